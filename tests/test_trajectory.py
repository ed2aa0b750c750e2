"""Trajectory (paper section 5.2): B-spline maths against scipy, exposure against closed form,
and flyability of planned trajectories checked independently (scipy's BSpline, own cell test)."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.integrate import simpson
from scipy.interpolate import BSpline
from scipy.ndimage import distance_transform_edt

from harness.worlds import FRAME, corners, flat, grid_path, independent_check, scenario
from stealthplan.envelope import FlightEnvelope
from stealthplan.errors import NoPathError
from stealthplan.pipeline import run_method
from stealthplan.radar import Radar, risk_field
from stealthplan.rcs import read_rcs_csv
from stealthplan.scenario import FlightSpec
from stealthplan.terrain import Terrain
from stealthplan.trajectory import (
    BLENDING,
    Trajectory,
    all_in_blocks,
    check_flyable,
    clamped_knots,
    clear_blocks,
    edge_risk_cost,
    exposure,
    exposure_rcs,
    middle_knots,
    plan_trajectory,
    segment_clear,
    segment_clear_fast,
    shortcut_path,
)
from stealthplan.trajectory import objective as objective_mod
from stealthplan.trajectory.clearance import _edt, clearance_field
from stealthplan.trajectory.fair import UnflyableCurve
from stealthplan.trajectory.fairing import _design_matrices, _fault_windows, _points_along
from stealthplan.trajectory.fields import Grid, Grids
from stealthplan.trajectory.objective import FairingObjective
from stealthplan.vehicle import FlightParams

RCS = Path(__file__).parent / "data" / "rcs"


# ---------------------------------------------------------------------------------------------
# B-spline maths


def test_knot_vector_is_eq12() -> None:
    k = clamped_knots(7)  # n = 4 interpolation parameters u_hat = 0..4
    assert k.tolist() == [0, 0, 0, 0, 1, 2, 3, 4, 4, 4, 4]
    assert len(k) == 7 + 4  # n_knot = m + 4 with m + 1 = 7 control points
    with pytest.raises(ValueError):
        clamped_knots(3)


ctrl_strategy = st.integers(4, 14).flatmap(
    lambda n: st.lists(st.tuples(st.floats(-5e3, 5e3), st.floats(-5e3, 5e3)),
                       min_size=n, max_size=n))


@settings(max_examples=40, deadline=None)
@given(pts=ctrl_strategy, seed=st.integers(0, 2**31))
def test_evaluation_matches_scipy_bspline(pts: list[tuple[float, float]], seed: int) -> None:
    ctrl = np.array(pts)
    traj = Trajectory.from_control_points(ctrl)
    spl = BSpline(traj.knots, ctrl, 3)
    u = np.concatenate([np.random.default_rng(seed).uniform(traj.u_min, traj.u_max, 50),
                        np.unique(traj.knots)])
    assert np.allclose(traj.evaluate(u), spl(u), rtol=0, atol=1e-9)
    assert np.allclose(traj.derivative(u, 1), spl.derivative(1)(u), rtol=0, atol=1e-9)
    assert np.allclose(traj.derivative(u, 2), spl.derivative(2)(u), rtol=0, atol=1e-9)
    # Clamped ends: start and goal exact.
    assert np.array_equal(traj.evaluate([traj.u_min])[0], ctrl[0])
    assert np.allclose(traj.evaluate([traj.u_max])[0], ctrl[-1], rtol=0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(pts=ctrl_strategy, seed=st.integers(0, 2**31))
@example(pts=[(0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 3006.0)], seed=375351)
def test_non_uniform_knots_match_scipy(pts: list[tuple[float, float]], seed: int) -> None:
    """The general Cox-de Boor path (non-uniform spans, no Listing 2 shortcut)."""
    ctrl = np.array(pts)
    rng = np.random.default_rng(seed)
    inner = np.sort(rng.uniform(0.0, 10.0, ctrl.shape[0] - 4))
    knots = np.concatenate([[0.0] * 4, inner, [10.0] * 4])
    if np.any(np.diff(np.unique(knots)) < 1e-3):
        return
    traj = Trajectory(ctrl, knots)
    spl = BSpline(knots, ctrl, 3)
    u = rng.uniform(0.0, 10.0, 60)
    assert np.allclose(traj.evaluate(u), spl(u), rtol=0, atol=1e-9)
    # a short end span makes the second derivative huge (6.7e7 for a span of 0.013): the
    # tolerance is a few hundred float64 ulps of its largest value
    want = spl.derivative(2)(u)
    tol = 1e-8 + 1e-13 * float(np.max(np.abs(want)))
    assert np.allclose(traj.derivative(u, 2), want, rtol=0, atol=tol)


def test_listing2_blending_matrix_is_uniform_bspline() -> None:
    rng = np.random.default_rng(1)
    p = rng.uniform(-100, 100, (4, 2))
    spl = BSpline(np.arange(-3.0, 5.0), p, 3)  # uniform knots; span [0, 1] uses all four
    t = np.linspace(0, 1, 11)
    # one uniform span: the evaluation takes Listing 2's matrix form (BLENDING)
    traj = Trajectory(p, np.arange(-3.0, 5.0))
    assert traj._uniform[3]
    got = traj.evaluate(t)
    assert np.allclose(got, spl(t), rtol=0, atol=1e-9)
    got1 = traj.derivative(t, 1)
    assert np.allclose(got1, spl.derivative(1)(t), rtol=0, atol=1e-9)
    assert np.allclose(BLENDING.sum(axis=1)[-1], 1.0)  # partition of unity at t = 0


def jumps_at(traj: Trajectory, k: float, eps: float = 1e-7) -> list[float]:
    """|f(k + eps) - f(k - eps)| for the curve and its first two derivatives."""
    out = []
    for order in (0, 1, 2):
        f = traj.evaluate if order == 0 else (lambda u, o=order: traj.derivative(u, o))
        out.append(float(np.max(np.abs(f([k + eps]) - f([k - eps])))))
    return out


@settings(max_examples=20, deadline=None)
@given(pts=ctrl_strategy)
def test_c2_continuity_at_knots(pts: list[tuple[float, float]]) -> None:
    ctrl = np.array(pts)
    traj = Trajectory.from_control_points(ctrl)
    scale = max(1.0, float(np.abs(ctrl).max()))
    # Continuous functions move by O(eps * |next derivative|) ~ 1e-7 * 100 * scale at most;
    # a jump would be O(scale).
    for k in np.unique(traj.knots)[1:-1]:
        assert max(jumps_at(traj, float(k))) <= 1e-4 * scale, k


def test_c2_check_detects_a_double_knot() -> None:
    """Negative control: a double interior knot makes the spline only C1 there."""
    ctrl = np.array([[0, 0], [100, 50], [200, -80], [300, 120], [400, 0], [500, 10.0]])
    traj = Trajectory(ctrl, np.array([0, 0, 0, 0, 1, 1, 2, 2, 2, 2.0]))
    j0, j1, j2 = jumps_at(traj, 1.0)
    assert j0 < 1e-3 and j1 < 1e-3 and j2 > 1.0


def test_sample_spacing_and_length() -> None:
    ctrl = np.array([[0, 0], [100, 0], [200, 0], [300, 0], [400, 0.0]])
    traj = Trajectory.from_control_points(ctrl)
    pts = traj.sample(7.0)
    assert np.max(np.hypot(*np.diff(pts, axis=0).T)) <= 7.0 + 1e-9
    assert traj.length_m == pytest.approx(400.0, rel=1e-12)
    circle = np.column_stack([np.cos(np.linspace(0, np.pi, 40)), np.sin(np.linspace(0, np.pi, 40))])
    c = Trajectory.from_control_points(500.0 * circle)
    u = np.linspace(c.u_min + 5, c.u_max - 5, 50)
    assert np.allclose(np.abs(c.curvature(u)), 1 / 500.0, rtol=2e-3)  # ~ a circle of 500 m
    assert np.all(c.curvature(u) > 0)  # counter-clockwise = left turn = positive


def test_flight_envelope() -> None:
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=500.0,
                         clearance_m=30.0)
    assert lim.min_turn_radius_m == pytest.approx(625.0 / (9.80665 * math.tan(math.pi / 6)))
    with pytest.raises(ValueError):
        FlightEnvelope(speed_mps=25.0, max_bank_deg=90.0, threshold_altitude_m=1.0, clearance_m=0.0)
    # one envelope: the scenario's [flight] and the simulated vehicle extend it
    spec = FlightSpec(threshold_altitude_m=500.0, speed_mps=25.0, max_bank_deg=30.0)
    sim = FlightParams(speed_mps=25.0, max_bank_deg=30.0, dt_s=0.1)
    assert isinstance(spec, FlightEnvelope) and isinstance(sim, FlightEnvelope)
    assert spec.min_turn_radius_m == sim.min_turn_radius_m == lim.min_turn_radius_m
    assert sim.turn_radius_m(50.0) == pytest.approx(4.0 * lim.min_turn_radius_m)
    assert sim.max_lateral_accel_mps2 == pytest.approx(9.80665 / math.sqrt(3.0))
    with pytest.raises(ValueError):
        FlightParams(max_bank_deg=0.0)
    with pytest.raises(TypeError):
        FlightSpec()  # type: ignore[call-arg]  # a scenario must give its threshold


# ---------------------------------------------------------------------------------------------
# exposure, eq. 9


def closed_form(r: Radar, ant_z: float, fly_z: float, a: np.ndarray, b: np.ndarray) -> float:
    """alpha R^4 * integral ds / (h^2 + s^2)^2 along the segment a-b."""
    d = (b - a) / np.hypot(*(b - a))
    rel = np.array([r.x_m, r.y_m]) - a
    s0 = -float(rel @ d)
    s1 = s0 + float(np.hypot(*(b - a)))
    perp = float(rel[0] * d[1] - rel[1] * d[0])
    h2 = perp**2 + (fly_z - ant_z) ** 2
    h = math.sqrt(h2)

    def f(s: float) -> float:
        return s / (2 * h2 * (h2 + s * s)) + math.atan(s / h) / (2 * h2 * h)

    return r.weight * r.range_m**4 * (f(s1) - f(s0))


@pytest.mark.parametrize("perp_m", [150.0, 600.0, 2500.0])
def test_exposure_closed_form_single_radar(perp_m: float) -> None:
    t = flat(100, 40.0)
    radar = Radar(x_m=2000.0, y_m=1000.0 + perp_m, range_m=1500.0, height_agl_m=20.0,
                  weight=0.7, masking=False)
    fly_z = 250.0
    risk = risk_field(t, [radar], np.full(t.shape, fly_z))
    a, b = np.array([100.0, 1000.0]), np.array([3900.0, 1000.0])
    want = closed_form(radar, 120.0, fly_z, a, b)
    assert exposure(np.array([a, b]), risk, step_m=2.0) == pytest.approx(want, rel=1e-6)
    # The same line as a spline (collinear, evenly spaced control points).
    traj = Trajectory.from_control_points(np.linspace(a, b, 30))
    assert exposure(traj, risk, step_m=2.0) == pytest.approx(want, rel=1e-6)
    # A polyline split in two pieces integrates the same.
    mid = np.array([1234.5, 1000.0])
    assert exposure(np.array([a, mid, b]), risk, step_m=2.0) == pytest.approx(want, rel=1e-6)


def test_exposure_rcs_scaling_and_aspect() -> None:
    t = flat(80, 50.0)
    radar = Radar(x_m=3500.0, y_m=2000.0, range_m=2000.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 300.0))
    towards = Trajectory.from_control_points(np.linspace([500.0, 2000.0], [3000.0, 2000.0], 20))
    away = Trajectory.from_control_points(np.linspace([3000.0, 2000.0], [500.0, 2000.0], 20))
    base = exposure(towards, risk)
    assert exposure(away, risk) == pytest.approx(base, rel=1e-9)
    table = read_rcs_csv(RCS / "aspect.csv", nominal_m2=0.05)  # nose-on = nominal
    # Flying straight at the radar it sees the nose (aspect 0): ratio 1.
    assert exposure_rcs(towards, risk, table, speed_mps=25.0) == pytest.approx(base, rel=1e-6)
    # Flying away it sees the tail (aspect 180): 0.08 / 0.05.
    got = exposure_rcs(away, risk, table, speed_mps=25.0)
    assert got == pytest.approx(base * 0.08 / 0.05, rel=1e-6)


def test_exposure_rcs_bank_follows_curvature() -> None:
    t = flat(80, 50.0)
    radar = Radar(x_m=2000.0, y_m=2000.0, range_m=1500.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 300.0))
    ang = np.linspace(0, 1.5 * np.pi, 60)
    # Counter-clockwise circle of 800 m around the radar: the radar is always 90 deg left.
    ccw = Trajectory.from_control_points(2000.0 + 800.0 * np.column_stack([np.cos(ang),
                                                                           np.sin(ang)]))
    table = read_rcs_csv(RCS / "aspect_bank.csv", nominal_m2=1.0)
    u = np.linspace(ccw.u_min + 3, ccw.u_max - 3, 20)
    # Left turn: bank = atan(-v^2 kappa / g) < 0; mirrored -> sigma(-90, +bank).
    mu = np.degrees(np.arctan(25.0**2 * ccw.curvature(u) / 9.80665))
    assert np.all(mu > 0)
    got = exposure_rcs(ccw, risk, table, speed_mps=25.0)
    plain = exposure(ccw, risk)
    lo, hi = float(table.sigma(-90.0, 0.0)), float(table.sigma(-90.0, 30.0))
    # Radar at aspect +90 (theta - phi + pi = +90 deg on a left circle), bank negative ->
    # sigma(90, -mu) = sigma(-90, mu), between the bank-0 and bank-30 values.
    assert lo * plain * 0.99 < got < hi * plain * 1.01


# ---------------------------------------------------------------------------------------------
# edges and middle knots


def test_shortcut_keeps_passable_and_lowers_cost() -> None:
    t, risk, passable, lim = scenario(4, 70, 40.0, 2, False)
    se = corners(passable)
    assert se is not None
    xy = grid_path(passable, risk.rho.astype(float), 40.0, *se)
    if xy is None:
        pytest.fail("test scenario has no grid path; pick another seed")
    edges = shortcut_path(xy, risk=risk, passable=passable, risk_weight=50.0)
    assert len(edges) < len(xy)
    assert np.array_equal(edges[0], xy[0]) and np.array_equal(edges[-1], xy[-1])
    assert all(any(np.array_equal(e, p) for p in xy) for e in edges)  # vertices of the grid path
    assert check_flyable(edges, terrain=t, risk=risk, passable=passable, limits=lim,
                         step_m=1.0, check_turn=False) == []


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([0.0, 0.001, 0.01, 0.05]),
       margin=st.sampled_from([0.0, 10.0, 45.0, 200.0]), cell=st.sampled_from([1.0, 30.0]))
def test_block_skipping_segment_test_is_the_plain_one(
    seed: int, density: float, margin: float, cell: float
) -> None:
    """Skipping the probes inside passable blocks never changes the answer (segments in any
    direction, across block edges, off the grid, with a lateral margin)."""
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(20, 90)), int(rng.integers(20, 90))
    passable = rng.random((rows, cols)) >= density
    wall = bool(rng.random() < 0.5)
    if wall:  # a row of impassable cells across the grid
        passable[int(rng.integers(rows)), :] = False
    safe, b = clear_blocks(passable, cell, margin)
    assert b * cell > max(margin, cell / 16.0)
    ends = rng.uniform(-0.1, 1.1, size=(60, 4)) * np.array([cols, rows, cols, rows]) * cell
    for x0, y0, x1, y1 in ends:
        want = segment_clear(passable, x0, y0, x1, y1, cell, margin)
        got = segment_clear_fast(passable, safe, b, x0, y0, x1, y1, cell, margin)
        assert got == want, (x0, y0, x1, y1)
    if density == 0.0 and margin == 0.0 and not wall:
        # an open grid: its inner blocks are all usable
        assert safe.any() or min(rows, cols) < 3 * b


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n_fields=st.integers(1, 5))
def test_packed_fields_evaluate_as_each_field(seed: int, n_fields: int) -> None:
    """The fairing's packed clearance fields give bitwise what each field gives its rows,
    a field shared by several runs included."""
    rng = np.random.default_rng(seed)
    grids = [Grid(rng.normal(size=(int(rng.integers(2, 30)), int(rng.integers(2, 30)))),
                   float(rng.uniform(0.5, 40)), float(rng.uniform(-100, 100)),
                   float(rng.uniform(0, 900))) for _ in range(n_fields)]
    cuts = np.sort(rng.integers(0, 400, size=2 * n_fields))
    runs = [(int(cuts[2 * i]), int(cuts[2 * i + 1]), grids[i % len(grids)])
            for i in range(n_fields)] + [(int(cuts[-1]), 400, grids[0])]
    x = rng.uniform(-300, 1300, 400)
    y = rng.uniform(-300, 1300, 400)
    val, dx, dy = Grids(runs)(x, y)
    for r0, r1, g in runs:
        want = g(x[r0:r1], y[r0:r1])
        for got, ref in zip((val, dx, dy), want, strict=True):
            assert np.array_equal(got[r0:r1], ref)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_fairing_gradient_is_the_objective_s_and_threads_change_nothing(seed: int) -> None:
    """The fairing objective's gradient agrees with central differences (risk, turn, speed,
    clearance and fairness terms all active), and its parallel passes give bitwise what the
    serial ones give."""
    rng = np.random.default_rng(seed)
    n = 40
    ctrl = np.column_stack([np.linspace(0.0, 3000.0, n),
                            250.0 * np.sin(np.linspace(0.0, 7.0, n))])
    ctrl += rng.normal(size=ctrl.shape) * 5.0
    b0, b1, b2, du = _design_matrices(clamped_knots(n), n, 8)
    rows = b0.shape[0]
    rho = Grid(rng.random((20, 80)) * 0.02, 50.0, -500.0, 500.0)
    near = Grid(rng.normal(size=(20, 80)) * 30 + 45, 50.0, -500.0, 500.0)
    far = Grid(rng.normal(size=(25, 90)) * 30 + 45, 40.0, -400.0, 600.0)
    sdf = Grids([(0, rows // 2, near), (rows // 2, rows, far)])
    free = np.arange(1, n - 1)
    obj = FairingObjective(b0, b1, b2, du, ctrl.copy(), free, sdf, rho, kappa_t=1.0 / 150.0,
                           margin_m=40.0, spacing_m=75.0, risk_weight=50.0,
                           length_ref_m=3000.0, per_span=8, w_con=10.0)
    z = ctrl[free].ravel()
    saved = objective_mod.PARALLEL_ROWS
    try:
        objective_mod.PARALLEL_ROWS = 10**9
        f, g = obj(z)
        objective_mod.PARALLEL_ROWS = 0
        fp, gp = obj(z)
    finally:
        objective_mod.PARALLEL_ROWS = saved
    assert fp == f and np.array_equal(gp, g)
    eps = 1e-4
    for k in rng.choice(z.size, 12, replace=False):
        zp, zm = z.copy(), z.copy()
        zp[k] += eps
        zm[k] -= eps
        fd = (obj(zp)[0] - obj(zm)[0]) / (2.0 * eps)
        assert fd == pytest.approx(g[k], rel=1e-3, abs=1e-7), k


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), margin=st.sampled_from([0.0, 25.0, 70.0]))
def test_a_polyline_passes_iff_each_of_its_legs_does(seed: int, margin: float) -> None:
    """The export confirms a whole waypoint polyline in one check: that must be the same
    verdict as checking its legs one by one (the same samples, the same boxes)."""
    rng = np.random.default_rng(seed)
    n, cell = 40, 30.0
    passable = rng.random((n, n)) >= rng.choice([0.0, 0.002, 0.01])
    elev = np.where(passable, 100.0, 900.0)
    t = Terrain(elevation_m=elev, cell_size_m=cell, frame=FRAME)
    risk = risk_field(t, [], np.full(t.shape, 300.0))
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=300.0,
                         clearance_m=30.0)
    poly = rng.uniform(2 * cell, (n - 2) * cell, (int(rng.integers(2, 8)), 2))
    kw = dict(terrain=t, risk=risk, passable=passable, limits=lim, check_turn=False,
              margin_m=margin)
    whole = not check_flyable(poly, **kw)
    legs = [not check_flyable(poly[i: i + 2], **kw) for i in range(len(poly) - 1)]
    assert whole == all(legs)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), pad=st.integers(1, 3),
       dtype=st.sampled_from([np.float32, np.float64]))
def test_padded_field_reads_as_the_padded_copy(seed: int, pad: int, dtype: type) -> None:
    """A field read with ``pad`` gives bitwise what numpy's edge-padded copy gives, inside,
    in the rim and beyond it (the fairing reads the rho grid so, without the copy)."""
    rng = np.random.default_rng(seed)
    v = rng.random((int(rng.integers(1, 25)), int(rng.integers(1, 25)))).astype(dtype)
    h, x0, ytop = float(rng.uniform(1, 50)), float(rng.uniform(-100, 100)), 900.0
    copy = Grid(np.pad(v, pad, mode="edge"), h, x0, ytop)
    lazy = Grid(v, h, x0, ytop, pad=pad)
    x = rng.uniform(x0 - 3 * h, x0 + (v.shape[1] + 2 * pad + 3) * h, 300)
    y = rng.uniform(ytop - (v.shape[0] + 2 * pad + 3) * h, ytop + 3 * h, 300)
    for got, want in zip(lazy(x, y), copy(x, y), strict=True):
        assert np.array_equal(got, want)


def test_clearance_field_of_an_open_window_is_flat_and_far() -> None:
    """A window with no impassable cell in sight reads as a constant clearance, at least the
    buffer, with no gradient (it used to measure from scipy's phantom feature beyond the
    window's corner); one obstacle in sight gives the signed distance to it."""
    cell = 30.0
    passable = np.ones((200, 200), dtype=bool)
    pts = np.array([[2500.0, 2500.0], [3500.0, 3200.0]])
    g = clearance_field(passable, cell, pts, 300.0)
    x = np.linspace(2300.0, 3700.0, 50)
    y = np.linspace(2300.0, 3400.0, 50)
    val, dx, dy = g(x, y)
    assert np.all(val == val[0]) and val[0] >= 300.0
    assert not dx.any() and not dy.any()
    passable[100, 100] = False  # the cell spanning x 3000-3030 m, y 2970-3000 m
    val, dx, dy = clearance_field(passable, cell, pts, 300.0)(np.array([3015.0]),
                                                              np.array([3100.0]))
    assert val[0] == pytest.approx(100.0, abs=cell / 4) and dy[0] > 0


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-3000.0, 6000.0), y=st.floats(-3000.0, 6000.0),
       w=st.floats(0.0, 900.0), h=st.floats(0.0, 900.0), buffer=st.floats(30.0, 400.0))
