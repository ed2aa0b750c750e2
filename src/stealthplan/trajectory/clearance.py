"""The clearance field the fairing keeps the curve inside: signed distance (m) to the
impassable cells, from two exact Euclidean distance transforms on sub-cells.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy.ndimage import distance_transform_edt

from ..arrays import BoolArray, FloatArray
from .fields import Grid


@njit(cache=True, nogil=True)
def _edt_1d(f: FloatArray, d: FloatArray, v: npt.NDArray[np.int64], z: FloatArray) -> None:
    """Felzenszwalb & Huttenlocher's lower envelope: d[q] = min_p (q - p)^2 + f[p], exact
    for integer f (intersections are rationals far from the integers they are compared to)."""
    n = f.shape[0]
    k = 0
    while k < n and f[k] == np.inf:
        k += 1
    if k == n:
        d[:] = np.inf
        return
    v[0] = k
    z[0] = -np.inf
    z[1] = np.inf
    top = 0
    for q in range(k + 1, n):
        if f[q] == np.inf:
            continue
        while True:
            p = v[top]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
            if s <= z[top] and top > 0:
                top -= 1
            else:
                break
        if s <= z[top]:  # top == 0: q's parabola is lower everywhere
            v[0] = q
            z[1] = np.inf
            continue
        top += 1
        v[top] = q
        z[top] = s
        z[top + 1] = np.inf
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        p = v[j]
        d[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, nogil=True)
def _edt(mask: BoolArray, background: bool) -> FloatArray:
    """Euclidean distance (cells) from each cell to the nearest cell where ``mask`` equals
    ``background`` (0 there): the exact transform scipy.ndimage.distance_transform_edt gives
    for ``mask != background``, in O(cells)."""
    rows, cols = mask.shape
    n = max(rows, cols)
    d = np.empty(n)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1)
    sq = np.empty((rows, cols))
    # columns a block at a time, read and written row by row (a strided column walk over a
    # large grid misses the cache on every cell)
    blk = 16
    fb = np.empty((blk, rows))
    for c0 in range(0, cols, blk):
        nb = min(blk, cols - c0)
        for r in range(rows):
            for j in range(nb):
                fb[j, r] = 0.0 if mask[r, c0 + j] == background else np.inf
        for j in range(nb):
            _edt_1d(fb[j], d[:rows], v, z)
            for r in range(rows):  # a loop, not a slice copy (see search._astar_kernel)
                fb[j, r] = d[r]
        for r in range(rows):
            for j in range(nb):
                sq[r, c0 + j] = fb[j, r]
    out = np.empty((rows, cols))
    for r in range(rows):
        _edt_1d(sq[r], d[:cols], v, z)
        for c in range(cols):
            out[r, c] = math.sqrt(d[c])
    return out


@njit(cache=True, nogil=True)
def _signed(fine: BoolArray, d_free: FloatArray, d_obst: FloatArray, h: float) -> FloatArray:
    """The clearance field from the two transforms, in place of ``d_free`` (m)."""
    rows, cols = fine.shape
    for r in range(rows):
        for c in range(cols):
            if fine[r, c]:
                d_free[r, c] = (d_free[r, c] - 0.5) * h
            else:
                d_free[r, c] = -(d_obst[r, c] - 0.5) * h
    return d_free


#: Sub-cells a clearance field may hold (it is refined k x k, k <= 4, within this).
_SUBCELLS = 3_000_000

#: Fields of fewer sub-cells take scipy's transform (the same values, under a millisecond
#: there; the demo's are all below): the kernel, 2-4x faster on larger ones, then needs no
#: compiling on a first run of a small grid.
SCIPY_SUBCELLS = 100_000


def clearance_field(
    passable: BoolArray, cell: float, xy_m: FloatArray, buffer_m: float,
    max_subcells: int = _SUBCELLS, max_k: int = 4,
) -> Grid:
    """Signed distance (m) to the impassable cells around a polyline's bounding box.

    > 0 inside passable cells, 0 on their boundary; beyond the grid counts as impassable.
    Computed on cells split k x k (k <= 4) so convex obstacle corners are not rounded off
    by more than a fraction of a sub-cell, as a cell-centre distance transform would.
    """
    rows, cols = passable.shape
    lo = np.min(xy_m, axis=0) - buffer_m
    hi = np.max(xy_m, axis=0) + buffer_m
    c0 = int(math.floor(lo[0] / cell)) - 1
    c1 = int(math.ceil(hi[0] / cell)) + 1
    r0 = int(math.floor(rows - hi[1] / cell)) - 1
    r1 = int(math.ceil(rows - lo[1] / cell)) + 1
    # beyond the grid is impassable: a huge buffer (a huge turn radius) needs no more than a
    # two-cell rim of it; a box wholly off the grid (a fairing's control points can stray
    # past its edge) gets the rim and the grid's two nearest lines, not a negative window
    c0, r0 = min(max(c0, -2), cols - 2), min(max(r0, -2), rows - 2)
    c1, r1 = max(min(c1, cols + 2), c0 + 4), max(min(r1, rows + 2), r0 + 4)
    win = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    ra, rb = max(r0, 0), min(r1, rows)
    ca, cb = max(c0, 0), min(c1, cols)
    if ra < rb and ca < cb:
        win[ra - r0: rb - r0, ca - c0: cb - c0] = passable[ra:rb, ca:cb]
    if win.all():
        # no obstacle in sight: a constant clearance (the window's size) with no gradient;
        # the polyline's samples stay buffer_m inside the window, so farther ones are moot
        return Grid(np.full((2, 2), float(max(win.shape)) * cell), cell, c0 * cell,
                    (rows - r0) * cell)
    k = max_k
    while k > 1 and win.size * k * k > max_subcells:
        k -= 1
    fine = np.repeat(np.repeat(win, k, axis=0), k, axis=1) if k > 1 else win
    if fine.all() or not fine.any() or fine.size < SCIPY_SUBCELLS:
        # no feature to measure from (scipy's conventions then), or a small field
        d_free = distance_transform_edt(fine)
        d_obst = distance_transform_edt(~fine)
    else:
        # the two transforms are independent and the kernel releases the GIL
        with ThreadPoolExecutor(max_workers=2) as pool:
            f_free = pool.submit(_edt, fine, False)
            d_obst = _edt(fine, True)
            d_free = f_free.result()
    h = cell / k
    return Grid(_signed(fine, d_free, d_obst, h), h, c0 * cell, (rows - r0) * cell)
