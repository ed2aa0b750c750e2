"""The public entry point: scenario -> terrain -> risk -> search -> trajectory -> mission.

``plan_mission`` chains the arrows of DESIGN.md and returns every intermediate value plus the
report; the CLI, the sweep and library users all call it. Stage timings are measured here.
The module holds the stages themselves (terrain, risk, the uncertainty draws' stage, search,
the trajectory by method) so that ``plan_mission``, ``studies.sweep``, the method comparison
(``studies.compare_methods``) and the warm re-planner (``replan.session.Planner``) chain the
same ones; the concepts each stage runs live in their own modules. The memory budget
(``memory``) is its own module, report.json's assembly is ``report.Report.of``, and one
trajectory method on a route (``run_method``, which needs no ``World``) is
``trajectory.method``; their names are still importable from here.

Why it stays one module past 500 lines: the stages are one sequence over one ``World``, and
each is written once here so that every caller runs the same ones; split by stage, each
caller would gather them from several places, the single place the stages are defined would
be gone, and ``World`` would sit apart from the functions that build and read it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .arrays import BoolArray, FloatArray
from .detection import RouteDetection, Sensor, route_detection
from .envelope import FlightEnvelope
from .errors import NoPathError, ResourceError, ScenarioError
from .geodesy import LocalFrame
from .memory import BYTES_PER_CELL as BYTES_PER_CELL
from .memory import BYTES_PER_CELL_LEVELLED as BYTES_PER_CELL_LEVELLED
from .memory import DEFAULT_MEMORY_SHARE as DEFAULT_MEMORY_SHARE
from .memory import available_memory_bytes as available_memory_bytes
from .memory import estimate_memory_bytes as estimate_memory_bytes
from .memory import memory_limit_cells as memory_limit_cells
from .memory import release_freed_memory
from .mission import Mission, MissionExport, export_mission
from .radar import Radar, RiskField, ViewshedResult, risk_field
from .rcs import RcsTable
from .report import DetectionReport, Report
from .report import radar_names as radar_names
from .report import search_levels_of as search_levels_of
from .scenario.spec import FlightSpec, PaperReading, Position, RadarSpec, Scenario, TerrainSpec
from .search import GridPath, aspect_field
from .terrain import Terrain, load_terrain_file, synthetic_terrain
from .terrain.grid import is_compact
from .trajectory import Trajectory, TrajectoryReport, exposure
from .trajectory.method import TrajectoryOutcome as TrajectoryOutcome
from .trajectory.method import run_method as run_method
from .uncertainty import (
    Ensemble,
)
from .zones import Zone, apply_zones, explain_blocked, threats_section

if TYPE_CHECKING:
    from .distributed import Runner

StageCallback = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class World:
    """Everything the search needs, shared by ``plan`` and ``sweep``."""

    scenario: Scenario
    terrain: Terrain
    altitude_m: FloatArray
    flyable: BoolArray
    risk: RiskField
    passable: BoolArray
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    timings_s: dict[str, float] = field(default_factory=dict)
    #: the no-fly zones in the local frame; their cells (with the margin) are not flyable
    zones: tuple[Zone, ...] = ()


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Every intermediate value of a plan plus the SPEC section 5 report."""

    world: World
    grid_path: GridPath
    trajectory: Trajectory
    trajectory_report: TrajectoryReport
    mission: Mission
    waypoints_xy_m: FloatArray
    fence_polygons_xy_m: list[FloatArray]
    report: Report
    #: the route's detection probability against the nominal radars (SPEC section 3)
    detection: RouteDetection | None = None
    #: with uncertain radars: the draws, the route's P_detect in each, and the nominal world
    #: (``world`` is the expected-risk world with robust = "mean")
    ensemble: Ensemble | None = None
    p_detect_draws: FloatArray | None = None
    nominal_world: World | None = None


@contextmanager
def _stage(name: str, timings: dict[str, float], on_stage: StageCallback | None) -> Iterator[None]:
    if on_stage is not None:
        on_stage(name)
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0