def test_clearance_field_of_a_box_anywhere_even_off_the_grid(
        x: float, y: float, w: float, h: float, buffer: float) -> None:
    """A polyline's box anywhere, wholly off the grid too (a fairing's control points strayed
    3 km past a mosaic's edge: "negative dimensions"), gives a field: negative off the grid
    (beyond it is impassable), positive on a passable cell well inside."""
    cell = 30.0
    passable = np.ones((100, 90), dtype=bool)
    pts = np.array([[x, y], [x + w, y + h]])
    g = clearance_field(passable, cell, pts, buffer)
    val, _, _ = g(pts[:, 0], pts[:, 1])
    assert np.all(np.isfinite(val))
    off = (pts[:, 0] < -2 * cell) | (pts[:, 0] > 92 * cell) | (pts[:, 1] < -2 * cell) \
        | (pts[:, 1] > 102 * cell)
    assert np.all(val[off] < 0)
    inside = ((pts[:, 0] > 2 * cell) & (pts[:, 0] < 88 * cell) & (pts[:, 1] > 2 * cell)
              & (pts[:, 1] < 98 * cell))
    assert np.all(val[inside] > 0)


@settings(max_examples=60, deadline=None)
@given(mask=hnp.arrays(np.bool_, st.tuples(st.integers(1, 40), st.integers(1, 40))),
       refine=st.integers(1, 3))
