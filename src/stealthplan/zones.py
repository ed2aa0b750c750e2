"""No-fly zones (SPEC section 2, ``[[no_fly]]`` and the polygons of ``[threats] files``).

A zone is impassable with the track margin: every cell whose square comes within
``track_margin_m`` of the zone, where the flight altitude lies in the zone's band, leaves the
flyable mask (so the grid search, the trajectory check and every waypoint leg keep out,
through the same ``passable`` mask they already use). A point in a passable cell is then more
than the margin from every binding zone; :func:`route_violations` checks the exported legs
against the exact polygons and circles all the same. Geometry is in local metres (shapely).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import shapely

from .arrays import BoolArray, FloatArray
from .errors import ScenarioError
from .geodesy import LocalFrame
from .scenario.spec import Position, Scenario, ZoneSpec
from .terrain import Terrain

if TYPE_CHECKING:
    from .mission.zone_fence import ZoneFence


#: quad_segs of the buffer used for the mask; its chords fall inside the true offset by at most
#: r (1 - cos(pi / (4 quad_segs))), which is added back.
_QUAD_SEGS = 16
_CHORD = 1.0 - math.cos(math.pi / (4 * _QUAD_SEGS))
_BLOCK_CELLS = 1 << 20


@dataclass(frozen=True, eq=False)
class Zone:
    """A zone in the local frame: a polygon ring ((K, 2) m, counter-clockwise, not closed)
    or a circle (``centre_xy_m``, ``radius_m``), with its spec (name, band, source)."""

    spec: ZoneSpec
    ring_xy_m: FloatArray | None = None
    centre_xy_m: tuple[float, float] | None = None
    radius_m: float = 0.0

    @property
    def name(self) -> str:
        return self.spec.name

    @cached_property
    def geometry(self) -> shapely.Geometry:
        """The exact polygon; a circle as a point (use :meth:`distance_m` for circles)."""
        if self.centre_xy_m is not None:
            return shapely.Point(*self.centre_xy_m)
        return shapely.Polygon(self.ring_xy_m)

    def distance_m(self, xy: npt.ArrayLike) -> FloatArray:
        """Distance (m) of (N, 2) points from the zone, 0 inside."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.centre_xy_m is not None:
            d = np.hypot(p[:, 0] - self.centre_xy_m[0], p[:, 1] - self.centre_xy_m[1])
            return np.maximum(d - self.radius_m, 0.0)
        g = self.geometry
        shapely.prepare(g)
        return np.asarray(shapely.distance(shapely.points(p), g), dtype=np.float64)

    def segment_distance_m(self, a: npt.ArrayLike, b: npt.ArrayLike) -> float:
        """Distance (m) of the segment a-b from the zone, 0 where it enters it."""
        pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if self.centre_xy_m is not None:
            c = np.asarray(self.centre_xy_m)
            ab = pb - pa
            t = 0.0 if not ab.any() else float(np.clip(np.dot(c - pa, ab) / np.dot(ab, ab),
                                                       0.0, 1.0))
            return max(float(np.hypot(*(pa + t * ab - c))) - self.radius_m, 0.0)
        return float(shapely.distance(shapely.LineString([pa, pb]), self.geometry))

    def bounds_m(self) -> tuple[float, float, float, float]:
        if self.centre_xy_m is not None:
            x, y = self.centre_xy_m
            r = self.radius_m
            return x - r, y - r, x + r, y + r
        assert self.ring_xy_m is not None
        lo, hi = self.ring_xy_m.min(axis=0), self.ring_xy_m.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _local(frame: LocalFrame, pos: Position) -> tuple[float, float]:
    if pos.is_geographic:
        assert pos.lat_deg is not None and pos.lon_deg is not None
        return frame.point_from_wgs84(pos.lat_deg, pos.lon_deg)
    assert pos.x_m is not None and pos.y_m is not None
    return pos.x_m, pos.y_m


def _error(spec: ZoneSpec, source: str, message: str) -> ScenarioError:
    if spec.source:  # from a file: the key already names the file and the feature
        return ScenarioError(message, key=spec.key)
    return ScenarioError(message, file=source, key=spec.key or None)


