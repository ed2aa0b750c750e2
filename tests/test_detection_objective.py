"""The detection objective and the P_detect budget (issue 28; SPEC sections 2, 3 and 5)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import integrate

from stealthplan.detection import Sensor, route_detection
from stealthplan.errors import NoPathError
from stealthplan.geodesy import LocalFrame
from stealthplan.hazard import HazardModel, hazard_field, hazard_integral
from stealthplan.pipeline import plan_mission, prepare
from stealthplan.radar import Radar, risk_field
from stealthplan.scenario import load_scenario
from stealthplan.search import search
from stealthplan.search.budget import smallest_mu
from stealthplan.terrain import Terrain

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
CELL = 50.0
ALT = 300.0
PFA = 1e-6
V = 25.0
T = 10.0


def s0(pfa: float = PFA) -> float:
    return math.log(pfa) / math.log(0.5) - 1.0


def look_h(r: float, r_max: float, pfa: float = PFA) -> float:
    """-ln(1 - P_d) of one look at 3-D range r (SPEC section 3), plain floats."""
    return -math.log(1.0 - pfa ** (1.0 / (1.0 + s0(pfa) * (r_max / r) ** 4)))


# --- the hazard integral against the discrete looks ---------------------------------------

def test_straight_pass_hazard_matches_discrete_looks() -> None:
    """A straight pass at 6 km from a 4 km radar (no masking): the hazard integral equals the
    quadrature of the closed form, and the exact looks' -ln(1 - P) within 1 % at any scan
    phase (the looks are a Riemann sum of a smooth bump 10 looks wide)."""
    rows, cols = 200, 600
    terrain = Terrain(elevation_m=np.zeros((rows, cols)), cell_size_m=CELL,
                      frame=LocalFrame.centred(36.5, -84.4))
    radar = Radar(x_m=15_000.0, y_m=7_500.0, range_m=4_000.0, height_agl_m=10.0,
                  masking=False)
    risk = risk_field(terrain, [radar], np.full((rows, cols), ALT))
    model = HazardModel.of([Sensor(pfa=PFA, scan_period_s=T)], speed_mps=V)
    offset, dz = 6_000.0, ALT - 10.0
    y = radar.y_m - offset

    def closed(x: float) -> float:
        return look_h(math.sqrt(x * x + offset**2 + dz**2), radar.range_m) / (V * T)

    want, _ = integrate.quad(closed, -15_000.0, 15_000.0, epsabs=1e-12, limit=200)
    poly = np.array([[0.0, y], [30_000.0, y]])
    got = hazard_integral(poly, risk, model, step_m=5.0)
    assert got == pytest.approx(want, rel=1e-4)
    assert 0.1 < want < 5.0  # a pass that matters: P between 10 % and 99 %
    for phase_m in (0.0, 60.0, 125.0, 190.0):  # start the looks at other scan phases
        p = route_detection(np.array([[phase_m, y], [30_000.0, y]]), risk, speed_mps=V,
                            sensors=[Sensor(pfa=PFA, scan_period_s=T)]).per_radar[0]
        assert -math.log1p(-p) == pytest.approx(want, rel=0.01)


def test_hazard_field_is_zero_where_unseen_and_pfa_far_away() -> None:
    rows, cols = 40, 40
    elev = np.zeros((rows, cols))
    elev[:, 20] = 400.0  # a wall above the flight altitude masks the east half
    terrain = Terrain(elevation_m=elev, cell_size_m=CELL, frame=LocalFrame.centred(36.5, -84.4))
    risk = risk_field(terrain, [Radar(x_m=300.0, y_m=1000.0, range_m=500.0, height_agl_m=10.0)],
                      np.full((rows, cols), ALT))
    model = HazardModel.of([Sensor()], speed_mps=V)
    h = hazard_field(risk, model).astype(float)
    assert np.all(h[:, 25:] == 0.0)
    # the field is computed in blocks of rows, each reading its own bits: any block size
    # (rows of 37 cells straddle the bytes) gives the same field
    odd = Terrain(elevation_m=np.where(np.arange(37)[None, :] == 20, 400.0, np.zeros((40, 37))),
                  cell_size_m=CELL, frame=LocalFrame.centred(36.5, -84.4))
    r2 = risk_field(odd, [Radar(x_m=300.0, y_m=1000.0, range_m=500.0, height_agl_m=10.0)],
                    np.full((40, 37), ALT))
    whole = hazard_field(r2, model, rows_per_block=1000)
    assert np.array_equal(hazard_field(r2, model, rows_per_block=3), whole)
    assert np.all(whole[:, 22:] == 0.0) and np.all(whole[:, :19] > 0.0)
    # far but seen: noise alone crosses the threshold, pfa per look
    far = h[0, 0]
    assert far >= -math.log1p(-PFA) / (V * T) * 0.999


# --- the budget search, by itself ----------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(st.floats(1e-4, 1e11), st.floats(0.01, 0.9))
def test_smallest_mu_finds_the_threshold_of_a_monotone_step(k: float, budget: float) -> None:
    # P(mu) = 1 - exp(-k / (1 + mu)), strictly falling: the budget's mu is k/-ln(1-b) - 1
    def p(mu: float) -> float:
        return -math.expm1(-k / (1.0 + mu))

    exact = max(0.0, k / -math.log1p(-budget) - 1.0)
    assume(exact < 1e12)
    res = smallest_mu(p, budget)
    assert res.mu is not None and res.p_detect is not None and res.p_detect <= budget
    assert res.mu >= exact * (1 - 1e-9)
    assert res.mu <= max(exact * 1.01, 1e3 if exact < 1e3 else 0.0) or res.mu == 0.0


def test_smallest_mu_reports_the_best_when_none_meets() -> None:
    res = smallest_mu(lambda mu: 0.3 + 0.5 / (1.0 + mu), 0.05)
    assert res.mu is None and res.best_p_detect == pytest.approx(0.3, abs=1e-9)


# --- plans on flat terrain with closed forms -----------------------------------------------

def flat_scenario(tmp_path: Path, *, radar_xy: tuple[float, float], range_m: float,
                  extra: str = "", start=(1_000.0, 2_000.0), goal=(14_000.0, 2_000.0),
                  high_risk_ratio: float = 1.0) -> Path:
    np.savez(tmp_path / "flat.npz", elevation_m=np.zeros((80, 300)), cell_size_m=CELL)
    text = f"""name = "flat"