@example(mask=np.eye(7, dtype=bool)[:, ::-1], refine=1)  # diagonal features only
def test_edt_equals_scipys_distance_transform(mask: np.ndarray, refine: int) -> None:
    """The clearance field's own transform (kept: 2-4x faster, tests/benchmarks/bench_edt.py)
    is exactly scipy.ndimage.distance_transform_edt: to the nearest False cell, and with
    ``background=True`` to the nearest True one (as the field's two transforms)."""
    fine = np.repeat(np.repeat(mask, refine, axis=0), refine, axis=1)
    assume(fine.any() and not fine.all())  # the field hands those to scipy itself
    assert np.array_equal(_edt(fine, False), distance_transform_edt(fine))
    assert np.array_equal(_edt(fine, True), distance_transform_edt(~fine))


def test_fault_windows_cover_and_merge() -> None:
    # span s of a clamped cubic is moved by control points s-3..s
    w = _fault_windows(np.array([10.2, 10.7, 40.0]), 100, 4)
    assert w == [(6, 17), (36, 47)]  # spans 13 and 43, four points either side
    assert _fault_windows(np.array([10.2, 15.0]), 100, 4) == [(6, 22)]  # touching: merged
    assert _fault_windows(np.array([0.0, 96.9]), 100, 4) == [(1, 7), (92, 98)]  # ends stay


