"""Planning for the chance of being seen (SPEC section 2 ``[search] objective = "detection"``,
``mu``, ``p_detect_max``): the detection hazard as the search's and the fairing's cost, and
the budget route.

The search prices an edge ``L (1 + mu mean h)`` (hazard.py; at the edge's heading where an RCS
table applies), and the fairing minimises ``integral (1 + mu h) ds`` (the hazard grid in place
of rho, mu in place of lambda). With ``p_detect_max`` the weight is searched
(search/budget.py) on the grid route's P_detect (exact looks, SPEC section 3), the route of
that weight is faired and exported, and the exported waypoints' P_detect is checked; the grid
target is the budget less ``BUDGET_MARGIN`` of it; where the exported route misses, the target
is halved and the search goes on from there (at most
``RETIGHTEN`` times). The budget search runs exact A* (w = 0.5, beta = 0): it looks for the
shortest route, which the greedy eq. 10 weights do not find.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray
from .detection import RouteDetection, route_detection
from .errors import NoPathError
from .geodesy import LocalFrame
from .hazard import HazardModel, hazard_field
from .search import GridPath, aspect_field, search
from .search.budget import smallest_mu

if TYPE_CHECKING:
    from .mission import MissionExport
    from .pipeline import PlanResult, StageCallback, World
    from .trajectory import Trajectory, TrajectoryReport
    from .uncertainty import Ensemble


#: Times the grid target is halved when the exported route misses the budget.
RETIGHTEN = 4
#: The grid route's target is the budget less this share of it: the exported route is checked
#: against the budget itself, and the margin keeps it there when an independent line of sight
#: (another DEM sampling, another horizon model) sees a look or two more than ours does.
BUDGET_MARGIN = 0.1


@dataclass(frozen=True, eq=False)
class HazardGrid:
    """The hazard model of a world's radars and its field h (1/m, float32, on the grid)."""

    model: HazardModel
    h: npt.NDArray[np.float32]


def hazard_grid(world: World) -> HazardGrid:
    """The world's hazard (its radars, speed_mps, each radar's pfa and scan period)."""
    from .pipeline import sensors_of

    sc = world.scenario
    model = HazardModel.of(sensors_of(sc), speed_mps=sc.flight.speed_mps)
    return HazardGrid(model=model, h=hazard_field(world.risk, model))


def detection_search(world: World, hz: HazardGrid, mu: float, *, w: float | None = None,
                     beta: float | None = None, plain_astar: bool = False) -> GridPath:
    """The weighted A* with the detection edge cost ``L (1 + mu mean h)``; beta's node term is
    ``beta * cell_size * mu * h(n)`` (the extra cost of a cell there)."""
    s = world.scenario.search
    table = world.scenario.aircraft.table
    aspect = (aspect_field(world.risk, table, hazard=hz.model)
              if table is not None and world.risk.radars else None)
    b = s.node_risk_weight if beta is None else beta
    return search(world.passable, hz.h, world.terrain.cell_size_m, world.start_cell,
                  world.goal_cell, w=s.w if w is None else w, risk_weight=mu,
                  node_risk_weight=b * mu, plain_astar=plain_astar, aspect=aspect)


def fairing_world(world: World, hz: HazardGrid, mu: float) -> World:
    """The world the fairing reads for the detection objective: the hazard in place of rho and
    mu in place of lambda (every exact figure, exposure included, still reads the radars); the
    hazard is full resolution everywhere, so no two-level rho (corridor_rho) goes with it."""
    sc = world.scenario
    return replace(world, risk=replace(world.risk, rho=hz.h, rho_levels=None),
                   scenario=replace(sc, search=replace(sc.search, risk_weight=mu)))


def checked_p(world: World, nominal: World, ensemble: Ensemble | None,
              poly: FloatArray) -> tuple[RouteDetection, FloatArray | None, float]:
    """The polyline's exact P_detect (nominal radars), its draws', and the figure the budget
    binds: ``p_detect_p95`` with robust = "mean", else P_detect."""
    from .pipeline import aircraft_rcs, sensors_of

    sc = world.scenario
    f = sc.flight
    det = route_detection(poly, nominal.risk, speed_mps=f.speed_mps, sensors=sensors_of(sc),
                          rcs=aircraft_rcs(sc), wind=f.wind)
    draws = None
    p = det.p_detect
    if ensemble is not None:
        draws = ensemble.route_p_detect(poly, nominal.risk, speed_mps=f.speed_mps,
                                        sensors=sensors_of(sc), rcs=aircraft_rcs(sc),
                                        wind=f.wind)
        if sc.search.robust == "mean":
            p = float(np.percentile(draws, 95))
    return det, draws, p


def where_seen(det: RouteDetection, poly: FloatArray, frame: LocalFrame,
               names: tuple[str, ...]) -> str:
    """``radar "east valley" 0.301, near 36.59N 84.18W``: the radar that dominates P_detect and
    the place of its likeliest look."""
    i = int(np.argmax(det.per_radar))
    looks = det.looks[i]
    d = float(looks.distance_m[int(np.argmax(looks.pd))]) if looks.pd.size else 0.0
    seg = np.hypot(*np.diff(poly, axis=0).T) if len(poly) > 1 else np.zeros(0)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    x = float(np.interp(d, cum, poly[:, 0]))
    y = float(np.interp(d, cum, poly[:, 1]))
    lat, lon = frame.point_to_wgs84(x, y)
    ns = "N" if lat >= 0 else "S"
    ew = "E" if lon >= 0 else "W"
    return (f'radar "{names[i]}" {det.per_radar[i]:.3g}, near {abs(lat):.2f}{ns} '
            f"{abs(lon):.2f}{ew}")