def load_terrain(scenario: Scenario, *, max_memory_bytes: int | None = None,
                 warm: bool = False) -> Terrain:
    """The scenario's terrain, refusing grids that would not fit in memory (``warm``: with a
    re-plan session's field on top, ``memory.WARM_BYTES_PER_CELL``)."""
    spec = scenario.terrain
    origin = None
    if spec.origin is not None:
        assert spec.origin.lat_deg is not None and spec.origin.lon_deg is not None
        origin = (spec.origin.lat_deg, spec.origin.lon_deg)
    ranges = [r.detection_range_m for r in scenario.radars]
    cell = _planning_cell(spec)
    max_cells = memory_limit_cells(max_memory_bytes, len(ranges), ranges_m=ranges,
                                   cell_size_m=cell, warm=warm)
    what = "this re-plan session" if warm else "this plan"
    if spec.file is not None:
        try:
            return _load_terrain_files(spec, origin, max_cells)
        except ResourceError as exc:
            shape = getattr(exc, "grid_shape", None)
            if shape is None:
                raise
            need = estimate_memory_bytes(int(shape[0]), int(shape[1]), len(ranges),
                                         ranges_m=ranges, cell_size_m=cell, warm=warm)
            limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
            raise ResourceError(
                f"{exc}: {what} would hold about {need / 2**30:.2f} GiB "
                f"({len(scenario.radars)} radars), over the limit of {limit / 2**30:.2f} GiB"
            ) from None
    assert spec.synthetic is not None
    rows, cols = spec.size
    if rows * cols > max_cells:
        need = estimate_memory_bytes(rows, cols, len(ranges), ranges_m=ranges,
                                     cell_size_m=cell, warm=warm)
        raise ResourceError(
            f"{scenario.source}: terrain.size: {rows} x {cols} = {rows * cols:,} cells needs "
            f"about {need / 2**30:.1f} GiB, over the limit; use a smaller size or a larger "
            "cell_size_m, or raise --max-memory")
    frame = LocalFrame.centred(*(origin or (0.0, 0.0)))
    return synthetic_terrain(spec.synthetic, seed=spec.seed, size=spec.size,
                             cell_size_m=spec.cell_size_m, frame=frame, base_m=spec.base_m,
                             relief_m=spec.relief_m)


def _planning_cell(spec: TerrainSpec) -> float | None:
    """The planning cell (m) the terrain will load at, where known before reading it (the
    memory estimate's windows): ``cell_size_m``, else the rasters' headers'."""
    if spec.cell_size_m:
        return float(spec.cell_size_m)
    if spec.file is None:
        return None
    from .terrain.io import planning_cell_m

    return planning_cell_m(list(spec.files) if spec.files else [spec.file])


def _load_terrain_files(spec: TerrainSpec, origin: tuple[float, float] | None,
                        max_cells: int) -> Terrain:
    """The terrain of ``[terrain] file``: one file, or the mosaic of several."""
    if spec.files:
        from .progress import report
        from .terrain.mosaic import load_mosaic

        return load_mosaic(spec.files, origin=origin, cell_size_m=spec.cell_size_m or None,
                           max_cells=max_cells, on_progress=report)
    assert spec.file is not None
    return load_terrain_file(spec.file, origin=origin, cell_size_m=spec.cell_size_m or None,
                             max_cells=max_cells)


def _local(frame: LocalFrame, pos: Position) -> tuple[float, float]:
    if pos.is_geographic:
        assert pos.lat_deg is not None and pos.lon_deg is not None
        return frame.point_from_wgs84(pos.lat_deg, pos.lon_deg)
    assert pos.x_m is not None and pos.y_m is not None
    return pos.x_m, pos.y_m


def flight_altitude(scenario: Scenario, terrain: Terrain) -> FloatArray:
    """z(p) per cell (m AMSL): the threshold, or terrain + terrain_agl_m (SPEC section 3).
    A constant z on a grid above COMPACT_MIN_CELLS is one value broadcast to the grid (a
    read-only view, no memory: ``radar.constant_altitude`` recognises it); else an array."""
    f = scenario.flight
    if f.altitude_frame == "terrain":
        assert f.terrain_agl_m is not None
        z = terrain.elevation_m + f.terrain_agl_m
        return np.where(np.isfinite(z), z, f.threshold_altitude_m)
    if is_compact(*terrain.shape):
        return np.broadcast_to(np.float64(f.threshold_altitude_m), terrain.shape)
    return np.full(terrain.shape, f.threshold_altitude_m, dtype=np.float64)