def test_points_along_lays_points_on_the_polyline_between_projections() -> None:
    poly = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]])
    pts = _points_along(poly, np.array([20.0, 7.0]), np.array([96.0, 50.0]), 5)
    assert pts.shape == (5, 2)
    on_first = np.isclose(pts[:, 1], 0.0) & (pts[:, 0] <= 100.0)
    on_second = np.isclose(pts[:, 0], 100.0)
    assert np.all(on_first | on_second)
    s = np.where(on_first, pts[:, 0], 100.0 + pts[:, 1])  # arc length along poly
    assert np.allclose(np.diff(s), (150.0 - 20.0) / 6.0)
    # projected the wrong way round: the chord instead
    back = _points_along(poly, np.array([96.0, 50.0]), np.array([20.0, 7.0]), 3)
    assert np.allclose(back, np.array([96.0, 50.0]) + np.array([[0.25], [0.5], [0.75]])
                       * np.array([-76.0, -43.0]))


def test_fairing_lowers_the_cost_of_an_exposed_route() -> None:
    """Eq. 11's cost (length + lambda * exposure) of the planned spline is below that of the
    string-pulled polyline it starts from, when radars see that polyline."""
    t = flat(120, 30.0)
    radars = [Radar(x_m=1800.0, y_m=1650.0, range_m=700.0, masking=False),
              Radar(x_m=1000.0, y_m=2100.0, range_m=500.0, masking=False)]
    risk = risk_field(t, radars, np.full(t.shape, 300.0))
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=300.0,
                         clearance_m=30.0)
    passable = ~risk.high_risk
    xy = grid_path(passable, risk.rho.astype(float), 30.0, (60, 2), (60, 117))
    assert xy is not None
    lam = 50.0
    traj, rep = plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                risk_weight=lam)
    edges = shortcut_path(xy, risk=risk, passable=passable, risk_weight=lam)
    poly_cost = (float(np.sum(np.hypot(*np.diff(edges, axis=0).T)))
                 + lam * exposure(edges, risk))
    assert rep.exposure > 0
    assert rep.length_m + lam * rep.exposure < poly_cost
    assert independent_check(traj, passable, 30.0, lim.min_turn_radius_m, 1.5) == []


