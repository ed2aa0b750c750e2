"""Shared mission builders for the flight tests: a home, takeoff and speed change, then
waypoints given in local metres from home."""

from __future__ import annotations

from stealthplan.geodesy import LocalFrame
from stealthplan.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
    deg_to_e7,
)

HOME = (36.52, -84.38)


def mission_from_local(points_m: list[tuple[float, float]], *, speed_mps: float = 25.0,
                       end: int = MAV_CMD_NAV_LOITER_UNLIM) -> list[MissionItem]:
    frame = LocalFrame.centred(*HOME)
    items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL,
                         lat_e7=deg_to_e7(HOME[0]), lon_e7=deg_to_e7(HOME[1]), alt_m=300.0),
             MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF,
                         frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, param1=10.0, alt_m=60.0),
             MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION,
                         param2=speed_mps)]
    for i, (x, y) in enumerate(points_m):
        lat, lon = frame.to_wgs84(x, y)
        cmd = end if i == len(points_m) - 1 else MAV_CMD_NAV_WAYPOINT
        items.append(MissionItem(seq=3 + i, command=cmd, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 lat_e7=deg_to_e7(float(lat)), lon_e7=deg_to_e7(float(lon)),
                                 alt_m=80.0))
    return items