[terrain]
file = "flat.npz"
origin = {{ lat = 36.5, lon = -84.4 }}
[flight]
threshold_altitude_m = {ALT}
clearance_m = 30.0
speed_mps = {V}
max_bank_deg = 30.0
[start]
x_m = {start[0]}
y_m = {start[1]}
[goal]
x_m = {goal[0]}
y_m = {goal[1]}
[[radar]]
name = "site"
x_m = {radar_xy[0]}
y_m = {radar_xy[1]}
height_agl_m = 10.0
detection_range_m = {range_m}
masking = false
[search]
w = 0.5
node_risk_weight = 0.0
high_risk_ratio = {high_risk_ratio}
{extra}
[mission]
end = "loiter"
"""
    p = tmp_path / "flat.toml"
    p.write_text(text)
    return p


def test_budget_met_by_the_straight_line_keeps_it(tmp_path: Path) -> None:
    """A radar 1.5 km off a 13 km straight line (R_max 600 m): the straight line's looks give
    P well under 0.05 by hand, so the budget route is the straight line (mu 0)."""
    path = flat_scenario(tmp_path, radar_xy=(7_500.0, 3_500.0), range_m=600.0,
                         extra="p_detect_max = 0.05")
    by_hand = 0.0
    for k in range(int(13_000.0 / (V * T)) + 1):
        x = 1_000.0 + k * V * T
        by_hand += look_h(math.sqrt((x - 7_500.0) ** 2 + 1_500.0**2 + 290.0**2), 600.0)
    assert -math.expm1(-by_hand) < 0.05
    res = plan_mission(load_scenario(path))
    det = res.report.as_dict()["detection"]
    assert det["objective"] == "detection" and det["p_detect_max"] == 0.05
    assert det["mu"] == 0.0 and det["p_detect"] <= 0.05
    assert res.trajectory_report.length_m == pytest.approx(13_000.0, rel=0.01)
    assert det["per_radar"] == [{"name": "site", "p_detect": det["p_detect"]}]


def test_budget_that_forces_a_detour(tmp_path: Path) -> None:
    """The radar stands on the straight line (R_max 1 km): the straight line is seen almost
    surely; the budget route goes round, within budget, shorter than a wide berth."""
    path = flat_scenario(tmp_path, radar_xy=(7_500.0, 2_000.0), range_m=1_000.0,
                         extra="p_detect_max = 0.05", high_risk_ratio=1e9)
    straight = sum(look_h(math.hypot(1_000.0 + k * V * T - 7_500.0, 290.0), 1_000.0)
                   for k in range(53))
    assert -math.expm1(-straight) > 0.99
    res = plan_mission(load_scenario(path))
    det = res.report.as_dict()["detection"]
    assert det["p_detect"] <= 0.05 and det["mu"] > 0.0
    # a berth of 1.8 km keeps P_d per look below 2e-3; going round at that offset costs
    # at most 2 * (hypot(6.5, 1.8) - 6.5) km more than the straight line
    assert 13_000.0 < res.trajectory_report.length_m < 13_000.0 + 2 * (
        math.hypot(6_500.0, 1_800.0) - 6_500.0) + 500.0


def test_impossible_budget_is_exit_3_naming_the_radar(tmp_path: Path, run_cli) -> None:
    """The goal lies 600 m from a 1.2 km radar: every route's last look is within v T
    (250 m) of it, so P >= P_d(3-D range at 850 m) by hand, far above 0.05."""
    path = flat_scenario(tmp_path, radar_xy=(13_400.0, 2_000.0), range_m=1_200.0,
                         extra="p_detect_max = 0.05", high_risk_ratio=1e9)
    bound = -math.expm1(-look_h(math.hypot(850.0, 290.0), 1_200.0))
    assert bound > 0.5
    code, out, err = run_cli("plan", str(path), "--out", str(tmp_path / "out"), "-q")
    assert code == 3 and not (tmp_path / "out").exists()
    assert 'no route keeps P_detect <= 0.05: the best found is' in err
    assert 'radar "site"' in err and "N " in err and err.rstrip().endswith("W)")
    best = float(err.split("the best found is ")[1].split(" ")[0])
    assert best >= bound * 0.999
    with pytest.raises(NoPathError):
        plan_mission(load_scenario(path))


def test_objective_keys_are_checked(tmp_path: Path, run_cli) -> None:
    for extra, key in (('objective = "seen"', "search.objective"),
                       ("p_detect_max = 1.0", "search.p_detect_max"),
                       ('objective = "exposure"\np_detect_max = 0.1', "search.p_detect_max"),
                       ("mu = -1.0", "search.mu")):
        path = flat_scenario(tmp_path, radar_xy=(7_500.0, 3_500.0), range_m=600.0,
                             extra=extra)
        code, _, err = run_cli("plan", str(path), "--out", str(tmp_path / "o"), "-q")
        assert code == 2 and key in err and "Traceback" not in err


# --- the detection objective is never worse than the exposure objective ---------------------

@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(4_000.0, 11_000.0), st.floats(500.0, 3_500.0), st.floats(600.0, 1_400.0))
def test_detection_objective_no_worse_than_exposure(tmp_path: Path, x: float, y: float,
                                                    r_max: float) -> None:
    """Exact A* (w = 0.5, beta = 0) under L + mu H gives H_d <= H_e + (L_e - L_d) / mu, so
    with mu = 1e6 and routes of ~13 km the detection route's -ln(1 - P) exceeds the exposure
    route's by at most ~0.01 on the grid; the fairing and the looks' phase add a little."""
    assume(abs(y - 2_000.0) > 1.0)
    path = flat_scenario(tmp_path, radar_xy=(x, y), range_m=r_max, high_risk_ratio=1e9)
    exp = plan_mission(load_scenario(path)).report.as_dict()["detection"]
    text = path.read_text().replace("[search]\n", '[search]\nobjective = "detection"\n')
    path.write_text(text)
    det = plan_mission(load_scenario(path)).report.as_dict()["detection"]
    assert det["objective"] == "detection" and det["mu"] == 1.0e6
    assert -math.log1p(-det["p_detect"]) <= -math.log1p(-exp["p_detect"]) + 0.03


def test_aspect_aware_detection_search_prices_the_heading(tmp_path: Path) -> None:
    """With an RCS table the detection search runs the aspect-aware kernel with the hazard:
    an isotropic table (ratio 1) gives the uniform search's route and cost exactly."""
    from stealthplan.detection_plan import hazard_grid
    from stealthplan.rcs import RcsTable
    from stealthplan.search import aspect_field

    path = flat_scenario(tmp_path, radar_xy=(7_500.0, 2_600.0), range_m=1_000.0,
                         high_risk_ratio=1e9)
    world = prepare(load_scenario(path))
    hz = hazard_grid(world)
    def table(sigma_m2: float) -> RcsTable:
        return RcsTable(aspect_deg=np.array([0.0, 90.0, 180.0]), elevation_deg=np.zeros(0),
                        bank_deg=np.zeros(0), rcs_m2=np.full((3, 1, 1), sigma_m2),
                        nominal_m2=1.0)

    args = (world.passable, hz.h, world.terrain.cell_size_m, world.start_cell, world.goal_cell)
    plain = search(*args, w=0.5, risk_weight=1e5, node_risk_weight=0.0)
    aware = search(*args, w=0.5, risk_weight=1e5, node_risk_weight=0.0,
                   aspect=aspect_field(world.risk, table(1.0), hazard=hz.model))
    assert np.array_equal(plain.cells, aware.cells)
    assert aware.path_cost == pytest.approx(plain.path_cost, rel=1e-5)
    # four times the RCS: each look's SNR x4, the hazard and the cost of the route higher
    big = search(*args, w=0.5, risk_weight=1e5, node_risk_weight=0.0,
                 aspect=aspect_field(world.risk, table(4.0), hazard=hz.model))
    assert big.path_cost > plain.path_cost * 1.0001