def test_middle_knot_moves_away_from_radar() -> None:
    t = flat(80, 50.0)
    radar = Radar(x_m=2000.0, y_m=1600.0, range_m=500.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 300.0))
    passable = ~risk.high_risk
    a, b = np.array([500.0, 2000.0]), np.array([3500.0, 2000.0])
    out = middle_knots(np.array([a, b]), risk=risk, passable=passable, risk_weight=500.0)
    assert len(out) == 3
    assert out[1][1] > 2000.0  # pushed north, away from the radar south of the edge
    before = edge_risk_cost(a, b, risk, risk_weight=500.0)
    after = (edge_risk_cost(a, out[1], risk, risk_weight=500.0)
             + edge_risk_cost(out[1], b, risk, risk_weight=500.0))
    assert after < before
    # eq. 11 by hand: L * (1 + lambda * mean of rho at L/6, L/2, 5L/6).
    pts = a + np.array([[1 / 6], [0.5], [5 / 6]]) * (b - a)
    by_hand = 3000.0 * (1 + 500.0 * np.mean(risk.sample(pts[:, 0], pts[:, 1])))
    assert before == pytest.approx(by_hand, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# flyability checks and planning


def test_check_flyable_reports_what_and_where() -> None:
    t = flat(60, 30.0)
    e = t.elevation_m.copy()
    e[20:25, 28:32] = 900.0  # a tower block of 4 x 5 cells near (885, 1065)
    t = Terrain(elevation_m=e, cell_size_m=30.0, frame=FRAME)
    radar = Radar(x_m=300.0, y_m=300.0, range_m=200.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 150.0))
    lim = FlightEnvelope(speed_mps=20.0, max_bank_deg=30.0, threshold_altitude_m=150.0,
                         clearance_m=50.0)
    passable = t.flyable(threshold_altitude_m=150.0, clearance_m=50.0) & ~risk.high_risk
    assert risk.high_risk.any()
    across = Trajectory.from_control_points(np.linspace([100.0, 1050.0], [1700.0, 1050.0], 12))
    v = check_flyable(across, terrain=t, risk=risk, passable=passable, limits=lim)
    assert [x.kind for x in v] == ["terrain"]
    assert 840 <= v[0].x_m <= 960 and v[0].value == 900.0
    radar_hit = Trajectory.from_control_points(np.linspace([100.0, 300.0], [1700.0, 300.0], 12))
    v = check_flyable(radar_hit, terrain=t, risk=risk, passable=passable, limits=lim)
    assert [x.kind for x in v] == ["high_risk"] and abs(v[0].x_m - 300.0) < 200.0
    ang = np.linspace(0, np.pi, 30)
    tight = Trajectory.from_control_points(900 + 30.0 * np.column_stack([np.cos(ang),
                                                                         np.sin(ang)]))
    v = check_flyable(tight, terrain=flat(60, 30.0), risk=risk_field(flat(60, 30.0), [],
                      np.full((60, 60), 500.0)), passable=np.ones((60, 60), bool), limits=lim)
    assert [x.kind for x in v] == ["turn_radius"] and v[0].value < lim.min_turn_radius_m
    off = Trajectory.from_control_points(np.linspace([100.0, 1500.0], [1900.0, 1500.0], 8))
    v = check_flyable(off, terrain=t, risk=risk, passable=passable, limits=lim)
    assert "off_grid" in [x.kind for x in v]


