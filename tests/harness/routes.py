"""Long synthetic routes for the rolling-upload tests and benchmark (issue 25): home, takeoff,
change speed, then waypoints on a gentle serpentine, then RTL, ArduPilot layout."""

from __future__ import annotations

import math

from stealthplan.geodesy import LocalFrame
from stealthplan.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
    deg_to_e7,
)


def long_route(n: int, *, spacing_m: float = 150.0, speed_mps: float = 20.0,
               lat0: float = 36.5, lon0: float = -84.4) -> list[MissionItem]:
    """``n`` items: home, takeoff, speed, ``n - 4`` waypoints ``spacing_m`` apart on a
    serpentine (2 km amplitude) that turns once round to the left, so that it ends near home
    (turns of at most ~10 deg + 360 deg / (n - 4) per waypoint), RTL. Ending near home keeps
    the time-scaled flights short: the final RTL leg of a route flown straight east was as
    long as the route itself."""
    frame = LocalFrame.centred(lat0, lon0)
    out = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL,
                    lat_e7=deg_to_e7(lat0), lon_e7=deg_to_e7(lon0), alt_m=300.0),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    param1=12.0, alt_m=80.0),
        MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION,
                    param1=0.0, param2=speed_mps, param3=-1.0),
    ]
    x = y = 0.0
    heading = 0.0
    for i in range(3, n - 1):
        heading = 0.6 * math.sin(i / 40.0) + 2.0 * math.pi * (i - 3) / (n - 4)  # from east
        x += spacing_m * math.cos(heading)
        y += spacing_m * math.sin(heading)
        lat, lon = frame.to_wgs84(x, y)
        out.append(MissionItem(seq=i, command=MAV_CMD_NAV_WAYPOINT,
                               frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                               lat_e7=deg_to_e7(float(lat)), lon_e7=deg_to_e7(float(lon)),
                               alt_m=100.0 + (i % 7)))
    out.append(MissionItem(seq=n - 1, command=MAV_CMD_NAV_RETURN_TO_LAUNCH,
                           frame=MAV_FRAME_MISSION))
    return out