def flyable_mask(scenario: Scenario, terrain: Terrain, altitude_m: FloatArray) -> BoolArray:
    """Section 4: terrain <= threshold - clearance and z <= threshold (NODATA never)."""
    f = scenario.flight
    mask = terrain.flyable(threshold_altitude_m=f.threshold_altitude_m, clearance_m=f.clearance_m)
    return np.asarray(mask & (altitude_m <= f.threshold_altitude_m + 1e-9))


def build_radars(scenario: Scenario, terrain: Terrain) -> tuple[Radar, ...]:
    """The scenario's radars in the local frame. Terrain masking needs the site on the DEM
    (the terrain between an off-grid radar and the area is unknown)."""
    return local_radars(scenario.radars, terrain, source=scenario.source)


def local_radars(specs: Sequence[RadarSpec], terrain: Terrain, *, source: str,
                 key: str = "radar") -> tuple[Radar, ...]:
    """``specs`` as Radars in the local frame (ScenarioError names ``source`` and
    ``key[i]`` for a masked site off the DEM)."""
    frame = terrain.frame
    out = []
    for i, spec in enumerate(specs):
        x, y = _local(frame, spec.position)
        if spec.masking and not bool(terrain.contains(x, y)):
            raise ScenarioError(
                f"site ({x:.0f}, {y:.0f}) m is outside the terrain grid (0..{terrain.width_m:.0f}"
                f" x 0..{terrain.height_m:.0f} m): terrain masking needs the site on the DEM; "
                "extend the DEM or set masking = false", file=source,
                key=f"{key}[{i}]")
        out.append(Radar(x_m=x, y_m=y, range_m=spec.detection_range_m,
                         height_agl_m=spec.height_agl_m, weight=spec.weight,
                         masking=spec.masking, name=spec.name))
    return tuple(out)


def _endpoint(scenario: Scenario, key: str, xy: tuple[float, float], terrain: Terrain,
              flyable: BoolArray, risk: RiskField) -> tuple[int, int]:
    x, y = xy
    from .blockage import describe_position

    # the position as the user gave it (lat/lon, with local metres)
    given = describe_position(scenario.start if key == "start" else scenario.goal, xy)
    if not bool(terrain.contains(x, y)):
        raise ScenarioError(
            f"{given} is outside the terrain grid (0..{terrain.width_m:.0f} x "
            f"0..{terrain.height_m:.0f} m)", file=scenario.source, key=key)
    r, c = terrain.cell_of(x, y)
    rows, cols = terrain.shape
    row = min(max(int(r), 0), rows - 1)
    col = min(max(int(c), 0), cols - 1)
    elev = terrain.elevation_m[row, col]
    if not flyable[row, col]:
        f = scenario.flight
        why = ("NODATA" if not math.isfinite(elev) else
               f"terrain {elev:.0f} m > threshold {f.threshold_altitude_m:g} - clearance "
               f"{f.clearance_m:g} m")
        raise ScenarioError(f"{given} is on unflyable terrain ({why})", file=scenario.source,
                            key=key)
    if risk.high_risk[row, col]:
        ratios = risk.per_radar_at(*terrain.cell_centre(row, col))[:, 0]
        i = int(np.argmax(ratios))
        raise ScenarioError(
            f"{given} is inside the coverage of {risk.radars[i].name!r} (rho = {ratios[i]:.3g} >= "
            f"high_risk_ratio {risk.high_risk_ratio:g})", file=scenario.source, key=key)
    return row, col


