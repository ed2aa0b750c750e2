"""Mission items: what the autopilot flies (MAVLink MISSION_ITEM_INT values, SPEC section 6).

No sockets here: the link sends these, the formats write them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from numba import njit

from .errors import NoPathError, ScenarioError
from .trajectory.raster import clear_blocks, segment_clear_fast

# MAVLink constants used across the project (values from common.xml).
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_RALLY_POINT = 5100

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. ``lat_e7``/``lon_e7`` are int32 degrees * 1e7 (the x/y fields),
    ``alt_m`` the z field in the item's frame (m)."""

    seq: int
    command: int
    frame: int = MAV_FRAME_GLOBAL
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_e7: int = 0
    lon_e7: int = 0
    alt_m: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.lat_e7 / 1e7

    @property
    def lon_deg(self) -> float:
        return self.lon_e7 / 1e7


def deg_to_e7(deg: float) -> int:
    """Degrees to int32 degE7, rounded to nearest (not truncated)."""
    return int(round(deg * 1e7))


@dataclass(frozen=True)
class Mission:
    """What goes to the vehicle: the mission list plus optional fence and rally lists.

    ``items`` is exactly the list transferred as MAV_MISSION_TYPE_MISSION: for ArduPilot it
    starts with the home item at seq 0; for PX4 it does not. ``home_*`` is the planned home
    (ground AMSL), written as ``plannedHomePosition`` in .plan files.
    """

    items: tuple[MissionItem, ...]
    home_lat_deg: float = 0.0
    home_lon_deg: float = 0.0
    home_alt_m: float = 0.0
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    autopilot: str = "ardupilot"  # "ardupilot" | "px4"
    vehicle: str = "fixed_wing"

    @property
    def nav_waypoints(self) -> tuple[MissionItem, ...]:
        """The NAV_WAYPOINT items flown: ArduPilot's home item (seq 0, also command 16) excluded."""
        items = self.items[1:] if self.autopilot == "ardupilot" else self.items
        return tuple(it for it in items if it.command == MAV_CMD_NAV_WAYPOINT)


# --------------------------------------------------------------------------- sampling

# The rest of this module turns the trajectory into items. It takes plain arrays so that it
# does not depend on how the trajectory is represented.

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
SegmentCheck = Callable[[FloatArray, FloatArray], bool]
#: True iff every leg of a polyline (k, 2) would pass the SegmentCheck.
PathCheck = Callable[[FloatArray], bool]

_UNREACHED = np.iinfo(np.int64).max

#: Commands whose x/y/z are a position (QGC's "specifies coordinate"); used by the formats.
LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 31})
#: MAV_FRAMEs whose x/y are WGS84 latitude/longitude.
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004


@njit(cache=True)
def _chord_ok_exact(xy: np.ndarray, i: int, j: int, tol: float) -> bool:
    ax, ay = xy[i, 0], xy[i, 1]
    dx, dy = xy[j, 0] - ax, xy[j, 1] - ay
    L2 = dx * dx + dy * dy
    tol2 = tol * tol
    for k in range(i + 1, j):
        px, py = xy[k, 0] - ax, xy[k, 1] - ay
        t = 0.0
        if L2 > 0.0:
            t = min(1.0, max(0.0, (px * dx + py * dy) / L2))
        ex, ey = px - t * dx, py - t * dy
        if ex * ex + ey * ey > tol2:
            return False
    return True


@njit(cache=True)
def _is_forbidden(keys: np.ndarray, key: int) -> bool:
    if keys.size == 0:
        return False
    k = np.searchsorted(keys, key)
    return bool(k < keys.size and keys[k] == key)


@njit(cache=True, inline="always")
def _pseudo_angle(x: float, y: float) -> float:
    """A strictly increasing stand-in for atan2(y, x) on (-pi, pi], valued in (-2, 2]
    (the "diamond angle"): rays compare as their angles do, without trigonometry."""
    t = y / (abs(x) + abs(y))
    if x >= 0.0:
        return t
    return (2.0 - t) if y >= 0.0 else (-2.0 - t)


