"""Writing a plan's files (SPEC section 4) into a directory (the CLI makes it atomic)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .pipeline import PlanResult


def fields_arrays(result: PlanResult) -> dict[str, Any]:
    """The arrays of fields.npz, named as SPEC section 4 names them."""
    w = result.world
    n = len(w.risk.radars)
    rows, cols = w.terrain.shape
    visible = np.zeros((n, rows, cols), dtype=bool)
    for i in range(n):
        visible[i] = w.risk.visible(i)
    return {
        "elevation_m": w.terrain.elevation_m,
        "flyable": w.flyable,
        "rho": w.risk.rho,
        "visible": visible,
        "transform": np.array(w.terrain.transform, dtype=np.float64),
        "crs_wkt": np.array(w.terrain.frame.crs_wkt),
    }


def write_plan_outputs(result: PlanResult, out: Path, *, save_fields: bool = False,
                       plot: bool = True, kml: bool = False) -> list[Path]:
    """Write mission.waypoints, mission.plan, path.geojson, report.json, plot.png (and
    fields.npz, the fence file, mission.kml when asked) into ``out``; returns the paths."""
    from .formats import geojson, plan, waypoints

    w = result.world
    written: list[Path] = []
    p = out / "mission.waypoints"
    waypoints.write(p, result.mission)
    written.append(p)
    if result.mission.fence:
        p = out / "mission.fence.waypoints"
        waypoints.write_fence(p, result.mission)
        written.append(p)
    p = out / "mission.plan"
    plan.write(p, result.mission)
    written.append(p)

    spline_xy = result.trajectory.sample(max(w.terrain.cell_size_m / 4.0, 1.0))
    p = out / "path.geojson"
    geojson.write(p, path_layers(result, spline_xy))
    written.append(p)

    p = out / "report.json"
    p.write_text(result.report.to_json())
    written.append(p)
    if plot:
        from .plot import plot_plan

        p = out / "plot.png"
        plot_plan(p, world=w, grid_xy_m=result.grid_path.xy_m, spline_xy_m=spline_xy,
                  waypoints_xy_m=result.waypoints_xy_m[1:])
        written.append(p)
    if save_fields:
        p = out / "fields.npz"
        np.savez_compressed(p, **fields_arrays(result))
        written.append(p)
    if kml:
        from .formats import kml as kml_format

        p = out / "mission.kml"
        kml_format.write(p, path_layers(result, spline_xy))
        written.append(p)
    return written


def _latlon(frame: Any, xy: np.ndarray) -> np.ndarray:
    lat, lon = frame.to_wgs84(xy[:, 0], xy[:, 1])
    return np.column_stack([lat, lon])


def path_layers(result: PlanResult, spline_xy_m: np.ndarray) -> Any:
    """What path.geojson (and mission.kml) show, in WGS84."""
    from .formats.geojson import PathLayers, RadarMark
    w = result.world
    frame = w.terrain.frame
    nav = result.mission.nav_waypoints
    return PathLayers(
        name=w.scenario.name,
        grid_path_latlon=_latlon(frame, result.grid_path.xy_m),
        spline_latlon=_latlon(frame, spline_xy_m),
        waypoints_latlon=np.array([[it.lat_deg, it.lon_deg] for it in nav]).reshape(-1, 2),
        waypoint_seq=tuple(it.seq for it in nav),
        waypoint_alt_m=tuple(it.alt_m for it in nav),
        waypoint_frame=nav[0].frame if nav else 0,
        start_latlon=frame.point_to_wgs84(*w.start_xy_m),
        goal_latlon=frame.point_to_wgs84(*w.goal_xy_m),
        radars=tuple(RadarMark(*frame.point_to_wgs84(r.x_m, r.y_m), range_m=r.range_m,
                               name=r.name) for r in w.risk.radars),
        high_risk_polygons_latlon=tuple(_latlon(frame, q) for q in result.fence_polygons_xy_m),
    )