def cluster_viewsheds(scenario: Scenario, terrain: Terrain, radars: tuple[Radar, ...], *,
                      runner: Runner, on_radar: Callable[[int, int], None] | None = None
                      ) -> dict[int, ViewshedResult]:
    """The masked radars' viewsheds (V_i of eq. 9) through ``runner``, one piece per radar;
    each worker loads the terrain from the scenario file itself (the draws' ``load_grid``).
    Keyed by radar index; ``on_radar(k, n)`` as each comes back (in radar order)."""
    from .radar import compute_viewshed, viewshed_pieces
    from .uncertainty.stage import load_grid

    key = _cluster_key(scenario)
    pieces = viewshed_pieces(terrain, radars)
    out: dict[int, ViewshedResult] = {}
    for res in runner.map(compute_viewshed, pieces, loader=load_grid, key=key):
        if res.shape != terrain.shape:
            raise ValueError(f"a viewshed ran on a {res.shape} grid, expected {terrain.shape} "
                             f"(is {key} the same file where it ran?)")
        out[res.index] = res
        if on_radar is not None:
            on_radar(len(out), len(pieces))
    return out


def _cluster_key(scenario: Scenario) -> str:
    """:func:`scenario_key`, which must name a file, since the workers load it themselves."""
    key = scenario_key(scenario)
    if not Path(key).is_file():
        raise ScenarioError("the scenario must be a file the cluster's workers can read",
                            file=scenario.source)
    return key


def _on_cluster(runner: Runner | None) -> bool:
    if runner is None:
        return False
    from .distributed import DaskRunner

    return isinstance(runner, DaskRunner)


def _rho_blocks(terrain: Terrain) -> bool:
    """Whether this grid's rho is computed in two levels (:mod:`.corridor_rho`): a grid
    searched coarse to fine, whose radars' fields are windowed."""
    from .radar import WINDOW_MIN_CELLS
    from .search.levels import LEVELS_MIN_CELLS

    cells = terrain.shape[0] * terrain.shape[1]
    return cells > LEVELS_MIN_CELLS and cells > WINDOW_MIN_CELLS


def prepare(scenario: Scenario, *, max_memory_bytes: int | None = None,
            on_stage: StageCallback | None = None,
            on_grid: Callable[[int], None] | None = None,
            runner: Runner | None = None, warm: bool = False) -> World:
    """Terrain, flight altitude, flyable nodes and the masked risk field (eqs. 5-9). With
    ``runner`` a Dask cluster the masked radars' viewsheds run there
    (:func:`cluster_viewsheds`) and rho is summed here as without it: bitwise the same field;
    on a two-level field the corridor's refinement goes there too, tile by tile, until
    ``rho_levels.detach()`` (:mod:`.corridor_rho`; :func:`plan_mission` detaches it).
    ``warm``: for a re-plan session, whose memory guard counts one more field."""
    timings: dict[str, float] = {}
    with _stage("terrain", timings, on_stage):
        terrain = load_terrain(scenario, max_memory_bytes=max_memory_bytes, warm=warm)
        if on_grid is not None:  # the grid's size, as soon as it is known (the CLI's compiles)
            on_grid(terrain.shape[0] * terrain.shape[1])
        altitude = flight_altitude(scenario, terrain)
        flyable = flyable_mask(scenario, terrain, altitude)
        start_xy = _local(terrain.frame, scenario.start)
        goal_xy = _local(terrain.frame, scenario.goal)
        radars = build_radars(scenario, terrain)
        zones, flyable = apply_zones(
            scenario.zones, terrain, altitude_m=altitude, flyable=flyable,
            margin_m=scenario.mission.track_margin_m,
            endpoints={"start": start_xy, "goal": goal_xy}, source=scenario.source)
        large = is_compact(*terrain.shape)
        if large:  # the merge's and the warp's freed memory, before the risk field's
            release_freed_memory()
    with _stage("risk", timings, on_stage):
        from .progress import callback

        blocks = _rho_blocks(terrain) and bool(radars)
        if _on_cluster(runner) and any(r.masking for r in radars):
            assert runner is not None
            remote = cluster_viewsheds(scenario, terrain, radars, runner=runner,
                                       on_radar=callback("viewsheds"))
            risk = risk_field(terrain, radars, altitude,
                              high_risk_ratio=scenario.search.high_risk_ratio,
                              visibility=lambda i: remote[i].visible(), rho_blocks=blocks)
        else:
            risk = risk_field(terrain, radars, altitude,
                              high_risk_ratio=scenario.search.high_risk_ratio,
                              on_radar=callback("viewsheds"), rho_blocks=blocks)
        passable = flyable & ~risk.high_risk
        if blocks:  # rho's coarse level now; full resolution where the search refines it
            from .corridor_rho import CorridorRho
            from .search.levels import coarse_factor

            rows, cols = terrain.shape
            tiles = runner if _on_cluster(runner) else None  # the corridor's tiles there too
            levels = CorridorRho(risk, passable, coarse_factor(rows * cols),
                                 lattice=risk.rho_lattice, runner=tiles,
                                 grid_key=_cluster_key(scenario) if tiles else "")
            risk = replace(risk, rho_levels=levels, rho_lattice=None)
        if large:  # the viewsheds' windows, before the search's corridor
            release_freed_memory()
    start_cell = _endpoint(scenario, "start", start_xy, terrain, flyable, risk)
    goal_cell = _endpoint(scenario, "goal", goal_xy, terrain, flyable, risk)
    return World(scenario=scenario, terrain=terrain, altitude_m=altitude, flyable=flyable,
                 risk=risk, passable=passable, start_xy_m=start_xy, goal_xy_m=goal_xy,
                 start_cell=start_cell, goal_cell=goal_cell, timings_s=timings, zones=zones)