# --- the shipped missions ------------------------------------------------------------------

def _independent_p_detect(out: Path, scenario: Path) -> float:
    """P_detect of the exported waypoints, computed here from SPEC section 3 alone: the
    .waypoints file read by pymavlink's loader, positions to the local frame by pyproj's
    azimuthal equidistant projection at the grid's frame, looks every T from the first
    NAV_WAYPOINT, 3-D ranges, Swerling I; the line of sight from the saved fields' V_i."""
    import tomllib

    from pymavlink import mavutil, mavwp

    from stealthplan.terrain import load_terrain_file

    sc = tomllib.loads(scenario.read_text())
    loader = mavwp.MAVWPLoader()
    loader.load(str(out / "mission.waypoints"))
    pts = [(w.x, w.y) for w in (loader.wp(i) for i in range(loader.count()))
           if w.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT]
    terrain = load_terrain_file(str(scenario.parent / sc["terrain"]["file"]))
    frame = terrain.frame
    xy = np.array([frame.point_from_wgs84(lat, lon) for lat, lon in pts])
    with np.load(out / "fields.npz") as f:
        visible = f["visible"]
        elev = f["elevation_m"]
    rows, cols = elev.shape
    cell = terrain.cell_size_m
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    v, period = sc["flight"]["speed_mps"], 10.0
    n = int(math.floor(cum[-1] / v / period + 1e-9)) + 1
    s = np.arange(n) * period * v
    lx, ly = np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1])
    alt = sc["flight"]["threshold_altitude_m"]
    log_miss = 0.0
    for i, r in enumerate(sc["radar"]):
        rx, ry = frame.point_from_wgs84(r["lat"], r["lon"])
        rr = min(max(int(rows - ry / cell), 0), rows - 1)
        rc = min(max(int(rx / cell), 0), cols - 1)
        ant = elev[rr, rc] + r["height_agl_m"]
        row = np.clip((rows - ly / cell).astype(int), 0, rows - 1)
        col = np.clip((lx / cell).astype(int), 0, cols - 1)
        seen = visible[i, row, col].astype(bool)
        rng2 = np.maximum((lx - rx) ** 2 + (ly - ry) ** 2 + (alt - ant) ** 2, 1.0)
        snr = s0() * (r["detection_range_m"] ** 2 / rng2) ** 2
        pd = np.where(seen, PFA ** (1.0 / (1.0 + snr)), 0.0)
        log_miss += float(np.sum(np.log1p(-pd)))
    return float(-math.expm1(log_miss))