def local_zones(specs: tuple[ZoneSpec, ...], frame: LocalFrame, *, source: str
                ) -> tuple[Zone, ...]:
    """The zones in the local frame (ScenarioError names a self-intersecting polygon)."""
    out: list[Zone] = []
    for spec in specs:
        if spec.centre is not None:
            out.append(Zone(spec=spec, centre_xy_m=_local(frame, spec.centre),
                            radius_m=spec.radius_m))
            continue
        ring = np.asarray([_local(frame, v) for v in spec.vertices], dtype=np.float64)
        poly = shapely.Polygon(ring)
        if not poly.is_valid:
            why = shapely.is_valid_reason(poly)
            raise _error(spec, source, f"no-fly zone {spec.name!r} is not a simple polygon "
                         f"({why})")
        if poly.area <= 0.0:
            raise _error(spec, source, f"no-fly zone {spec.name!r} has no area")
        if not poly.exterior.is_ccw:
            ring = ring[::-1].copy()
        out.append(Zone(spec=spec, ring_xy_m=np.ascontiguousarray(ring)))
    return tuple(out)


def _band_mask(zone: Zone, altitude_m: FloatArray) -> BoolArray:
    s = zone.spec
    m = np.ones(altitude_m.shape, dtype=bool)
    if s.floor_m is not None:
        m &= altitude_m >= s.floor_m
    if s.ceiling_m is not None:
        m &= altitude_m <= s.ceiling_m
    return m


