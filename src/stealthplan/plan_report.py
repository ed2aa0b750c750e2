"""report.json of one plan (SPEC section 5), assembled from its stages' values: the search
figures (Table 1), the trajectory's, the mission's; ``plan``, the detection objective and the
re-plan all build it here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .report import MissionReport, Report, SearchReport, TrajectorySection

if TYPE_CHECKING:
    from .mission import MissionExport
    from .pipeline import World
    from .search import GridPath
    from .trajectory import TrajectoryReport


def radar_names(world: World) -> tuple[str, ...]:
    """The radars' names, in order (report.json ``detection.per_radar``)."""
    return tuple(r.name for r in world.risk.radars)


def search_levels_of(path: GridPath) -> tuple[dict[str, float | int], ...]:
    """report.json ``search.levels`` of a path (one level for a path found in one)."""
    from .search.levels import LevelledPath

    if isinstance(path, LevelledPath):
        return tuple(lv.as_dict() for lv in path.levels)
    return ()


def build_report(world: World, path: GridPath, trep: TrajectoryReport, export: MissionExport,
                 *, track_margin_m: float, timings_s: dict[str, float]) -> Report:
    """report.json (SPEC section 5) of one plan."""
    sc = world.scenario
    mission = export.mission
    nav = mission.nav_waypoints
    wps = export.waypoints_xy_m
    legs = np.hypot(*np.diff(wps, axis=0).T) if len(wps) > 1 else np.zeros(1)
    search_report = SearchReport(
        w=sc.search.w, explored_nodes=int(path.explored_nodes), path_cost=path.path_cost,
        path_length_m=path.length_m, cells=int(len(path.cells)),
        grid_shape=world.terrain.shape, cell_size_m=world.terrain.cell_size_m,
        passable_cells=int(world.passable.sum()),
        high_risk_cells=int(world.risk.high_risk.sum()), levels=search_levels_of(path))
    mission_report = MissionReport(
        items=len(mission.items), waypoints=len(nav),
        frame=int(nav[0].frame) if nav else None,
        altitude_m=float(nav[0].alt_m) if nav else None, autopilot=mission.autopilot,
        fence_items=len(mission.fence), max_leg_m=float(legs.max()),
        tolerance_m=sc.mission.tolerance_m, rtl_leg=export.rtl_leg,
        fence_polygons=len(export.fence_polygons_xy_m) if sc.mission.fence else 0,
        fence_skipped_regions=export.fence_skipped_regions)
    return Report(scenario=sc.name, search=search_report,
                  trajectory=TrajectorySection(figures=trep, track_margin_m=track_margin_m,
                                               wind=world.scenario.flight.wind,
                                               method=sc.trajectory.method,
                                               paper_reading=(sc.trajectory.paper
                                                              if sc.trajectory.method
                                                              == "paper" else None)),
                  mission=mission_report, timings_s=dict(timings_s))
