"""Polygon geometry for the fences (local metres): point in polygon, simplicity, crossings and
clearance, containment of cell squares, Douglas-Peucker simplification, the outward offset,
and how far points lie outside. Decided in floating point: ``tests/test_fence.py`` checks
each verdict against exact rational arithmetic; they agree except for a cell within rounding
(1e-9 of a cell) of an edge, where the answer may be "not contained", the safe side for a
fence.

The compiled kernels are ports of the vectorised forms (and of matplotlib's point-in-path
test) with the same arithmetic, so every decision is the one those make, bit for bit.

Why one module past 500 lines: the kernels share a handful of predicates (crossing, segment
hit, NaN-propagating min/max) whose arithmetic must be the same in each verdict, and the
vectorised twins in ``polygon_vec`` mirror them by name; splitting them would put the same
predicate behind two imports.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import BoolArray, FloatArray, IntArray
from .polygon_vec import outside_parts, simplify_idx


def area2(p: FloatArray) -> float:
    x, y = p[:, 0], p[:, 1]
    return float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


# ------------------------------------------------------------------ compiled geometry kernels


@njit(cache=True, nogil=True)
def _dp_keep(p: FloatArray, first: int | np.int64, n: int, tol: float,
             keep: BoolArray) -> None:
    """Douglas-Peucker on the open chain p[first], p[first + 1], ... (n points, indices
    modulo len(p)): marks the kept chain indices (ends included) in ``keep``. Distances are
    |cross| / hypot as in the vectorised form, and the first maximum wins (np.argmax)."""
    m = p.shape[0]
    keep[0] = True
    keep[n - 1] = True
    # Every push but the first comes in a pair from a newly kept interior index.
    sa = np.empty(2 * n + 2, dtype=np.int64)
    sb = np.empty(2 * n + 2, dtype=np.int64)
    sa[0], sb[0] = 0, n - 1
    top = 1
    while top > 0:
        top -= 1
        a, b = sa[top], sb[top]
        if b <= a + 1:
            continue
        pa, pb = (first + a) % m, (first + b) % m
        sx, sy = p[pb, 0] - p[pa, 0], p[pb, 1] - p[pa, 1]
        L = math.hypot(sx, sy)
        k = -1
        best = 0.0
        for i in range(a + 1, b):
            q = (first + i) % m
            rx, ry = p[q, 0] - p[pa, 0], p[q, 1] - p[pa, 1]
            d = math.hypot(rx, ry) if L == 0.0 else abs(sx * ry - sy * rx) / L
            if d != d:  # np.argmax stops at the first NaN
                k, best = i, d
                break
            if k < 0 or d > best:
                k, best = i, d
        if best > tol:
            keep[k] = True
            sa[top], sb[top] = a, k
            sa[top + 1], sb[top + 1] = k, b
            top += 2


@njit(cache=True, nogil=True)
def _inside(poly: FloatArray, pts: FloatArray) -> BoolArray:
    """matplotlib's ``Path(poly).contains_points(pts)`` (the crossings-multiply test of its
    _path.h, implicitly closed, same comparisons): True strictly per that rule."""
    n, m = poly.shape[0], pts.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    if n < 3:
        return out
    for i in range(m):
        tx, ty = pts[i, 0], pts[i, 1]
        if not (math.isfinite(tx) and math.isfinite(ty)):
            continue
        vtx0, vty0 = poly[0, 0], poly[0, 1]
        yflag0 = vty0 >= ty
        flag = False
        for k in range(1, n + 1):
            k1 = k if k < n else 0
            vtx1, vty1 = poly[k1, 0], poly[k1, 1]
            yflag1 = vty1 >= ty
            if yflag0 != yflag1:
                if ((vty1 - ty) * (vtx0 - vtx1) >= (vtx1 - tx) * (vty0 - vty1)) == yflag1:
                    flag = not flag
            yflag0 = yflag1
            vtx0, vty0 = vtx1, vty1
        out[i] = flag
    return out


@njit(cache=True, nogil=True)
def _seg_dist(poly: FloatArray, k: int, px: float, py: float) -> float:
    """Distance (m) of (px, py) to edge k of the closed polyline ``poly``."""
    n = poly.shape[0]
    ax, ay = poly[k, 0], poly[k, 1]
    k2 = k + 1 if k + 1 < n else 0
    bx, by = poly[k2, 0] - ax, poly[k2, 1] - ay
    dx, dy = px - ax, py - ay
    L2 = bx * bx + by * by
    t = min(max((dx * bx + dy * by) / L2, 0.0), 1.0) if L2 > 0 else 0.0
    return math.hypot(dx - t * bx, dy - t * by)


@njit(cache=True, nogil=True)
def _far_outside(poly: FloatArray, pts: FloatArray, order: IntArray,
                 scale: float) -> IntArray:
    """Indices (ascending) of the points outside ``poly`` whose distance to its boundary is
    within 1e-9 (1 + top + scale) of the largest such distance ``top``; empty if none is
    outside. A point's scan over the edges stops once it is below the running threshold:
    it cannot be selected, and it is rescanned in full should the final threshold fall to
    its partial minimum, so the selection is the one full scans of every point give. Points
    are visited in ``order`` (a permutation; along the boundary, each scan starts at the
    edge nearest the previous point, and ends after ~1.5 edges instead of ~9)."""
    n, m = poly.shape[0], pts.shape[0]
    outside = ~_inside(poly, pts)
    near = np.empty(m)  # full distance, or an upper bound of it where the scan stopped
    full = np.zeros(m, dtype=np.bool_)
    top = -np.inf
    thr = -np.inf
    start = 0
    for p in order:
        if not outside[p]:
            continue
        px, py = pts[p, 0], pts[p, 1]
        best = np.inf
        kbest = start
        stopped = False
        for j in range(n):
            k = start + j
            if k >= n:
                k -= n
            d = _seg_dist(poly, k, px, py)
            if d < best:
                best, kbest = d, k
                if best < thr:
                    stopped = True
                    break
        start = kbest
        near[p] = best
        if not stopped:
            full[p] = True
            if best > top:
                top = best
                thr = top - 1e-9 * (1.0 + top + scale)
    if top == -np.inf:
        return np.zeros(0, dtype=np.intp)
    while True:
        thr = top - 1e-9 * (1.0 + top + scale)
        again = False
        for p in range(m):
            if outside[p] and not full[p] and near[p] >= thr:
                best = np.inf
                for k in range(n):
                    best = min(best, _seg_dist(poly, k, pts[p, 0], pts[p, 1]))
                near[p] = best
                full[p] = True
                if best > top:
                    top = best
                    again = True
        if not again:
            break
    cnt = 0
    for p in range(m):
        if full[p] and near[p] >= thr:
            cnt += 1
    idx = np.empty(cnt, dtype=np.intp)
    cnt = 0
    for p in range(m):
        if full[p] and near[p] >= thr:
            idx[cnt] = p
            cnt += 1
    return idx


@njit(cache=True, nogil=True)
def _outside_parts(poly: FloatArray, pts: FloatArray, order: IntArray,
                   scale: float) -> tuple[IntArray, IntArray]:
    """The candidates of ``_far_outside`` and the edges within its margin of each
    candidate's nearest-edge distance: the only edges that can hold a candidate's minimum
    when the distances carry rounding << margin."""
    idx = _far_outside(poly, pts, order, scale)
    n = poly.shape[0]
    near = np.zeros(n, dtype=np.bool_)
    if idx.shape[0] == 0:
        return idx, np.nonzero(near)[0]
    d = np.empty((idx.shape[0], n))
    top = -np.inf
    for c in range(idx.shape[0]):
        p = idx[c]
        best = np.inf
        for k in range(n):
            d[c, k] = _seg_dist(poly, k, pts[p, 0], pts[p, 1])
            best = min(best, d[c, k])
        top = max(top, best)
    margin = 1e-9 * (1.0 + top + scale)
    for c in range(idx.shape[0]):
        lo = d[c, 0]  # d[c].min(), NaN if any is (a loop: np.min compiles a generic take)
        for k in range(1, n):
            v = d[c, k]
            if v != v or lo != lo:
                lo = np.nan
            elif v < lo:
                lo = v
        lim = lo + margin
        for k in range(n):
            if d[c, k] <= lim:
                near[k] = True
    return idx, np.nonzero(near)[0]


@njit(cache=True, nogil=True)
def _cross1(ox: float, oy: float, ax: float, ay: float, bx: float,
            by: float) -> float:
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, nogil=True)
def _nmin(a: float, b: float) -> float:
    """np.minimum: NaN if either is."""
    if a != a or b != b:
        return np.nan
    return a if a <= b else b


@njit(cache=True, nogil=True)
def _nmax(a: float, b: float) -> float:
    """np.maximum: NaN if either is."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b