def zone_cells(zone: Zone, *, shape: tuple[int, int], cell_size_m: float,
               altitude_m: FloatArray, margin_m: float) -> BoolArray:
    """Cells (rows north to south) whose square comes within ``margin_m`` of ``zone`` where
    the flight altitude lies in its band: a superset (centre within margin + half diagonal,
    with the buffer's chord error added back)."""
    rows, cols = shape
    cs = cell_size_m
    reach = margin_m + cs * math.sqrt(0.5)
    x0, y0, x1, y1 = zone.bounds_m()
    c0 = max(int(math.floor((x0 - reach) / cs)), 0)
    c1 = min(int(math.ceil((x1 + reach) / cs)), cols - 1)
    r_s = min(max(int(math.floor((rows * cs - (y1 + reach)) / cs)), 0), rows - 1)
    r_n = min(max(int(math.ceil((rows * cs - (y0 - reach)) / cs)), 0), rows - 1)
    out = np.zeros(shape, dtype=bool)
    if c0 > c1 or r_s > r_n or x1 + reach < 0 or y1 + reach < 0:
        return out
    cc = (np.arange(c0, c1 + 1) + 0.5) * cs
    grown = None
    if zone.centre_xy_m is None:
        grown = zone.geometry.buffer(reach * (1.0 + _CHORD) + 1e-6 * cs,
                                     quad_segs=_QUAD_SEGS)
        shapely.prepare(grown)
    # row blocks of about a million cells: the point grids stay small on a mosaic
    step = max(1, _BLOCK_CELLS // max(len(cc), 1))
    for b0 in range(r_s, r_n + 1, step):
        b1 = min(b0 + step, r_n + 1)
        rr = (rows - np.arange(b0, b1) - 0.5) * cs
        gx, gy = np.meshgrid(cc, rr)
        if zone.centre_xy_m is not None:
            near = (np.hypot(gx - zone.centre_xy_m[0], gy - zone.centre_xy_m[1])
                    <= zone.radius_m + reach)
        else:
            near = shapely.intersects_xy(grown, gx, gy)  # the boundary included
        window = np.s_[b0:b1, c0:c1 + 1]
        out[window] = near & _band_mask(zone, altitude_m[window])
    return out


def zones_mask(zones: tuple[Zone, ...], *, shape: tuple[int, int], cell_size_m: float,
               altitude_m: FloatArray, margin_m: float) -> BoolArray:
    """Union of :func:`zone_cells` over ``zones``: the cells no route may enter."""
    out = np.zeros(shape, dtype=bool)
    for z in zones:
        out |= zone_cells(z, shape=shape, cell_size_m=cell_size_m, altitude_m=altitude_m,
                          margin_m=margin_m)
    return out


def endpoint_zone_error(zones: tuple[Zone, ...], xy: tuple[float, float], *,
                        altitude_m: float, blocked: bool, margin_m: float, key: str,
                        source: str) -> ScenarioError | None:
    """The error for a start or goal (``key``) inside a zone, or in a cell the zone's
    margin blocks (``blocked``), naming the zone; None if clear."""
    for z in zones:
        if not z.spec.binds_at(altitude_m):
            continue
        d = float(z.distance_m(np.array([xy]))[0])
        where = f" ({z.spec.source})" if z.spec.source else ""
        if d <= 0.0:
            return ScenarioError(f"inside no-fly zone {z.name!r}{where}", file=source, key=key)
    if blocked:
        dists = [(float(z.distance_m(np.array([xy]))[0]), z) for z in zones
                 if z.spec.binds_at(altitude_m)]
        if dists:
            d, z = min(dists, key=lambda t: t[0])
            where = f" ({z.spec.source})" if z.spec.source else ""
            return ScenarioError(
                f"{d:.0f} m from no-fly zone {z.name!r}{where}: within the track margin "
                f"({margin_m:g} m, plus half a cell) that keeps routes out of it",
                file=source, key=key)
    return None


@dataclass(frozen=True)
class ZoneViolation:
    """A leg of the route closer to a zone than the margin."""

    zone: str
    leg: int
    distance_m: float


def route_violations(xy_m: npt.ArrayLike, zones: tuple[Zone, ...], *, margin_m: float,
                     altitude_at: npt.ArrayLike | None = None) -> list[ZoneViolation]:
    """Each leg of the polyline ``xy_m`` ((N, 2) m) that comes closer than ``margin_m`` to a
    zone binding at its altitude (``altitude_at``: per vertex, AMSL; None: every zone binds),
    by the exact segment distance."""
    p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    alt = None if altitude_at is None else np.asarray(altitude_at, dtype=np.float64)
    out: list[ZoneViolation] = []
    for z in zones:
        for k in range(len(p) - 1):
            if alt is not None and not (z.spec.binds_at(float(alt[k]))
                                        or z.spec.binds_at(float(alt[k + 1]))):
                continue
            d = z.segment_distance_m(p[k], p[k + 1])
            if d < margin_m - 1e-6 or d <= 0.0:  # entering it, whatever the margin
                out.append(ZoneViolation(zone=z.name, leg=k, distance_m=d))
    return out


def apply_zones(specs: tuple[ZoneSpec, ...], terrain: Terrain, *, altitude_m: FloatArray,
                flyable: BoolArray, margin_m: float, endpoints: dict[str, tuple[float, float]],
                source: str) -> tuple[tuple[Zone, ...], BoolArray]:
    """The zones in ``terrain``'s frame and ``flyable`` without the cells they block
    (:func:`zones_mask`); ScenarioError for an endpoint (``{"start": xy, ...}``) inside a
    zone or its margin, naming the zone."""
    if not specs:
        return (), flyable
    zones = local_zones(specs, terrain.frame, source=source)
    blocked = zones_mask(zones, shape=terrain.shape, cell_size_m=terrain.cell_size_m,
                         altitude_m=altitude_m, margin_m=margin_m)
    rows, cols = terrain.shape
    for key, xy in endpoints.items():
        if not bool(terrain.contains(*xy)):
            continue  # the endpoint check names it
        r, c = terrain.cell_of(*xy)
        row, col = min(max(int(r), 0), rows - 1), min(max(int(c), 0), cols - 1)
        err = endpoint_zone_error(zones, xy, altitude_m=float(altitude_m[row, col]),
                                  blocked=bool(blocked[row, col]), margin_m=margin_m, key=key,
                                  source=source)
        if err is not None:
            raise err
    return zones, flyable & ~blocked


@dataclass(frozen=True)
class ThreatsSection:
    """report.json ``threats``: each radar and zone with its source ("" inline, else
    ``file#feature``), and each zone's fence (issue 26)."""

    radars: tuple[dict[str, object], ...]
    zones: tuple[dict[str, object], ...]
    #: what the files held that is neither a radar nor a zone, left out
    ignored: tuple[str, ...] = ()
    #: coverage polygons left off the fence to make room for the zones' fences
    coverage_fences_dropped: int = 0
    #: zones the straight RTL leg from the goal home comes within the margin of (end = "rtl":
    #: the autopilot flies it unplanned)
    rtl_leg_zones: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, object]:
        return {"radars": [dict(r) for r in self.radars], "zones": [dict(z) for z in self.zones],
                "ignored": list(self.ignored),
                "coverage_fences_dropped": self.coverage_fences_dropped,
                "rtl_leg_zones": list(self.rtl_leg_zones)}