@njit(cache=True)
def _min_hop_dp(
    xy: np.ndarray, tol: float, max_spacing: float, forbidden: np.ndarray,
    passable: np.ndarray, cell: float, margin: float, safe: np.ndarray, b: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact fewest-hop DP over chords (i, j) within ``tol`` of points i..j, length <= spacing.

    For each i the scan keeps the wedge of ray directions from p_i that pass within ``tol``
    of every point seen so far (Chan & Chin 1996): a chord is inside the tolerance iff its
    direction lies in the wedge, as long as no point projects beyond its end; otherwise it is
    checked point by point. The scan stops when the wedge is empty or a point is farther than
    spacing + tol, after which no chord from i can qualify: O(N * reach) in all.
    Directions are measured from the first point's ray in pseudo-angles (monotone in the
    angle; a cone's edges are its axis turned by asin(tol / L), by rotation, not by angle).
    With ``cell > 0`` a chord must also stay clear of impassable cells of ``passable``
    (the compiled segment test of the trajectory), so the answer is minimal among safe chords
    without re-solving.
    """
    n = xy.shape[0]
    dist = np.full(n, _UNREACHED, dtype=np.int64)
    parent = np.full(n, -1, dtype=np.int64)
    dist[0] = 0
    for i in range(n - 1):
        if dist[i] == _UNREACHED:
            continue
        nxt = dist[i] + 1
        xi, yi = xy[i, 0], xy[i, 1]
        have = False
        # the first ray's unit vector (the frame of the pseudo-angles)
        ux = 1.0
        uy = 0.0
        lo = -math.inf
        hi = math.inf
        maxd = 0.0
        for j in range(i + 1, n):
            dx, dy = xy[j, 0] - xi, xy[j, 1] - yi
            L = math.sqrt(dx * dx + dy * dy)
            # the ray in the first ray's frame
            rx = dx * ux + dy * uy
            ry = dy * ux - dx * uy
            if L <= max_spacing and dist[j] > nxt:
                ok = maxd <= tol
                if not ok and L > 0.0:
                    psi = _pseudo_angle(rx, ry)
                    if lo <= psi <= hi:
                        ok = maxd <= L or _chord_ok_exact(xy, i, j, tol)
                if ok and not _is_forbidden(forbidden, i * n + j) and (
                        cell <= 0.0 or segment_clear_fast(passable, safe, b, xi, yi,
                                                          xy[j, 0], xy[j, 1], cell, margin)):
                    dist[j] = nxt
                    parent[j] = i
            if L > tol:
                if L > max_spacing + tol:
                    break
                if not have:
                    have = True
                    ux, uy = dx / L, dy / L
                    rx, ry = L, 0.0
                # the cone of rays within tol of p_j: the ray turned by +-asin(tol / L)
                sa = tol / L
                ca = math.sqrt(1.0 - sa * sa)
                c = _pseudo_angle(rx, ry)
                c_lo = _pseudo_angle(rx * ca + ry * sa, ry * ca - rx * sa)
                c_hi = _pseudo_angle(rx * ca - ry * sa, ry * ca + rx * sa)
                # unwrap across the cut at +-pi: the cone is narrower than a half turn
                if c_lo > c:
                    c_lo -= 4.0
                if c_hi < c:
                    c_hi += 4.0
                lo = max(lo, c_lo)
                hi = min(hi, c_hi)
                if lo > hi:
                    break
            maxd = max(maxd, L)
    return dist, parent


def _backtrack(parent: IntArray, n: int) -> list[int]:
    idx = [n - 1]
    while idx[-1] != 0:
        idx.append(int(parent[idx[-1]]))
    return idx[::-1]


def sample_indices(
    curve_xy_m: npt.ArrayLike,
    *,
    tolerance_m: float,
    max_spacing_m: float,
    segment_ok: SegmentCheck | None = None,
    passable: npt.NDArray[np.bool_] | None = None,
    cell_size_m: float = 0.0,
    margin_m: float = 0.0,
    max_rounds: int = 40,
    path_ok: PathCheck | None = None,
) -> list[int]:
    """Indices into ``curve_xy_m`` of the fewest waypoints (see :func:`sample_waypoints`)."""
    xy = np.ascontiguousarray(np.asarray(curve_xy_m, dtype=np.float64))
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
        raise ValueError(f"curve_xy_m must be (N, 2) with N >= 1, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("curve_xy_m has non-finite coordinates")
    if not (tolerance_m > 0 and max_spacing_m > 0):
        raise ValueError(f"tolerance_m and max_spacing_m must be > 0, got {tolerance_m}, "
                         f"{max_spacing_m}")
    n = xy.shape[0]
    if n == 1:
        return [0]
    steps = np.hypot(*np.diff(xy, axis=0).T)
    if np.any(steps > max_spacing_m):
        k = int(np.argmax(steps > max_spacing_m))
        raise ValueError(f"curve samples {k} and {k + 1} are {steps[k]:.1f} m apart, more than "
                         f"max_spacing_m = {max_spacing_m}")
    forbidden: set[int] = set()
    ok_cache: dict[tuple[int, int], bool] = {}
    if passable is not None and cell_size_m > 0:
        grid = np.ascontiguousarray(passable, dtype=np.bool_)
        cell = float(cell_size_m)
        safe, b = clear_blocks(grid, cell, float(margin_m))
    else:
        grid = np.ones((1, 1), dtype=np.bool_)
        cell = 0.0
        safe, b = np.zeros((0, 0), dtype=np.bool_), 1

    def leg_ok(i: int, j: int) -> bool:
        if segment_ok is None:
            return True
        if (i, j) not in ok_cache:
            ok_cache[(i, j)] = bool(segment_ok(xy[i].copy(), xy[j].copy()))
        return ok_cache[(i, j)]

    def require_adjacent(i: int) -> None:
        if not leg_ok(i, i + 1):
            raise NoPathError(
                f"the trajectory itself fails the terrain/high-risk check between samples {i} "
                f"and {i + 1} at ({xy[i, 0]:.1f}, {xy[i, 1]:.1f}) m")

    idx: list[int] = []
    for _ in range(max_rounds):
        keys = np.array(sorted(forbidden), dtype=np.int64)
        dist, parent = _min_hop_dp(xy, float(tolerance_m), float(max_spacing_m), keys,
                                   grid, cell, float(margin_m), safe, b)
        if dist[n - 1] == _UNREACHED:  # pragma: no cover - adjacent legs are never forbidden
            raise NoPathError("no waypoint sequence passes the terrain/high-risk check")
        idx = _backtrack(parent, n)
        if path_ok is not None and path_ok(xy[np.asarray(idx, dtype=np.intp)]):
            return idx  # all legs at once: the usual case, one call instead of one per leg
        bad = [(a, b) for a, b in zip(idx[:-1], idx[1:], strict=True) if not leg_ok(a, b)]
        if not bad:
            return idx
        for a, b in bad:
            if b == a + 1:
                require_adjacent(a)
            forbidden.add(a * n + b)
    # Still failing after max_rounds re-solves (many near-identical chords clip an obstacle):
    # split the failing legs at their middle sample until every leg passes. Valid, no longer
    # provably minimal.
    out = [idx[0]]
    stack = [(a, b) for a, b in zip(idx[:-1], idx[1:], strict=True)][::-1]
    while stack:
        a, b = stack.pop()
        if leg_ok(a, b):
            out.append(b)
        elif b == a + 1:
            require_adjacent(a)
        else:
            m = (a + b) // 2
            stack.append((m, b))
            stack.append((a, m))
    return out


def sample_waypoints(
    curve_xy_m: npt.ArrayLike,
    *,
    tolerance_m: float,
    max_spacing_m: float,
    segment_ok: SegmentCheck | None = None,
    passable: npt.NDArray[np.bool_] | None = None,
    cell_size_m: float = 0.0,
    margin_m: float = 0.0,
    path_ok: PathCheck | None = None,
) -> FloatArray:
    """The fewest waypoints (a subset of the curve's samples, first and last kept), m.

    ``curve_xy_m`` is (N, 2) dense samples of the spline (local metres, step ~<= 1 m). Every
    leg between consecutive waypoints stays within ``tolerance_m`` of the samples it replaces
    (exact point-to-segment distance; since the curve is continuous from one end of the chord
    to the other, every chord point is then within ``tolerance_m`` of the curve too, up to
    half a sample step), is at most ``max_spacing_m`` long and passes ``segment_ok(a, b)``
    (the caller's terrain + high-risk check).

    Minimality: an exact dynamic programme over all chords (fewest hops in the DAG of valid
    chords; see ``_min_hop_dp``), not a greedy scan, because tolerance validity is not
    monotone (a shorter chord inside a valid one can fail). ``segment_ok`` is a Python
    callable, so it is called lazily: the DP runs, failing legs of its answer are forbidden
    and the DP re-runs, until every leg passes: the result is then minimal over all valid
    chords. After 40 rounds failing legs are bisected instead (valid, not provably minimal).
    Raises :class:`NoPathError` if even adjacent samples fail ``segment_ok``.
    With ``passable`` (the planner's grid, rows north to south) and ``cell_size_m``, chords
    crossing an impassable cell are excluded inside the compiled programme, so
    ``segment_ok`` then only confirms (re-solves become rare); ``margin_m`` widens that test
    to a lateral track margin. ``path_ok(polyline)``, if given, must be True exactly when
    every leg passes ``segment_ok``: it confirms a whole answer in one call.
    """
    xy = np.asarray(curve_xy_m, dtype=np.float64)
    idx = sample_indices(xy, tolerance_m=tolerance_m, max_spacing_m=max_spacing_m,
                         segment_ok=segment_ok, passable=passable, cell_size_m=cell_size_m,
                         margin_m=margin_m, path_ok=path_ok)
    out: FloatArray = xy[np.asarray(idx, dtype=np.intp)].copy()
    return out


def acceptance_radii(
    waypoints_xy_m: npt.ArrayLike,
    *,
    min_turn_radius_m: float,
    min_radius_m: float = 10.0,
    max_radius_m: float = 150.0,
) -> FloatArray:
    """Acceptance radius (MAV_CMD_NAV_WAYPOINT param2, m) of each waypoint for the turn ahead.

    A vehicle turning at radius R through a heading change theta flies the arc tangent to
    both legs; that arc starts R * tan(theta / 2) before the corner, so that is when the
    waypoint should count as reached. The value is clamped to [min_radius_m, max_radius_m]
    (autopilots also switch when the vehicle passes the waypoint, so a small radius on a
    straight leg is safe) and to half of each adjacent leg, so one waypoint's circle never
    swallows its neighbour. The first and last waypoints (no turn ahead) get min_radius_m.
    """
    xy = np.asarray(waypoints_xy_m, dtype=np.float64).reshape(-1, 2)
    m = xy.shape[0]
    radii = np.full(m, float(min_radius_m))
    if m < 2:
        return radii
    legs = np.diff(xy, axis=0)
    leg_len = np.hypot(legs[:, 0], legs[:, 1])
    for k in range(1, m - 1):
        a, b = legs[k - 1], legs[k]
        la, lb = leg_len[k - 1], leg_len[k]
        theta = 0.0
        if la > 0 and lb > 0:
            c = float(np.clip(np.dot(a, b) / (la * lb), -1.0, 1.0))
            theta = math.acos(c)
        lead = min_turn_radius_m * math.tan(min(theta, math.radians(179.0)) / 2.0)
        radii[k] = min(max(lead, min_radius_m), max_radius_m)
    half = 0.5 * leg_len
    radii[:-1] = np.minimum(radii[:-1], half)
    radii[1:] = np.minimum(radii[1:], half)
    out: FloatArray = radii
    return out


# --------------------------------------------------------------------------- items

AltitudeFrame = Literal["amsl", "relative", "terrain"]
EndAction = Literal["rtl", "loiter", "land", "none"]
Autopilot = Literal["ardupilot", "px4"]

_ALT_FRAMES = ("amsl", "relative", "terrain")
_ENDS = ("rtl", "loiter", "land", "none")
_AUTOPILOTS = ("ardupilot", "px4")


@dataclass(frozen=True)
class MissionSettings:
    """How the waypoints become items (SPEC section 6).

    ``threshold_m`` is the flight altitude AMSL (frames "amsl"/"relative"); ``terrain_agl_m``
    the height above ground with "terrain". ``takeoff_alt_m`` is the climb-out height above
    home (None: straight to the cruise altitude). ``speed_mps`` goes to DO_CHANGE_SPEED as
    airspeed. ``loiter_radius_m`` is LOITER_UNLIM's param3 (0: the autopilot's default).
    """

    altitude_frame: AltitudeFrame = "amsl"
    threshold_m: float = 0.0
    terrain_agl_m: float | None = None
    speed_mps: float = 25.0
    end: EndAction = "rtl"
    autopilot: Autopilot = "ardupilot"
    takeoff_alt_m: float | None = None
    takeoff_pitch_deg: float = 15.0
    loiter_radius_m: float = 0.0

    def __post_init__(self) -> None:
        def bad(key: str, msg: str) -> ScenarioError:
            return ScenarioError(msg, file=None, key=key)

        if self.altitude_frame not in _ALT_FRAMES:
            raise bad("flight.altitude_frame", f"must be one of {', '.join(_ALT_FRAMES)}, "
                      f"got {self.altitude_frame!r}")
        if self.end not in _ENDS:
            raise bad("mission.end", f"must be one of {', '.join(_ENDS)}, got {self.end!r}")
        if self.autopilot not in _AUTOPILOTS:
            raise bad("mission.autopilot", f"must be one of {', '.join(_AUTOPILOTS)}, "
                      f"got {self.autopilot!r}")
        if self.autopilot == "px4" and self.altitude_frame == "terrain":
            raise bad("flight.altitude_frame", "PX4 does not support terrain-relative mission "
                      "altitudes (MAV_FRAME_GLOBAL_TERRAIN_ALT); use \"amsl\" or \"relative\"")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise bad("flight.speed_mps", f"must be > 0, got {self.speed_mps}")
        if not math.isfinite(self.threshold_m):
            raise bad("flight.threshold_altitude_m", f"must be finite, got {self.threshold_m}")
        if self.altitude_frame == "terrain" and not (
                self.terrain_agl_m is not None and math.isfinite(self.terrain_agl_m)
                and self.terrain_agl_m > 0):
            raise bad("flight.terrain_agl_m", "must be > 0 with altitude_frame = \"terrain\", "
                      f"got {self.terrain_agl_m}")
        if self.takeoff_alt_m is not None and not (
                math.isfinite(self.takeoff_alt_m) and self.takeoff_alt_m > 0):
            raise bad("mission.takeoff_alt_m", f"must be > 0, got {self.takeoff_alt_m}")
        if not (math.isfinite(self.loiter_radius_m) and self.loiter_radius_m >= 0):
            raise bad("mission.loiter_radius_m", f"must be >= 0, got {self.loiter_radius_m}")


def mission_frame(settings: MissionSettings) -> int:
    """The MAV_FRAME of the navigation items for ``settings.altitude_frame``."""
    return {"amsl": MAV_FRAME_GLOBAL, "relative": MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "terrain": MAV_FRAME_GLOBAL_TERRAIN_ALT}[settings.altitude_frame]


def _check_latlon(lat: FloatArray, lon: FloatArray, what: str) -> None:
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon))):
        raise ValueError(f"{what}: non-finite latitude/longitude")
    if np.any(np.abs(lat) > 90.0) or np.any(np.abs(lon) > 180.0):
        raise ValueError(f"{what}: latitude/longitude out of range")


def fence_items(
    polygons_latlon_deg: Sequence[npt.ArrayLike], *, inclusion: bool = False
) -> tuple[MissionItem, ...]:
    """MAV_MISSION_TYPE_FENCE items for polygons of (K, 2) lat/lon (deg), K >= 3 each.

    Commands 5002 (exclusion) or 5001 (inclusion), param1 = the polygon's vertex count,
    frame MAV_FRAME_GLOBAL, altitude 0; seq runs over all polygons. The .plan reader rebuilds
    fences with this same function, so round trips are exact.
    """
    cmd = (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
           else MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    items: list[MissionItem] = []
    for poly in polygons_latlon_deg:
        p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        if p.shape[0] < 3:
            raise ValueError(f"a fence polygon needs >= 3 vertices, got {p.shape[0]}")
        _check_latlon(p[:, 0], p[:, 1], "fence polygon")
        for lat, lon in p:
            items.append(MissionItem(
                seq=len(items), command=cmd, frame=MAV_FRAME_GLOBAL, param1=float(p.shape[0]),
                lat_e7=deg_to_e7(float(lat)), lon_e7=deg_to_e7(float(lon)), alt_m=0.0,
                autocontinue=0, mission_type=MAV_MISSION_TYPE_FENCE))
    return tuple(items)


def build_mission(
    waypoints_latlon_deg: npt.ArrayLike,
    *,
    home_lat_deg: float,
    home_lon_deg: float,
    home_ground_m: float,
    waypoint_ground_m: npt.ArrayLike,
    acceptance_radii_m: npt.ArrayLike,
    settings: MissionSettings,
    fence_polygons_latlon: Sequence[npt.ArrayLike] = (),
) -> Mission:
    """The MAVLink mission for (M, 2) lat/lon waypoints (SPEC section 6, issue 4 item 2).

    ArduPilot: seq 0 home (frame 0, alt = home ground AMSL), then NAV_TAKEOFF, DO_CHANGE_SPEED
    (airspeed ``speed_mps``), NAV_WAYPOINTs (param2 = acceptance radius), the end item. PX4:
    the same without the home item (PX4 keeps home out of the transferred list). Altitudes:
    "amsl" frame 0 at the threshold, "relative" frame 3 at threshold - home ground, "terrain"
    frame 10 at ``terrain_agl_m``. ``waypoint_ground_m`` (terrain AMSL under each waypoint)
    places the LAND item and is checked against the flight altitude.
    """
    wp = np.asarray(waypoints_latlon_deg, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1:
        raise ValueError(f"waypoints_latlon_deg must be (M, 2) with M >= 1, got {wp.shape}")
    m = wp.shape[0]
    ground = np.asarray(waypoint_ground_m, dtype=np.float64).reshape(-1)
    radii = np.asarray(acceptance_radii_m, dtype=np.float64).reshape(-1)
    if ground.size != m or radii.size != m:
        raise ValueError(f"waypoint_ground_m and acceptance_radii_m need {m} values, got "
                         f"{ground.size} and {radii.size}")
    _check_latlon(wp[:, 0], wp[:, 1], "waypoints")
    _check_latlon(np.array([home_lat_deg]), np.array([home_lon_deg]), "home")
    if not (math.isfinite(home_ground_m) and np.all(np.isfinite(ground))
            and np.all(np.isfinite(radii)) and np.all(radii >= 0)):
        raise ValueError("home_ground_m, waypoint_ground_m and acceptance_radii_m must be "
                         "finite (radii >= 0)")
    s = settings
    frame = mission_frame(s)
    if s.altitude_frame == "amsl":
        cruise = s.threshold_m
    elif s.altitude_frame == "relative":
        cruise = s.threshold_m - home_ground_m
    else:
        assert s.terrain_agl_m is not None
        cruise = s.terrain_agl_m
    if s.altitude_frame != "terrain" and np.any(ground >= s.threshold_m):
        k = int(np.argmax(ground >= s.threshold_m))
        raise ScenarioError(
            f"waypoint {k} has terrain {ground[k]:.1f} m at or above the flight altitude "
            f"{s.threshold_m:.1f} m", file=None, key="flight.threshold_altitude_m")
    # Climb-out height above home, in the mission's frame.
    climb = s.takeoff_alt_m if s.takeoff_alt_m is not None else (
        s.terrain_agl_m if s.altitude_frame == "terrain" else s.threshold_m - home_ground_m)
    assert climb is not None
    takeoff_alt = {"amsl": home_ground_m + climb, "relative": climb, "terrain": climb}[
        s.altitude_frame]

    # Home is quantised to degE7 so that every file format round-trips it exactly.
    h_lat_e7, h_lon_e7 = deg_to_e7(home_lat_deg), deg_to_e7(home_lon_deg)
    items: list[MissionItem] = []

    def add(**kw: float | int) -> None:
        items.append(MissionItem(seq=len(items), **kw))  # type: ignore[arg-type]

    if s.autopilot == "ardupilot":
        add(command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, lat_e7=h_lat_e7,
            lon_e7=h_lon_e7, alt_m=float(home_ground_m))
    # ArduPilot ignores the takeoff position; PX4 uses it as the takeoff point: both get home.
    add(command=MAV_CMD_NAV_TAKEOFF, frame=frame, param1=float(s.takeoff_pitch_deg),
        lat_e7=h_lat_e7, lon_e7=h_lon_e7, alt_m=float(takeoff_alt))
    add(command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=0.0,
        param2=float(s.speed_mps), param3=-1.0)
    for k in range(m):
        add(command=MAV_CMD_NAV_WAYPOINT, frame=frame, param2=float(radii[k]),
            lat_e7=deg_to_e7(float(wp[k, 0])), lon_e7=deg_to_e7(float(wp[k, 1])),
            alt_m=float(cruise))
    goal_lat_e7, goal_lon_e7 = deg_to_e7(float(wp[-1, 0])), deg_to_e7(float(wp[-1, 1]))
    if s.end == "rtl":
        add(command=MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=MAV_FRAME_MISSION)
    elif s.end == "loiter":
        add(command=MAV_CMD_NAV_LOITER_UNLIM, frame=frame, param3=float(s.loiter_radius_m),
            lat_e7=goal_lat_e7, lon_e7=goal_lon_e7, alt_m=float(cruise))
    elif s.end == "land":
        land_alt = {"amsl": float(ground[-1]), "relative": float(ground[-1] - home_ground_m),
                    "terrain": 0.0}[s.altitude_frame]
        add(command=MAV_CMD_NAV_LAND, frame=frame, lat_e7=goal_lat_e7, lon_e7=goal_lon_e7,
            alt_m=land_alt)
    return Mission(
        items=tuple(items), home_lat_deg=h_lat_e7 / 1e7, home_lon_deg=h_lon_e7 / 1e7,
        home_alt_m=float(home_ground_m), fence=fence_items(fence_polygons_latlon),
        autopilot=s.autopilot)
