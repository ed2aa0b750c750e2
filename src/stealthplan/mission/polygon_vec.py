"""The fence's polygon tests in vectorised numpy, for small grids: the decisions of the
compiled kernels of :mod:`.polygon`, bit for bit (the kernels are ports of these forms and
of matplotlib's point-in-path test; tests/test_fence.py compares the two), with nothing to
compile on the first run after an install (the kernels take ~3 CPU-s to compile).

A few milliseconds on the demo's regions; on a large grid's thousands of boundary cells the
kernels are 5-16x faster (tests/benchmarks/bench_fence.py), so :func:`.fence.fence_polygons`
takes these below ``regions.SCIPY_CELLS`` cells only.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray, FloatArray, IntArray

_CHUNK = 2048  # cells per Liang-Barsky block: memory bounded by edges x _CHUNK


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    r: FloatArray = (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (
        a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])
    return r


def segments_intersect(p1: FloatArray, p2: FloatArray, q1: FloatArray,
                       q2: FloatArray) -> npt.NDArray[np.bool_]:
    """Pairwise closed-segment intersection, (M,) x (V,) -> (M, V) (touching counts)."""
    a, b = p1[:, None, :], p2[:, None, :]
    c, d = q1[None, :, :], q2[None, :, :]
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    proper = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    # Collinear pairs need overlapping extents as well.
    col = (d1 == 0) & (d2 == 0)
    ox = (np.minimum(a[..., 0], b[..., 0]) <= np.maximum(c[..., 0], d[..., 0])) & (
        np.minimum(c[..., 0], d[..., 0]) <= np.maximum(a[..., 0], b[..., 0]))
    oy = (np.minimum(a[..., 1], b[..., 1]) <= np.maximum(c[..., 1], d[..., 1])) & (
        np.minimum(c[..., 1], d[..., 1]) <= np.maximum(a[..., 1], b[..., 1]))
    out: npt.NDArray[np.bool_] = np.where(col, ox & oy, proper)
    return out


def inside(poly: FloatArray, pts: FloatArray) -> BoolArray:
    """matplotlib's ``Path(poly).contains_points(pts)`` (``polygon._inside``)."""
    if poly.shape[0] < 3 or pts.shape[0] == 0:
        return np.zeros(pts.shape[0], dtype=bool)
    from matplotlib.path import Path as MplPath  # only where a small grid's fence needs it

    out: BoolArray = MplPath(poly).contains_points(pts)
    return out


def _seg_dists(poly: FloatArray, pts: FloatArray) -> FloatArray:
    """(points, edges) distances (m) to the closed polyline's edges, ``polygon._seg_dist``'s
    arithmetic elementwise (no dot product: its rounding would differ)."""
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :] - a
    dx, dy = pts[:, None, 0] - a[..., 0], pts[:, None, 1] - a[..., 1]
    bx, by = b[..., 0], b[..., 1]
    L2 = bx * bx + by * by
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(L2 > 0, np.minimum(np.maximum((dx * bx + dy * by) / L2, 0.0), 1.0), 0.0)
    out: FloatArray = np.hypot(dx - t * bx, dy - t * by)
    return out


def outside_parts(poly: FloatArray, pts: FloatArray, scale: float) -> tuple[IntArray, IntArray]:
    """``polygon._outside_parts`` by full scans: the points outside ``poly`` within 1e-9 (1 +
    top + scale) of the largest boundary distance ``top`` (ascending), and the edges within
    that margin of each one's nearest-edge distance."""
    out_idx = np.flatnonzero(~inside(poly, pts))
    if out_idx.size == 0:
        return out_idx.astype(np.intp), np.zeros(0, dtype=np.intp)
    d = _seg_dists(poly, pts[out_idx])
    near = d.min(axis=1)
    top = float(near.max())
    thr = top - 1e-9 * (1.0 + top + scale)
    sel = near >= thr
    idx = out_idx[sel].astype(np.intp)
    ds = d[sel]
    top = float(ds.min(axis=1).max())
    margin = 1e-9 * (1.0 + top + scale)
    edges = np.flatnonzero((ds <= ds.min(axis=1, keepdims=True) + margin).any(axis=0))
    return idx, edges.astype(np.intp)


