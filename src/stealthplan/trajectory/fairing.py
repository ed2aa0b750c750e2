"""Fairing: the penalty optimisation of the control points around the faults (section 5.2),
round after round with rising constraint weights and widening windows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy import sparse

from ..arrays import FloatArray
from .bspline import DEGREE, basis_derivatives, clamped_knots, find_span
from .fields import Grid, Grids
from .lbfgs import minimize_lbfgs
from .objective import FairingObjective


def _design_matrices(
    knots: FloatArray, n_ctrl: int, per_span: int
) -> tuple[sparse.csr_matrix, sparse.csr_matrix, sparse.csr_matrix, FloatArray]:
    us, dus = [], []
    for s in range(DEGREE, n_ctrl):
        a, b = knots[s], knots[s + 1]
        if b > a:
            us.append(a + (np.arange(per_span) + 0.5) * (b - a) / per_span)
            dus.append(np.full(per_span, (b - a) / per_span))
    u = np.concatenate(us)
    span = find_span(knots, n_ctrl, u)
    ders = basis_derivatives(knots, span, u, 2)  # (3, 4, N)
    rows = np.repeat(np.arange(u.size), 4)
    cols = (span[:, None] - DEGREE + np.arange(4)[None, :]).ravel()
    mats = [sparse.csr_matrix((ders[k].T.ravel(), (rows, cols)), shape=(u.size, n_ctrl))
            for k in range(3)]
    return mats[0], mats[1], mats[2], np.concatenate(dus)


def _fault_windows(
    u_bad: FloatArray, n_ctrl: int, half: int
) -> list[tuple[int, int]]:
    """Runs [a, b] of interior control points within ``half`` of the spans holding the
    parameters ``u_bad``; runs whose spans would touch are merged."""
    span = np.clip(np.floor(u_bad).astype(np.intp) + DEGREE, DEGREE, n_ctrl - 1)
    out: list[tuple[int, int]] = []
    for s in np.unique(span).tolist():
        a = max(1, s - DEGREE - half)
        b = min(n_ctrl - 2, s + half)
        if out and a <= out[-1][1] + DEGREE + 1:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def fair_control_points(
    ctrl0: FloatArray, *, field: Callable[[FloatArray, bool], Grid], rho: Grid, kappa_t: float,
    margin_m: float, spacing_m: float, risk_weight: float,
    faults: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]] | None,
    exposed: FloatArray, half: int,
    rounds: int = 6, per_span: int = 8, ftol: float = 1e-7,
    maxiter: int = 400, safe: FloatArray | None = None, chunk_spans: int = 0,
    deadline: float | None = None,
) -> tuple[FloatArray, bool]:
    """Optimise the control points around the faults (``faults(p)``: parameters u of the
    failing samples) with rising constraint weights and widening windows until none is left;
    the first round also takes the stretches ``exposed`` (parameters u) to lower their cost.
    Without ``faults``, one round over all interior points (a coarse level: never "done").

    Control points away from every fault and exposure keep their place, so the work follows
    the number of problem spots, not the length of the route. ``field(box, long)`` is the
    clearance field for the control points ``box`` of a window (or, in windows longer than
    ``chunk_spans`` spans, of a chunk of that many spans); ``faults`` also gives the
    parameters and points of cell faults. A cell fault still in place after a round at a
    raised weight means the curve is caught across an obstacle (a thin ridge pulls it both
    ways): its window is laid back on the ``safe`` polyline, once, and the rounds go on.
    With ``deadline`` (``time.monotonic()``), no round starts after it (not done then)."""
    n = ctrl0.shape[0]
    p = ctrl0.copy()
    if faults is None:
        u_bad = np.arange(n - DEGREE, dtype=np.float64)
        rounds = 1
    else:
        u_bad, cells_u, cells = faults(p)
        if u_bad.size == 0 and exposed.size == 0:
            return p, True
        u_bad = np.concatenate([u_bad, exposed])
    b0, b1, b2, du = _design_matrices(clamped_knots(n), n, per_span)
    length0 = float(np.sum(np.hypot(*np.diff(ctrl0, axis=0).T)))
    w = 1.0
    relaid = False
    for k in range(rounds):
        if (k or faults is not None) and deadline is not None and time.monotonic() > deadline:
            return p, False
        windows = _fault_windows(u_bad, n, half)
        free = np.concatenate([np.arange(a, b + 1) for a, b in windows])
        rows: list[npt.NDArray[np.intp]] = []
        sdf: list[tuple[int, int, Grid]] = []
        r = 0
        for a, b in windows:
            # span s (knots s..s+1) is moved by control points s-3..s: the samples of
            # spans a..b+3 (the clamped ends included) are those the window changes
            s0, s1 = max(a, DEGREE), min(b + DEGREE, n - 1)
            rows.append(np.arange((s0 - DEGREE) * per_span, (s1 - DEGREE + 1) * per_span))
            # B-spline samples stay in their control points' convex hull: the box of the
            # points of the spans (plus how far they may move) bounds where a field is read
            step = chunk_spans if 0 < chunk_spans < s1 - s0 + 1 else s1 - s0 + 1
            for c0 in range(s0, s1 + 1, step):
                c1 = min(c0 + step - 1, s1)
                m = (c1 - c0 + 1) * per_span
                sdf.append((r, r + m, field(p[c0 - DEGREE: c1 + 1], step < s1 - s0 + 1)))
                r += m
        idx = np.concatenate(rows)
        obj = FairingObjective(b0[idx], b1[idx], b2[idx], du[idx], p.copy(), free, Grids(sdf),
                               rho, kappa_t, margin_m, spacing_m, risk_weight,
                               max(length0, 1.0), per_span, w)
        z = minimize_lbfgs(obj, p[free].ravel().copy(), maxiter=maxiter,
                           first_step=0.05 * spacing_m, ftol=ftol)
        p[free] = z.reshape(-1, 2)
        if faults is None:
            return p, False
        prev = cells
        u_bad, cells_u, cells = faults(p)
        if u_bad.size == 0:
            return p, True
        if safe is not None and not relaid and w > 1.0 and cells.size and prev.size:
            near = np.min(np.hypot(cells[:, None, 0] - prev[None, :, 0],
                                   cells[:, None, 1] - prev[None, :, 1]), axis=1) < spacing_m
            spans = np.floor(cells_u[near]).astype(np.intp) + DEGREE
            for a, b in windows:
                if np.any((spans >= a) & (spans <= b + DEGREE)):
                    p[a: b + 1] = _points_along(safe, p[a - 1], p[b + 1], b - a + 1)
                    relaid = True
            if relaid:
                u_bad, cells_u, cells = faults(p)
                if u_bad.size == 0:  # laid back, the windows are already flyable
                    return p, True
                w = 0.1  # the relaid windows start again at weight 1
        w *= 10.0
        half = int(math.ceil(1.5 * half))
    return p, False


def _points_along(poly: FloatArray, a: FloatArray, b: FloatArray, k: int) -> FloatArray:
    """``k`` points evenly along ``poly`` strictly between its points nearest ``a`` and ``b``
    (by arc length; the chord a-b if they project in the wrong order)."""
    d = poly[1:] - poly[:-1]
    seg = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(seg)])

    def project(q: FloatArray) -> float:
        t = np.clip(np.einsum("ij,ij->i", q - poly[:-1], d) / np.maximum(seg**2, 1e-300), 0, 1)
        e = poly[:-1] + t[:, None] * d - q
        i = int(np.argmin(np.hypot(e[:, 0], e[:, 1])))
        return float(s[i] + t[i] * seg[i])

    sa, sb = project(a), project(b)
    if not sb > sa:
        f = np.linspace(0.0, 1.0, k + 2)[1:-1, None]
        out: FloatArray = a + f * (b - a)
        return out
    q = np.linspace(sa, sb, k + 2)[1:-1]
    return np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])
