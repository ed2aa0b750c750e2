"""Building the item list: waypoints (lat/lon) plus the scenario's choices -> a
:class:`Mission` (SPEC section 6: home, takeoff, speed, waypoints, the end item; fences)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..arrays import FloatArray
from ..errors import ScenarioError
from ..scenario.spec import (
    ALTITUDE_FRAMES,
    AUTOPILOTS,
    END_ACTIONS,
    AltitudeFrame,
    Autopilot,
    EndAction,
    unsupported_altitude_frame,
)
from .items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
    Mission,
    MissionItem,
    deg_to_e7,
)


@dataclass(frozen=True)
class MissionSettings:
    """How the waypoints become items (SPEC section 6).

    ``threshold_altitude_m`` is the flight altitude AMSL (frames "amsl"/"relative");
    ``terrain_agl_m`` the height above ground with "terrain". ``takeoff_alt_m`` is the
    climb-out height above home (None: straight to the cruise altitude). ``speed_mps`` goes
    to DO_CHANGE_SPEED as airspeed. ``loiter_radius_m`` is LOITER_UNLIM's param3 (0: the
    autopilot's default).
    """

    altitude_frame: AltitudeFrame = "amsl"
    threshold_altitude_m: float = 0.0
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

        if self.altitude_frame not in ALTITUDE_FRAMES:
            raise bad("flight.altitude_frame", f"must be one of {', '.join(ALTITUDE_FRAMES)}, "
                      f"got {self.altitude_frame!r}")
        if self.end not in END_ACTIONS:
            raise bad("mission.end", f"must be one of {', '.join(END_ACTIONS)}, got {self.end!r}")
        if self.autopilot not in AUTOPILOTS:
            raise bad("mission.autopilot", f"must be one of {', '.join(AUTOPILOTS)}, "
                      f"got {self.autopilot!r}")
        why = unsupported_altitude_frame(self.autopilot, self.altitude_frame)
        if why is not None:
            raise bad("flight.altitude_frame", why)
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise bad("flight.speed_mps", f"must be > 0, got {self.speed_mps}")
        if not math.isfinite(self.threshold_altitude_m):
            raise bad("flight.threshold_altitude_m",
                      f"must be finite, got {self.threshold_altitude_m}")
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
        cruise = s.threshold_altitude_m
    elif s.altitude_frame == "relative":
        cruise = s.threshold_altitude_m - home_ground_m
    else:
        assert s.terrain_agl_m is not None
        cruise = s.terrain_agl_m
    if s.altitude_frame != "terrain" and np.any(ground >= s.threshold_altitude_m):
        k = int(np.argmax(ground >= s.threshold_altitude_m))
        raise ScenarioError(
            f"waypoint {k} has terrain {ground[k]:.1f} m at or above the flight altitude "
            f"{s.threshold_altitude_m:.1f} m", file=None, key="flight.threshold_altitude_m")
    # Climb-out height above home, in the mission's frame.
    climb = s.takeoff_alt_m if s.takeoff_alt_m is not None else (
        s.terrain_agl_m if s.altitude_frame == "terrain"
        else s.threshold_altitude_m - home_ground_m)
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