@njit(cache=True, nogil=True)
def _seg_hit(ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float,
             dy: float) -> bool:
    """One pair of ``polygon_vec.segments_intersect``: closed segments ab and cd meet."""
    d1 = _cross1(cx, cy, dx, dy, ax, ay)
    d2 = _cross1(cx, cy, dx, dy, bx, by)
    d3 = _cross1(ax, ay, bx, by, cx, cy)
    d4 = _cross1(ax, ay, bx, by, dx, dy)
    if d1 == 0 and d2 == 0:  # collinear: overlapping extents
        ox = (_nmin(ax, bx) <= _nmax(cx, dx)) and (_nmin(cx, dx) <= _nmax(ax, bx))
        oy = (_nmin(ay, by) <= _nmax(cy, dy)) and (_nmin(cy, dy) <= _nmax(ay, by))
        return ox and oy
    return d1 * d2 <= 0 and d3 * d4 <= 0


@njit(cache=True, nogil=True)
def _is_simple(poly: FloatArray) -> bool:
    n = poly.shape[0]
    if n < 3:
        return False
    for i in range(n):
        i2 = i + 1 if i + 1 < n else 0
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            j2 = j + 1 if j + 1 < n else 0
            if _seg_hit(poly[i, 0], poly[i, 1], poly[i2, 0], poly[i2, 1],
                        poly[j, 0], poly[j, 1], poly[j2, 0], poly[j2, 1]):
                return False
    return True


