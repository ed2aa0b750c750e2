"""The mission side: from a planned trajectory to what the autopilot flies (SPEC section 6).

- :mod:`.items` — :class:`MissionItem` / :class:`Mission` values and the MAVLink numbers;
- :mod:`.sampling` — the fewest waypoints that keep the tolerance (an exact DP), and
  acceptance radii;
- :mod:`.builder` — :class:`MissionSettings` and the item list (:func:`build_mission`);
- :mod:`.fence` — exclusion polygons around the high-risk cells, from :mod:`.regions` (the
  mask's connected regions and their outlines) and :mod:`.polygon` (exact polygon geometry);
- :mod:`.export` — the pipeline's export stage, chaining the above.

No sockets here: the link sends these, the formats write them. The public names of the
modules are re-exported here.
"""

from ..scenario.spec import AltitudeFrame, Autopilot, EndAction
from .builder import MissionSettings, build_mission, fence_items, mission_frame
from .export import MissionExport, RtlLeg, export_mission, mission_settings, sample_step_m
from .fence import FenceResult, fence_polygons
from .items import (
    GLOBAL_FRAMES,
    LOCATION_COMMANDS,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MAV_TYPE_FIXED_WING,
    MAV_TYPE_QUADROTOR,
    MAV_TYPE_VTOL_QUADROTOR,
    Mission,
    MissionItem,
    deg_to_e7,
)
from .sampling import PathCheck, SegmentCheck, acceptance_radii, sample_indices, sample_waypoints

__all__ = [
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_AUTOPILOT_PX4",
    "MAV_TYPE_FIXED_WING",
    "MAV_TYPE_QUADROTOR",
    "MAV_TYPE_VTOL_QUADROTOR",
    "GLOBAL_FRAMES",
    "LOCATION_COMMANDS",
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION",
    "MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_LOITER_TO_ALT",
    "MAV_CMD_NAV_LOITER_TURNS",
    "MAV_CMD_NAV_LOITER_UNLIM",
    "MAV_CMD_NAV_RALLY_POINT",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_INT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT",
    "MAV_FRAME_MISSION",
    "MAV_MISSION_TYPE_FENCE",
    "MAV_MISSION_TYPE_MISSION",
    "MAV_MISSION_TYPE_RALLY",
    "AltitudeFrame",
    "Autopilot",
    "EndAction",
    "FenceResult",
    "Mission",
    "MissionExport",
    "MissionItem",
    "MissionSettings",
    "PathCheck",
    "RtlLeg",
    "SegmentCheck",
    "acceptance_radii",
    "build_mission",
    "deg_to_e7",
    "export_mission",
    "fence_items",
    "fence_polygons",
    "mission_frame",
    "mission_settings",
    "sample_indices",
    "sample_step_m",
    "sample_waypoints",
]
