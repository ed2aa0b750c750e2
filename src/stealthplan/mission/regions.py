"""The 8-connected regions of a raster mask (rows north to south) and their outlines, for
the fences: labels from row runs (as ``ndimage.label`` numbers them), holes filled, boundary
cells, and a smooth outer ring traced with contourpy (the 0.5 level of the region blurred by
one cell, after filling holes and diagonal-only contacts: the mid-line of the cell staircase).

The compiled kernels give exactly what scipy's labelling, hole filling and erosion give (tests
compare them); they do the work once per region from its runs, 4-5x faster than scipy. Below
:data:`SCIPY_CELLS` scipy itself does it: a few milliseconds there (5 ms on the demo), and a
first run after an install does not compile the kernels (2 CPU-s).
"""

from __future__ import annotations

import contourpy
import numpy as np
from numba import njit
from scipy import ndimage

from ..arrays import BoolArray, FloatArray, IntArray
from .polygon import area2


@njit(cache=True, nogil=True)
def _edge_cells(region: BoolArray, row: IntArray, start: IntArray,
                stop: IntArray) -> tuple[IntArray, IntArray]:
    """Rows, columns (row-major) of the region's cells with a 4-neighbour outside it or past
    the array's edge, ``np.nonzero(region & ~binary_erosion(region, border_value=0))``, from
    the region's maximal runs (row-major) in the same array: a run's two ends, and the cells
    between them with a gap above or below."""
    h = region.shape[0]
    total = 0
    for r in range(row.shape[0]):
        total += stop[r] - start[r]
    rows = np.empty(total, dtype=np.intp)
    cols = np.empty(total, dtype=np.intp)
    cnt = 0
    for r in range(row.shape[0]):
        i, s, e = row[r], start[r], stop[r]
        whole = i == 0 or i == h - 1
        for j in range(s, e):
            if whole or j == s or j == e - 1 or not (region[i - 1, j] and region[i + 1, j]):
                rows[cnt] = i
                cols[cnt] = j
                cnt += 1
    return rows[:cnt].copy(), cols[:cnt].copy()


@njit(cache=True, nogil=True)
def _fill_holes(region: BoolArray) -> BoolArray:
    """``ndimage.binary_fill_holes``: background not 4-connected to the outside is filled."""
    nr, nc = region.shape
    reach = np.zeros((nr, nc), dtype=np.bool_)
    stack = np.empty(nr * nc, dtype=np.int64)
    top = 0
    for i in range(nr):
        for j in range(nc):
            if (i == 0 or j == 0 or i == nr - 1 or j == nc - 1) and not region[i, j] \
                    and not reach[i, j]:
                reach[i, j] = True
                stack[top] = i * nc + j
                top += 1
    while top > 0:
        top -= 1
        i, j = divmod(stack[top], nc)
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            a, b = i + di, j + dj
            if 0 <= a < nr and 0 <= b < nc and not region[a, b] and not reach[a, b]:
                reach[a, b] = True
                stack[top] = a * nc + b
                top += 1
    return ~reach


@njit(cache=True, nogil=True)
def _row_runs(mask: BoolArray) -> tuple[IntArray, IntArray, IntArray]:
    """Row, first and past-last column of every horizontal run of True cells, row-major."""
    nr, nc = mask.shape
    n = 0
    for i in range(nr):
        prev = False
        for j in range(nc):
            v = mask[i, j]
            if v and not prev:
                n += 1
            prev = v
    row = np.empty(n, dtype=np.intp)
    start = np.empty(n, dtype=np.intp)
    stop = np.empty(n, dtype=np.intp)
    n = 0
    for i in range(nr):
        prev = False
        for j in range(nc):
            v = mask[i, j]
            if v and not prev:
                row[n] = i
                start[n] = j
            elif prev and not v:
                stop[n] = j
                n += 1
            prev = v
        if prev:
            stop[n] = nc
            n += 1
    return row, start, stop


@njit(cache=True, nogil=True)
def _root(parent: IntArray, x: int | np.int64) -> int | np.int64:
    while parent[x] != x:
        parent[x] = parent[parent[x]]  # path halving
        x = parent[x]
    return x


@njit(cache=True, nogil=True)
def _run_components(row: IntArray, start: IntArray,
                    stop: IntArray) -> tuple[IntArray, int]:
    """8-connected component of each run (0..n-1, numbered in order of the component's first
    run, i.e. of its first cell row-major, as ``ndimage.label`` numbers them) and n."""
    n = row.shape[0]
    parent = np.arange(n)
    # np.int64, not a literal 0: a literal would compile _root once more (numba types a call
    # on a constant as a separate specialisation)
    k = np.int64(0)
    r = np.int64(0)
    while r < n:
        i = row[r]
        first = r
        while k < first and row[k] < i - 1:  # the previous row's runs are [k, first)
            k += 1
        while r < n and row[r] == i:
            s, e = start[r], stop[r]
            while k < first and stop[k] < s:  # ends left of the diagonal contact
                k += 1
            kk = k
            while kk < first and start[kk] <= e:
                a, b = _root(parent, r), _root(parent, kk)
                if a < b:
                    parent[b] = a
                elif b < a:
                    parent[a] = b
                kk += 1
            if kk > k:  # the last one touched may touch the next run too
                k = kk - 1
            r += 1
        k = first
    comp = np.empty(n, dtype=np.intp)
    m = 0
    for q in range(n):
        rt = _root(parent, q)  # the smallest run of the component: union keeps the least
        if rt == q:
            comp[q] = m
            m += 1
        else:
            comp[q] = comp[rt]
    return comp, m