def planned_trajectory_case(seed: int, cell: float, n_radars: int, masking: bool) -> str:
    """Plan one random scenario and check the result independently; returns the outcome:
    "planned", "no_path" (NoPathError, exit 3) or "no_grid_path" (no start/goal or grid
    path to smooth)."""
    n = int(3600 / cell)
    t, risk, passable, lim = scenario(seed, n, cell, n_radars, masking)
    se = corners(passable)
    if se is None:
        return "no_grid_path"
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    if xy is None or len(xy) < 2:
        return "no_grid_path"
    try:
        traj, rep = plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim)
    except NoPathError as exc:
        assert exc.exit_code == 3
        return "no_path"
    assert np.array_equal(traj.evaluate([traj.u_min])[0], xy[0])
    assert np.allclose(traj.evaluate([traj.u_max])[0], xy[-1], atol=1e-9)
    assert independent_check(traj, passable, cell, lim.min_turn_radius_m, cell / 20.0) == []
    assert rep.required_turn_radius_m >= rep.min_turn_radius_m
    assert rep.max_terrain_under_path_m <= lim.threshold_altitude_m - lim.clearance_m
    assert not rep.intrudes_high_risk
    # Exposure as reported agrees with an independent trapezoid along scipy's curve.
    spl = BSpline(traj.knots, traj.control_points_xy_m, 3)
    u = np.linspace(traj.u_min, traj.u_max, 40 * traj.n_ctrl)
    p, v = spl(u), spl.derivative(1)(u)
    f = risk.rho_at(p[:, 0], p[:, 1]) * np.hypot(v[:, 0], v[:, 1])
    indep = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(u)))
    assert rep.exposure == pytest.approx(indep, rel=2e-2, abs=1e-3)
    # Never costlier than the grid path it smooths, in the search's own objective (length +
    # lambda * exposure, eqs. 9-10; lambda = plan_trajectory's default 50): the planner trades
    # exposure for length where that is cheaper, so the exposure alone may exceed the grid
    # path's (seed 8736 below: 1.25 x, at 5 % lower cost; "1.10 x + 1 m" failed there).
    # Measured on 34 random cases: the cost ratio runs from 0.86 to 1.0033.
    cost = rep.length_m + 50.0 * rep.exposure
    assert cost <= 1.01 * (rep.grid_path_length_m + 50.0 * rep.grid_path_exposure)
    return "planned"


def test_planned_trajectories_are_flyable_or_no_path() -> None:
    """Random scenarios: every planned curve passes the independent checks, and most cases
    really plan (the checks had work to do). Scenarios without a grid path to smooth are
    assumed away (hypothesis draws others). Measured on 120 random cases: 85 planned, 35 had
    no grid path, none ended in NoPathError; the floor, 60 % of the cases that reach the
    planner, leaves room for a few to turn infeasible."""
    outcomes: Counter[str] = Counter()

    @settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow],
              database=None)
    @given(seed=st.integers(0, 10_000), cell=st.sampled_from([30.0, 60.0, 90.0]),
           n_radars=st.integers(0, 4), masking=st.booleans())
    # the coarse levels once went round an obstacle the grid path threads: a curve twice the
    # grid path's length, four times its exposure, and still flyable (kept: it was "ok")
    @example(seed=1374, cell=90.0, n_radars=1, masking=True)
    # the curve is 1.25 x the grid path's exposure there, and 5 % cheaper in length + lambda J
    @example(seed=8736, cell=60.0, n_radars=1, masking=True)
    # the coarse levels' curve cost 1.023 x the grid path, under the 1.05 detour rule then
    @example(seed=145, cell=90.0, n_radars=2, masking=False)
    def case(seed: int, cell: float, n_radars: int, masking: bool) -> None:
        outcome = planned_trajectory_case(seed, cell, n_radars, masking)
        outcomes[outcome] += 1
        assume(outcome != "no_grid_path")

    case()
    cases = outcomes["planned"] + outcomes["no_path"]
    assert cases >= 6 and outcomes["planned"] >= 0.6 * cases, outcomes


@pytest.mark.parametrize(("seed", "cell"), [(1, 30.0), (10, 30.0), (15, 30.0), (30, 30.0),
                                          (35, 30.0), (38, 90.0)])
def test_track_margin_is_kept_around_convex_corners(seed: int, cell: float) -> None:
    """With a track margin the planned curve keeps every cell within the margin's square
    clear, at the square's corners too (the fairing's Euclidean clearance must reach
    sqrt(2) x margin there). The 30 m scenarios failed with NoPathError when it reached only
    1.2 x margin; in the 90 m one, laying a window back on the safe polyline clears the
    last fault (the fairing must then stop, not optimise an empty window set)."""
    margin = 25.0
    t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, seed % 5, bool(seed % 2))
    se = corners(passable)
    assert se is not None
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    assert xy is not None
    traj, _ = plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                              track_margin_m=margin)
    # independent: every sample's square of half-width `margin`, probed on a lattice finer
    # than a cell, lies over passable cells
    spl = BSpline(traj.knots, traj.control_points_xy_m, 3)
    pts = spl(np.linspace(traj.u_min, traj.u_max, 60 * traj.n_ctrl))
    assert np.max(np.hypot(*np.diff(pts, axis=0).T)) < cell / 8.0
    off = np.linspace(-margin, margin, 9)
    rows, cols = passable.shape
    for dx in off:
        for dy in off:
            r = np.floor(rows - (pts[:, 1] + dy) / cell).astype(int)
            c = np.floor((pts[:, 0] + dx) / cell).astype(int)
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            assert inside.all()
            assert passable[r, c].all(), (dx, dy)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), half=st.floats(0.0, 90.0), cell=st.sampled_from([10.0, 30.0]))
