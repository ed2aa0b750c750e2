"""The planner: a grid path to a flyable risk-aware cubic B-spline and its report (section 5.2).

Pipeline (SPEC section 3): the grid path is string-pulled into straight edges
(:mod:`.shortcut`), each edge gets a risk-minimising middle knot (eq. 11); a clamped cubic
B-spline (:mod:`.bspline`) is laid over that polyline and faired (:mod:`.fairing`) coarse to
fine; the result is checked densely (:mod:`.flyability`) and returned only if flyable, else
:class:`~stealthplan.errors.NoPathError`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray, FloatArray
from ..envelope import FlightEnvelope
from ..errors import NoPathError
from ..radar import RiskField
from ..terrain import Terrain
from .bspline import DEGREE, Trajectory
from .clearance import clearance_field
from .fairing import fair_control_points
from .fields import Grid
from .flyability import Violation, check_flyable, default_step_m, sample_checks, true_runs
from .quadrature import exposure, exposure_rcs
from .raster import all_in_blocks
from .shortcut import middle_knots, resample_polyline, shortcut_path

if TYPE_CHECKING:
    from ..rcs import RcsTable



#: The fairing lowers the path cost where radar risk adds more than this share to it per
#: metre (lambda * rho > EXPOSED_SHARE); elsewhere the string-pulled polyline is kept.
EXPOSED_SHARE = 0.01

#: A faired curve from the coarse levels costing more than this times the safe polyline is
#: a detour round obstacles the finer path threads. The fairing from the safe path is tried
#: from 1.0 (any curve costlier than the polyline it smooths; the cheaper one is kept): at
#: 1.05 a curve 2.3 % costlier was kept (tests/test_trajectory.py, seed 145).
DETOUR = 1.0


@dataclass(frozen=True)
class TrajectoryReport:
    """SPEC section 5 ``trajectory`` figures (m; exposure in m per eq. 9)."""

    length_m: float
    exposure: float
    straight_line_exposure: float
    grid_path_exposure: float
    min_turn_radius_m: float  # the aircraft's limit, v^2 / (g tan(max_bank))
    required_turn_radius_m: float  # tightest turn along the trajectory (inf if straight)
    max_terrain_under_path_m: float  # highest terrain cell the trajectory passes over
    intrudes_high_risk: bool
    grid_path_length_m: float
    edges: int
    control_points: int
    exposure_rcs: float | None = None

    def as_dict(self) -> dict[str, float | int | bool | None]:
        """JSON-safe mapping (non-finite numbers become None)."""
        out: dict[str, float | int | bool | None] = {}
        for k, v in self.__dict__.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out


#: On a long route (see ``fit_spline``), a multigrid levels' polygon costing more than this
#: times the safe polyline is not faired further: the fairing at the coarse spacing only
#: moves it locally, and the safe path's fairing is the candidate then.
LONG_DETOUR = 1.2

#: a faired curve's turn radius is accepted from R_min times this
RADIUS_MARGIN = 1.02


class UnflyableCurve(NoPathError):
    """No flyable spline with the track margin asked for; ``as_faired(margin_m)`` gives the
    faired curve and its report if it is flyable with ``margin_m`` instead, else None;
    ``control_points`` are that curve's (a warm start for another fairing), and on a long
    route ``repair_points`` the last curve repaired from the cost-optimised one (before any
    restart from the safe path: what ``plan_trajectory(repair_from=)`` repairs with a smaller
    margin; None on a short route, see ``fit_spline``)."""

    def __init__(self, message: str, *,
                 as_faired: Callable[[float], tuple[Trajectory, TrajectoryReport] | None],
                 control_points: FloatArray, repair_points: FloatArray | None = None) -> None:
        super().__init__(message)
        self.as_faired = as_faired
        self.control_points = control_points
        self.repair_points = repair_points


def plan_trajectory(
    grid_path_xy_m: npt.ArrayLike,
    *,
    terrain: Terrain,
    risk: RiskField,
    passable: BoolArray,
    limits: FlightEnvelope,
    rcs: RcsTable | None = None,
    risk_weight: float = 50.0,
    track_margin_m: float = 0.0,
    deadline: float | None = None,
    warm_start: FloatArray | None = None,
    repair_from: FloatArray | None = None,
) -> tuple[Trajectory, TrajectoryReport]:
    """Flyable risk-aware cubic B-spline along a grid path (section 5.2), with its report.

    ``track_margin_m`` is kept between the curve and any unflyable or high-risk cell, for the
    autopilot's cross-track error. ``deadline`` (``time.monotonic()``) stops the repairs that
    would start after it (a re-plan in flight bounds its time so; see ``fit_spline``), and
    ``warm_start`` control points (an earlier fairing's, e.g. ``UnflyableCurve``'s) replace
    the coarse-to-fine levels. ``repair_from`` control points (``UnflyableCurve``'s
    ``repair_points``, faired for a wider margin) skip the fairing for cost: only their
    faults are repaired, so the curve keeps the wider margin away from them.

    Raises :class:`NoPathError` naming the place and the reason if no flyable spline is found.
    """
    xy = np.asarray(grid_path_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        raise ValueError("a grid path needs at least a start and a goal")
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])
    xy = xy[keep]
    if len(xy) < 2:
        raise NoPathError("start and goal coincide: nothing to fly")
    passable = np.asarray(passable, dtype=bool)
    bad = check_flyable(xy, terrain=terrain, risk=risk, passable=passable, limits=limits,
                        check_turn=False)
    if bad:
        v = bad[0]
        raise NoPathError(f"grid path not flyable at ({v.x_m:.0f}, {v.y_m:.0f}) m: {v.detail}")

    edges = shortcut_path(xy, risk=risk, passable=passable, risk_weight=risk_weight)
    safe = middle_knots(edges, risk=risk, passable=passable, risk_weight=risk_weight)

    repaired: list[FloatArray] = []
    ctrl, viol = fit_spline(safe, terrain=terrain, risk=risk, passable=passable, limits=limits,
                            risk_weight=risk_weight, margin_m=track_margin_m, deadline=deadline,
                            warm_start=warm_start, repair_from=repair_from, repaired=repaired)
    if viol:
        worst = viol[0]
        kinds = sorted({v.kind for v in viol})
        step = default_step_m(terrain, limits)

        def as_faired(margin_m: float) -> tuple[Trajectory, TrajectoryReport] | None:
            # the curve as faired, if flyable with a smaller track margin (checked as
            # fit_spline accepts a curve)
            traj = Trajectory.from_control_points(ctrl)
            if check_flyable(traj, terrain=terrain, risk=risk, passable=passable,
                             limits=limits, step_m=step, radius_margin=RADIUS_MARGIN,
                             margin_m=margin_m + step if margin_m > 0 else 0.0):
                return None
            return traj, trajectory_report(traj, xy, terrain=terrain, risk=risk,
                                           limits=limits, rcs=rcs, edges=len(edges) - 1)

        raise UnflyableCurve(
            f"no flyable trajectory near ({worst.x_m:.0f}, {worst.y_m:.0f}) m: {worst.detail}"
            f" ({len(viol)} problem spot(s): {', '.join(kinds)}); min turn radius "
            f"{limits.min_turn_radius_m:.0f} m, cell {terrain.cell_size_m:.0f} m",
            as_faired=as_faired, control_points=ctrl,
            repair_points=repaired[0] if repaired else None,
        )
    traj = Trajectory.from_control_points(ctrl)
    return traj, trajectory_report(traj, xy, terrain=terrain, risk=risk, limits=limits,
                                   rcs=rcs, edges=len(edges) - 1)


def fit_spline(
    safe_xy_m: FloatArray, *, terrain: Terrain, risk: RiskField, passable: BoolArray,
    limits: FlightEnvelope, risk_weight: float, margin_m: float = 0.0,
    deadline: float | None = None, warm_start: FloatArray | None = None,
    repair_from: FloatArray | None = None, repaired: list[FloatArray] | None = None,
) -> tuple[FloatArray, list[Violation]]:
    """Control points of a faired spline over a safe polyline and its remaining violations
    (empty when flyable with a 2 % turn-radius margin and ``margin_m`` lateral clearance).

    With ``deadline`` (a ``time.monotonic()`` value), no further candidate or repair starts
    that would end after it (judged by the last one's time), nor a fairing round after it
    (``fair_control_points``): the violations left are
    returned, so the caller can settle for less (the re-plan in flight drops the track
    margin then). Without it the result is deterministic. ``warm_start``: control points to
    fair from at the coarse spacing, after the safe path and instead of the multigrid
    levels. ``repair_from``: control points only to repair (the candidates are skipped).
    ``repaired`` (a list) receives, on a long route (its cost optimised on a coarser polygon
    than the repairs', over ~1500 x the fine spacing: 120 km at R_min 160 m), the last curve
    repaired from the cost-optimised one. There a second fairing from scratch with a smaller
    margin costs a whole route's optimisation (6-7 s of a 440 km one); on a short route it
    is cheap, and flew better: table1 planned for a 10 m/s tailwind, its margin's curve
    repaired, flew with a cross-track p95 of 7.3 m against 5.9 m faired again.

    Why one function of ~140 lines: the candidates (multigrid levels, the safe path, the
    warm start) and the repairs on finer polygons are one decision sequence over closures
    that share this route's clearance fields, check margin, risk weight and the last
    fairing's time (``took``, for the deadline); split apart, each piece would take all of
    them as arguments. The candidates are tried in the order the comments give."""
    safe = safe_xy_m
    cell = float(terrain.cell_size_m)
    r_min = limits.min_turn_radius_m
    pad = 2
    rho = Grid(risk.rho, cell, -pad * cell, (terrain.shape[0] + pad) * cell, pad=pad)
    step = default_step_m(terrain, limits)
    margin = RADIUS_MARGIN
    # The export tests the waypoint legs against the same margin on its own samples of the
    # curve: accept the curve with one check step more, so its samples always pass there.
    check_m = margin_m + step if margin_m > 0 else 0.0

    def violations(p: FloatArray) -> list[Violation]:
        return check_flyable(Trajectory.from_control_points(p), terrain=terrain, risk=risk,
                             passable=passable, limits=limits, step_m=step,
                             radius_margin=margin, margin_m=check_m)

    def faults(p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        # the samples and tests of violations(), located by curve parameter; and where
        # the cell faults are (one point per run)
        sc = sample_checks(Trajectory.from_control_points(p), terrain=terrain,
                           passable=passable, step_m=step, margin_m=check_m, check_turn=True)
        mid = [a + (b - a) // 2 for a, b in true_runs(~sc.cells_ok)]
        return sc.u[sc.faults(r_min * margin)], sc.u[mid], sc.pts[mid]

    def exposed(p: FloatArray) -> FloatArray:
        # where radar risk adds more than EXPOSED_SHARE to the path cost per metre
        traj = Trajectory.from_control_points(p)
        u = traj.sample_params(step)
        if not risk.radars:
            return u[:0]
        xy = traj.evaluate(u)
        out: FloatArray = u[risk_weight * risk.sample(xy[:, 0], xy[:, 1]) > EXPOSED_SHARE]
        return out

    buffer = 2.0 * r_min + 4.0 * cell
    # The check looks at every cell meeting a square of half-width check_m around each
    # sample; the fairing's clearance field is Euclidean, so it must keep the square's
    # corners (sqrt 2 check_m away) clear too, plus a little for the field's sub-cells.
    clear_m = 0.3 * cell + math.sqrt(2.0) * check_m

    def field(box: FloatArray, long: bool) -> Grid:
        # a chunk of a long window is one of many: 2 x 2 sub-cells keep their sum small
        return clearance_field(passable, cell, box, buffer, max_k=2 if long else 4)

    def level_field(spacing: float) -> Callable[[FloatArray, bool], Grid]:
        # a coarse level cannot follow single cells: one field over the whole route on
        # blocks of about a quarter of its spacing (a block is passable if all its cells are)
        f = max(2, int(spacing // (4.0 * cell)))
        blocks = all_in_blocks(passable, f, from_south=True)
        grid = clearance_field(blocks, cell * f, safe, buffer, max_k=1)
        return lambda box, long: grid

    took = [0.0]  # the last fairing's time (s), for the deadline

    def fair(ctrl: FloatArray, spacing: float, exposed_u: FloatArray, *,
             level: bool = False, rounds: int = 6) -> tuple[FloatArray, bool]:
        t = time.monotonic()
        try:
            return _fair(ctrl, spacing, exposed_u, level=level, rounds=rounds)
        finally:
            took[0] = time.monotonic() - t

    def _fair(ctrl: FloatArray, spacing: float, exposed_u: FloatArray, *,
              level: bool, rounds: int) -> tuple[FloatArray, bool]:
        return fair_control_points(
            ctrl, field=level_field(spacing) if level else field, rho=rho,
            kappa_t=0.9 / r_min, margin_m=clear_m, spacing_m=spacing,
            risk_weight=risk_weight, faults=None if level else faults,
            exposed=exposed_u, half=int(math.ceil(2.0 * r_min / spacing)) + DEGREE,
            rounds=rounds, maxiter=100 if level else 150, safe=safe,
            chunk_spans=max(4, int(math.ceil(2000.0 / spacing))), deadline=deadline)

    def path_cost(path: Trajectory | FloatArray) -> float:
        # the search's objective, length + lambda * exposure (eq. 9 at cell steps)
        length = (path.length_m if isinstance(path, Trajectory)
                  else float(np.sum(np.hypot(*np.diff(path, axis=0).T))))
        return length + risk_weight * exposure(path, risk, step_m=cell)

    def resampled(ctrl: FloatArray, spacing: float) -> FloatArray:
        dense = Trajectory.from_control_points(ctrl).sample(0.25 * spacing)
        return resample_polyline(dense, spacing)

    def late() -> bool:
        # another fairing like the last would end past the deadline
        return deadline is not None and time.monotonic() + took[0] > deadline

    fine = float(np.clip(0.5 * r_min, 0.5 * cell, 3.0 * cell))
    total = float(np.sum(np.hypot(*np.diff(safe, axis=0).T)))
    # The cost optimisation moves whole exposed stretches: on long routes it runs on a
    # coarser polygon (at most ~1500 points); repairs are local and may be finer.
    coarse = max(fine, total / 1500.0)
    long_route = coarse > fine  # over ~1500 fine spacings: faired coarse first
    start = resample_polyline(safe, coarse)
    exposed_u = exposed(start)
    ok = False
    levels = [coarse * 2.0**k for k in range(5, 0, -1) if total / (coarse * 2.0**k) >= 16]
    if repair_from is not None:
        ctrl, ok = repair_from, False
    elif warm_start is not None:
        # the safe path first (cheap where it works), then an earlier fairing of this route
        # (with a wider margin), which has done the levels' work
        ctrl, ok = fair(start, coarse, exposed_u)
        if not ok:
            ctrl, ok = fair(resampled(warm_start, coarse), coarse, exposed_u)
    elif exposed_u.size and levels:
        # Coarse to fine (multigrid): moving a long stretch away from a radar is a few steps
        # for a few control points, and hundreds for many; each level starts the next.
        ctrl = resample_polyline(safe, levels[0])
        for spacing in levels:
            ctrl, _ = fair(resampled(ctrl, spacing), spacing, exposed_u, level=True)
        ctrl = resampled(ctrl, coarse)
        if long_route and path_cost(ctrl) > LONG_DETOUR * path_cost(safe):
            # a long route whose levels went far round (the mosaic's 440 km route: 627 km,
            # 1.78x the safe path's cost): its fairing (1.6-1.9 s there) is not tried, the
            # safe path's below is; kept, it was never the cheaper
            ok = False
        else:
            ctrl, ok = fair(ctrl, coarse, exposed(ctrl))
        cost = path_cost(Trajectory.from_control_points(ctrl)) if ok else math.inf
        if ok and cost > DETOUR * path_cost(safe) and not late():
            # the coarse levels went round what the finer path threads: a detour. The
            # fairing from the safe path is the other candidate; the cheaper one is kept.
            alt, alt_ok = fair(start, coarse, exposed_u)
            if alt_ok and path_cost(Trajectory.from_control_points(alt)) < cost:
                ctrl = alt
    if not ok and not late() and warm_start is None and repair_from is None:
        # start again from the safe path
        ctrl, ok = fair(start, coarse, exposed_u)
    # Repairs of what is left, on finer control polygons: first resampled from the faired
    # curve (keeping what the cost optimisation gained), then restarted from the safe path.
    finest = max(0.5 * fine, total / 20_000.0)
    for spacing, restart in ((fine, False), (finest, False), (finest, True)):
        if ok or late():
            break
        if (spacing >= coarse and not restart) or (restart and repair_from is not None):
            continue
        ctrl = resample_polyline(safe, spacing) if restart else resampled(ctrl, spacing)
        ctrl, ok = fair(ctrl, spacing, ctrl[:0, 0])
        if repaired is not None and not restart and long_route:
            repaired[:] = [ctrl]
    if repaired is not None and not repaired and long_route:
        repaired.append(ctrl)
    return ctrl, ([] if ok else violations(ctrl))


def trajectory_report(
    traj: Trajectory, grid_path_xy_m: FloatArray, *, terrain: Terrain, risk: RiskField,
    limits: FlightEnvelope, rcs: RcsTable | None = None, edges: int = 0,
) -> TrajectoryReport:
    """The SPEC section 5 figures of a trajectory, integrated independently of its planning."""
    step = default_step_m(terrain, limits)
    u = traj.sample_params(step)
    pts = traj.evaluate(u)
    kappa = float(np.max(np.abs(traj.curvature(u))))
    row, col = terrain.cell_of(pts[:, 0], pts[:, 1])
    rows, cols = terrain.shape
    row = np.clip(row, 0, rows - 1)
    col = np.clip(col, 0, cols - 1)
    grid = np.asarray(grid_path_xy_m, dtype=np.float64)
    ends = np.array([traj.start_xy_m, traj.goal_xy_m])
    return TrajectoryReport(
        length_m=traj.length_m,
        exposure=exposure(traj, risk),
        straight_line_exposure=exposure(ends, risk),
        grid_path_exposure=exposure(grid, risk),
        min_turn_radius_m=limits.min_turn_radius_m,
        required_turn_radius_m=(1.0 / kappa) if kappa > 0 else math.inf,
        max_terrain_under_path_m=float(np.max(terrain.elevation_m[row, col])),
        intrudes_high_risk=bool(np.any(risk.is_high_risk(pts[:, 0], pts[:, 1]))),
        grid_path_length_m=float(np.sum(np.hypot(*np.diff(grid, axis=0).T))),
        edges=edges,
        control_points=traj.n_ctrl,
        exposure_rcs=(exposure_rcs(traj, risk, rcs, speed_mps=limits.speed_mps)
                      if rcs is not None else None),
    )
