"""A warm planning session for re-planning in flight (issue 14).

``Planner(scenario)`` loads the terrain, the flyable mask and the briefed radars' viewsheds and
risk once (``pipeline.prepare``). ``replan(start, radars=...)`` then adds only the new radars'
viewsheds and rho_i to the kept field (``reach.extend_risk_field``, eqs. 5-9, cached per radar),
searches (eq. 10) from the end of a lead-in to the goal inside a window around the start and
the goal (the whole grid if the window has no path), and runs the same trajectory and export
stages as ``plan`` (``pipeline.trajectory_stage``, ``mission.export_mission``,
``Report.of``).

Leaving along the velocity (a departure from the paper, which plans from rest): the route
starts with a straight lead-in of ``lead_in_m`` (>= the minimum turn radius R_min) along the
current course; the grid search and the spline start at its end. The control polygon of the
flown curve is the lead-in's (three points on the course line, so the B-spline leaves tangent
to the velocity, eq. 12's clamped end) followed by the spline's (less its first few points
where that corner would be too tight). The curve is then checked like any trajectory (turn
radius >= R_min everywhere, terrain, high-risk cells), so the first turn respects the turn
radius, or the next candidate (a longer lead-in) is tried.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import NoPathError, ScenarioError
from ..pipeline import (
    PlanResult,
    World,
    check_zones,
    flight_limits,
    grid_route,
    local_radars,
    prepare,
    trajectory_stage,
)
from ..radar import Radar, RiskField
from ..reach import extend_risk_field
from ..report import Report
from ..scenario.spec import RadarSpec, Scenario
from ..search import GridPath, search

StageCallback = Callable[[str], None]

#: Lead-in lengths tried, in minimum turn radii (the first flyable one is kept).
LEAD_IN_FACTORS = (1.5, 2.5, 4.0)
#: How many of the spline's first control points the join may leave out.
JOIN_DROPS = 8
#: The longest a re-plan spends fairing with the track margin before it settles for the
#: curve without it (s); the default of ``Planner(margin_budget_s=...)``.
MARGIN_BUDGET_S = 0.4


@dataclass(frozen=True)
class Departure:
    """Where a re-planned route starts: local metres, course (rad, from east,
    counter-clockwise, eq. 1's phi) and ground speed (m/s)."""

    x_m: float
    y_m: float
    course_rad: float
    speed_mps: float

    @property
    def unit(self) -> FloatArray:
        return np.array([math.cos(self.course_rad), math.sin(self.course_rad)])


@dataclass(frozen=True, eq=False)
class Replanned:
    """A re-plan: the plan (``plan.mission`` without NAV_TAKEOFF, home the scenario's start),
    the departure, the lead-in's end, the search window (row0, row1, col0, col1) and the
    stage timings (s)."""

    plan: PlanResult
    departure: Departure
    lead_in_end_xy_m: tuple[float, float]
    lead_in_m: float
    window: tuple[int, int, int, int]
    timings_s: dict[str, float] = field(default_factory=dict)
    rejected: tuple[str, ...] = ()  # why shorter lead-ins were not flyable
    rejoin_seq: int | None = None  # the vehicle's own item the route rejoins (local plan)

    @property
    def route_items(self) -> tuple[Any, ...]:
        """The items after home: DO_CHANGE_SPEED, the NAV_WAYPOINTs, the end item; for a
        local plan (``rejoin_seq``) without the end item and the last waypoint (the rejoin
        point, the vehicle's own item ``rejoin_seq``)."""
        items = tuple(self.plan.mission.items[1:])
        if self.rejoin_seq is None:
            return items
        last = max(i for i, it in enumerate(items) if it.command == 16)
        return items[:last]


class Planner:
    """A warm session on one scenario: terrain, flyable mask, briefed and pop-up radars'
    viewsheds and risk stay in memory between re-plans."""

    def __init__(self, scenario: Scenario, *, max_memory_bytes: int | None = None,
                 on_stage: StageCallback | None = None,
                 margin_budget_s: float | None = MARGIN_BUDGET_S) -> None:
        self.scenario = scenario
        #: a re-plan's time bound for keeping the track margin (None: as ``plan``, unbounded,
        #: and deterministic); past it the curve is faired without the margin, which the
        #: report's ``track_margin_m`` shows
        self.margin_budget_s = margin_budget_s
        # the guard counts the pop-up set's field too (``memory.WARM_BYTES_PER_CELL``): a
        # session that fits only the briefed field would run out of memory at its first
        # re-plan, in flight
        self.world: World = prepare(scenario, max_memory_bytes=max_memory_bytes,
                                    on_stage=on_stage, warm=True)
        self.limits = flight_limits(scenario)
        self._fields: dict[tuple[Radar, ...], RiskField] = {(): self.world.risk}
        self.home_xy_m = self.world.start_xy_m

    @property
    def min_turn_radius_m(self) -> float:
        return float(self.limits.min_turn_radius_m)

    def radars_from_specs(self, specs: Sequence[RadarSpec], *, source: str) -> tuple[Radar, ...]:
        """Pop-up radar specs (a threats file) in the local frame."""
        return local_radars(specs, self.world.terrain, source=source)

    def risk_with(self, radars: Sequence[Radar]) -> RiskField:
        """The briefed field plus ``radars``: only radars not seen before are computed.

        The briefed field and the last set's are kept, no others: each is a whole field
        (rho, the high-risk mask, the bits; 0.6 GiB on a 10^8-cell mosaic), and a guard's
        threats grow one file at a time, so the next set extends the last one. Every set
        kept made memory grow by a field per threats file."""
        key = tuple(radars)
        if key in self._fields:
            return self._fields[key]
        # the longest cached prefix of these radars, extended by the rest
        k = max(n for n in range(len(key) + 1) if key[:n] in self._fields)
        risk = extend_risk_field(self._fields[key[:k]], key[k:])
        self._fields = {(): self.world.risk, key: risk}
        return risk

    def world_with(self, radars: Sequence[Radar]) -> World:
        risk = self.risk_with(radars)
        if risk is self.world.risk:
            return self.world
        return replace(self.world, risk=risk, passable=self.world.flyable & ~risk.high_risk)

    def replan(self, departure: Departure, *, radars: Sequence[Radar] = (),
               on_stage: StageCallback | None = None,
               route_ahead: Sequence[tuple[int, FloatArray]] = ()) -> Replanned:
        """Plan from ``departure`` to the scenario's goal against the briefed radars plus
        ``radars``. Raises NoPathError (exit 3) if the departure is in coverage or over
        unflyable terrain, or no flyable route leaves along the course.

        ``route_ahead`` (seq, local xy) are the waypoints the vehicle flies now, from the
        departure on: given, the plan is local. It ends on the first of them at least 3 R_min
        past the last stretch of that route which the new field makes high-risk (or over
        unflyable terrain), and the vehicle flies its own route from there (``rejoin_seq``);
        if that route is clear, or no such waypoint exists, the plan goes to the goal."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        if on_stage is not None:
            on_stage("risk")
        world = self.world_with(radars)
        timings["risk"] = time.perf_counter() - t0
        rejoin = self._rejoin(world, departure, route_ahead)
        if rejoin is not None:
            seq, xy = rejoin
            r, c = (int(v) for v in world.terrain.cell_of(*xy))
            world = replace(world, goal_xy_m=(float(xy[0]), float(xy[1])), goal_cell=(r, c))
        terrain = world.terrain
        p0 = np.array([departure.x_m, departure.y_m])
        where = f"the vehicle at ({p0[0]:.0f}, {p0[1]:.0f}) m"
        if not bool(terrain.contains(*p0)):
            raise NoPathError(f"{where} is outside the terrain grid")
        r, c = (int(v) for v in terrain.cell_of(*p0))
        if not world.flyable[r, c]:
            raise NoPathError(f"{where} is over unflyable terrain")
        if world.risk.high_risk[r, c]:
            raise NoPathError(f"{where} is already inside radar coverage: no stealthy route "
                              "leaves from there")
        r_min = self.min_turn_radius_m
        errors: list[str] = []
        for factor in LEAD_IN_FACTORS:
            lead = factor * r_min
            try:
                out = self._replan_with(world, departure, lead, timings, on_stage)
            except NoPathError as exc:
                errors.append(f"lead-in {lead:.0f} m: {exc}")
                continue
            return replace(out, rejected=tuple(errors),
                           rejoin_seq=None if rejoin is None else rejoin[0])
        if rejoin is not None:
            # no local way round: plan to the goal
            return self.replan(departure, radars=radars, on_stage=on_stage)
        raise NoPathError("no flyable route leaves along the current course; " + "; ".join(
            errors[-1:]))

    def _replan_with(self, world: World, departure: Departure, lead_m: float,
                     timings: dict[str, float], on_stage: StageCallback | None) -> Replanned:
        from ..mission import export_mission
        from ..trajectory import Trajectory, check_flyable, trajectory_report

        terrain = world.terrain
        p0 = np.array([departure.x_m, departure.y_m])
        p1 = p0 + lead_m * departure.unit
        lead_leg = np.vstack([p0, p1])
        if not bool(terrain.contains(*p1)) or check_flyable(
                lead_leg, terrain=terrain, risk=world.risk, passable=world.passable,
                limits=self.limits, check_turn=False):
            raise NoPathError(f"the {lead_m:.0f} m lead-in along the course leaves flyable, "
                              "uncovered terrain")
        r1, c1 = (int(v) for v in terrain.cell_of(*p1))
        start_cell = (r1, c1)
        from_p1 = replace(world, start_xy_m=(float(p1[0]), float(p1[1])), start_cell=start_cell)
        t = time.perf_counter()
        if on_stage is not None:
            on_stage("search")
        path, window = self._search(from_p1)
        timings["search"] = timings.get("search", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        if on_stage is not None:
            on_stage("trajectory")
        # the course is the start tangent of method "paper" (section 5.2's initial knot,
        # the aircraft's heading where known); "fair" leaves it to the join below
        spline, _, margin = trajectory_stage(from_p1, path,
                                             margin_budget_s=self.margin_budget_s,
                                             start_heading_rad=departure.course_rad)
        # the flown curve: the lead-in's control points on the course line, then the
        # spline's (its first point is the lead-in's end); where that corner is too tight,
        # the spline's first control points are left out so the B-spline rounds it wider
        lead_ctrl = p0 + np.outer(np.array([0.0, 1.0 / 3.0, 2.0 / 3.0]), p1 - p0)
        sc = spline.control_points_xy_m
        traj = None
        why = ""
        for k in range(min(JOIN_DROPS, len(sc) - 2)):
            cand = Trajectory.from_control_points(np.vstack([lead_ctrl, sc[k:]]))
            bad = check_flyable(cand, terrain=terrain, risk=world.risk,
                                passable=world.passable, limits=self.limits, margin_m=0.0)
            if not bad:
                traj = cand
                break
            v = bad[0]
            why = f"at ({v.x_m:.0f}, {v.y_m:.0f}) m: {v.detail}"
        if traj is None:
            raise NoPathError(f"the turn from the course onto the route is not flyable {why}")
        route = np.vstack([p0, grid_route(from_p1, path)])
        trep = trajectory_report(traj, route, terrain=terrain, risk=world.risk,
                                 limits=self.limits)
        timings["trajectory"] = timings.get("trajectory", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        if on_stage is not None:
            on_stage("export")
        r0, c0 = (int(v) for v in terrain.cell_of(*p0))
        from_p0 = replace(world, start_xy_m=(float(p0[0]), float(p0[1])), start_cell=(r0, c0))
        export = export_mission(
            traj, flight=self.scenario.flight, spec=self.scenario.mission, terrain=terrain,
            risk=world.risk, passable=world.passable, limits=self.limits,
            start_xy_m=from_p0.start_xy_m, goal_xy_m=world.goal_xy_m, margin_m=margin,
            home_xy_m=self.home_xy_m)
        export = check_zones(from_p0, export)  # no-fly zones: exact legs, zone fences
        mission = _airborne(export.mission)
        export = replace(export, mission=mission)
        timings["export"] = time.perf_counter() - t
        report = Report.of(from_p0, path, trep, export, track_margin_m=margin,
                              timings_s=dict(timings))
        plan = PlanResult(world=from_p0, grid_path=path, trajectory=traj, trajectory_report=trep,
                          mission=mission, waypoints_xy_m=export.waypoints_xy_m,
                          fence_polygons_xy_m=export.fence_polygons_xy_m, report=report)
        return Replanned(plan=plan, departure=departure,
                         lead_in_end_xy_m=(float(p1[0]), float(p1[1])), lead_in_m=lead_m,
                         window=window, timings_s=timings)

    def _rejoin(self, world: World, departure: Departure,
                route_ahead: Sequence[tuple[int, FloatArray]]
                ) -> tuple[int, FloatArray] | None:
        """Where a local re-plan rejoins the vehicle's route (see ``replan``), or None."""
        if not route_ahead:
            return None
        pts = np.vstack([[departure.x_m, departure.y_m]] + [p for _, p in route_ahead])
        seqs = [-1] + [s for s, _ in route_ahead]
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        step = 0.5 * world.terrain.cell_size_m
        along = np.arange(0.0, cum[-1] + step, step)
        k = np.clip(np.searchsorted(cum, along, side="right") - 1, 0, len(pts) - 2)
        t = ((along - cum[k]) / np.maximum(cum[k + 1] - cum[k], 1e-9))[:, None]
        xy = pts[k] + t * (pts[k + 1] - pts[k])
        terrain = world.terrain
        rows, cols = terrain.shape
        r, c = terrain.cell_of(xy[:, 0], xy[:, 1])
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        bad = ~inside
        bad[inside] = ~world.passable[r[inside], c[inside]]
        if not bad.any():
            return None
        need = float(along[np.nonzero(bad)[0][-1]]) + 3.0 * self.min_turn_radius_m
        for i in range(1, len(pts)):
            if cum[i] >= need:
                return seqs[i], pts[i]
        return None

    def _search(self, world: World) -> tuple[GridPath, tuple[int, int, int, int]]:
        """Eq. 10 from the world's start to its goal, first inside a window around both
        (a local search: the cells beyond it are not explored), else on the whole grid."""
        s = self.scenario.search
        rows, cols = world.terrain.shape
        (sr, sc), (gr, gc) = world.start_cell, world.goal_cell
        span = max(abs(sr - gr), abs(sc - gc))
        pad = max(32, int(0.3 * span))
        window = (max(0, min(sr, gr) - pad), min(rows, max(sr, gr) + pad + 1),
                  max(0, min(sc, gc) - pad), min(cols, max(sc, gc) + pad + 1))
        cell = world.terrain.cell_size_m
        tries = [window] if window != (0, rows, 0, cols) else []
        tries.append((0, rows, 0, cols))
        for k, (r0, r1, c0, c1) in enumerate(tries):
            if world.risk.rho_levels is not None:  # a long-range field: rho where searched
                world.risk.rho_levels.refine_box(r0, r1, c0, c1)
            passable = np.ascontiguousarray(world.passable[r0:r1, c0:c1])
            rho = np.ascontiguousarray(world.risk.rho[r0:r1, c0:c1])
            try:
                p = search(passable, rho, cell, (sr - r0, sc - c0), (gr - r0, gc - c0),
                           w=s.w, risk_weight=s.risk_weight, node_risk_weight=s.node_risk_weight)
            except NoPathError:
                if k == len(tries) - 1:
                    from ..blockage import find_blockage, unreachable_message

                    blockage = find_blockage(world)  # in lat/lon, what blocks, what to try
                    if blockage is None:
                        raise
                    raise NoPathError(unreachable_message(
                        world, blockage, geographic_start=True, explain_hint=False)) from None
                continue
            cells = p.cells + np.array([r0, c0])
            xy = np.stack([(cells[:, 1] + 0.5) * cell, (rows - cells[:, 0] - 0.5) * cell],
                          axis=1).astype(np.float64)
            return (GridPath(cells=cells, xy_m=xy, explored_nodes=p.explored_nodes,
                             path_cost=p.path_cost, length_m=p.length_m), (r0, r1, c0, c1))
        raise AssertionError("unreachable")


def _airborne(mission: Any) -> Any:
    """The mission for an aircraft already flying: NAV_TAKEOFF dropped, items resequenced."""
    from ..mission import MAV_CMD_NAV_TAKEOFF

    items = [it for it in mission.items if it.command != MAV_CMD_NAV_TAKEOFF]
    return replace(mission, items=tuple(replace(it, seq=i) for i, it in enumerate(items)))


def departure_from(planner: Planner, lat_deg: float, lon_deg: float, *, course_rad: float,
                   speed_mps: float) -> Departure:
    """A Departure at a WGS84 position, in the planner's local frame."""
    x, y = planner.world.terrain.frame.point_from_wgs84(lat_deg, lon_deg)
    return Departure(x_m=float(x), y_m=float(y), course_rad=course_rad, speed_mps=speed_mps)


__all__ = ["Departure", "Planner", "Replanned", "ScenarioError", "departure_from"]