@njit(cache=True, nogil=True)
def _path_hits(poly: FloatArray, path: FloatArray) -> bool:
    """Does any segment of the open polyline ``path`` meet any edge of the closed ``poly``?"""
    n = poly.shape[0]
    for i in range(path.shape[0] - 1):
        for j in range(n):
            j2 = j + 1 if j + 1 < n else 0
            if _seg_hit(path[i, 0], path[i, 1], path[i + 1, 0], path[i + 1, 1],
                        poly[j, 0], poly[j, 1], poly[j2, 0], poly[j2, 1]):
                return True
    return False


@njit(cache=True, nogil=True)
def _edges_hit_cells(poly: FloatArray, lo: FloatArray,
                     c: float) -> bool:
    """Does any polygon edge meet any closed cell square [lo, lo + c]? (Liang-Barsky, the
    vectorised form's arithmetic: t in [0, 1], NaN-propagating min/max.)"""
    n = poly.shape[0]
    for e in range(n):
        e2 = e + 1 if e + 1 < n else 0
        a0, a1 = poly[e, 0], poly[e, 1]
        d0, d1 = poly[e2, 0] - a0, poly[e2, 1] - a1
        for b in range(lo.shape[0]):
            t0, t1 = 0.0, 1.0
            for ax in range(2):
                a = a0 if ax == 0 else a1
                dd = d0 if ax == 0 else d1
                blo = lo[b, ax]
                bhi = blo + c
                if dd == 0:
                    inside = a >= blo and a <= bhi
                    tmin = -np.inf if inside else np.inf
                    tmax = np.inf if inside else -np.inf
                else:
                    ta, tb = (blo - a) / dd, (bhi - a) / dd
                    tmin, tmax = _nmin(ta, tb), _nmax(ta, tb)
                t0 = _nmax(t0, tmin)
                t1 = _nmin(t1, tmax)
            if t0 <= t1:
                return True
    return False


@njit(cache=True, nogil=True)
def _all_inside(poly: FloatArray, pts: FloatArray) -> bool:
    ins = _inside(poly, pts)
    for i in range(ins.shape[0]):  # np.all, as a loop (one generic kernel less to compile)
        if not ins[i]:
            return False
    return True


@njit(cache=True, nogil=True)
def _clear(poly: FloatArray, path: FloatArray) -> bool:
    """``clear_of``: no path vertex inside, no path segment meeting an edge."""
    if path.shape[0] == 0:
        return True
    ins = _inside(poly, path)
    for i in range(ins.shape[0]):  # np.any, as a loop
        if ins[i]:
            return False
    return path.shape[0] < 2 or not _path_hits(poly, path)


