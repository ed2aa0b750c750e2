"""Uncertain radars (SPEC sections 2-3): seeded draws, expected risk, P_detect over draws."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import BASE_SCENARIO, RADARS
from harness.stats import linear_percentile
from stealthplan import distributed
from stealthplan.detection import Sensor, route_detection
from stealthplan.pipeline import build_radars, flight_altitude, load_terrain
from stealthplan.radar import Radar, risk_field
from stealthplan.scenario import load_scenario
from stealthplan.uncertainty import (
    DRAWS_PER_PIECE,
    DrawPlan,
    RadarUncertainty,
    compute_draws,
    draw_radars,
    draw_stream,
    p95,
    run_draws,
)
from stealthplan.uncertainty.stage import load_grid

ROUTE = np.array([[300.0, 300.0], [1500.0, 1400.0], [2700.0, 2700.0]])


@pytest.fixture(scope="module")
def scenario_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    p = tmp_path_factory.mktemp("unc") / "scenario.toml"
    p.write_text(BASE_SCENARIO + RADARS)
    return str(p)


def setup(path: str, *, sigma_p: float = 150.0, sigma_r: float = 60.0, samples: int = 10,
          seed: int = 3, certain_second: bool = True,
          window: float | None = None):  # type: ignore[no-untyped-def]
    sc = load_scenario(path)
    grid = load_grid(path)
    radars = build_radars(sc, grid.terrain)
    unc = [RadarUncertainty(sigma_p, sigma_r)] * len(radars)
    if certain_second:
        unc[1] = RadarUncertainty()
    plan = DrawPlan(radars=radars, uncertainties=tuple(unc), seed=seed, samples=samples,
                    window_ranges=window)
    return sc, grid, plan


def test_same_seed_same_draws_and_children_of_one_sequence() -> None:
    a = draw_stream(11, 5).standard_normal(6)
    b = draw_stream(11, 5).standard_normal(6)
    assert np.array_equal(a, b)
    # the d-th draw's stream is the d-th child SeedSequence(seed).spawn gives
    child = np.random.SeedSequence(11).spawn(8)[5]
    assert np.array_equal(a, np.random.default_rng(child).standard_normal(6))
    assert not np.array_equal(a, draw_stream(11, 6).standard_normal(6))
    assert not np.array_equal(a, draw_stream(12, 5).standard_normal(6))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32), sigma=st.floats(1.0, 500.0),
       picks=st.lists(st.integers(0, 200), min_size=1, max_size=6))
def test_a_subset_of_draws_is_the_same_wherever_it_is_drawn(seed: int, sigma: float,
                                                             picks: list[int]) -> None:
    radars = (Radar(x_m=5000.0, y_m=5000.0, range_m=2000.0),
              Radar(x_m=4000.0, y_m=3000.0, range_m=1000.0))
    unc = (RadarUncertainty(sigma, 0.1 * sigma), RadarUncertainty())
    ext = (10000.0, 10000.0)
    full = [draw_radars(radars, unc, seed=seed, index=d, extent_m=ext) for d in range(201)]
    for d in reversed(picks):  # any order, any subset
        assert draw_radars(radars, unc, seed=seed, index=d, extent_m=ext) == full[d]
    assert all(f[1] == radars[1] for f in full)  # a certain radar never moves


def test_draw_statistics_follow_the_sigmas() -> None:
    r = Radar(x_m=50000.0, y_m=50000.0, range_m=5000.0, height_agl_m=12.0)
    u = RadarUncertainty(position_sigma_m=300.0, detection_range_sigma_m=400.0)
    d = np.array([[q.x_m, q.y_m, q.range_m] for q in
                  (draw_radars([r], [u], seed=0, index=k, extent_m=(1e5, 1e5))[0]
                   for k in range(4000))])
    assert np.mean(d, axis=0) == pytest.approx([50000.0, 50000.0, 5000.0], abs=30.0)
    assert np.std(d, axis=0) == pytest.approx([300.0, 300.0, 400.0], rel=0.06)
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 0.06
    # clamped: to the grid and to R_max >= 0
    wide = RadarUncertainty(position_sigma_m=1e6, detection_range_sigma_m=1e6)
    for k in range(50):
        q = draw_radars([r], [wide], seed=1, index=k, extent_m=(1e5, 2e5))[0]
        assert 0.0 <= q.x_m <= 1e5 and 0.0 <= q.y_m <= 2e5 and q.range_m >= 0.0


def test_pieces_are_independent_of_how_the_draws_are_grouped(scenario_path: str) -> None:
    _, grid, plan = setup(scenario_path, samples=10)
    ens = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=grid.terrain.shape)
    assert [r.index for r in ens.records] == list(range(10))
    assert len(plan.pieces()) == math.ceil(10 / DRAWS_PER_PIECE)
    # one draw alone, in another "process" (a fresh context), is the same draw
    distributed.clear_cache()
    alone = compute_draws(load_grid(scenario_path), (plan, (7,)))
    rec = alone.records[0]
    assert rec.radars == ens.records[7].radars
    assert rec.visible_z == ens.records[7].visible_z
    # and it is what risk_field says of the drawn radar
    drawn = plan.drawn(7, grid.terrain)
    rf = risk_field(grid.terrain, [drawn[0]], grid.altitude_m)
    assert np.array_equal(alone.rho_sum, rf.rho.astype(np.float64))
    assert np.array_equal(rec.visible_window(0), rf.visible(0))
    # same seed, same ensemble; another seed, another one
    again = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=grid.terrain.shape)
    assert np.array_equal(again.rho_sum, ens.rho_sum)
    other = run_draws(replace(plan, seed=4), grid_key=scenario_path, loader=load_grid,
                      shape=grid.terrain.shape)
    assert not np.array_equal(other.rho_sum, ens.rho_sum)


def test_expected_risk_is_the_mean_over_the_draws(scenario_path: str) -> None:
    sc, grid, plan = setup(scenario_path, samples=6)
    ens = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=grid.terrain.shape)
    nominal = risk_field(grid.terrain, plan.radars, grid.altitude_m)
    fixed = risk_field(grid.terrain, [plan.radars[1]], grid.altitude_m)
    exp = ens.expected_risk(fixed, nominal)
    # independently: the mean of whole draws' fields, the certain radar in every one
    fields = []
    for d in range(6):
        drawn = plan.drawn(d, grid.terrain)
        fields.append(risk_field(grid.terrain, drawn, grid.altitude_m))
    mean = np.mean([f.rho.astype(np.float64) for f in fields], axis=0)
    np.testing.assert_allclose(exp.rho, mean, rtol=2e-6, atol=1e-12)
    assert not np.allclose(exp.rho, nominal.rho, rtol=1e-2)  # the draws moved something
    share_high = np.mean([f.high_risk for f in fields], axis=0)
    assert np.array_equal(exp.high_risk, fixed.high_risk | (share_high >= 0.5))
    share = ens.seen_share(nominal)
    seen_any = np.mean([np.any([f.visible(i) for i in range(2)], axis=0) for f in fields],
                       axis=0)
    np.testing.assert_allclose(share, seen_any, atol=1e-6)
    assert np.any((share > 0.0) & (share < 1.0))  # coverage some draws have, others not


def test_route_p_detect_over_draws_matches_each_draw(scenario_path: str) -> None:
    sc, grid, plan = setup(scenario_path, samples=8, sigma_p=120.0)
    ens = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=grid.terrain.shape)
    nominal = risk_field(grid.terrain, plan.radars, grid.altitude_m)
    sens = [Sensor(pfa=1e-6, scan_period_s=6.0), Sensor(pfa=1e-5, scan_period_s=4.0)]
    got = ens.route_p_detect(ROUTE, nominal, speed_mps=20.0, sensors=sens)
    for d in range(8):
        drawn = plan.drawn(d, grid.terrain)
        want = route_detection(ROUTE, risk_field(grid.terrain, drawn, grid.altitude_m),
                               speed_mps=20.0, sensors=sens).p_detect
        assert got[d] == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert np.ptp(got) > 0.0
    assert p95(got) == pytest.approx(linear_percentile(got, 95), rel=1e-12, abs=1e-15)


def test_p95_is_the_linear_order_statistic() -> None:
    # 0, 1, ..., 100: h = 100 * 0.95 = 95 exactly, the value 95
    assert p95(np.arange(101.0)) == pytest.approx(95.0, rel=1e-12)
    # 8 draws of 10 k (k = 0..7), shuffled: h = 7 * 0.95 = 6.65, so 60 + 0.65 * (70 - 60)
    assert p95([30.0, 70.0, 0.0, 50.0, 10.0, 60.0, 20.0, 40.0]) == pytest.approx(66.5, rel=1e-12)
    # one draw is its own p95; equal draws too
    assert p95([0.25]) == 0.25 and p95([0.5] * 7) == pytest.approx(0.5, rel=1e-12)
    # uniform on [0, 1]: 20001 evenly spaced draws have h = 19000, the value 0.95 exactly
    assert p95(np.linspace(0.0, 1.0, 20001)) == pytest.approx(0.95, rel=1e-12)


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60))
def test_p95_matches_the_order_statistic_by_hand(values: list[float]) -> None:
    assert p95(values) == pytest.approx(linear_percentile(values, 95), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("window", [None, 1.0, 2.0])
def test_tiny_sigmas_reproduce_the_nominal_figures(scenario_path: str,
                                                   window: float | None) -> None:
    sc, grid, plan = setup(scenario_path, sigma_p=1e-6, sigma_r=1e-6, samples=4,
                           certain_second=False, window=window)
    ens = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=grid.terrain.shape)
    nominal = risk_field(grid.terrain, plan.radars, grid.altitude_m)
    none = risk_field(grid.terrain, [], grid.altitude_m)
    np.testing.assert_allclose(ens.expected_risk(none, nominal).rho, nominal.rho, rtol=1e-5)
    p = ens.route_p_detect(ROUTE, nominal, speed_mps=20.0)
    want = route_detection(ROUTE, nominal, speed_mps=20.0).p_detect
    assert p == pytest.approx([want] * 4, rel=1e-6)


def test_windowed_draws_keep_the_nominal_far_field(scenario_path: str) -> None:
    sc, grid, plan = setup(scenario_path, samples=4, window=1.0, certain_second=False)
    t = grid.terrain
    wins = [plan.window(i, t) for i in range(2)]
    assert all(w != (0, 59, 0, 59) for w in wins)  # partial windows on this grid
    ens = run_draws(plan, grid_key=scenario_path, loader=load_grid, shape=t.shape)
    none = risk_field(t, [], grid.altitude_m)
    nominal = risk_field(t, plan.radars, grid.altitude_m)
    got = ens.expected_risk(none, nominal).rho
    # independently: per draw and radar, the drawn radar's whole-grid field in its window,
    # the nominal radar's field outside
    want = np.zeros(t.shape)
    for d in range(4):
        drawn = plan.drawn(d, t)
        for i, (r0, r1, c0, c1) in enumerate(wins):
            inside = np.zeros(t.shape, dtype=bool)
            inside[r0:r1 + 1, c0:c1 + 1] = True
            assert inside[t.cell_of(drawn[i].x_m, drawn[i].y_m)]
            moved = risk_field(t, [drawn[i]], grid.altitude_m).rho
            fixed = risk_field(t, [plan.radars[i]], grid.altitude_m).rho
            want += np.where(inside, moved, fixed)
    np.testing.assert_allclose(got, want / 4, rtol=2e-6, atol=1e-12)
    assert ens.records[0].visible_window(0).shape == (wins[0][1] - wins[0][0] + 1,
                                                      wins[0][3] - wins[0][2] + 1)


def test_bad_plans_are_refused(scenario_path: str) -> None:
    with pytest.raises(ValueError, match="position_sigma_m"):
        RadarUncertainty(position_sigma_m=-1.0)
    with pytest.raises(ValueError, match="detection_range_sigma_m"):
        RadarUncertainty(detection_range_sigma_m=math.nan)
    r = (Radar(x_m=0.0, y_m=0.0, range_m=1.0),)
    with pytest.raises(ValueError, match="samples"):
        DrawPlan(radars=r, uncertainties=(RadarUncertainty(),), samples=0)
    with pytest.raises(ValueError, match="uncertainties"):
        DrawPlan(radars=r, uncertainties=())


def test_local_grid_is_the_pipelines(scenario_path: str) -> None:
    sc = load_scenario(scenario_path)
    t = load_terrain(sc)
    g = load_grid(scenario_path)
    assert np.array_equal(g.terrain.elevation_m, t.elevation_m)
    assert np.array_equal(g.altitude_m, flight_altitude(sc, t))
    assert Path(scenario_path).exists()