def threats_section(scenario: Scenario, zones: tuple[Zone, ...],
                    fences: tuple[ZoneFence, ...], *, coverage_fences_dropped: int = 0,
                    rtl_leg_m: FloatArray | None = None) -> ThreatsSection | None:
    """The ``threats`` section, or None when every radar is inline and there is no zone."""
    if not zones and not scenario.threat_notes and not any(r.source for r in scenario.radars):
        return None
    radars = tuple(dict[str, object](name=r.name, source=r.source or "inline")
                   for r in scenario.radars)
    by_name = {id(z): f for z, f in zip(zones, fences, strict=False)} if fences else {}
    out = []
    for z in zones:
        s = z.spec
        entry: dict[str, object] = {
            "name": s.name, "source": s.source or "inline",
            "kind": "circle" if z.centre_xy_m is not None else "polygon",
            "vertices": 0 if z.ring_xy_m is None else len(z.ring_xy_m),
            "radius_m": z.radius_m if z.centre_xy_m is not None else None,
            "floor_m": s.floor_m, "ceiling_m": s.ceiling_m,
            "area_m2": round(math.pi * z.radius_m ** 2 if z.centre_xy_m is not None
                             else float(z.geometry.area), 1)}
        f = by_name.get(id(z))
        entry["fence"] = None if f is None else {
            "kind": f.kind, "vertices": f.vertices, "simplified_outward": f.simplified,
            "grown_m": round(f.grown_m, 2), "note": f.note,
            "uploaded": scenario.mission.fence and f.kind is not None}
        out.append(entry)
    rtl: tuple[str, ...] = ()
    if rtl_leg_m is not None and scenario.mission.end == "rtl":
        rtl = tuple(dict.fromkeys(v.zone for v in route_violations(
            rtl_leg_m, zones, margin_m=scenario.mission.track_margin_m)))
    return ThreatsSection(radars=radars, zones=tuple(out), ignored=scenario.threat_notes,
                          coverage_fences_dropped=coverage_fences_dropped, rtl_leg_zones=rtl)


def explain_blocked(zones: tuple[Zone, ...], terrain: Terrain, *, passable: BoolArray,
                    altitude_m: FloatArray, margin_m: float, start_cell: tuple[int, int],
                    goal_cell: tuple[int, int]) -> str | None:
    """When no path exists: which zones (their cells with the margin) cut the start from the
    goal, if the goal were reachable without them; else None."""
    from scipy import ndimage

    if not zones:
        return None
    cells = [zone_cells(z, shape=terrain.shape, cell_size_m=terrain.cell_size_m,
                        altitude_m=altitude_m, margin_m=margin_m) for z in zones]
    freed = passable.copy()
    for c in cells:
        freed |= c
    # 4-connected, as the search's graph (no corner cutting) is
    labels, _ = ndimage.label(freed)
    if labels[start_cell] == 0 or labels[start_cell] != labels[goal_cell]:
        return None
    own, _ = ndimage.label(passable)
    region = own == own[start_cell]
    edge = ndimage.binary_dilation(region) & ~region
    names = [z.name for z, c in zip(zones, cells, strict=True) if (c & edge).any()]
    return ("without the no-fly zones the goal is reachable: "
            + ", ".join(map(repr, names or [z.name for z in zones]))
            + f" (with the {margin_m:g} m track margin) cut every way")
