"""Exclusion fences for the no-fly zones (``[mission] fence = true``), beside the coverage ones.

Each zone binding at the flight altitude becomes a MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
polygon or a MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION circle, grown outward by ``SLACK_M`` so that
the degE7 rounding of its vertices never cuts into the zone. The autopilot's fence storage is
a budget of items (ArduPilot ``AC_PolyFence_loader::max_items()``: "84 items on PixHawk", and
its bytes, :func:`fence_budget`; PX4 ``DM_KEY_FENCE_POINTS_MAX`` = 64). A polygon with more
vertices than its share is simplified OUTWARD (:func:`outward_simplify`: the fence always
contains the zone). A zone whose fence would touch the route, or that finds no room, is left
out, and the report says which. The zones come first in the budget; the coverage polygons
keep what is left (in order), and the report counts those dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import shapely

from ..arrays import FloatArray
from ..geodesy import LocalFrame
from ..scenario.spec import MissionSpec
from .builder import fence_items
from .items import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_FRAME_GLOBAL,
    MAV_MISSION_TYPE_FENCE,
    MissionItem,
    deg_to_e7,
)

if TYPE_CHECKING:  # no import cycle: zones imports the terrain and scenario types
    from ..zones import Zone
    from .export import MissionExport


#: Fence items each autopilot stores (see the module docstring for the sources).
FENCE_BUDGET = {"ardupilot": 84, "px4": 64}
#: ArduPilot's fence storage (bytes): max_items() = size / 8 = 84 on a Pixhawk.
ARDUPILOT_FENCE_BYTES = 84 * 8


def fence_budget(autopilot: str, *, polygons: int, circles: int) -> int:
    """Fence items ``autopilot`` can store for ``polygons`` polygons and ``circles`` circles.

    ArduPilot (``AC_PolyFence_loader::fence_storage_space_required``) needs 4 header bytes,
    1 type + 1 count + 8 per vertex for each polygon and 1 + 12 for each circle, within the
    storage, and at most ``max_items()`` items; PX4 stores ``DM_KEY_FENCE_POINTS_MAX`` items.
    """
    items = FENCE_BUDGET[autopilot]
    if autopilot != "ardupilot":
        return items
    free = ARDUPILOT_FENCE_BYTES - 4 - 2 * polygons - 13 * circles
    return max(0, min(items, circles + free // 8))
#: Outward growth of every zone fence (m): clear of the zone after degE7 rounding (1.1 cm).
SLACK_M = 1.0
#: Clearance (m) a zone fence keeps from the route (ArduPilot's FENCE_MARGIN default is 2 m).
ROUTE_CLEARANCE_M = 2.0


@dataclass(frozen=True)
class ZoneFence:
    """What the fence holds for one zone: ``kind`` "polygon" | "circle" | None (left out),
    its vertex count, how far (m) it reaches beyond the zone at most (the outward
    simplification plus the slack), and why it was left out or simplified."""

    zone: str
    kind: str | None
    vertices: int
    simplified: bool
    grown_m: float
    note: str = ""
    ring_xy_m: FloatArray | None = None


def outward_simplify(ring_xy_m: npt.ArrayLike, max_vertices: int, *,
                     slack_m: float = SLACK_M) -> tuple[FloatArray, float]:
    """The smallest of :func:`outward_candidates`: (ring, how far it reaches beyond)."""
    return outward_candidates(ring_xy_m, max_vertices, slack_m=slack_m)[0]


def outward_candidates(ring_xy_m: npt.ArrayLike, max_vertices: int, *,
                       slack_m: float = SLACK_M) -> list[tuple[FloatArray, float]]:
    """Simple polygons of at most ``max_vertices`` (>= 4) vertices that each contain the polygon
    ``ring_xy_m`` grown by ``slack_m``, with how far (m) each reaches beyond the polygon at
    most, smallest area first.

    Two candidates: (1) Douglas-Peucker at tolerance t keeps every
    vertex within t of the simplified ring, so the simplified ring grown by t (mitred corners)
    contains the original; t grows geometrically until the vertex count fits. (2) The convex
    hull, its shortest-cost edges removed one at a time by extending the neighbouring edges
    to meet (the result still contains the hull), then offset by the slack. Containment is
    checked exactly; the minimum rotated rectangle (4 vertices) is the last resort.
    """
    if max_vertices < 4:
        raise ValueError(f"max_vertices must be >= 4, got {max_vertices}")
    base = shapely.Polygon(np.asarray(ring_xy_m, dtype=np.float64))
    if not base.is_valid:
        base = shapely.make_valid(base).convex_hull
    target = base.buffer(slack_m * 0.5, quad_segs=8)
    x0, y0, x1, y1 = base.bounds
    size = max(x1 - x0, y1 - y0, 1e-9)
    found: list[FloatArray] = []
    for t in [0.0] + [size * 1e-4 * 2.0 ** (k / 2) for k in range(0, 40)]:
        s = base.simplify(t, preserve_topology=True) if t > 0 else base
        ring = _ring(s.buffer(t + slack_m, join_style="mitre", mitre_limit=4.0))
        if ring is not None and len(ring) <= max_vertices and _covers(ring, target):
            found.append(ring)
            break
    hull = _ring(base.convex_hull)  # cheap, and it wins for jagged zones
    if hull is not None:
        ring = _offset_convex(_reduce_convex(hull, max_vertices), slack_m)
        if ring is not None and len(ring) <= max_vertices and _covers(ring, target):
            found.append(ring)
    if not found:
        rect = _ring(base.minimum_rotated_rectangle)
        assert rect is not None
        ring = _offset_convex(rect, slack_m)
        assert ring is not None
        found.append(ring)
    found.sort(key=lambda r: shapely.Polygon(r).area)
    return [(r, reach_m(r, base)) for r in found]


def reach_m(ring: FloatArray, zone: shapely.Geometry) -> float:
    """How far (m) the fence ``ring`` reaches beyond ``zone`` at most (its boundary sampled
    at 1/200 of its size, and every vertex)."""
    line = shapely.LinearRing(ring)
    pts = shapely.get_coordinates(shapely.segmentize(line, max(line.length / 400.0, 1e-6)))
    return float(np.max(shapely.distance(shapely.points(pts), zone)))


def _covers(ring: FloatArray, target: shapely.Geometry) -> bool:
    poly = shapely.Polygon(ring)
    return bool(poly.is_valid and poly.covers(target))


def _reduce_convex(ring: FloatArray, max_vertices: int) -> FloatArray:
    """A convex CCW ``ring`` with edges removed (neighbours extended to meet) until it has
    ``max_vertices``: each removal adds the least area among those possible."""
    p = [np.asarray(v, dtype=np.float64) for v in ring]
    while len(p) > max_vertices:
        k = len(p)
        best: tuple[float, int, FloatArray] | None = None
        for i in range(k):
            a, b, c, d = p[i - 1], p[i], p[(i + 1) % k], p[(i + 2) % k]
            u, w = b - a, c - d  # edge a->b extended past b, edge d->c extended past c
            den = u[0] * w[1] - u[1] * w[0]
            if abs(den) < 1e-12:
                continue
            r = c - b
            s = (r[0] * w[1] - r[1] * w[0]) / den
            t = (u[0] * r[1] - u[1] * r[0]) / den
            if s <= 0 or t >= 0:
                continue  # the extensions meet behind: the turn is >= 180 degrees
            q = b + s * u
            area = 0.5 * abs((q[0] - b[0]) * (c[1] - b[1]) - (q[1] - b[1]) * (c[0] - b[0]))
            if best is None or area < best[0]:
                best = (area, i, q)
        if best is None:
            break
        _, i, q = best
        j = (i + 1) % k
        p[i] = q
        del p[j]
    return np.asarray(p)


def _offset_convex(ring: FloatArray, d: float) -> FloatArray | None:
    """A convex CCW ring with every edge moved ``d`` outward (the same vertex count)."""
    k = len(ring)
    e = np.roll(ring, -1, axis=0) - ring
    n = np.column_stack([e[:, 1], -e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
    c = np.einsum("ij,ij->i", n, ring) + d
    out = []
    for i in range(k):
        j = (i - 1) % k  # the edge before vertex i
        a = np.array([n[j], n[i]])
        if abs(np.linalg.det(a)) < 1e-12:
            out.append(ring[i] + d * n[i])
            continue
        out.append(np.linalg.solve(a, np.array([c[j], c[i]])))
    got = np.asarray(out)
    return got if shapely.Polygon(got).is_valid else None


def _ring(geom: shapely.Geometry) -> FloatArray | None:
    """The exterior of a polygon (counter-clockwise, not closed, collinear points dropped)."""
    if geom.geom_type != "Polygon" or geom.is_empty:
        return None
    g = shapely.Polygon(geom.exterior).simplify(0.0)
    if not g.exterior.is_ccw:
        g = shapely.Polygon(list(g.exterior.coords)[::-1])
    ring = np.asarray(g.exterior.coords, dtype=np.float64)[:-1]
    return ring if len(ring) >= 3 else None


def zone_fences(zones: tuple[Zone, ...], *, budget: int, route_xy_m: FloatArray,
                altitude_m: FloatArray) -> list[ZoneFence]:
    """The fence of each zone under ``budget`` items in all (see the module docstring)."""
    route = shapely.LineString(route_xy_m) if len(route_xy_m) > 1 else shapely.Point(
        route_xy_m[0])
    binding = [z for z in zones if any(z.spec.binds_at(float(a)) for a in altitude_m)]
    out: dict[int, ZoneFence] = {}
    for z in zones:
        if z not in binding:
            out[id(z)] = ZoneFence(z.name, None, 0, False, 0.0,
                                   "its floor/ceiling band is not flown: a 2-D fence would "
                                   "forbid flying over or under it")
    circles = [z for z in binding if z.centre_xy_m is not None]
    polys = [z for z in binding if z.centre_xy_m is None]
    left = budget
    for z in circles:
        if left < 1:
            out[id(z)] = ZoneFence(z.name, None, 0, False, 0.0, "no room in the fence budget")
            continue
        assert z.centre_xy_m is not None
        d = float(shapely.distance(route, shapely.Point(*z.centre_xy_m))) - z.radius_m
        if d - SLACK_M - 0.1 < ROUTE_CLEARANCE_M:
            out[id(z)] = ZoneFence(z.name, None, 0, False, 0.0, "the fence would touch the "
                                   "route")
            continue
        out[id(z)] = ZoneFence(z.name, "circle", 1, False, SLACK_M)
        left -= 1
    sizes = [len(z.ring_xy_m) if z.ring_xy_m is not None else 0 for z in polys]
    least = [min(n, 4) for n in sizes]  # the fewest vertices each could be fenced with
    total = sum(sizes)
    for i, z in enumerate(polys):
        assert z.ring_xy_m is not None
        n = sizes[i]
        rest = sum(least[i + 1:])
        share = n if total <= left else max(least[i], int(math.floor(left * n / max(total, 1))))
        share = min(share, left - rest)
        total -= n
        fits = [(r, g) for r, g in outward_candidates(z.ring_xy_m, min(max(share, 4), 255))
                if len(r) <= share] if share >= least[i] else []
        if not fits:
            out[id(z)] = ZoneFence(z.name, None, 0, False, 0.0, "no room in the fence budget")
            continue
        clear = [(r, g) for r, g in fits
                 if float(shapely.distance(route, shapely.Polygon(r))) >= ROUTE_CLEARANCE_M]
        ring, grown = (clear or fits)[0]
        if not clear:
            out[id(z)] = ZoneFence(z.name, None, 0, False, 0.0,
                                   f"its fence ({len(ring)} vertices, up to {grown:.0f} m "
                                   "beyond the zone) would touch the route")
            continue
        simplified = len(ring) < n
        out[id(z)] = ZoneFence(
            z.name, "polygon", len(ring), simplified, grown,
            f"simplified outward from {n} to {len(ring)} vertices (fence budget {budget})"
            if simplified else "", ring)
        left -= len(ring)
    return [out[id(z)] for z in zones]


def _groups(fence: tuple[MissionItem, ...]) -> list[tuple[MissionItem, ...]]:
    """The coverage fence list as its polygons (param1 = each one's vertex count)."""
    out = []
    k = 0
    while k < len(fence):
        n = max(int(fence[k].param1), 1)
        out.append(fence[k:k + n])
        k += n
    return out


def with_zone_fences(export: MissionExport, zones: tuple[Zone, ...], *, spec: MissionSpec,
                     frame: LocalFrame, altitude_m: FloatArray) -> MissionExport:
    """``export`` with its zones' fences recorded and, with ``spec.fence``, on the mission's
    fence list after the coverage polygons (polygons, then circles: the .plan order)."""
    mission = export.mission
    # the zones first: they are the law, the coverage fences advice; the coverage polygons
    # then fill what is left, in order
    groups = _groups(mission.fence)
    n_cov = len(groups)
    n_poly = sum(1 for z in zones if z.centre_xy_m is None)
    budget = fence_budget(spec.autopilot, polygons=n_cov + n_poly,
                          circles=len(zones) - n_poly)
    fences = zone_fences(zones, budget=budget, route_xy_m=export.waypoints_xy_m,
                         altitude_m=altitude_m)
    if not spec.fence:
        return replace(export, zone_fences=tuple(fences))
    left = budget - sum(f.vertices for f in fences)
    coverage: list[MissionItem] = []
    dropped = 0
    for group in groups:
        if len(coverage) + len(group) <= left:
            coverage.extend(group)
        else:
            dropped += 1
    polys: list[FloatArray] = []
    circles: list[MissionItem] = []
    for z, f in zip(zones, fences, strict=True):
        if f.kind == "polygon" and f.ring_xy_m is not None:
            lat, lon = frame.to_wgs84(f.ring_xy_m[:, 0], f.ring_xy_m[:, 1])
            polys.append(np.column_stack([lat, lon]))
        elif f.kind == "circle" and z.centre_xy_m is not None:
            lat_c, lon_c = frame.point_to_wgs84(*z.centre_xy_m)
            # decimetres, up: float32 carries them exactly enough, and never inside the zone
            radius = math.ceil((z.radius_m + SLACK_M) * 10.0) / 10.0
            circles.append(MissionItem(
                seq=0, command=MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, frame=MAV_FRAME_GLOBAL,
                param1=radius, lat_e7=deg_to_e7(lat_c), lon_e7=deg_to_e7(lon_c),
                autocontinue=0, mission_type=MAV_MISSION_TYPE_FENCE))
    items = [*coverage, *fence_items(polys), *circles]
    items = [replace(it, seq=k) for k, it in enumerate(items)]
    return replace(export, mission=replace(mission, fence=tuple(items)),
                   zone_fences=tuple(fences), coverage_fences_dropped=dropped)
