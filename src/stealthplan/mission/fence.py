"""Geofences from the high-risk mask: simplified polygons that contain every high-risk cell.

Each 8-connected region of high-risk cells becomes one exclusion polygon (its outer boundary;
holes are dropped, which only excludes more), so the autopilot itself refuses to enter radar
coverage. The boundary is traced (:mod:`.regions`), simplified by Douglas-Peucker with
tolerance t, then offset outward (mitred corners, squared where a miter would spike) by the
smallest distance that brings every boundary cell corner inside (:mod:`.polygon`).
Containment is then verified exactly (every boundary cell's corners inside, no edge crossing
a cell, the polygon simple), as is clearance from the flight polyline when given; t grows
while the polygon has too many vertices and shrinks while it touches the path.
Polygons are in local metres (x east, y north of the grid's south-west corner).

Speed without changing a bit: the per-region work (labels from row runs, boundary cells,
traced ring) is done once per call; each distinct simplified ring is tried once, however many
tolerances (and vertex-budget retries) give it, and not at all when its offset would have
too many vertices; the geometric tests are compiled ports of the vectorised forms and of
matplotlib's point-in-path test with the same arithmetic. The offset distance itself stays
the vectorised formula, on the few candidate points a compiled pass selects (its last bit
depends on how many rows it is given, so those rows are exactly the ones selected before).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray, FloatArray, IntArray
from .polygon import (
    angular_order,
    area2,
    cell_corners,
    cell_lo,
    offset_apply,
    offset_frame,
    outside_distance,
    simplify_indices,
    verify_polygon,
)
from .polygon_vec import verify_polygon as verify_polygon_vec
from .regions import SCIPY_CELLS, outer_ring, region_masks


@dataclass(frozen=True, eq=False)
class FenceResult:
    """Exclusion polygons (each (K, 2) local metres, counter-clockwise, not closed), the
    tolerance each was simplified with, and how many regions got no polygon because every
    candidate touched the flight path (the path then flies through a hole of the region)."""

    polygons_xy_m: tuple[FloatArray, ...]
    tolerances_m: tuple[float, ...]
    skipped_regions: int = 0


@dataclass(frozen=True, eq=False)
class _Region:
    """One 8-connected region: its traced ring and its boundary cells' squares."""

    ring: FloatArray  # contiguous (K, 2) m
    corners: FloatArray  # (4B, 2) m: the corners of the B boundary cells
    lo: FloatArray  # (B, 2) m: their south-west corners
    order: IntArray  # the corners by angle about their centroid: along the boundary


def _regions(mask: BoolArray, cs: float, compiled: bool) -> list[_Region]:
    n_rows = mask.shape[0]
    out: list[_Region] = []
    for r0, c0, _, filled, er, ec in region_masks(mask, compiled=compiled):
        ring = np.ascontiguousarray(outer_ring(filled, r0, c0, n_rows, cs), dtype=np.float64)
        lo = np.ascontiguousarray(cell_lo(er + r0, ec + c0, n_rows, cs))
        corners = cell_corners(lo, cs)
        out.append(_Region(ring=ring, corners=corners, lo=lo, order=angular_order(corners)))
    return out



def _candidate(reg: _Region, q: FloatArray, *, path: FloatArray, max_vertices: int,
               cs: float, compiled: bool) -> FloatArray | None:
    """The verified offset of one simplified ring ``q``, or None if it fails or blocks."""
    if len(q) < 3 or area2(q) <= 0:
        return None
    frame = offset_frame(q)
    # The offset's vertex count depends on the corner angles only, not on the distance.
    if len(q) + int(np.count_nonzero(~(1.0 + frame[4] > 0.5))) > max_vertices:
        return None
    # The smallest outward offset that brings every boundary corner inside, grown a
    # little until the exact containment check passes.
    d = outside_distance(q, reg.corners, reg.order, compiled=compiled) + 1e-6 * cs
    verify = verify_polygon if compiled else verify_polygon_vec
    for _ in range(4):
        poly = offset_apply(q, frame, d)
        verdict = verify(poly, reg.corners, reg.lo, cs, path) if area2(poly) > 0 else 0
        if verdict:
            return poly if verdict == 2 else None
        d = d * 1.1 + 0.01 * cs
    return None


