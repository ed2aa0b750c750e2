"""Edges of the trajectory (section 5.2): line-of-sight string pulling of the grid path, the
eq. 11 middle-knot search, and resampling of the resulting polyline.
"""

from __future__ import annotations

import math
import types
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit, prange

from ..arrays import BoolArray, FloatArray
from ..radar import RiskField
from .objective import PARALLEL_CELLS
from .raster import clear_blocks, segment_clear, segment_clear_fast, segment_cost

#: Candidate edges whose costs the string pulling computes at once.
_SHORTCUT_BATCH = 8


def _shortcut_py(xy: np.ndarray, passable: np.ndarray, safe: np.ndarray, b: int,
                 rho: np.ndarray, cell: float, lam: float) -> np.ndarray:
    """Greedy string pulling: from each kept vertex, the farthest later vertex reachable by a
    clear segment whose cost is no more than the grid steps it replaces."""
    n = xy.shape[0]
    prefix = np.zeros(n)
    for i in range(1, n):
        prefix[i] = prefix[i - 1] + segment_cost(rho, xy[i - 1, 0], xy[i - 1, 1], xy[i, 0],
                                                 xy[i, 1], cell, lam)
    keep = np.zeros(n, dtype=np.int64)
    m = 0
    keep[m] = 0
    i = 0
    while i < n - 1:
        # The farthest j before the first blocked segment whose cost passes: find the
        # block, then test costs backwards from it (the first pass is the answer).
        stop = n
        for j in range(i + 2, n):
            if not segment_clear_fast(passable, safe, b, xy[i, 0], xy[i, 1], xy[j, 0],
                                      xy[j, 1], cell, 0.0):
                stop = j
                break
        # the costs of a batch of candidates at a time, on all cores; the first that
        # passes, in the serial (descending) order, is kept
        best = i + 1
        hi = stop - 1
        ok = np.zeros(_SHORTCUT_BATCH, dtype=np.bool_)
        while hi > i + 1 and best == i + 1:
            k_n = min(_SHORTCUT_BATCH, hi - i - 1)
            for k in prange(k_n):
                j = hi - k
                c = segment_cost(rho, xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1], cell, lam)
                ok[k] = c <= (prefix[j] - prefix[i]) * (1.0 + 1e-9) + 1e-9
            for k in range(k_n):
                if ok[k]:
                    best = hi - k
                    break
            hi -= k_n
        m += 1
        keep[m] = best
        i = best
    return keep[: m + 1]


def _variant(fn: Any, name: str) -> types.FunctionType:
    """A copy of ``fn`` named ``name`` (numba keys its cache by the function's qualified
    name: the serial and parallel kernels each get their own)."""
    f = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    f.__qualname__ = name
    f.__doc__ = fn.__doc__
    return f


#: The string pulling on all cores, and serially (prange is range there: the same result) for
#: grids below PARALLEL_CELLS, where it compiles in a third of the time.
_shortcut = njit(cache=True, parallel=True)(_variant(_shortcut_py, "_shortcut"))
_shortcut_serial = njit(cache=True)(_variant(_shortcut_py, "_shortcut_serial"))


def shortcut_path(
    grid_path_xy_m: FloatArray, *, risk: RiskField, passable: BoolArray, risk_weight: float
) -> FloatArray:
    """Line-of-sight reduction of a grid path to straight edges (vertices (k, 2)).

    An edge replaces grid steps only if every cell it touches is passable and its cost
    ``L + lambda * integral rho ds`` does not exceed theirs.
    """
    xy = np.ascontiguousarray(grid_path_xy_m, dtype=np.float64)
    rho = np.ascontiguousarray(risk.rho)  # float32 is read exactly: no 8 B/cell copy
    cell = float(risk.terrain.cell_size_m)
    pas = np.ascontiguousarray(passable)
    safe, b = clear_blocks(pas, cell)
    kernel = _shortcut if pas.size >= PARALLEL_CELLS else _shortcut_serial
    keep = kernel(xy, pas, safe, b, rho, cell, float(risk_weight))
    out: FloatArray = xy[keep]
    return out


def edge_risk_cost(
    a: npt.ArrayLike, b: npt.ArrayLike, risk: RiskField, *, risk_weight: float
) -> float:
    """Eq. 11 edge cost ``L * (1 + lambda * mean(rho at L/6, L/2, 5L/6))`` (m).

    rho at a point is ``sum_j alpha_j (R_max_j / d_j)^4`` (eq. 11's ``alpha_j / d^4`` in the
    normalised units of SPEC section 3), taken bilinear from the risk grid as the search does.
    """
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    length = float(np.hypot(*(pb - pa)))
    t = np.array([1.0 / 6.0, 0.5, 5.0 / 6.0])[:, None]
    pts = pa + t * (pb - pa)
    rho = risk.sample(pts[:, 0], pts[:, 1])
    return length * (1.0 + risk_weight * float(np.mean(rho)))


def middle_knots(
    vertices: FloatArray, *, risk: RiskField, passable: BoolArray, risk_weight: float,
    max_offset_cells: int = 6,
) -> FloatArray:
    """Section 5.2's middle-knot search: per edge, the point near it minimising eq. 11.

    Candidates lie at a third, half and two thirds of the edge, offset perpendicular by
    whole cells; a candidate must keep both half-edges clear, and is taken only if it lowers
    the edge's dense cost (length + lambda * exposure) too. Returns the polyline with the
    chosen middle knots inserted (edges without a better candidate stay straight).
    """
    cell = float(risk.terrain.cell_size_m)
    rho = np.ascontiguousarray(risk.rho)  # float32 is read exactly: no 8 B/cell copy
    pas = np.ascontiguousarray(passable)
    out = [vertices[0]]
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        if length < 3.0 * cell or not risk.radars:
            out.append(b)
            continue
        n = np.array([-d[1], d[0]]) / length
        best = edge_risk_cost(a, b, risk, risk_weight=risk_weight)
        best_pt = None
        for frac in (1.0 / 3.0, 0.5, 2.0 / 3.0):
            for k in range(-max_offset_cells, max_offset_cells + 1):
                if k == 0:
                    continue
                m = a + frac * d + k * cell * n
                c = (edge_risk_cost(a, m, risk, risk_weight=risk_weight)
                     + edge_risk_cost(m, b, risk, risk_weight=risk_weight))
                if c < best and segment_clear(pas, a[0], a[1], m[0], m[1], cell) and \
                        segment_clear(pas, m[0], m[1], b[0], b[1], cell):
                    best, best_pt = c, m
        if best_pt is not None:
            dense_old = segment_cost(rho, a[0], a[1], b[0], b[1], cell, risk_weight)
            dense_new = (segment_cost(rho, a[0], a[1], best_pt[0], best_pt[1], cell, risk_weight)
                         + segment_cost(rho, best_pt[0], best_pt[1], b[0], b[1], cell,
                                        risk_weight))
            if dense_new < dense_old:
                out.append(best_pt)
        out.append(b)
    return np.array(out)


def resample_polyline(poly: FloatArray, spacing_m: float) -> FloatArray:
    """Points along ``poly`` at equal arc-length spacing close to ``spacing_m``, ends exact;
    at least four points."""
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    n = max(3, int(math.ceil(total / spacing_m)))
    q = np.linspace(0.0, total, n + 1)
    out = np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])
    out[0], out[-1] = poly[0], poly[-1]
    return out
