"""The public entry point: scenario -> terrain -> risk -> search -> trajectory -> mission.

``plan_mission`` chains the arrows of DESIGN.md and returns every intermediate value plus the
report; the CLI, the sweep and library users all call it. Stage timings are measured here.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .errors import NoPathError, ResourceError, ScenarioError
from .geodesy import LocalFrame
from .mission import Mission, MissionExport, export_mission
from .radar import Radar, RiskField, risk_field
from .rcs import read_rcs_csv
from .report import MissionReport, Report, SearchReport, TrajectorySection
from .scenario import Position, Scenario
from .search import GridPath, search
from .terrain import Terrain, load_terrain_file, synthetic_terrain
from .trajectory import Trajectory, TrajectoryReport, exposure, plan_trajectory

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
StageCallback = Callable[[str], None]

#: Bytes of working memory per grid cell at peak (elevation, altitude, risk, masks, viewshed
#: and search state), measured on the risk and search stages; plus one bit per radar per cell.
BYTES_PER_CELL = 120
DEFAULT_MEMORY_SHARE = 0.6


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


def available_memory_bytes() -> int:
    """MemAvailable from /proc/meminfo (Linux), else total physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def estimate_memory_bytes(rows: int, cols: int, n_radars: int) -> int:
    """Peak working memory (bytes) of planning a rows x cols grid with ``n_radars``."""
    cells = rows * cols
    return cells * BYTES_PER_CELL + cells * n_radars // 8


def memory_limit_cells(max_memory_bytes: int | None, n_radars: int) -> int:
    """Largest grid (cells) allowed under ``max_memory_bytes`` (default: a safe share of RAM)."""
    limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
    return max(4, int(limit / (BYTES_PER_CELL + n_radars / 8)))


@contextmanager
def _stage(name: str, timings: dict[str, float], on_stage: StageCallback | None) -> Iterator[None]:
    if on_stage is not None:
        on_stage(name)
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0


def load_terrain(scenario: Scenario, *, max_memory_bytes: int | None = None) -> Terrain:
    """The scenario's terrain, refusing grids that would not fit in memory."""
    spec = scenario.terrain
    origin = None
    if spec.origin is not None:
        assert spec.origin.lat_deg is not None and spec.origin.lon_deg is not None
        origin = (spec.origin.lat_deg, spec.origin.lon_deg)
    max_cells = memory_limit_cells(max_memory_bytes, len(scenario.radars))
    if spec.file is not None:
        return load_terrain_file(spec.file, origin=origin,
                                 cell_size_m=spec.cell_size_m or None, max_cells=max_cells)
    assert spec.synthetic is not None
    rows, cols = spec.size
    if rows * cols > max_cells:
        need = estimate_memory_bytes(rows, cols, len(scenario.radars))
        raise ResourceError(
            f"{scenario.source}: terrain.size: {rows} x {cols} = {rows * cols:,} cells needs "
            f"about {need / 2**30:.1f} GiB, over the limit; use a smaller size or a larger "
            "cell_size_m, or raise --max-memory")
    frame = LocalFrame.centred(*(origin or (0.0, 0.0)))
    return synthetic_terrain(spec.synthetic, seed=spec.seed, size=spec.size,
                             cell_size_m=spec.cell_size_m, frame=frame, base_m=spec.base_m,
                             relief_m=spec.relief_m)


def _local(frame: LocalFrame, pos: Position) -> tuple[float, float]:
    if pos.is_geographic:
        assert pos.lat_deg is not None and pos.lon_deg is not None
        return frame.point_from_wgs84(pos.lat_deg, pos.lon_deg)
    assert pos.x_m is not None and pos.y_m is not None
    return pos.x_m, pos.y_m


def flight_altitude(scenario: Scenario, terrain: Terrain) -> FloatArray:
    """z(p) per cell (m AMSL): the threshold, or terrain + terrain_agl_m (SPEC section 3)."""
    f = scenario.flight
    if f.altitude_frame == "terrain":
        assert f.terrain_agl_m is not None
        z = terrain.elevation_m + f.terrain_agl_m
        return np.where(np.isfinite(z), z, f.threshold_altitude_m)
    return np.full(terrain.shape, f.threshold_altitude_m, dtype=np.float64)


def flyable_mask(scenario: Scenario, terrain: Terrain, altitude_m: FloatArray) -> BoolArray:
    """Section 4: terrain <= threshold - clearance and z <= threshold (NODATA never)."""
    f = scenario.flight
    mask = terrain.flyable(threshold_altitude_m=f.threshold_altitude_m, clearance_m=f.clearance_m)
    return np.asarray(mask & (altitude_m <= f.threshold_altitude_m + 1e-9))