def run_search(world: World, *, w: float | None = None, beta: float | None = None,
               plain_astar: bool = False) -> GridPath:
    """The weighted A* of eq. 10 on the world's graph (``w``, ``beta`` override the
    scenario's ``search.w`` and ``search.node_risk_weight``); with an RCS table, each edge
    priced at its heading to each radar (eqs. 2-4)."""
    s = world.scenario.search
    table = world.scenario.aircraft.table
    aspect = aspect_field(world.risk, table) if table is not None and world.risk.radars \
        else None
    from .progress import report
    from .search.levels import search_levels

    try:
        return search_levels(world.passable, world.risk.rho, world.terrain.cell_size_m,
                             world.start_cell, world.goal_cell, w=s.w if w is None else w,
                             risk_weight=s.risk_weight,
                             node_risk_weight=s.node_risk_weight if beta is None else beta,
                             plain_astar=plain_astar, aspect=aspect, on_progress=report,
                             rho_levels=world.risk.rho_levels)
    except NoPathError:
        from .blockage import find_blockage, unreachable_message

        blockage = find_blockage(world)  # in the user's terms: where, what blocks, what to try
        if blockage is None:
            raise
        raise NoPathError(unreachable_message(world, blockage)) from None


def grid_path_exposure(world: World, path: GridPath) -> float:
    """Exposure (eq. 9) along the grid path's cell-centre polyline."""
    return exposure(path.xy_m, world.risk)


def sensors_of(scenario: Scenario) -> tuple[Sensor, ...]:
    """Each radar's pfa and scan period (SPEC section 2)."""
    return tuple(Sensor(pfa=r.pfa, scan_period_s=r.scan_period_s) for r in scenario.radars)


def scenario_key(scenario: Scenario) -> str:
    """The key pieces load the scenario by where they run: its file's absolute path."""
    return str(Path(scenario.source).resolve())


def grid_route(world: World, path: GridPath) -> FloatArray:
    """The grid path's polyline with its ends moved from cell centres to the exact start and
    goal (each lies inside its end cell, so the end segments stay in passable cells)."""
    if len(path.xy_m) == 1:  # start and goal in one cell
        return np.array([world.start_xy_m, world.goal_xy_m], dtype=np.float64)
    xy = np.array(path.xy_m, dtype=np.float64)
    xy[0] = world.start_xy_m
    xy[-1] = world.goal_xy_m
    return xy


def flight_limits(scenario: Scenario) -> FlightSpec:
    """The flight envelope the trajectory keeps to: the scenario's [flight] table."""
    return scenario.flight


