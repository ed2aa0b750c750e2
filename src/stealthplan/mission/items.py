"""Mission items: what the autopilot flies (MAVLink MISSION_ITEM_INT values, SPEC section 6),
and the MAVLink numbers they are made of.

No sockets here: the link sends these, the formats write them. The numbers are pymavlink's
own names for common.xml's enums, read from its generated MAVLink 2 ``common`` module:
constants only, so planning does not load ``mavutil`` (about 0.2 s); the wire set-up is
:mod:`stealthplan.mavlink`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from pymavlink.dialects.v20 import common as _mav

from ..scenario.spec import Autopilot

MAV_FRAME_GLOBAL: Final[int] = _mav.MAV_FRAME_GLOBAL
MAV_FRAME_MISSION: Final[int] = _mav.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT: Final[int] = _mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_INT: Final[int] = _mav.MAV_FRAME_GLOBAL_INT
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: Final[int] = _mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MAV_FRAME_GLOBAL_TERRAIN_ALT: Final[int] = _mav.MAV_FRAME_GLOBAL_TERRAIN_ALT
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: Final[int] = _mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT

MAV_CMD_NAV_WAYPOINT: Final[int] = _mav.MAV_CMD_NAV_WAYPOINT
MAV_CMD_NAV_LOITER_UNLIM: Final[int] = _mav.MAV_CMD_NAV_LOITER_UNLIM
MAV_CMD_NAV_LOITER_TURNS: Final[int] = _mav.MAV_CMD_NAV_LOITER_TURNS
MAV_CMD_NAV_LOITER_TIME: Final[int] = _mav.MAV_CMD_NAV_LOITER_TIME
MAV_CMD_NAV_RETURN_TO_LAUNCH: Final[int] = _mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LAND: Final[int] = _mav.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF: Final[int] = _mav.MAV_CMD_NAV_TAKEOFF
MAV_CMD_NAV_LOITER_TO_ALT: Final[int] = _mav.MAV_CMD_NAV_LOITER_TO_ALT
MAV_CMD_DO_CHANGE_SPEED: Final[int] = _mav.MAV_CMD_DO_CHANGE_SPEED
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: Final[int] = (
    _mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: Final[int] = (
    _mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: Final[int] = _mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: Final[int] = _mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
MAV_CMD_NAV_RALLY_POINT: Final[int] = _mav.MAV_CMD_NAV_RALLY_POINT

MAV_MISSION_TYPE_MISSION: Final[int] = _mav.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE: Final[int] = _mav.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY: Final[int] = _mav.MAV_MISSION_TYPE_RALLY

MAV_AUTOPILOT_ARDUPILOTMEGA: Final[int] = _mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4: Final[int] = _mav.MAV_AUTOPILOT_PX4
MAV_TYPE_FIXED_WING: Final[int] = _mav.MAV_TYPE_FIXED_WING
MAV_TYPE_QUADROTOR: Final[int] = _mav.MAV_TYPE_QUADROTOR
MAV_TYPE_VTOL_QUADROTOR: Final[int] = _mav.MAV_TYPE_VTOL_QUADROTOR

#: Commands whose x/y/z are a position (QGC's "specifies coordinate"); used by the formats.
LOCATION_COMMANDS: Final = frozenset({
    MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TO_ALT})
#: MAV_FRAMEs whose x/y are WGS84 latitude/longitude.
GLOBAL_FRAMES: Final = frozenset({
    MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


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
    autopilot: Autopilot = "ardupilot"
    vehicle: str = "fixed_wing"

    @property
    def nav_waypoints(self) -> tuple[MissionItem, ...]:
        """The NAV_WAYPOINT items flown: ArduPilot's home item (seq 0, also command 16) excluded."""
        items = self.items[1:] if self.autopilot == "ardupilot" else self.items
        return tuple(it for it in items if it.command == MAV_CMD_NAV_WAYPOINT)