def build_radars(scenario: Scenario, terrain: Terrain) -> tuple[Radar, ...]:
    """The scenario's radars in the local frame. Terrain masking needs the site on the DEM
    (the terrain between an off-grid radar and the area is unknown)."""
    frame = terrain.frame
    out = []
    for i, spec in enumerate(scenario.radars):
        x, y = _local(frame, spec.position)
        if spec.masking and not bool(terrain.contains(x, y)):
            raise ScenarioError(
                f"site ({x:.0f}, {y:.0f}) m is outside the terrain grid (0..{terrain.width_m:.0f}"
                f" x 0..{terrain.height_m:.0f} m): terrain masking needs the site on the DEM; "
                "extend the DEM or set masking = false", file=scenario.source,
                key=f"radar[{i}]")
        out.append(Radar(x_m=x, y_m=y, range_m=spec.detection_range_m,
                         height_agl_m=spec.height_agl_m, weight=spec.weight,
                         masking=spec.masking, name=spec.name))
    return tuple(out)


def _endpoint(scenario: Scenario, key: str, xy: tuple[float, float], terrain: Terrain,
              flyable: BoolArray, risk: RiskField) -> tuple[int, int]:
    x, y = xy
    if not bool(terrain.contains(x, y)):
        raise ScenarioError(
            f"({x:.1f}, {y:.1f}) m is outside the terrain grid (0..{terrain.width_m:.0f} x "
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
        raise ScenarioError(f"on unflyable terrain ({why})", file=scenario.source, key=key)
    if risk.high_risk[row, col]:
        ratios = risk.per_radar_at(*terrain.cell_centre(row, col))[:, 0]
        i = int(np.argmax(ratios))
        raise ScenarioError(
            f"inside the coverage of {risk.radars[i].name!r} (rho = {ratios[i]:.3g} >= "
            f"high_risk_ratio {risk.high_risk_ratio:g})", file=scenario.source, key=key)
    return row, col


def prepare(scenario: Scenario, *, max_memory_bytes: int | None = None,
            on_stage: StageCallback | None = None) -> World:
    """Terrain, flight altitude, flyable nodes and the masked risk field (eqs. 5-9)."""
    timings: dict[str, float] = {}
    with _stage("terrain", timings, on_stage):
        terrain = load_terrain(scenario, max_memory_bytes=max_memory_bytes)
        altitude = flight_altitude(scenario, terrain)
        flyable = flyable_mask(scenario, terrain, altitude)
        start_xy = _local(terrain.frame, scenario.start)
        goal_xy = _local(terrain.frame, scenario.goal)
        radars = build_radars(scenario, terrain)
    with _stage("risk", timings, on_stage):
        risk = risk_field(terrain, radars, altitude,
                          high_risk_ratio=scenario.search.high_risk_ratio)
        passable = flyable & ~risk.high_risk
    start_cell = _endpoint(scenario, "start", start_xy, terrain, flyable, risk)
    goal_cell = _endpoint(scenario, "goal", goal_xy, terrain, flyable, risk)
    return World(scenario=scenario, terrain=terrain, altitude_m=altitude, flyable=flyable,
                 risk=risk, passable=passable, start_xy_m=start_xy, goal_xy_m=goal_xy,
                 start_cell=start_cell, goal_cell=goal_cell, timings_s=timings)


def run_search(world: World, *, w: float | None = None, beta: float | None = None,
               plain_astar: bool = False) -> GridPath:
    """The weighted A* of eq. 10 on the world's graph (``w``, ``beta`` override the
    scenario's ``search.w`` and ``search.node_risk_weight``)."""
    s = world.scenario.search
    return search(world.passable, world.risk.rho, world.terrain.cell_size_m,
                  world.start_cell, world.goal_cell, w=s.w if w is None else w,
                  risk_weight=s.risk_weight,
                  node_risk_weight=s.node_risk_weight if beta is None else beta,
                  plain_astar=plain_astar)


def grid_path_exposure(world: World, path: GridPath) -> float:
    """Exposure (eq. 9) along the grid path's cell-centre polyline."""
    return exposure(path.xy_m, world.risk)


@dataclass(frozen=True)
class SweepRow:
    """One row of the paper's Table 1: ``w`` None is plain A* ("w is not used")."""

    w: float | None
    explored_nodes: int
    path_cost: float
    exposure: float
    length_m: float


def sweep(scenario: Scenario, ws: Sequence[float], *, beta: float | None = None,
          max_memory_bytes: int | None = None,
          on_stage: StageCallback | None = None) -> list[SweepRow]:
    """Table 1 for ``scenario``: the plain A* row, then one row per w (``beta`` overrides
    ``search.node_risk_weight``)."""
    world = prepare(scenario, max_memory_bytes=max_memory_bytes, on_stage=on_stage)
    rows: list[SweepRow] = []
    for w in [None, *ws]:
        if on_stage is not None:
            on_stage("search" if w is None else f"search w={w:g}")
        path = run_search(world, w=w, beta=beta, plain_astar=w is None)
        rows.append(SweepRow(w=w, explored_nodes=path.explored_nodes, path_cost=path.path_cost,
                             exposure=grid_path_exposure(world, path), length_m=path.length_m))
    return rows


def _grid_route(world: World, path: GridPath) -> FloatArray:
    """The grid path's polyline with its ends moved from cell centres to the exact start and
    goal (each lies inside its end cell, so the end segments stay in passable cells)."""
    if len(path.xy_m) == 1:  # start and goal in one cell
        return np.array([world.start_xy_m, world.goal_xy_m], dtype=np.float64)
    xy = np.array(path.xy_m, dtype=np.float64)
    xy[0] = world.start_xy_m
    xy[-1] = world.goal_xy_m
    return xy


def plan_mission(scenario: Scenario, *, max_memory_bytes: int | None = None,
                 on_stage: StageCallback | None = None) -> PlanResult:
    """Plan ``scenario`` end to end: terrain, masked risk (eqs. 5-9), weighted A* (eq. 10),
    flyable B-spline (eqs. 11-12), waypoint sampling and MAVLink items (SPEC section 6)."""
    world = prepare(scenario, max_memory_bytes=max_memory_bytes, on_stage=on_stage)
    timings = dict(world.timings_s)
    f = scenario.flight
    with _stage("search", timings, on_stage):
        path = run_search(world)
    limits = f  # the [flight] table is the flight envelope the trajectory keeps to
    with _stage("trajectory", timings, on_stage):
        rcs = None
        if scenario.aircraft.rcs_table is not None:
            rcs = read_rcs_csv(scenario.aircraft.rcs_table, nominal_m2=scenario.aircraft.rcs_m2)
        route = _grid_route(world, path)
        margin = scenario.mission.track_margin_m
        try:
            traj, trep = plan_trajectory(
                route, terrain=world.terrain, risk=world.risk, passable=world.passable,
                limits=limits, rcs=rcs, risk_weight=scenario.search.risk_weight,
                track_margin_m=margin)
        except NoPathError:
            if margin <= 0:
                raise
            # too tight for the margin: plan on the bare constraints and say so in the report
            margin = 0.0
            traj, trep = plan_trajectory(
                route, terrain=world.terrain, risk=world.risk, passable=world.passable,
                limits=limits, rcs=rcs, risk_weight=scenario.search.risk_weight)
    with _stage("export", timings, on_stage):
        export = export_mission(
            traj, flight=f, spec=scenario.mission, terrain=world.terrain, risk=world.risk,
            passable=world.passable, limits=limits, start_xy_m=world.start_xy_m,
            goal_xy_m=world.goal_xy_m, margin_m=margin)
    report = build_report(world, path, trep, export, track_margin_m=margin, timings_s=timings)
    return PlanResult(world=world, grid_path=path, trajectory=traj, trajectory_report=trep,
                      mission=export.mission, waypoints_xy_m=export.waypoints_xy_m,
                      fence_polygons_xy_m=export.fence_polygons_xy_m, report=report)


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
        high_risk_cells=int(world.risk.high_risk.sum()))
    mission_report = MissionReport(
        items=len(mission.items), waypoints=len(nav),
        frame=int(nav[0].frame) if nav else None,
        altitude_m=float(nav[0].alt_m) if nav else None, autopilot=mission.autopilot,
        fence_items=len(mission.fence), max_leg_m=float(legs.max()),
        tolerance_m=sc.mission.tolerance_m, rtl_leg=export.rtl_leg,
        fence_polygons=len(export.fence_polygons_xy_m) if sc.mission.fence else 0,
        fence_skipped_regions=export.fence_skipped_regions)
    return Report(scenario=sc.name, search=search_report,
                  trajectory=TrajectorySection(figures=trep, track_margin_m=track_margin_m),
                  mission=mission_report, timings_s=dict(timings_s))