def test_the_box_check_is_the_numpy_probe_passes(seed: int, half: float, cell: float) -> None:
    """flyability's compiled box check against the numpy passes it replaced (a pass per
    probe, dx outer and dy inner): the same verdicts and the same first failing cell."""
    from stealthplan.trajectory.flyability import _box_cells_ok

    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 30))
    t = flat(n, cell)
    passable = rng.random((n, n)) < 0.8
    x = rng.uniform(-2 * cell, (n + 2) * cell, 200)
    y = rng.uniform(-2 * cell, (n + 2) * cell, 200)
    ok, br, bc = _box_cells_ok(passable, t, x, y, half)
    want = np.ones(x.shape, dtype=bool)
    wr, wc = t.cell_of(x, y)
    offsets = np.linspace(-half, half, max(1, int(math.ceil(2.0 * half / cell))) + 1)
    for dx in offsets:
        for dy in offsets:
            r, k = t.cell_of(x + dx, y + dy)
            inside = (r >= 0) & (r < n) & (k >= 0) & (k < n)
            good = np.zeros(x.shape, dtype=bool)
            good[inside] = passable[r[inside], k[inside]]
            newly = want & ~good
            wr, wc = np.where(newly, r, wr), np.where(newly, k, wc)
            want &= good
    assert np.array_equal(ok, want)
    assert np.array_equal(br, wr) and np.array_equal(bc, wc)


def _margin_case(t: Terrain, passable: np.ndarray, lim: FlightEnvelope, margin: float
                 ) -> tuple[UnflyableCurve, Any]:
    """A radar-free route corner to corner whose margin fails: the failure the margin's
    fairing raises, and the outcome ``run_method`` plans."""
    n, cell = passable.shape[0], t.cell_size_m
    risk = risk_field(t, [], np.full(t.shape, 500.0))
    xy = grid_path(passable, risk.rho.astype(float), cell, (n - 5, 5), (5, n - 5))
    assert xy is not None
    with pytest.raises(UnflyableCurve) as err:
        plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                        track_margin_m=margin)
    out = run_method(xy, method="fair", terrain=t, risk=risk, passable=passable, limits=lim,
                     track_margin_m=margin)
    return err.value, out


def test_a_margin_too_wide_for_one_gap_is_dropped_only_round_it() -> None:
    """A long route (8.5 km on 5 m control spacing: over 1500 spacings, ``fit_spline``'s
    long-route rule) through a 40 m gap in a wall, which 25 m each side cannot fly, and round
    a block, which it can. The curve faired for the margin is repaired without it, so the
    margin is kept everywhere more than 400 m from the gap (probed on a lattice,
    independently of the planner's check), and the outcome reports the margin as 0. Faired
    again from scratch without the margin (before this), 988 samples came within 25 m of
    the block or the wall away from the gap."""
    n, cell, margin = 600, 10.0, 25.0
    t = flat(n, cell)
    passable = np.ones((n, n), dtype=bool)
    passable[200:366, 233:400] = False  # a block whose corner the route rounds
    passable[100:106, :] = False  # a wall across the north...
    passable[100:106, 500:504] = True  # ...with a 40 m gap
    lim = FlightEnvelope(speed_mps=10.0, max_bank_deg=45.0, threshold_altitude_m=500.0,
                         clearance_m=20.0)
    err, out = _margin_case(t, passable, lim, margin)
    assert err.repair_points is not None  # a long route: repaired, not faired again
    assert out.problem is None and out.trajectory is not None
    assert out.track_margin_m == 0.0
    traj = out.trajectory
    assert independent_check(traj, passable, cell, lim.min_turn_radius_m, 1.0) == []
    spl = BSpline(traj.knots, traj.control_points_xy_m, 3)
    pts = spl(np.linspace(traj.u_min, traj.u_max, 60 * traj.n_ctrl))
    gap = np.array([502.0 * cell, (n - 103.0) * cell])
    far = np.hypot(*(pts - gap).T) > 400.0
    off = np.linspace(-margin, margin, 9)
    within = np.zeros(len(pts), dtype=bool)
    for dx in off:
        for dy in off:
            r = np.clip(np.floor(n - (pts[:, 1] + dy) / cell).astype(int), 0, n - 1)
            c = np.clip(np.floor((pts[:, 0] + dx) / cell).astype(int), 0, n - 1)
            within |= ~passable[r, c]
    assert within[~far].any()  # the gap itself is too narrow for the margin
    assert not within[far].any()


def test_a_long_route_s_detouring_levels_are_not_faired(monkeypatch: pytest.MonkeyPatch
                                                       ) -> None:
    """On a long route (8.5 km on 5 m spacings) with a radar, LONG_DETOUR decides whether
    the multigrid levels' polygon gets its fairing at the coarse spacing: at 0 (every
    polygon a detour) the first such fairing starts from another polygon (the safe path's)
    than at infinity, and the route is still planned, flyable."""
    from stealthplan.trajectory import fair as fair_mod

    n, cell = 600, 10.0
    t = flat(n, cell)
    passable = np.ones((n, n), dtype=bool)
    passable[200:366, 233:400] = False
    lim = FlightEnvelope(speed_mps=10.0, max_bank_deg=45.0, threshold_altitude_m=500.0,
                         clearance_m=20.0)
    radar = Radar(x_m=4500.0, y_m=1500.0, range_m=1500.0, height_agl_m=10.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 500.0))
    passable &= ~risk.high_risk
    xy = grid_path(passable, risk.rho.astype(float), cell, (n - 5, 5), (5, n - 5))
    assert xy is not None
    real = fair_mod.fair_control_points
    first: dict[float, np.ndarray] = {}
    for detour in (math.inf, 0.0):
        calls: list[tuple[float, bool, np.ndarray]] = []

        def counted(ctrl0: np.ndarray, _calls: list[tuple[float, bool, np.ndarray]] = calls,
                    **k: object) -> object:
            _calls.append((float(k["spacing_m"]),  # type: ignore[arg-type]
                           k["faults"] is not None, ctrl0.copy()))
            return real(ctrl0, **k)  # type: ignore[arg-type]

        monkeypatch.setattr(fair_mod, "fair_control_points", counted)
        monkeypatch.setattr(fair_mod, "LONG_DETOUR", detour)
        traj, _ = plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim)
        assert independent_check(traj, passable, cell, lim.min_turn_radius_m, 1.0) == []
        levels = [sp for sp, faulted, _ in calls if not faulted]
        assert levels  # the multigrid ran
        coarse = min(levels) / 2.0
        first[detour] = next(p for sp, faulted, p in calls
                             if faulted and abs(sp - coarse) < 1e-6 * coarse)
    a, b = first[math.inf], first[0.0]
    assert a.shape != b.shape or not np.array_equal(a, b)


