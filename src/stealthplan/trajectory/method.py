"""One trajectory method on a grid route: the cubic B-spline of section 5.2 faired flyable
(``"fair"``, :func:`.fair.plan_trajectory`) or the paper's own method as written
(``"paper"``, :func:`.paper.plan_paper_trajectory`), with the mission's track margin and,
where the terrain is too tight for it, without it. ``plan``, ``compare`` and the warm
re-planner run their methods through :func:`run_method` (``pipeline.trajectory_outcome``
gives it a world's fields).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from ..arrays import BoolArray, FloatArray
from ..envelope import FlightEnvelope
from ..errors import NoPathError
from ..radar import RiskField
from ..rcs import RcsTable
from ..scenario.spec import PaperReading
from ..terrain import Terrain
from .bspline import Trajectory
from .fair import TrajectoryReport, UnflyableCurve, plan_trajectory
from .flyability import Violation
from .paper import plan_paper_trajectory


@dataclass(frozen=True, eq=False)
class TrajectoryOutcome:
    """One trajectory method's result on a route: the curve and its report (None if the
    method found none), ``problem`` (None when flyable: the first violation or the reason),
    and the track margin it was checked with."""

    method: str
    trajectory: Trajectory | None
    report: TrajectoryReport | None
    problem: str | None
    track_margin_m: float
    reading: PaperReading | None = None  # method "paper": the reading of section 5.2


def _paper_problem(violations: list[Violation], limits: FlightEnvelope) -> str | None:
    if not violations:
        return None
    v = violations[0]
    kinds = sorted({x.kind for x in violations})
    return (f"the paper's section 5.2 curve is not flyable near ({v.x_m:.0f}, {v.y_m:.0f}) m: "
            f"{v.detail} ({len(violations)} problem spot(s): {', '.join(kinds)}; min turn "
            f"radius {limits.min_turn_radius_m:.0f} m); nothing exported: [trajectory] "
            "method = \"fair\" repairs it")


def run_method(route: FloatArray, *, method: str, terrain: Terrain, risk: RiskField,
               passable: BoolArray, limits: FlightEnvelope, rcs: RcsTable | None = None,
               risk_weight: float = 50.0, track_margin_m: float = 0.0,
               margin_budget_s: float | None = None, paper: PaperReading | None = None,
               start_heading_rad: float | None = None) -> TrajectoryOutcome:
    """One trajectory method (``"fair"`` or ``"paper"``) on a route, with the track margin,
    and without it where the terrain is too tight for it (as ``plan`` does).
    ``margin_budget_s`` bounds the fairing's time with the margin (``"fair"``: no repair
    starts after it); then the curve faired so far is kept, with margin 0, where it is
    flyable so, and else faired again without the margin from it. Not bounded (``"fair"``),
    on a long route (``UnflyableCurve.repair_points``): the curve faired for the margin has
    its faults repaired without it (the margin is dropped round them only); on a short one,
    or if that fails, the curve is faired again without the margin.
    ``paper`` is the reading of ``"paper"`` (default PaperReading()), ``start_heading_rad``
    the aircraft's heading at the route's start where known (``"paper"`` only)."""
    kw: dict[str, Any] = dict(terrain=terrain, risk=risk, passable=passable, limits=limits,
                              rcs=rcs, risk_weight=risk_weight)
    out: TrajectoryOutcome | None = None
    warm = None  # bounded: the curve faired for the margin starts the fairing without it
    repair = None  # not bounded: the curve faired for the margin, repaired without it first
    for margin in [track_margin_m] + ([0.0] if track_margin_m > 0 else []):
        if method == "paper":
            res = plan_paper_trajectory(route, track_margin_m=margin, reading=paper,
                                        start_heading_rad=start_heading_rad, **kw)
            out = TrajectoryOutcome(method, res.trajectory, res.report,
                                    _paper_problem(res.violations, limits), margin,
                                    reading=res.reading)
        else:
            deadline = (None if margin_budget_s is None or margin == 0.0
                        else time.monotonic() + margin_budget_s)
            try:
                got = (_repaired(route, repair, **kw) if repair is not None and margin == 0.0
                       else None)
                if got is None:
                    got = plan_trajectory(route, track_margin_m=margin, deadline=deadline,
                                          warm_start=warm, **kw)
                out = TrajectoryOutcome(method, got[0], got[1], None, margin)
            except UnflyableCurve as exc:
                # bounded: the curve faired for the margin, where flyable without it, is
                # taken as it is (no second fairing)
                got = exc.as_faired(0.0) if deadline is not None else None
                if got is not None:
                    out = TrajectoryOutcome(method, got[0], got[1], None, 0.0)
                    break
                if deadline is not None:
                    warm = exc.control_points
                else:
                    repair = exc.repair_points
                out = TrajectoryOutcome(method, None, None, str(exc), margin)
            except NoPathError as exc:
                out = TrajectoryOutcome(method, None, None, str(exc), margin)
        if out.problem is None:
            break
    assert out is not None
    return out


def _repaired(route: FloatArray, ctrl: FloatArray, **kw: Any
              ) -> tuple[Trajectory, TrajectoryReport] | None:
    """The curve faired for the track margin (``ctrl``), its faults repaired without the
    margin: the margin is dropped only round them (None if the repairs fail)."""
    try:
        return plan_trajectory(route, track_margin_m=0.0, repair_from=ctrl, **kw)
    except UnflyableCurve:
        return None