@njit(cache=True, nogil=True)
def verify_polygon(poly: FloatArray, corners: FloatArray, lo: FloatArray, c: float,
            path: FloatArray) -> int:
    """0: not simple or a cell not inside; 1: a fence that touches ``path``; 2: a fence."""
    if not _is_simple(poly) or not _all_inside(poly, corners) or _edges_hit_cells(poly, lo, c):
        return 0
    return 2 if _clear(poly, path) else 1


# ------------------------------------------------------------------------ public geometry


@njit(cache=True, nogil=True)
def _simplify_idx(p: FloatArray, tol: float) -> IntArray:
    """Indices of ``simplify_ring(p, tol)`` for a ring of more than 3 points: split at the
    point farthest from p[0] (the first such, as np.argmax), Douglas-Peucker on the chains
    p[0..far] and p[far..], p[0]."""
    n = p.shape[0]
    far = 0
    dmax = 0.0
    for i in range(n):
        d = math.hypot(p[i, 0] - p[0, 0], p[i, 1] - p[0, 1])
        if d != d:
            far = i
            break
        if i == 0 or d > dmax:
            far, dmax = i, d
    ka = np.zeros(far + 1, dtype=np.bool_)
    _dp_keep(p, np.int64(0), far + 1, tol, ka)  # not a literal 0: one specialisation
    kb = np.zeros(n - far + 1, dtype=np.bool_)
    _dp_keep(p, far, n - far + 1, tol, kb)
    cnt = 0
    for i in range(far + 1):
        cnt += ka[i]
    for i in range(1, n - far):
        cnt += kb[i]
    out = np.empty(cnt, dtype=np.intp)
    cnt = 0
    for i in range(far + 1):
        if ka[i]:
            out[cnt] = i
            cnt += 1
    for i in range(1, n - far):
        if kb[i]:
            out[cnt] = far + i
            cnt += 1
    return out


def simplify_indices(p: FloatArray, tol: float, *, compiled: bool = True) -> IntArray:
    """Indices of ``simplify_ring(p, tol)`` into the contiguous float ring ``p`` (by the
    kernel, or the same by :mod:`.polygon_vec` where not ``compiled``)."""
    if len(p) <= 3:
        return np.arange(len(p))
    if not compiled:
        return simplify_idx(p, tol)
    out: IntArray = _simplify_idx(p, tol)
    return out


def simplify_ring(ring: FloatArray, tol: float, *, compiled: bool = True) -> FloatArray:
    """Douglas-Peucker on a closed ring (not repeated at the end), split at two far vertices."""
    p = np.ascontiguousarray(ring, dtype=np.float64)
    out: FloatArray = p[simplify_indices(p, tol, compiled=compiled)]
    return out


OffsetFrame = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


def offset_frame(p: FloatArray) -> OffsetFrame:
    """Unit tangents in/out, outward normals in/out and their cosine at each vertex."""
    e_in = p - np.roll(p, 1, axis=0)  # edge arriving at each vertex
    e_out = np.roll(p, -1, axis=0) - p
    t1 = e_in / np.hypot(e_in[:, 0], e_in[:, 1])[:, None]
    t2 = e_out / np.hypot(e_out[:, 0], e_out[:, 1])[:, None]
    n1 = np.column_stack([t1[:, 1], -t1[:, 0]])  # outward normal of a CCW ring
    n2 = np.column_stack([t2[:, 1], -t2[:, 0]])
    c = np.array([float(np.dot(n1[k], n2[k])) for k in range(len(p))], dtype=np.float64)
    return t1, t2, n1, n2, c


def offset_apply(p: FloatArray, frame: OffsetFrame, d: float) -> FloatArray:
    t1, t2, n1, n2, c = frame
    mit = 1.0 + c > 0.5  # miter length d * sqrt(2 / (1 + c)) <= 2d
    sq = ~mit
    count = np.where(mit, 1, 2)
    at = np.cumsum(count) - count
    out = np.empty((int(count.sum()), 2))
    out[at[mit]] = p[mit] + d * (n1[mit] + n2[mit]) / (1.0 + c[mit])[:, None]
    out[at[sq]] = p[sq] + d * n1[sq] + d * t1[sq]
    out[at[sq] + 1] = p[sq] + d * n2[sq] - d * t2[sq]
    return out


