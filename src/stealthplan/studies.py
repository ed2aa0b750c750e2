"""Studies over one scenario, built on the pipeline's stages: the paper's Table 1 sweep over w
(``stealthplan sweep``: independent rows, on a Dask cluster too) and the trajectory methods
side by side (``stealthplan compare``, issues 13 and 27): ``"fair"`` and every reading of
``"paper"`` (section 5.2) on the same grid path, with the figures of the paper's comparison
(flyable, exposure, length, path cost, control points, waypoints, time)."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .detection import route_detection
from .envelope import FlightEnvelope
from .errors import ScenarioError
from .mission import MissionExport, export_mission
from .pipeline import (
    BoolArray,
    FloatArray,
    StageCallback,
    TrajectoryOutcome,
    World,
    grid_path_exposure,
    grid_route,
    prepare,
    run_search,
    scenario_key,
    sensors_of,
    trajectory_outcome,
)
from .radar import RiskField
from .scenario.spec import FlightSpec, MissionSpec, PaperReading, Scenario
from .search import GridPath
from .terrain import Terrain
from .trajectory import Trajectory
from .trajectory.paper import all_readings

if TYPE_CHECKING:
    from .distributed import Runner


@dataclass(frozen=True, eq=False)
class MethodRow:
    """One trajectory method on one scenario (``stealthplan compare``): ``path_cost`` is the
    search's objective along the curve, length + lambda * exposure (m); ``waypoints`` the
    NAV_WAYPOINT count of the export (None: not flyable, nothing exported); ``time_s`` the
    trajectory stage (both margins where the first fails); the ``paper_*`` fields the
    reading of a ``"paper"`` row (None for ``"fair"``; the parametrization is None for
    ``"approximate"``), ``failures`` the violation kinds found (sorted),
    ``required_turn_radius_m`` the curve's tightest turn, ``track_margin_m`` the margin it
    was checked with (0 where the scenario's was dropped as too tight)."""

    method: str
    flyable: bool
    problem: str | None
    exposure: float | None
    exposure_rcs: float | None
    length_m: float | None
    path_cost: float | None
    control_points: int | None
    waypoints: int | None
    time_s: float
    trajectory: Trajectory | None = field(repr=False, default=None)
    paper_fit: str | None = None
    paper_parametrization: str | None = None
    paper_vertices: bool | None = None
    paper_smoothing_knots: bool | None = None
    failures: tuple[str, ...] = ()
    required_turn_radius_m: float | None = None
    track_margin_m: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-safe mapping of the figures (without the curve; a non-finite radius is
        None)."""
        out = {k: v for k, v in self.__dict__.items() if k != "trajectory"}
        out["failures"] = list(self.failures)
        r = out["required_turn_radius_m"]
        if r is not None and not math.isfinite(r):
            out["required_turn_radius_m"] = None
        return out

    @property
    def label(self) -> str:
        """``fair``, or ``paper`` with its reading (``paper interpolate/chord/knots``)."""
        if self.paper_fit is None:
            return self.method
        reading = PaperReading(fit=self.paper_fit,  # type: ignore[arg-type]
                               parametrization=self.paper_parametrization or "uniform",  # type: ignore[arg-type]
                               vertices=bool(self.paper_vertices),
                               smoothing_knots=bool(self.paper_smoothing_knots))
        return f"{self.method} {reading.label}"


def method_row(out: TrajectoryOutcome, *, time_s: float, risk_weight: float,
               export: Callable[[Trajectory, float], MissionExport]) -> MethodRow:
    """The :class:`MethodRow` of an outcome; ``export(traj, margin)`` exports a flyable
    curve as ``plan`` would (its NAV_WAYPOINT items are counted)."""
    rep = out.report
    wps = None
    if out.problem is None and out.trajectory is not None:
        wps = len(export(out.trajectory, out.track_margin_m).mission.nav_waypoints)
    return MethodRow(
        method=out.method, flyable=out.problem is None, problem=out.problem,
        exposure=None if rep is None else float(rep.exposure),
        exposure_rcs=None if rep is None or rep.exposure_rcs is None
        else float(rep.exposure_rcs),
        length_m=None if rep is None else float(rep.length_m),
        path_cost=None if rep is None else float(rep.length_m + risk_weight * rep.exposure),
        control_points=None if rep is None else int(rep.control_points),
        waypoints=wps, time_s=time_s, trajectory=out.trajectory,
        **({} if out.reading is None else out.reading.as_fields()),  # type: ignore[arg-type]
        failures=failure_kinds(out.problem),
        required_turn_radius_m=None if rep is None else float(rep.required_turn_radius_m),
        track_margin_m=out.track_margin_m)


def failure_kinds(problem: str | None) -> tuple[str, ...]:
    """The violation kinds named in a paper row's problem (``_paper_problem``'s "N problem
    spot(s): kind, kind"), or ("no_path",) for another problem."""
    if problem is None:
        return ()
    m = re.search(r"problem spot\(s\): ([a-z_, ]+);", problem)
    if m is None:
        return ("no_path",)
    return tuple(k.strip() for k in m.group(1).split(","))


def route_exporter(*, terrain: Terrain, risk: RiskField, passable: BoolArray,
                   limits: FlightEnvelope, route: FloatArray, flight: FlightSpec | None = None,
                   spec: MissionSpec | None = None
                   ) -> Callable[[Trajectory, float], MissionExport]:
    """``export(traj, margin)`` for :func:`method_row`: ``export_mission`` from the route's
    start to its goal (default flight and mission settings from ``limits``)."""
    fl = flight or FlightSpec(threshold_altitude_m=limits.threshold_altitude_m,
                              clearance_m=limits.clearance_m, speed_mps=limits.speed_mps,
                              max_bank_deg=limits.max_bank_deg)
    ms = spec or MissionSpec()
    start = (float(route[0, 0]), float(route[0, 1]))
    goal = (float(route[-1, 0]), float(route[-1, 1]))

    def export(traj: Trajectory, margin: float) -> MissionExport:
        return export_mission(traj, flight=fl, spec=ms, terrain=terrain, risk=risk,
                              passable=passable, limits=limits, start_xy_m=start,
                              goal_xy_m=goal, margin_m=margin)

    return export


@dataclass(frozen=True, eq=False)
class Comparison:
    """``compare``'s result: the world, the grid path every method starts from, one row per
    method and reading."""

    world: World
    grid_path: GridPath
    rows: list[MethodRow]


def compare_methods(scenario: Scenario, *, methods: Sequence[str] = ("fair", "paper"),
                    readings: Sequence[PaperReading] | None = None,
                    max_memory_bytes: int | None = None,
                    on_stage: StageCallback | None = None) -> Comparison:
    """Every trajectory method on the same world and grid path, figures side by side:
    ``"paper"`` gives one row per reading (default :func:`all_readings`, with the scenario's
    ``paper_smoothing_knots``)."""
    if readings is None:
        readings = all_readings(smoothing_knots=scenario.trajectory.paper.smoothing_knots)
    world = prepare(scenario, max_memory_bytes=max_memory_bytes, on_stage=on_stage)
    if on_stage is not None:
        on_stage("search")
    path = run_search(world)
    route = grid_route(world, path)
    limits = scenario.flight
    export = route_exporter(terrain=world.terrain, risk=world.risk, passable=world.passable,
                            limits=limits, route=route, flight=scenario.flight,
                            spec=scenario.mission)
    rows = []
    runs: list[tuple[str, PaperReading | None]] = []
    for method in methods:
        runs += [(method, r) for r in readings] if method == "paper" else [(method, None)]
    for method, reading in runs:
        name = method if reading is None else f"{method} {reading.label}"
        if on_stage is not None:
            on_stage(f"trajectory {name}")
        t0 = time.perf_counter()
        out = trajectory_outcome(world, route, method=method, limits=limits, paper=reading)
        dt = time.perf_counter() - t0
        if on_stage is not None and out.problem is None:
            on_stage(f"export {name}")
        rows.append(method_row(out, time_s=dt, risk_weight=scenario.search.risk_weight,
                               export=export))
    return Comparison(world=world, grid_path=path, rows=rows)


# --------------------------------------------------------------------------- Table 1

@dataclass(frozen=True)
class SweepRow:
    """One row of the paper's Table 1: ``w`` None is plain A* ("w is not used")."""

    w: float | None
    explored_nodes: int
    path_cost: float
    exposure: float
    length_m: float
    #: P_detect of the grid path's polyline flown at speed_mps (SPEC section 3)
    p_detect: float = 0.0


def sweep_row(world: World, piece: tuple[float | None, float | None]) -> SweepRow:
    """One row of Table 1: ``piece = (w, beta)``, w None for plain A*."""
    w, beta = piece
    path = run_search(world, w=w, beta=beta, plain_astar=w is None)
    det = route_detection(path.xy_m, world.risk, speed_mps=world.scenario.flight.speed_mps,
                          sensors=sensors_of(world.scenario))
    return SweepRow(w=w, explored_nodes=path.explored_nodes, path_cost=path.path_cost,
                    exposure=grid_path_exposure(world, path), length_m=path.length_m,
                    p_detect=det.p_detect)


def load_world(scenario_path: str) -> World:
    """The world of a scenario file, as a sweep worker builds it for itself."""
    from .scenario import load_scenario

    return prepare(load_scenario(scenario_path))


def sweep(scenario: Scenario, ws: Sequence[float], *, beta: float | None = None,
          max_memory_bytes: int | None = None, on_stage: StageCallback | None = None,
          runner: Runner | None = None,
          on_grid: Callable[[int], None] | None = None) -> list[SweepRow]:
    """Table 1 for ``scenario``: the plain A* row, then one row per w (``beta`` overrides
    ``search.node_risk_weight``). The rows are independent pieces: on ``runner`` (a Dask
    cluster, distributed.py) each worker builds the world from the scenario file itself."""
    from .distributed import DaskRunner, LocalRunner, prime

    pieces: list[tuple[float | None, float | None]] = [(w, beta) for w in [None, *ws]]
    key = scenario_key(scenario)
    if runner is None or not isinstance(runner, DaskRunner):
        world = prepare(scenario, max_memory_bytes=max_memory_bytes, on_stage=on_stage,
                        on_grid=on_grid)
        prime(load_world, key, world)
        runner = runner or LocalRunner()
    elif not Path(key).is_file():
        raise ScenarioError("the scenario must be a file the cluster's workers can read",
                            file=scenario.source)
    rows: list[SweepRow] = []
    for (w, _), row in zip(pieces, runner.map(sweep_row, pieces, loader=load_world, key=key),
                           strict=True):
        if on_stage is not None:
            on_stage("search" if w is None else f"search w={w:g}")
        rows.append(row)
    return rows