def fence_polygons(
    high_risk: npt.ArrayLike,
    *,
    cell_size_m: float,
    tolerance_m: float,
    max_vertices: int = 48,
    max_total_vertices: int | None = None,
    keep_clear_xy: npt.ArrayLike | None = None,
    compiled: bool | None = None,
) -> FenceResult:
    """Exclusion polygons around the high-risk cells (bool mask, rows north to south).

    Each polygon contains every cell of its region (verified exactly), has at most
    ``max_vertices`` vertices and, if ``keep_clear_xy`` ((M, 2) local metres, the flight
    polyline) is given, neither contains nor touches it. With ``max_total_vertices`` (the
    autopilot's fence storage: PX4 keeps 64 fence points by default) the tolerance is doubled
    until the total fits; if it never does, the last (coarsest) attempt is returned and the
    caller can compare its vertex count. See the module docstring. The geometry runs in
    the compiled kernels from ``regions.SCIPY_CELLS`` cells on, in scipy and vectorised numpy
    below (nothing to compile on a small grid's first run); ``compiled`` forces one or the
    other, and both give the same polygons.
    """
    mask = np.asarray(high_risk, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"high_risk must be 2-D, got shape {mask.shape}")
    if not (cell_size_m > 0 and tolerance_m > 0 and max_vertices >= 4):
        raise ValueError("cell_size_m and tolerance_m must be > 0, max_vertices >= 4")
    path = (np.zeros((0, 2)) if keep_clear_xy is None
            else np.asarray(keep_clear_xy, dtype=np.float64).reshape(-1, 2))
    if compiled is None:
        compiled = mask.size >= SCIPY_CELLS
    regions = _regions(mask, cell_size_m, compiled)
    # Outcome per region and distinct simplified ring: many tolerances give the same one.
    tried: list[dict[bytes, FloatArray | None]] = [{} for _ in regions]
    res = _fence_at(regions, tried, tolerance_m=tolerance_m, path=path,
                    max_vertices=max_vertices, cs=cell_size_m, compiled=compiled)
    t = tolerance_m
    for _ in range(8):
        if max_total_vertices is None or sum(map(len, res.polygons_xy_m)) <= max_total_vertices:
            break
        t *= 2.0
        res = _fence_at(regions, tried, tolerance_m=t, path=path, max_vertices=max_vertices,
                        cs=cell_size_m, compiled=compiled)
    return res


def _fence_at(regions: list[_Region], tried: list[dict[bytes, FloatArray | None]], *,
              tolerance_m: float, path: FloatArray, max_vertices: int,
              cs: float, compiled: bool) -> FenceResult:
    # Coarser first for the vertex budget, then finer to get clear of the path.
    schedule = [tolerance_m * 2.0 ** (k / 2) for k in range(0, 17)] + [
        tolerance_m * 2.0 ** (-k / 2) for k in range(1, 9)]
    polys: list[FloatArray] = []
    tols: list[float] = []
    skipped = 0
    for reg, memo in zip(regions, tried, strict=True):
        for t in schedule:
            idx = simplify_indices(reg.ring, t, compiled=compiled)
            key = idx.tobytes()
            if key not in memo:
                memo[key] = _candidate(reg, reg.ring[idx], path=path,
                                       max_vertices=max_vertices, cs=cs, compiled=compiled)
            poly = memo[key]
            if poly is not None:
                polys.append(poly)
                tols.append(t)
                break
        else:
            skipped += 1
    return FenceResult(polygons_xy_m=tuple(polys), tolerances_m=tuple(tols),
                       skipped_regions=skipped)
