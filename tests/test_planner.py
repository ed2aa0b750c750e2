"""The warm Planner's time bound on the track margin (issue 14) and the curve kept when the
margin is out of reach (``UnflyableCurve.as_faired``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.popup import departure_and_site
from harness.worlds import corners, grid_path, independent_check, scenario
from stealthplan.radar import Radar
from stealthplan.replan.inflight import PLAN_SAFETY, LatencyModel
from stealthplan.replan.session import Departure, Planner
from stealthplan.scenario import load_scenario
from stealthplan.trajectory import check_flyable, plan_trajectory
from stealthplan.trajectory import fair as traj_planner
from stealthplan.trajectory.fair import UnflyableCurve

DEMO = Path(__file__).resolve().parents[1] / "missions" / "demo.toml"


@pytest.fixture(scope="module")
def demo() -> tuple[Any, np.ndarray]:
    from stealthplan.pipeline import plan_mission

    sc = load_scenario(DEMO)
    return sc, np.asarray(plan_mission(sc).waypoints_xy_m)


def _popup_case(route: np.ndarray) -> tuple[Departure, Radar, list[tuple[int, np.ndarray]]]:
    # the vehicle at 20 % of the demo's route, a pop-up on the route at 43 % (a case where the
    # 25 m track margin cannot be kept round the new coverage)
    dep, (x, y), ahead, length = departure_and_site(route, 0.2, 0.43)
    radar = Radar(x_m=x, y_m=y, range_m=float(min(0.03 * length, 4000.0)),
                  height_agl_m=15.0, name="pop-up")
    return dep, radar, ahead


def _count_fairings(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    calls: list[float] = []
    orig = traj_planner.fair_control_points

    def counted(*a: Any, **k: Any) -> Any:
        calls.append(k["spacing_m"])
        return orig(*a, **k)

    monkeypatch.setattr(traj_planner, "fair_control_points", counted)
    return calls


def test_bounded_margin_does_less_and_stays_flyable(demo: tuple[Any, np.ndarray],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    sc, route = demo
    dep, radar, ahead = _popup_case(route)
    calls = _count_fairings(monkeypatch)
    free = Planner(sc, margin_budget_s=None).replan(dep, radars=[radar], route_ahead=ahead)
    n_free = len(calls)
    calls.clear()
    planner = Planner(sc, margin_budget_s=0.0)
    bounded = planner.replan(dep, radars=[radar], route_ahead=ahead)
    n_bounded = len(calls)
    assert n_bounded < n_free  # no repair after the first fairing with the margin
    world = bounded.plan.world
    assert world.risk.radars[-1] == radar  # planned against the pop-up too
    for rp in (free, bounded):
        # turn radius, terrain and the high-risk cells (the pop-up's coverage among them)
        assert not check_flyable(rp.plan.trajectory, terrain=world.terrain, risk=world.risk,
                                 passable=world.passable, limits=planner.limits)
        # the case: even unbounded, the 25 m margin cannot be kept round the new coverage
        assert rp.plan.report.as_dict()["trajectory"]["track_margin_m"] == 0.0


def test_as_faired_keeps_only_a_curve_flyable_with_the_smaller_margin() -> None:
    t, risk, passable, lim = scenario(38, 40, 90.0, 3, False)
    se = corners(passable)
    assert se is not None
    xy = grid_path(passable, risk.rho.astype(float), 90.0, *se)
    assert xy is not None
    with pytest.raises(UnflyableCurve) as err:  # a margin wider than the valleys
        plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                        track_margin_m=2000.0, deadline=time.monotonic())
    assert err.value.as_faired(2000.0) is None  # what failed fails
    # on this input the curve faired before the margin is flyable without it (the
    # independent check says so), so it is kept
    got = err.value.as_faired(0.0)
    assert got is not None
    traj, trep = got
    assert not check_flyable(traj, terrain=t, risk=risk, passable=passable, limits=lim)
    assert independent_check(traj, passable, 90.0, lim.min_turn_radius_m, 4.5) == []
    assert trep.control_points == traj.n_ctrl


def test_latency_model_floor() -> None:
    m = LatencyModel(plan_s=0.1, per_item_s=0.01, fixed_s=0.05)
    assert m.predict_s(10) == pytest.approx(PLAN_SAFETY * 0.1 + 0.05 + 0.1)
    assert m.predict_s(10, plan_floor_s=0.5) == pytest.approx(0.5 + 0.05 + 0.1)
    m.update_plan(0.8)  # a longer plan is taken at once
    assert m.predict_s(0, plan_floor_s=0.5) == pytest.approx(PLAN_SAFETY * 0.8 + 0.05)
    m.update_plan(0.4)  # a shorter one by the EWMA (alpha 0.5)
    assert m.plan_s == pytest.approx(0.6)


def test_the_planner_keeps_the_briefed_field_and_the_last_sets_only(demo) -> None:
    """A guard's threats grow one file at a time: each set extends the last one's field,
    and only the briefed field and the last set's are kept (each is a whole field). Every
    field is bitwise the last one's extended by the new radar, and a set seen before and
    dropped is computed again to the same field."""
    from stealthplan.reach import extend_risk_field

    sc, route = demo
    planner = Planner(sc, margin_budget_s=None)
    base = planner.world.risk
    sites = [departure_and_site(route, 0.2, f)[1] for f in (0.3, 0.5, 0.7)]
    pops = [Radar(x_m=x, y_m=y, range_m=1500.0, height_agl_m=15.0, name=f"pop-up {i}")
            for i, (x, y) in enumerate(sites)]
    fields = []
    want = base
    for n in (1, 2, 3):
        got = planner.risk_with(pops[:n])
        assert set(planner._fields) == {(), tuple(pops[:n])}
        assert planner._fields[()] is base
        want = extend_risk_field(want, pops[n - 1:n])  # the last set's, extended
        assert np.array_equal(got.rho, want.rho)
        assert np.array_equal(got.high_risk, want.high_risk)
        fields.append(got)
    assert planner.risk_with(pops[:3]) is fields[2]  # the last set: kept
    again = planner.risk_with(pops[:1])  # dropped: computed again
    assert again is not fields[0] and np.array_equal(again.rho, fields[0].rho)
    assert planner.risk_with([]) is base