def _dp_open(p: FloatArray, tol: float) -> list[int]:
    """Douglas-Peucker on an open chain; indices kept (ends included; ``polygon._dp_keep``)."""
    keep = [0, len(p) - 1]
    stack = [(0, len(p) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        seg = p[b] - p[a]
        rel = p[a + 1:b] - p[a]
        L = float(np.hypot(*seg))
        if L == 0.0:
            d = np.hypot(rel[:, 0], rel[:, 1])
        else:
            d = np.abs(seg[0] * rel[:, 1] - seg[1] * rel[:, 0]) / L
        k = int(np.argmax(d))
        if d[k] > tol:
            m = a + 1 + k
            keep.append(m)
            stack.append((a, m))
            stack.append((m, b))
    return sorted(set(keep))


def simplify_idx(p: FloatArray, tol: float) -> IntArray:
    """``polygon._simplify_idx``: split the ring (more than 3 points) at the first point
    farthest from p[0], Douglas-Peucker on p[0..far] and p[far..], p[0]."""
    far = int(np.argmax(np.hypot(*(p - p[0]).T)))
    a = _dp_open(p[: far + 1], tol)
    b = _dp_open(np.vstack([p[far:], p[:1]]), tol)
    return np.array(a + [far + k for k in b[1:-1]], dtype=np.intp)


def is_simple(poly: FloatArray) -> bool:
    """No two non-adjacent edges of the closed polygon meet (``polygon._is_simple``)."""
    n = len(poly)
    if n < 3:
        return False
    a, b = poly, np.roll(poly, -1, axis=0)
    hit = segments_intersect(a, b, a, b)
    i, j = np.triu_indices(n, k=2)
    adjacent = (i == 0) & (j == n - 1)
    return not bool(np.any(hit[i[~adjacent], j[~adjacent]]))


def _edges_hit_boxes(poly: FloatArray, lo: FloatArray, hi: FloatArray) -> bool:
    """Does any polygon edge meet any closed box [lo, hi]? (Liang-Barsky, NaN-propagating
    min/max as ``polygon._edges_hit_cells``)"""
    a = poly[:, None, :]
    dvec = (np.roll(poly, -1, axis=0) - poly)[:, None, :]
    t0 = np.zeros((poly.shape[0], lo.shape[0]))
    t1 = np.ones_like(t0)
    with np.errstate(divide="ignore", invalid="ignore"):
        for ax in (0, 1):
            dd = dvec[..., ax]
            ta = (lo[None, :, ax] - a[..., ax]) / dd
            tb = (hi[None, :, ax] - a[..., ax]) / dd
            tmin, tmax = np.minimum(ta, tb), np.maximum(ta, tb)
            par = dd == 0
            inb = (a[..., ax] >= lo[None, :, ax]) & (a[..., ax] <= hi[None, :, ax])
            tmin = np.where(par, np.where(inb, -np.inf, np.inf), tmin)
            tmax = np.where(par, np.where(inb, np.inf, -np.inf), tmax)
            t0 = np.maximum(t0, tmin)
            t1 = np.minimum(t1, tmax)
    return bool(np.any(t0 <= t1))


def _clear(poly: FloatArray, path: FloatArray) -> bool:
    """The polyline ``path`` neither enters nor touches ``poly`` (``polygon._clear``)."""
    if path.shape[0] == 0:
        return True
    if np.any(inside(poly, path)):
        return False
    if path.shape[0] < 2:
        return True
    return not bool(np.any(segments_intersect(path[:-1], path[1:], poly,
                                              np.roll(poly, -1, axis=0))))


def verify_polygon(poly: FloatArray, corners: FloatArray, lo: FloatArray, c: float,
                   path: FloatArray) -> int:
    """``polygon.verify_polygon``: 0 not simple or a cell not inside; 1 a fence that touches
    ``path``; 2 a fence."""
    if not is_simple(poly) or not np.all(inside(poly, corners)):
        return 0
    for k in range(0, len(lo), _CHUNK):
        if _edges_hit_boxes(poly, lo[k:k + _CHUNK], lo[k:k + _CHUNK] + c):
            return 0
    return 2 if _clear(poly, path) else 1