def trajectory_outcome(world: World, route: FloatArray, *, method: str,
                       limits: FlightEnvelope,
                       margin_budget_s: float | None = None,
                       paper: PaperReading | None = None,
                       start_heading_rad: float | None = None) -> TrajectoryOutcome:
    """:func:`run_method` with the world's fields and the scenario's settings (``paper``:
    the scenario's reading unless given)."""
    sc = world.scenario
    return run_method(route, method=method, terrain=world.terrain, risk=world.risk,
                      passable=world.passable, limits=limits, rcs=sc.aircraft.table,
                      risk_weight=sc.search.risk_weight,
                      track_margin_m=sc.mission.track_margin_m,
                      margin_budget_s=margin_budget_s,
                      paper=sc.trajectory.paper if paper is None else paper,
                      start_heading_rad=start_heading_rad)


def plan_mission(scenario: Scenario, *, max_memory_bytes: int | None = None,
                 on_stage: StageCallback | None = None,
                 runner: Runner | None = None,
                 on_grid: Callable[[int], None] | None = None,
                 world: World | None = None) -> PlanResult:
    """Plan ``scenario`` end to end: terrain, masked risk (eqs. 5-9), weighted A* (eq. 10),
    the trajectory (``[trajectory] method``: eqs. 11-12), waypoint sampling and MAVLink items
    (SPEC section 6), and the route's detection probability, over the draws of uncertain
    radars too (``runner`` runs the draws and the masked radars' viewsheds: this process by
    default, or a Dask cluster). An unflyable curve raises :class:`NoPathError` (nothing
    exported). ``on_grid`` hears the grid's cell count as soon as the terrain is loaded.
    ``world``: this scenario's prepared world, if one is at hand (a warm re-planning session);
    otherwise it is prepared here."""
    if world is None:
        world = prepare(scenario, max_memory_bytes=max_memory_bytes, on_stage=on_stage,
                        on_grid=on_grid, runner=runner)
        try:
            return plan_mission(scenario, max_memory_bytes=max_memory_bytes,
                                on_stage=on_stage, runner=runner, world=world)
        finally:  # the runner closes with the command; later refinements run here
            if world.risk.rho_levels is not None:
                world.risk.rho_levels.detach()
    nominal = world
    timings = dict(world.timings_s)
    f = scenario.flight
    ensemble = None
    if any(r.uncertain for r in scenario.radars):
        with _stage("uncertainty", timings, on_stage):
            from .uncertainty.stage import robust_world, run_uncertainty

            ensemble = run_uncertainty(scenario, world, runner=runner,
                                       max_memory_bytes=max_memory_bytes)
            if scenario.search.robust == "mean":
                world = robust_world(world, ensemble)
    if scenario.search.objective == "detection":  # P_detect priced (detection_plan.py)
        from .detection_plan import plan_detection

        return plan_detection(world, nominal, ensemble, timings, on_stage)
    with _stage("search", timings, on_stage):
        try:
            path = run_search(world)
        except NoPathError as exc:
            why = explain_blocked(world.zones, world.terrain, passable=world.passable,
                                  altitude_m=world.altitude_m,
                                  margin_m=scenario.mission.track_margin_m,
                                  start_cell=world.start_cell, goal_cell=world.goal_cell)
            if why is None:
                raise
            raise NoPathError(f"{exc}; {why}") from None
    limits = flight_limits(scenario)
    with _stage("trajectory", timings, on_stage):
        traj, trep, margin = trajectory_stage(world, path)
    with _stage("export", timings, on_stage):
        export = export_mission(
            traj, flight=f, spec=scenario.mission, terrain=world.terrain, risk=world.risk,
            passable=world.passable, limits=limits, start_xy_m=world.start_xy_m,
            goal_xy_m=world.goal_xy_m, margin_m=margin)
        export = check_zones(world, export)
    with _stage("detection", timings, on_stage):
        # the waypoint polyline from the first NAV_WAYPOINT (the first sample is home)
        wps = export.waypoints_xy_m
        poly = wps[1:] if len(wps) > 1 else wps
        sensors = sensors_of(scenario)
        rcs = aircraft_rcs(scenario)
        det = route_detection(poly, nominal.risk, speed_mps=f.speed_mps, sensors=sensors,
                              rcs=rcs, wind=f.wind)
        p_draws = None
        if ensemble is not None:
            p_draws = ensemble.route_p_detect(poly, nominal.risk, speed_mps=f.speed_mps,
                                              sensors=sensors, rcs=rcs, wind=f.wind)
    report = Report.of(world, path, trep, export, track_margin_m=margin, timings_s=timings)
    report = replace(report, detection=DetectionReport.of(det, p_draws,
                                                          robust=scenario.search.robust,
                                                          names=radar_names(nominal)),
                     threats=threats_section(
                         scenario, world.zones, export.zone_fences,
                         coverage_fences_dropped=export.coverage_fences_dropped,
                         rtl_leg_m=np.array([world.goal_xy_m, world.start_xy_m])))
    return PlanResult(world=world, grid_path=path, trajectory=traj, trajectory_report=trep,
                      mission=export.mission, waypoints_xy_m=export.waypoints_xy_m,
                      fence_polygons_xy_m=export.fence_polygons_xy_m, report=report,
                      detection=det, ensemble=ensemble, p_detect_draws=p_draws,
                      nominal_world=nominal)


