"""Benchmark: ``fence.fence_polygons`` against the implementation it replaced, same process.

Usage: ``PYTHONPATH=src python3 tests/benchmarks/bench_fence.py [--inputs FILE] [--repeat 3]``

Inputs: the high-risk mask, cell size, tolerance and flight waypoints of the end-to-end plan
benchmark, saved as an ``.npz`` (keys high_risk, cell, tol, wps; default
/work/notes/fence_inputs.npz) when the file exists; otherwise a seeded synthetic case of the
same size (4000 x 3300 cells of 27.6 m, 20 irregular blobs with holes, a 260-vertex polyline
threading between them). Both calls of the pipeline are timed: ArduPilot's
(``max_total_vertices=None``) and PX4's (``max_total_vertices=64``, tolerance doubled until the
fence fits). Each is the best of ``--repeat`` runs after a warm-up (JIT cache load), new and
reference interleaved; the script then asserts that the polygons (``np.array_equal`` each),
tolerances and skipped counts are identical and exits non-zero if not.

The reference below is a verbatim copy of ``src/stealthplan/fence.py`` (since moved to
``src/stealthplan/mission/fence.py``) as of commit ce5a04e (only
``fence_polygons``/``_fence_polygons``/``FenceResult`` renamed) so the comparison keeps
working after the module changes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import contourpy
import numpy as np
import numpy.typing as npt
from matplotlib.path import Path as MplPath
from numba import njit
from scipy import ndimage

from stealthplan.mission import fence

DEFAULT_INPUTS = Path("/work/notes/fence_inputs.npz")


def synthetic_case(seed: int = 11) -> tuple[np.ndarray, float, float, np.ndarray]:
    """(high_risk, cell, tol, waypoints): 20 blobs on 4000 x 3300 clear of a crossing polyline."""
    rng = np.random.default_rng(seed)
    rows, cols, cell = 4000, 3300, 27.6
    # A wavy polyline from the south-west corner to the north-east one (local metres).
    s = np.linspace(0.0, 1.0, 260)
    px = s * (cols - 1) * cell
    py = s * (rows - 1) * cell + 9000.0 * np.sin(6.0 * s) * s * (1.0 - s)
    wps = np.column_stack([px, py])
    # Path as (row, col) for keeping the blobs off it.
    prow = rows - 1 - py / cell
    pcol = px / cell
    mask = np.zeros((rows, cols), dtype=bool)
    placed = 0
    while placed < 20:
        r, c = rng.uniform(0, rows), rng.uniform(0, cols)
        rad = rng.uniform(80, 300)
        if np.min(np.hypot(prow - r, pcol - c)) < rad * 1.6 + 15:
            continue
        lo_r, hi_r = int(max(r - 1.6 * rad, 0)), int(min(r + 1.6 * rad + 1, rows))
        lo_c, hi_c = int(max(c - 1.6 * rad, 0)), int(min(c + 1.6 * rad + 1, cols))
        yy, xx = np.mgrid[lo_r:hi_r, lo_c:hi_c]
        ang = np.arctan2(yy - r, xx - c)
        # a ragged edge (like a viewshed's) and a few satellite lobes
        wob = 1.0 + 0.15 * np.sin(5 * ang + rng.uniform(0, 6)) + 0.08 * np.sin(
            13 * ang + rng.uniform(0, 6))
        blob = np.hypot(yy - r, xx - c) <= rad * wob
        for _ in range(3):
            a, k = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 0.5)
            blob |= np.hypot(yy - r - 0.9 * rad * np.sin(a), xx - c - 0.9 * rad * np.cos(a)) \
                <= k * rad
        blob &= ~(np.hypot(yy - r, xx - c) <= 0.2 * rad)  # a hole (terrain shadow)
        blob &= rng.random(blob.shape) > 0.002  # speckle: small holes and ragged cells
        mask[lo_r:hi_r, lo_c:hi_c] |= blob
        placed += 1
    return mask, cell, cell, wps


def best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def same(a: Any, b: Any) -> bool:
    return (len(a.polygons_xy_m) == len(b.polygons_xy_m)
            and all(np.array_equal(p, q) for p, q in zip(a.polygons_xy_m, b.polygons_xy_m,
                                                          strict=True))
            and a.tolerances_m == b.tolerances_m and a.skipped_regions == b.skipped_regions)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", type=Path, default=DEFAULT_INPUTS)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if args.inputs.exists():
        d = np.load(args.inputs)
        mask, cell, tol, wps = (d["high_risk"], float(d["cell"]), float(d["tol"]),
                                np.asarray(d["wps"], dtype=np.float64))
        print(f"inputs: {args.inputs}")
    else:
        mask, cell, tol, wps = synthetic_case()
        print(f"inputs: synthetic ({args.inputs} not found)")
    print(f"grid {mask.shape[0]} x {mask.shape[1]}, {int(mask.sum())} high-risk cells, "
          f"cell {cell:.3f} m, tolerance {tol:.3f} m, {len(wps)} waypoints")
    ok = True
    for budget in (None, 64):
        def new(budget: int | None = budget) -> Any:
            return fence.fence_polygons(mask, cell_size_m=cell, tolerance_m=tol,
                                        max_total_vertices=budget, keep_clear_xy=wps)

        def ref(budget: int | None = budget) -> Any:
            return _reference_fence_polygons(mask, cell_size_m=cell, tolerance_m=tol,
                                             max_total_vertices=budget, keep_clear_xy=wps)

        t_new_warm, _ = best_of(new, 1)  # loads (or compiles) the JIT cache
        t_ref_warm, _ = best_of(ref, 1)
        t_new, t_ref = math.inf, math.inf
        for _ in range(args.repeat):  # interleaved so load spikes hit both alike
            tn, res_new = best_of(new, 1)
            tr, res_ref = best_of(ref, 1)
            t_new, t_ref = min(t_new, tn), min(t_ref, tr)
        eq = same(res_new, res_ref)
        ok &= eq
        n_v = sum(map(len, res_new.polygons_xy_m))
        print(f"max_total_vertices={budget}: {len(res_new.polygons_xy_m)} polygons, {n_v} "
              f"vertices, {res_new.skipped_regions} skipped | new {t_new:.3f} s "
              f"(first {t_new_warm:.3f} s), reference {t_ref:.3f} s (first {t_ref_warm:.3f} s), "
              f"ratio new/ref {t_new / t_ref:.3f} ({t_ref / t_new:.1f}x) | identical: {eq}")
    if not ok:
        print("MISMATCH: the new fence differs from the reference", file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------- reference (commit ce5a04e)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class RefFenceResult:
    """Exclusion polygons (each (K, 2) local metres, counter-clockwise, not closed), the
    tolerance each was simplified with, and how many regions got no polygon because every
    candidate touched the flight path (the path then flies through a hole of the region)."""

    polygons_xy_m: tuple[FloatArray, ...]
    tolerances_m: tuple[float, ...]
    skipped_regions: int = 0


def _area2(p: FloatArray) -> float:
    x, y = p[:, 0], p[:, 1]
    return float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _dp_open(p: FloatArray, tol: float) -> list[int]:
    """Douglas-Peucker on an open chain; indices kept (ends included)."""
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


def simplify_ring(ring: FloatArray, tol: float) -> FloatArray:
    """Douglas-Peucker on a closed ring (not repeated at the end), split at two far vertices."""
    p = np.asarray(ring, dtype=np.float64)
    if len(p) <= 3:
        return p.copy()
    far = int(np.argmax(np.hypot(*(p - p[0]).T)))
    a = _dp_open(p[: far + 1], tol)
    b = _dp_open(np.vstack([p[far:], p[:1]]), tol)
    idx = a + [far + k for k in b[1:-1]]
    out: FloatArray = p[idx]
    return out


def offset_ring(ring: FloatArray, d: float) -> FloatArray:
    """Counter-clockwise ring moved outward by ``d`` (m): mitred, squared past a 2x miter."""
    p = np.asarray(ring, dtype=np.float64)
    e_in = p - np.roll(p, 1, axis=0)  # edge arriving at each vertex
    e_out = np.roll(p, -1, axis=0) - p
    t1 = e_in / np.hypot(e_in[:, 0], e_in[:, 1])[:, None]
    t2 = e_out / np.hypot(e_out[:, 0], e_out[:, 1])[:, None]
    n1 = np.column_stack([t1[:, 1], -t1[:, 0]])  # outward normal of a CCW ring
    n2 = np.column_stack([t2[:, 1], -t2[:, 0]])
    out: list[FloatArray] = []
    for k in range(len(p)):
        c = float(np.dot(n1[k], n2[k]))
        if 1.0 + c > 0.5:  # miter length d * sqrt(2 / (1 + c)) <= 2d
            out.append(p[k] + d * (n1[k] + n2[k]) / (1.0 + c))
        else:
            out.append(p[k] + d * n1[k] + d * t1[k])
            out.append(p[k] + d * n2[k] - d * t2[k])
    return np.array(out)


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


def is_simple(poly: FloatArray) -> bool:
    """True if no two non-adjacent edges of the closed polygon meet."""
    n = len(poly)
    if n < 3:
        return False
    a, b = poly, np.roll(poly, -1, axis=0)
    hit = segments_intersect(a, b, a, b)
    i, j = np.triu_indices(n, k=2)
    adjacent = (i == 0) & (j == n - 1)
    return not bool(np.any(hit[i[~adjacent], j[~adjacent]]))


def _edges_hit_boxes(poly: FloatArray, lo: FloatArray, hi: FloatArray) -> bool:
    """Does any polygon edge meet any closed axis-aligned box [lo, hi]? (Liang-Barsky)"""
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
            inside = (a[..., ax] >= lo[None, :, ax]) & (a[..., ax] <= hi[None, :, ax])
            tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
            tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
            t0 = np.maximum(t0, tmin)
            t1 = np.minimum(t1, tmax)
    return bool(np.any(t0 <= t1))


def contains_cells(poly: FloatArray, rows: npt.NDArray[np.intp], cols: npt.NDArray[np.intp], *,
                   n_rows: int, cell_size_m: float) -> bool:
    """Exact: every cell square (row, col) lies inside the simple polygon ``poly``."""
    c = cell_size_m
    x0, y0 = cols * c, (n_rows - rows - 1) * c
    corners = np.concatenate([np.column_stack([x0 + dx, y0 + dy])
                              for dx in (0.0, c) for dy in (0.0, c)])
    if not np.all(MplPath(poly).contains_points(corners)):
        return False
    lo = np.column_stack([x0, y0]).astype(np.float64)
    for k in range(0, len(lo), 2048):  # chunks bound memory to edges x 2048
        if _edges_hit_boxes(poly, lo[k:k + 2048], lo[k:k + 2048] + c):
            return False
    return True


def clear_of(poly: FloatArray, path_xy: FloatArray) -> bool:
    """True if the polyline ``path_xy`` neither enters nor touches the polygon."""
    if path_xy.shape[0] == 0:
        return True
    if np.any(MplPath(poly).contains_points(path_xy)):
        return False
    if path_xy.shape[0] < 2:
        return True
    hit = segments_intersect(path_xy[:-1], path_xy[1:], poly, np.roll(poly, -1, axis=0))
    return not bool(np.any(hit))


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


def _outer_ring(region: BoolArray, r0: int, c0: int, n_rows: int, cell: float) -> FloatArray:
    """A smooth outer boundary of one region (CCW, local metres): the 0.5 contour of the
    region (holes and diagonal-only contacts filled) blurred by one cell, which follows the
    mid-line of the cell staircase. Containment comes from the offset applied afterwards."""
    z = np.pad(_close_diagonals(ndimage.binary_fill_holes(region)), 3).astype(np.float64)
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
    ring = max(rings, key=lambda r: abs(_area2(r)))
    return ring if _area2(ring) > 0 else ring[::-1]


def _outside_distance(poly: FloatArray, pts: FloatArray) -> float:
    """Largest distance (m) of the points outside ``poly`` from its boundary (0 if none)."""
    out = pts[~MplPath(poly).contains_points(pts)]
    if len(out) == 0:
        return 0.0
    # A compiled pass finds each point's distance to within rounding; the vectorised formula
    # below then runs on the few points that can hold the maximum, so the result is the one
    # it gives on all of them (~10x faster on large regions' thousands of corners).
    near = _boundary_distances(np.ascontiguousarray(poly, dtype=np.float64),
                               np.ascontiguousarray(out, dtype=np.float64))
    top = float(near.max())
    out = out[near >= top - 1e-9 * (1.0 + top + float(np.abs(poly).max()))]
    a = poly
    ab = np.roll(poly, -1, axis=0) - a
    best = np.full(len(out), np.inf)
    for k in range(len(a)):
        L2 = float(ab[k] @ ab[k])
        t = np.clip((out - a[k]) @ ab[k] / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(out))
        best = np.minimum(best, np.hypot(*(out - a[k] - t[:, None] * ab[k]).T))
    return float(best.max())


@njit(cache=True, nogil=True)
def _boundary_distances(poly: FloatArray, pts: FloatArray) -> FloatArray:
    """Distance (m) of each point to the closed polyline ``poly``."""
    n = poly.shape[0]
    out = np.empty(pts.shape[0])
    for p in range(pts.shape[0]):
        best = np.inf
        for k in range(n):
            ax, ay = poly[k, 0], poly[k, 1]
            k2 = k + 1 if k + 1 < n else 0
            bx, by = poly[k2, 0] - ax, poly[k2, 1] - ay
            dx, dy = pts[p, 0] - ax, pts[p, 1] - ay
            L2 = bx * bx + by * by
            t = min(max((dx * bx + dy * by) / L2, 0.0), 1.0) if L2 > 0 else 0.0
            d = math.hypot(dx - t * bx, dy - t * by)
            if d < best:
                best = d
        out[p] = best
    return out


def _reference_fence_polygons(
    high_risk: npt.ArrayLike,
    *,
    cell_size_m: float,
    tolerance_m: float,
    max_vertices: int = 48,
    max_total_vertices: int | None = None,
    keep_clear_xy: npt.ArrayLike | None = None,
) -> RefFenceResult:
    """Exclusion polygons around the high-risk cells (bool mask, rows north to south).

    Each polygon contains every cell of its region (verified exactly), has at most
    ``max_vertices`` vertices and, if ``keep_clear_xy`` ((M, 2) local metres, the flight
    polyline) is given, neither contains nor touches it. With ``max_total_vertices`` (the
    autopilot's fence storage: PX4 keeps 64 fence points by default) the tolerance is doubled
    until the total fits; if it never does, the last (coarsest) attempt is returned and the
    caller can compare its vertex count. See the module docstring.
    """
    res = _reference_fence_once(high_risk, cell_size_m=cell_size_m, tolerance_m=tolerance_m,
                          max_vertices=max_vertices, keep_clear_xy=keep_clear_xy)
    t = tolerance_m
    for _ in range(8):
        if max_total_vertices is None or sum(map(len, res.polygons_xy_m)) <= max_total_vertices:
            break
        t *= 2.0
        res = _reference_fence_once(high_risk, cell_size_m=cell_size_m, tolerance_m=t,
                              max_vertices=max_vertices, keep_clear_xy=keep_clear_xy)
    return res


def _reference_fence_once(
    high_risk: npt.ArrayLike,
    *,
    cell_size_m: float,
    tolerance_m: float,
    max_vertices: int,
    keep_clear_xy: npt.ArrayLike | None,
) -> RefFenceResult:
    mask = np.asarray(high_risk, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"high_risk must be 2-D, got shape {mask.shape}")
    if not (cell_size_m > 0 and tolerance_m > 0 and max_vertices >= 4):
        raise ValueError("cell_size_m and tolerance_m must be > 0, max_vertices >= 4")
    path = (np.zeros((0, 2)) if keep_clear_xy is None
            else np.asarray(keep_clear_xy, dtype=np.float64).reshape(-1, 2))
    n_rows = mask.shape[0]
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    boxes = ndimage.find_objects(labels)
    # Coarser first for the vertex budget, then finer to get clear of the path.
    schedule = [tolerance_m * 2.0 ** (k / 2) for k in range(0, 17)] + [
        tolerance_m * 2.0 ** (-k / 2) for k in range(1, 9)]
    polys: list[FloatArray] = []
    tols: list[float] = []
    skipped = 0
    for lab, box in enumerate(boxes, start=1):
        if box is None:
            continue
        region = labels[box] == lab
        r0, c0 = box[0].start, box[1].start
        edge = region & ~ndimage.binary_erosion(region, border_value=0)
        er, ec = np.nonzero(edge)
        ring = _outer_ring(region, r0, c0, n_rows, cell_size_m)
        found = False
        cs = cell_size_m
        x0, y0 = (ec + c0) * cs, (n_rows - (er + r0) - 1) * cs
        corners = np.concatenate([np.column_stack([x0 + dx, y0 + dy])
                                  for dx in (0.0, cs) for dy in (0.0, cs)])
        for t in schedule:
            q = simplify_ring(ring, t)
            if len(q) < 3 or _area2(q) <= 0:
                continue
            # The smallest outward offset that brings every boundary corner inside, grown a
            # little until the exact containment check passes.
            d = _outside_distance(q, corners) + 1e-6 * cs
            for _ in range(4):
                poly = offset_ring(q, d)
                ok = (len(poly) <= max_vertices and is_simple(poly) and _area2(poly) > 0
                      and contains_cells(poly, er + r0, ec + c0, n_rows=n_rows,
                                         cell_size_m=cs))
                if ok or len(poly) > max_vertices:
                    break
                d = d * 1.1 + 0.01 * cs
            if ok and clear_of(poly, path):
                polys.append(poly)
                tols.append(t)
                found = True
                break
        if not found:
            skipped += 1
    return RefFenceResult(polygons_xy_m=tuple(polys), tolerances_m=tuple(tols),
                       skipped_regions=skipped)


if __name__ == "__main__":
    sys.exit(main())