def test_unseen_mission_is_within_its_budget(tmp_path: Path, run_cli) -> None:
    out = tmp_path / "unseen"
    code, _, err = run_cli("plan", str(MISSIONS / "unseen.toml"), "--out", str(out), "-q",
                           "--save-fields")
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    det = report["detection"]
    assert det["p_detect_max"] == 0.05 and det["p_detect"] <= 0.05
    indep = _independent_p_detect(out, MISSIONS / "unseen.toml")
    assert indep == pytest.approx(det["p_detect"], rel=0.02, abs=1e-4)
    assert indep <= 0.05 * 1.02


def test_demo_budget_mission_is_refused_with_its_radar(tmp_path: Path, run_cli) -> None:
    code, _, err = run_cli("plan", str(MISSIONS / "demo_budget.toml"), "--out",
                           str(tmp_path / "o"), "-q")
    assert code == 3 and 'radar "east valley"' in err and "no route keeps" in err


def test_tradeoff_json_rows_and_the_exposure_route(tmp_path: Path, run_cli) -> None:
    path = flat_scenario(tmp_path, radar_xy=(7_500.0, 2_000.0), range_m=1_000.0,
                         high_risk_ratio=1e9)
    code, out, err = run_cli("tradeoff", str(path), "--mu", "0,1e4,1e7", "--format", "json",
                             "-q")
    assert code == 0, err
    rows = json.loads(out)
    assert [r["mu"] for r in rows] == [0.0, 1e4, 1e7, None]
    assert [r["objective"] for r in rows] == ["detection"] * 3 + ["exposure"]
    for r in rows:
        assert {"mu", "length_m", "p_detect", "exposure_m"} <= set(r)
    det = rows[:3]
    # the straight line first (through the radar), then safer and longer routes
    assert det[0]["length_m"] == pytest.approx(13_000.0, rel=0.01) and det[0]["p_detect"] > 0.99
    assert det[-1]["p_detect"] < det[0]["p_detect"] and det[-1]["length_m"] > det[0]["length_m"]
    assert det[-1]["marginal_m_per_pp"] is not None and det[-1]["marginal_m_per_pp"] > 0


