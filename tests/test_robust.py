"""Uncertain radars end to end (SPEC sections 2, 3, 5): scenario keys, the detection block of
report.json, robust = "mean", and the CLI's errors."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import BASE_SCENARIO, RADARS, free_port
from harness.scenarios import UNCERTAIN
from harness.stats import linear_percentile, mean
from stealthplan.detection import route_detection
from stealthplan.pipeline import plan_mission, sensors_of
from stealthplan.scenario import load_scenario
from stealthplan.uncertainty import ExpectedRiskField


def _search(robust: str = "nominal", samples: int = 8, seed: int = 4) -> str:
    return f'\n[search]\nrobust = "{robust}"\nsamples = {samples}\nseed = {seed}\n'


@pytest.mark.parametrize(("where", "line", "key", "why"), [
    ("radar", "position_sigma_m = -1.0", "radar[0].position_sigma_m", "must be >= 0"),
    ("radar", "detection_range_sigma_m = -5", "radar[0].detection_range_sigma_m",
     "must be >= 0"),
    ("radar", "pfa = 1.0", "radar[0].pfa", "must be < 1"),
    ("radar", "pfa = 0.0", "radar[0].pfa", "must be > 0"),
    ("radar", "scan_period_s = 0", "radar[0].scan_period_s", "must be > 0"),
    ("radar", "scan_period_s = -2.5", "radar[0].scan_period_s", "must be > 0"),
    ("search", "samples = 0", "search.samples", "must be >= 1"),
    ("search", "samples = 100000", "search.samples", "must be <= 65535"),
    ("search", 'robust = "max"', "search.robust", "must be one of"),
    ("search", "seed = -1", "search.seed", "must be >= 0"),
    ("search", "samples = 2.5", "search.samples", "must be an integer"),
])
def test_bad_uncertainty_keys_exit_2_naming_the_key(write_scenario, run_cli, tmp_path: Path,
                                                    where: str, line: str, key: str,
                                                    why: str) -> None:
    if where == "radar":
        text = BASE_SCENARIO + RADARS.replace('name = "west"', f'name = "west"\n{line}', 1)
    else:
        text = BASE_SCENARIO + RADARS + f"\n[search]\n{line}\n"
    sc = write_scenario(text)
    code, out, err = run_cli("plan", sc, "--out", tmp_path / "out")
    assert code == 2
    assert err.strip().splitlines() == [err.strip()]  # one line, no traceback
    assert err.startswith(f"stealthplan: error: {sc}: {key}: {why}")
    assert not (tmp_path / "out").exists()


def test_samples_too_many_for_the_memory_exit_2(write_scenario, run_cli, tmp_path: Path) -> None:
    sc = write_scenario(BASE_SCENARIO + UNCERTAIN + _search(samples=60000))
    code, _, err = run_cli("plan", sc, "--out", tmp_path / "out", "--max-memory", "3M")
    assert code == 2
    assert f"{sc}: search.samples: 60000 draws" in err and "over the limit" in err
    assert not (tmp_path / "out").exists()


def test_report_detection_block_with_uncertain_radars(write_scenario) -> None:
    sc = load_scenario(write_scenario(BASE_SCENARIO + UNCERTAIN + _search(samples=10)))
    r = plan_mission(sc)
    d = json.loads(r.report.to_json())["detection"]
    assert r.detection is not None and r.p_detect_draws is not None
    assert r.nominal_world is not None and r.ensemble is not None
    assert list(d) == ["p_detect", "per_radar", "objective", "p_detect_max", "mu", "uncertain"]
    # the report's figures are the route's: its NAV_WAYPOINT polyline at speed_mps
    poly = r.waypoints_xy_m[1:]
    again = route_detection(poly, r.nominal_world.risk, speed_mps=sc.flight.speed_mps,
                            sensors=sensors_of(sc))
    per = [e["p_detect"] for e in d["per_radar"]]
    assert d["p_detect"] == again.p_detect and per == list(again.per_radar)
    assert d["p_detect"] == pytest.approx(1 - np.prod([1 - p for p in per]), rel=1e-12)
    u = d["uncertain"]
    assert u["samples"] == 10 == len(r.p_detect_draws)
    # SPEC section 3's figures, by hand from the draws: the mean, and the linear order
    # statistic at h = (10 - 1) * 0.95 = 8.55 (the 9th value plus 0.55 of the step to the 10th)
    assert u["p_detect_mean"] == pytest.approx(mean(r.p_detect_draws), rel=1e-12)
    x = sorted(r.p_detect_draws)
    assert u["p_detect_p95"] == pytest.approx(x[8] + 0.55 * (x[9] - x[8]), rel=1e-12)
    assert u["p_detect_p95"] == pytest.approx(linear_percentile(x, 95), rel=1e-12)
    assert min(r.p_detect_draws) <= u["p_detect_p95"] <= max(r.p_detect_draws)
    assert np.ptp(r.p_detect_draws) > 0.0  # the draws moved the radars
    assert r.world is r.nominal_world  # robust = "nominal" plans on the radars as given
    assert "uncertainty" in r.report.timings_s


def test_robust_mean_plans_on_the_expected_risk_of_the_same_draws(write_scenario) -> None:
    nominal = plan_mission(load_scenario(write_scenario(
        BASE_SCENARIO + UNCERTAIN + _search(samples=8), name="n.toml")))
    robust = plan_mission(load_scenario(write_scenario(
        BASE_SCENARIO + UNCERTAIN + _search("mean", samples=8), name="r.toml")))
    assert isinstance(robust.world.risk, ExpectedRiskField)
    assert robust.nominal_world is not None and robust.world is not robust.nominal_world
    assert nominal.ensemble is not None and robust.ensemble is not None
    # the same seed: the same draws, whichever route is then flown through them
    assert robust.ensemble.rho_sum.tobytes() == nominal.ensemble.rho_sum.tobytes()
    exp = robust.world.risk
    assert not np.array_equal(exp.rho, robust.nominal_world.risk.rho)
    d = robust.report.as_dict()["detection"]["uncertain"]
    assert d["robust"] == "mean" and d["samples"] == 8
    assert robust.report.search.w == nominal.report.search.w


def test_certain_radars_report_no_uncertain_block(write_scenario, run_cli,
                                                  tmp_path: Path) -> None:
    sc = write_scenario(BASE_SCENARIO + RADARS)
    code, _, err = run_cli("plan", sc, "--out", tmp_path / "out")
    assert code == 0
    d = json.loads((tmp_path / "out" / "report.json").read_text())["detection"]
    assert list(d)[:2] == ["p_detect", "per_radar"] and 0.0 < d["p_detect"] < 1.0
    assert f"P_detect {d['p_detect']:.3g}" in err  # the summary line
    assert "draws" not in err


def test_unreachable_scheduler_exit_4_naming_it(write_scenario, run_cli,
                                                tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{free_port(__import__('socket').SOCK_STREAM)}"
    sc = write_scenario(BASE_SCENARIO + UNCERTAIN + _search())
    for cmd in (["plan", sc, "--out", tmp_path / "out"], ["sweep", sc, "--w", "0.5"]):
        t0 = time.monotonic()
        code, out, err = run_cli(*cmd, "--scheduler", address, "--scheduler-timeout", "2")
        assert time.monotonic() - t0 < 30.0
        assert code == 4
        assert err.strip().splitlines() == [err.strip()]
        assert address in err and "Dask scheduler" in err
    assert not (tmp_path / "out").exists()


def test_plot_shades_uncertain_coverage_and_profiles_p_detect(write_scenario,
                                                             tmp_path: Path) -> None:
    from PIL import Image

    from stealthplan.plot import plot_plan

    r = plan_mission(load_scenario(write_scenario(BASE_SCENARIO + UNCERTAIN + _search())))
    assert r.ensemble is not None and r.nominal_world is not None
    share = r.ensemble.seen_share(r.nominal_world.risk)
    assert np.any((share > 0) & (share < 1))
    spline = r.trajectory.sample(10.0)
    kw = dict(world=r.world, grid_xy_m=r.grid_path.xy_m, spline_xy_m=spline,
              waypoints_xy_m=r.waypoints_xy_m[1:])
    plot_plan(tmp_path / "a.png", **kw)
    plot_plan(tmp_path / "b.png", **kw, detection=r.detection, seen_share=share)
    a = np.asarray(Image.open(tmp_path / "a.png").convert("RGB"), dtype=int)
    b = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"), dtype=int)
    assert a.shape == b.shape
    changed = np.any(a != b, axis=2)
    top, bottom = changed[: a.shape[0] * 2 // 3], changed[a.shape[0] * 3 // 4:]
    assert top.mean() > 0.01  # the map's shading
    assert bottom.any()  # the profile's P_detect curve
    # shaded pixels lean purple: more blue than green where they changed on the map
    diff = b[: a.shape[0] * 2 // 3][top] - a[: a.shape[0] * 2 // 3][top]
    assert np.mean(diff[:, 2] - diff[:, 1]) > 0