@dataclass(frozen=True, eq=False)
class Candidate:
    """A faired, exported route of weight ``mu`` and its checked P_detect."""

    mu: float
    path: GridPath
    trajectory: Trajectory
    report: TrajectoryReport
    margin_m: float
    export: MissionExport
    poly: FloatArray
    detection: RouteDetection
    draws: FloatArray | None
    p_checked: float


def candidate(world: World, nominal: World, ensemble: Ensemble | None, hz: HazardGrid,
              path: GridPath, mu: float, timings: dict[str, float],
              on_stage: StageCallback | None) -> Candidate:
    """Fair, export and check the grid path of weight ``mu`` (the stages of ``plan``)."""
    from .mission import export_mission
    from .pipeline import _stage, check_zones, flight_limits, trajectory_stage

    sc = world.scenario
    with _stage("trajectory", timings, on_stage):
        traj, trep, margin = trajectory_stage(fairing_world(world, hz, mu), path)
    with _stage("export", timings, on_stage):
        export = export_mission(
            traj, flight=sc.flight, spec=sc.mission, terrain=world.terrain, risk=world.risk,
            passable=world.passable, limits=flight_limits(sc), start_xy_m=world.start_xy_m,
            goal_xy_m=world.goal_xy_m, margin_m=margin)
        export = check_zones(world, export)  # no-fly zones: exact legs, zone fences
    with _stage("detection", timings, on_stage):
        wps = export.waypoints_xy_m
        poly = wps[1:] if len(wps) > 1 else wps  # from the first NAV_WAYPOINT
        det, draws, p = checked_p(world, nominal, ensemble, poly)
    return Candidate(mu=mu, path=path, trajectory=traj, report=trep, margin_m=margin,
                     export=export, poly=poly, detection=det, draws=draws, p_checked=p)


def _infeasible(budget: float, p: float, det: RouteDetection, poly: FloatArray,
                nominal: World, robust: bool) -> NoPathError:
    from .report import radar_names

    what = "P_detect (95th percentile over the draws)" if robust else "P_detect"
    return NoPathError(
        f"no route keeps {what} <= {budget:g}: the best found is {p:.3g} "
        f"({where_seen(det, poly, nominal.terrain.frame, radar_names(nominal))})")


def plan_detection(world: World, nominal: World, ensemble: Ensemble | None,
                   timings: dict[str, float], on_stage: StageCallback | None) -> PlanResult:
    """``plan_mission``'s stages from the search on, with the detection objective (and the
    budget where ``p_detect_max`` is set). Raises NoPathError (exit 3) where no route meets
    the budget, naming the best P_detect, its radar and where."""
    from .pipeline import PlanResult, _stage, grid_route
    from .report import DetectionReport, Report, radar_names
    from .zones import threats_section

    sc = world.scenario
    s = sc.search
    budget = s.p_detect_max
    robust = ensemble is not None and s.robust == "mean"
    with _stage("search", timings, on_stage):
        hz = hazard_grid(world)
    if budget is None:
        with _stage("search", timings, on_stage):
            path = detection_search(world, hz, s.mu)
        best = candidate(world, nominal, ensemble, hz, path, s.mu, timings, on_stage)
        mu_used = s.mu
    else:
        paths: dict[float, GridPath] = {}
        grid_det: dict[float, tuple[RouteDetection, FloatArray]] = {}

        def grid_p(mu: float) -> float:
            path = detection_search(world, hz, mu, w=0.5, beta=0.0)
            poly = grid_route(world, path)
            det, _, p = checked_p(world, nominal, ensemble, poly)
            paths[mu] = path
            grid_det[mu] = (det, poly)
            return p

        target = budget * (1.0 - BUDGET_MARGIN)
        floor = 0.0
        met: Candidate | None = None
        tried: Candidate | None = None
        for _ in range(RETIGHTEN + 1):
            with _stage("search", timings, on_stage):
                res = smallest_mu(grid_p, target, mu_floor=floor)
            if res.mu is None:
                if tried is not None and tried.p_checked < res.best_p_detect:
                    raise _infeasible(budget, tried.p_checked, tried.detection, tried.poly,
                                      nominal, robust)
                det, poly = grid_det[res.best_mu]
                raise _infeasible(budget, res.best_p_detect, det, poly, nominal, robust)
            tried = candidate(world, nominal, ensemble, hz, paths[res.mu], res.mu, timings,
                              on_stage)
            if tried.p_checked <= budget:
                met = tried
                break
            # the faired, exported route missed: ask the grid route for more margin
            target = 0.5 * target
            floor = res.mu
        if met is None:
            assert tried is not None
            raise _infeasible(budget, tried.p_checked, tried.detection, tried.poly, nominal,
                              robust)
        best = met
        mu_used = best.mu
    report = Report.of(world, best.path, best.report, best.export,
                          track_margin_m=best.margin_m, timings_s=timings)
    report = replace(report, detection=DetectionReport.of(
        best.detection, best.draws, robust=s.robust, names=radar_names(nominal),
        objective="detection", p_detect_max=budget, mu=mu_used),
        threats=threats_section(
            sc, world.zones, best.export.zone_fences,
            coverage_fences_dropped=best.export.coverage_fences_dropped,
            rtl_leg_m=np.array([world.goal_xy_m, world.start_xy_m])))
    return PlanResult(world=world, grid_path=best.path, trajectory=best.trajectory,
                      trajectory_report=best.report, mission=best.export.mission,
                      waypoints_xy_m=best.export.waypoints_xy_m,
                      fence_polygons_xy_m=best.export.fence_polygons_xy_m, report=report,
                      detection=best.detection, ensemble=ensemble, p_detect_draws=best.draws,
                      nominal_world=nominal)