@njit(cache=True, nogil=True)
def _label_runs(mask: BoolArray) -> tuple[IntArray, IntArray, IntArray, IntArray, int]:
    """The runs of ``mask`` (row, start, stop) and the component of each (``_run_components``)."""
    row, start, stop = _row_runs(mask)
    comp, n = _run_components(row, start, stop)
    return row, start, stop, comp, n


@njit(cache=True, nogil=True)
def _paint(row: IntArray, start: IntArray, stop: IntArray, h: int,
           w: int) -> BoolArray:
    out = np.zeros((h, w), dtype=np.bool_)
    for r in range(row.shape[0]):
        out[row[r], start[r]:stop[r]] = True
    return out


@njit(cache=True, nogil=True)
def _region_cells(row: IntArray, start: IntArray, stop: IntArray, h: int,
                  w: int) -> tuple[BoolArray, BoolArray, IntArray, IntArray]:
    """A region's cells in its h x w box from its runs, the same with holes filled, and its
    boundary cells (rows, columns)."""
    region = _paint(row, start, stop, h, w)
    er, ec = _edge_cells(region, row, start, stop)
    return region, _fill_holes(region), er, ec


#: masks of fewer cells go through scipy.ndimage (the same result, no kernel to compile)
SCIPY_CELLS = 1_000_000

Regions = list[tuple[int, int, BoolArray, BoolArray, IntArray, IntArray]]


def _scipy_region_masks(mask: BoolArray) -> Regions:
    """:func:`region_masks` by scipy.ndimage: label, find_objects, fill holes, erosion."""
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    out: Regions = []
    for lab, box in enumerate(ndimage.find_objects(labels), start=1):
        region = labels[box] == lab
        er, ec = np.nonzero(region & ~ndimage.binary_erosion(region, border_value=0))
        out.append((box[0].start, box[1].start, region, ndimage.binary_fill_holes(region),
                    er.astype(np.intp), ec.astype(np.intp)))
    return out


def region_masks(mask: BoolArray, *, compiled: bool | None = None) -> Regions:
    """(first row, first column, cells, cells with holes filled, boundary cells' rows,
    columns) of each 8-connected region in its bounding box, in ``ndimage.label`` order:
    ``labels[box] == lab`` for the boxes of ``find_objects``; boundary cells as
    ``_edge_cells`` (box coordinates). By the kernels from :data:`SCIPY_CELLS` on, by scipy
    below (``compiled`` forces one or the other; both give the same)."""
    if not (mask.size >= SCIPY_CELLS if compiled is None else compiled):
        return _scipy_region_masks(np.asarray(mask, dtype=bool))
    row, start, stop, comp, n = _label_runs(np.ascontiguousarray(mask, dtype=bool))
    order = np.argsort(comp, kind="stable")  # row-major within each region
    bounds = np.searchsorted(comp[order], np.arange(n + 1))
    out: Regions = []
    for m in range(n):
        sel = order[bounds[m]:bounds[m + 1]]
        r0, c0 = int(row[sel[0]]), int(start[sel].min())
        rr, s, e = row[sel] - r0, start[sel] - c0, stop[sel] - c0
        out.append((r0, c0, *_region_cells(rr, s, e, int(rr[-1]) + 1, int(e.max()))))
    return out


def _close_diagonals(region: BoolArray) -> BoolArray:
    """Fill every 2x2 block whose cells touch only diagonally, so the traced boundary has no
    saddle (where a contour may split one region into two rings). Only adds cells."""
    r = region.copy()
    while True:
        a, b, c, d = r[:-1, :-1], r[:-1, 1:], r[1:, :-1], r[1:, 1:]
        saddle = (a & d & ~b & ~c) | (b & c & ~a & ~d)
        if not saddle.any():
            return r
        for dr in (0, 1):
            for dc in (0, 1):
                r[dr:dr + saddle.shape[0], dc:dc + saddle.shape[1]] |= saddle


def outer_ring(filled: BoolArray, r0: int, c0: int, n_rows: int, cell: float) -> FloatArray:
    """A smooth outer boundary of one region (CCW, local metres): the 0.5 contour of the
    region (``filled``: its holes filled; diagonal-only contacts are filled here) blurred by
    one cell, which follows the mid-line of the cell staircase. Containment comes from the
    offset applied afterwards."""
    z = np.pad(_close_diagonals(filled), 3).astype(np.float64)
    z = ndimage.gaussian_filter(z, sigma=1.0, mode="constant")
    x = (c0 - 3 + np.arange(z.shape[1]) + 0.5) * cell
    y = (n_rows - (r0 - 3) - np.arange(z.shape[0]) - 0.5) * cell
    lines = contourpy.contour_generator(x, y, z, line_type="Separate").lines(0.5)
    rings = [np.asarray(ln)[:-1] for ln in lines if len(ln) >= 4]
    if not rings:  # a lone cell blurs below 0.5: trace the cell's own diamond instead
        return np.array([[(c0 + 0.5) * cell, (n_rows - r0 - 1) * cell],
                         [(c0 + 1) * cell, (n_rows - r0 - 0.5) * cell],
                         [(c0 + 0.5) * cell, (n_rows - r0) * cell],
                         [c0 * cell, (n_rows - r0 - 0.5) * cell]])
    ring = max(rings, key=lambda r: abs(area2(r)))
    return ring if area2(ring) > 0 else ring[::-1]
