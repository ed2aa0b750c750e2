"""Mission items: what the autopilot flies (MAVLink MISSION_ITEM_INT values, SPEC section 6).

No sockets here: the link sends these, the formats write them.
"""

from __future__ import annotations

from dataclasses import dataclass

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