def offset_ring(ring: FloatArray, d: float) -> FloatArray:
    """Counter-clockwise ring moved outward by ``d`` (m): mitred, squared past a 2x miter."""
    p = np.asarray(ring, dtype=np.float64)
    return offset_apply(p, offset_frame(p), d)


def _f64(a: npt.ArrayLike) -> FloatArray:
    out: FloatArray = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
    return out


def is_simple(poly: FloatArray) -> bool:
    """True if no two non-adjacent edges of the closed polygon meet."""
    return bool(_is_simple(_f64(poly)))


def points_in_polygon(poly: FloatArray, pts: FloatArray) -> BoolArray:
    """Which points (N, 2) lie inside the closed polygon (K, 2), exactly as matplotlib's
    ``Path(poly).contains_points(pts)`` decides (boundary points either way)."""
    out: BoolArray = _inside(_f64(poly), _f64(pts))
    return out


def cell_lo(rows: IntArray, cols: IntArray, n_rows: int, c: float) -> FloatArray:
    """South-west corners (m) of cells (row, col)."""
    lo: FloatArray = np.column_stack([cols * c, (n_rows - rows - 1) * c]).astype(np.float64)
    return lo


def cell_corners(lo: FloatArray, c: float) -> FloatArray:
    x0, y0 = lo[:, 0], lo[:, 1]
    out: FloatArray = np.concatenate([np.column_stack([x0 + dx, y0 + dy])
                                      for dx in (0.0, c) for dy in (0.0, c)])
    return out


def _contains(poly: FloatArray, corners: FloatArray, lo: FloatArray, c: float) -> bool:
    return bool(_all_inside(poly, corners)) and not _edges_hit_cells(poly, lo, c)


def contains_cells(poly: FloatArray, rows: npt.NDArray[np.intp], cols: npt.NDArray[np.intp], *,
                   n_rows: int, cell_size_m: float) -> bool:
    """Exact: every cell square (row, col) lies inside the simple polygon ``poly``."""
    lo = np.ascontiguousarray(cell_lo(np.asarray(rows), np.asarray(cols), n_rows, cell_size_m))
    return _contains(_f64(poly), cell_corners(lo, cell_size_m), lo, cell_size_m)


def clear_of(poly: FloatArray, path_xy: FloatArray) -> bool:
    """True if the polyline ``path_xy`` neither enters nor touches the polygon."""
    return bool(_clear(_f64(poly), _f64(path_xy)))


def angular_order(pts: FloatArray) -> IntArray:
    """A visiting order of the points by angle about their centroid."""
    c = pts.mean(axis=0) if len(pts) else np.zeros(2)
    out: IntArray = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]), kind="stable")
    return out


def outside_distance(poly: FloatArray, pts: FloatArray,
                      order: IntArray | None = None, *, compiled: bool = True) -> float:
    """Largest distance (m) of the points outside ``poly`` from its boundary (0 if none);
    ``order`` visits the points along the boundary (any permutation gives the same). Not
    ``compiled``: :mod:`.polygon_vec` picks the points and edges (the same ones)."""
    # A compiled pass picks the points within rounding of the maximum (and, for those, the
    # edges within rounding of their nearest); the vectorised formula below then runs on
    # those few, so the result is the one it gives on all points and edges. The rounding of
    # either form is ~1e-16 of the distance, the margin 1e-9 of the coordinates.
    q = np.ascontiguousarray(poly, dtype=np.float64)
    scale = float(np.abs(poly).max())
    if not compiled:
        idx, edges = outside_parts(q, np.ascontiguousarray(pts, dtype=np.float64), scale)
    else:
        if order is None:
            order = angular_order(pts)
        idx, edges = _outside_parts(q, pts, order, scale)
    if len(idx) == 0:
        return 0.0
    out = pts[idx]
    a = poly
    ab = np.roll(poly, -1, axis=0) - a
    best = np.full(len(out), np.inf)
    for k in edges:
        L2 = float(ab[k] @ ab[k])
        t = np.clip((out - a[k]) @ ab[k] / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(out))
        best = np.minimum(best, np.hypot(*(out - a[k] - t[:, None] * ab[k]).T))
    return float(best.max())