def check_zones(world: World, export: MissionExport) -> MissionExport:
    """The exported legs checked against the exact zones (SPEC section 2): none may come
    closer than the track margin (NoPathError if one does, which the mask should prevent);
    with ``[mission] fence``, the zones' exclusion fences added beside the coverage ones."""
    from .mission.zone_fence import with_zone_fences
    from .zones import route_violations

    if not world.zones:
        return export
    wps = export.waypoints_xy_m
    rows, cols = world.terrain.shape
    r, c = world.terrain.cell_of(wps[:, 0], wps[:, 1])
    alt = world.altitude_m[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)]
    bad = route_violations(wps, world.zones, margin_m=world.scenario.mission.track_margin_m,
                           altitude_at=alt)
    if bad:
        v = bad[0]
        raise NoPathError(f"waypoint leg {v.leg + 1} passes {v.distance_m:.1f} m from no-fly "
                          f"zone {v.zone!r}, inside the track margin "
                          f"({world.scenario.mission.track_margin_m:g} m); nothing exported")
    return with_zone_fences(export, world.zones, spec=world.scenario.mission,
                            frame=world.terrain.frame, altitude_m=alt)


def aircraft_rcs(scenario: Scenario) -> RcsTable | None:
    """The aircraft's RCS table (eqs. 2-4), where the scenario gives one."""
    return scenario.aircraft.table


def trajectory_stage(world: World, path: GridPath, *, margin_budget_s: float | None = None,
                     start_heading_rad: float | None = None
                     ) -> tuple[Trajectory, TrajectoryReport, float]:
    """The flyable B-spline along ``path`` by the scenario's ``[trajectory] method`` (section
    5.2) with its report and the track margin kept (m): the scenario's, or 0 where the route
    is too tight for it (the report says so). An unflyable curve raises NoPathError. ``plan``
    and the re-plan (``planner.Planner``, with ``margin_budget_s``: see :func:`run_method`)
    both call it. On a field whose rho is full resolution only where refined
    (:mod:`.corridor_rho`), a curve that leaves the refined blocks has them refined around it
    and is faired once more: what it flies through is priced cell by cell."""
    def fair() -> TrajectoryOutcome:
        return trajectory_outcome(world, grid_route(world, path),
                                  method=world.scenario.trajectory.method,
                                  limits=flight_limits(world.scenario),
                                  margin_budget_s=margin_budget_s,
                                  start_heading_rad=start_heading_rad)

    outcome = fair()
    levels = world.risk.rho_levels
    if levels is not None and outcome.trajectory is not None and levels.refine_along(
            world.terrain, outcome.trajectory.sample(world.terrain.cell_size_m)):
        outcome = fair()
    if outcome.problem is not None:
        raise NoPathError(outcome.problem)
    assert outcome.trajectory is not None and outcome.report is not None
    return outcome.trajectory, outcome.report, outcome.track_margin_m