def test_robust_mean_budget_binds_the_95th_percentile(write_scenario) -> None:
    """robust = "mean": the budget applies to p_detect_p95 over the draws (SPEC section 2).
    A radar (unmasked, uncertain) on the start-goal diagonal; the budget route's p95,
    recomputed from its draws, is within the budget, and is what binds: the nominal P_detect
    is far below it, so a nominal budget would have allowed a shorter route."""
    from conftest import BASE_SCENARIO, RADARS

    radars = RADARS.replace("x_m = 900.0\ny_m = 2100.0", "x_m = 1500.0\ny_m = 1500.0").replace(
        "detection_range_m = 500.0", "detection_range_m = 500.0\nposition_sigma_m = 150.0\n"
        "detection_range_sigma_m = 60.0").replace("height_agl_m = 15.0",
                                                  "height_agl_m = 15.0\nmasking = false")
    text = (BASE_SCENARIO + radars + '\n[search]\nrobust = "mean"\nsamples = 8\nseed = 4\n'
            "w = 0.5\nnode_risk_weight = 0.0\nhigh_risk_ratio = 1e6\np_detect_max = 0.05\n")
    res = plan_mission(load_scenario(write_scenario(text)))
    d = res.report.as_dict()["detection"]
    assert res.p_detect_draws is not None and d["p_detect_max"] == 0.05
    p95 = float(np.percentile(res.p_detect_draws, 95))
    assert d["uncertain"]["p_detect_p95"] == p95 and p95 <= 0.05
    assert d["p_detect"] < 0.2 * p95  # the nominal figure is not what bound the route
    nominal = plan_mission(load_scenario(write_scenario(
        text.replace('robust = "mean"', 'robust = "nominal"'))))
    assert nominal.trajectory_report.length_m < res.trajectory_report.length_m