def test_a_short_route_s_margin_failure_is_faired_again() -> None:
    """On a short route (6 km on 24 m spacings) the curve is not kept for a repair: dropping
    the margin fairs it again from scratch, as before (fit_spline says why)."""
    n, cell = 200, 30.0
    t = flat(n, cell)
    passable = np.ones((n, n), dtype=bool)
    passable[30:32, :] = False
    passable[30:32, 150:151] = True  # a 30 m gap
    lim = FlightEnvelope(speed_mps=20.0, max_bank_deg=40.0, threshold_altitude_m=500.0,
                         clearance_m=20.0)
    err, out = _margin_case(t, passable, lim, 25.0)
    assert err.repair_points is None
    assert out.problem is None and out.track_margin_m == 0.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), b=st.integers(1, 12), from_south=st.booleans())
def test_blocks_are_all_of_their_cells(seed: int, b: int, from_south: bool) -> None:
    """A block is passable iff all its b x b cells are (cells beyond the grid are not),
    against a reshape of the grid padded on the north (from_south) or south side."""
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 50)), int(rng.integers(1, 50))
    passable = rng.random((rows, cols)) < rng.uniform(0.7, 1.0)
    nr, nc = -(-rows // b), -(-cols // b)
    pad = np.zeros((nr * b, nc * b), dtype=bool)
    pad[nr * b - rows if from_south else 0:][:rows, :cols] = passable
    want = pad.reshape(nr, b, nc, b).all(axis=(1, 3))
    assert np.array_equal(all_in_blocks(passable, b, from_south=from_south), want)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), step=st.sampled_from([3.0, 10.0, 70.0]))
def test_exposure_is_composite_simpson_per_segment_and_span(seed: int, step: float) -> None:
    """The vectorised quadratures give what scipy's Simpson gives on each polyline segment
    (zero-length ones skipped) and each spline span, with n even steps <= ``step``."""
    rng = np.random.default_rng(seed)
    t = flat(60, 40.0)
    radars = [Radar(x_m=float(rng.uniform(0, 2400)), y_m=float(rng.uniform(0, 2400)),
                    range_m=float(rng.uniform(200, 1500)), masking=False) for _ in range(2)]
    risk = risk_field(t, radars, np.full(t.shape, 300.0))
    poly = rng.uniform(100, 2300, (int(rng.integers(4, 9)), 2))
    poly = np.insert(poly, 1, poly[0], axis=0)  # a zero-length segment
    want = 0.0
    for a, b in zip(poly[:-1], poly[1:], strict=True):
        length = float(np.hypot(*(b - a)))
        if length == 0.0:
            continue
        n = 2 * max(1, math.ceil(length / (2 * step)))
        q = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
        want += float(simpson(risk.rho_at(q[:, 0], q[:, 1]), dx=length / n))
    assert exposure(poly, risk, step_m=step) == pytest.approx(want, rel=1e-12, abs=1e-300)
    traj = Trajectory.from_control_points(poly[1:])
    want = 0.0
    seg = np.hypot(*np.diff(traj.control_points_xy_m, axis=0).T)
    for s in range(3, traj.n_ctrl):
        a, b = traj.knots[s], traj.knots[s + 1]
        n = 2 * max(1, math.ceil(float(seg[s - 3: s].sum()) / (2 * step)))
        u = np.linspace(a, b, n + 1)
        q, v = traj.evaluate(u), traj.derivative(u, 1)
        want += float(simpson(risk.rho_at(q[:, 0], q[:, 1]) * np.hypot(v[:, 0], v[:, 1]),
                              dx=(b - a) / n))
    assert exposure(traj, risk, step_m=step) == pytest.approx(want, rel=1e-12, abs=1e-300)


def test_hairpin_beyond_turn_limit_raises_no_path() -> None:
    """A 1-cell corridor with a U-bend of 60 m: impossible at a 110 m minimum radius."""
    n, cell = 40, 30.0
    e = np.full((n, n), 900.0)
    e[5:35, 10] = 100.0  # down
    e[34, 10:13] = 100.0  # across (two cells: centres 60 m apart)
    e[5:35, 12] = 100.0  # back up
    t = Terrain(elevation_m=e, cell_size_m=cell, frame=FRAME)
    risk = risk_field(t, [], np.full((n, n), 500.0))
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=500.0,
                         clearance_m=30.0)
    passable = t.flyable(threshold_altitude_m=500.0, clearance_m=30.0)
    xy = grid_path(passable, risk.rho.astype(float), cell, (5, 10), (5, 12))
    assert xy is not None
    with pytest.raises(NoPathError) as ei:
        plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim)
    assert ei.value.exit_code == 3


def test_gentle_route_is_planned_and_report_is_json_safe() -> None:
    t = flat(100, 30.0)
    radar = Radar(x_m=1500.0, y_m=1300.0, range_m=600.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 300.0))
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=300.0,
                         clearance_m=30.0)
    passable = ~risk.high_risk
    xy = grid_path(passable, risk.rho.astype(float), 30.0, (90, 5), (90, 95))
    assert xy is not None
    table = read_rcs_csv(RCS / "aspect.csv", nominal_m2=0.4)
    traj, rep = plan_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                rcs=table)
    assert independent_check(traj, passable, 30.0, lim.min_turn_radius_m, 1.5) == []
    assert rep.exposure_rcs is not None and rep.exposure_rcs > 0
    assert rep.straight_line_exposure >= rep.exposure  # the straight line passes the radar
    d = rep.as_dict()
    assert {"length_m", "exposure", "straight_line_exposure", "min_turn_radius_m",
            "required_turn_radius_m", "max_terrain_under_path_m", "intrudes_high_risk"} <= set(d)
    assert d["length_m"] == pytest.approx(traj.length_m)
