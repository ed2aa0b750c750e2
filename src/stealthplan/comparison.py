"""The trajectory methods side by side on one scenario (``stealthplan compare``, issue 13):
each method (``"fair"``, ``"paper"``) on the same grid path, with the figures of the paper's
comparison (flyable, exposure, length, path cost, control points, waypoints, time)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .envelope import FlightEnvelope
from .mission import MissionExport, export_mission
from .pipeline import (
    BoolArray,
    FloatArray,
    StageCallback,
    TrajectoryOutcome,
    World,
    grid_route,
    prepare,
    run_search,
    trajectory_outcome,
)
from .radar import RiskField
from .scenario.spec import FlightSpec, MissionSpec, Scenario
from .search import GridPath
from .terrain import Terrain
from .trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class MethodRow:
    """One trajectory method on one scenario (``stealthplan compare``): ``path_cost`` is the
    search's objective along the curve, length + lambda * exposure (m); ``waypoints`` the
    NAV_WAYPOINT count of the export (None: not flyable, nothing exported); ``time_s`` the
    trajectory stage (both margins where the first fails)."""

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

    def as_dict(self) -> dict[str, Any]:
        """JSON-safe mapping of the figures (without the curve)."""
        return {k: v for k, v in self.__dict__.items() if k != "trajectory"}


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
        waypoints=wps, time_s=time_s, trajectory=out.trajectory)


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
    """``compare``'s result: the world, the grid path both methods start from, one row each."""

    world: World
    grid_path: GridPath
    rows: list[MethodRow]


def compare_methods(scenario: Scenario, *, methods: Sequence[str] = ("fair", "paper"),
                    max_memory_bytes: int | None = None,
                    on_stage: StageCallback | None = None) -> Comparison:
    """Every trajectory method on the same world and grid path, figures side by side."""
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
    for method in methods:
        if on_stage is not None:
            on_stage(f"trajectory {method}")
        t0 = time.perf_counter()
        out = trajectory_outcome(world, route, method=method, limits=limits)
        dt = time.perf_counter() - t0
        if on_stage is not None and out.problem is None:
            on_stage(f"export {method}")
        rows.append(method_row(out, time_s=dt, risk_weight=scenario.search.risk_weight,
                               export=export))
    return Comparison(world=world, grid_path=path, rows=rows)
