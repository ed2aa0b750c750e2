"""The readings of the paper's section 5.2 (issue 27): each curve against an independent
construction from the same points (scipy's ``make_interp_spline`` with the same parameters and
end tangents; scipy's ``BSpline`` with the located points as control points), the points each
reading fits taken from the located knots independently, the smoothing knots and the start
heading, the verdict of each reading against an independent sampling, and the scenario keys."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline, make_interp_spline

from stealthplan.errors import ScenarioError
from stealthplan.scenario import parse_scenario
from stealthplan.scenario.spec import PaperReading
from stealthplan.trajectory.paper import (
    AS_CODED,
    all_readings,
    approximate_points,
    interpolate_knots,
    parameters,
    plan_paper_trajectory,
)
from test_trajectory import corners, grid_path, scenario

points = st.lists(st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4)), min_size=2,
                  max_size=30)
PARS = ("uniform", "chord", "centripetal")


def own_params(q: np.ndarray, par: str) -> np.ndarray:
    """u_hat built here: j, cumulative chord, cumulative sqrt chord (Piegl & Tiller 9.5, Lee)."""
    if par == "uniform":
        return np.arange(len(q), dtype=float)
    d = np.linalg.norm(q[1:] - q[:-1], axis=1)
    return np.concatenate([[0.0], np.cumsum(d if par == "chord" else d ** 0.5)])


def scipy_interp(q: np.ndarray, u: np.ndarray, d0: np.ndarray | None = None) -> BSpline:
    if d0 is None:
        d0 = (q[1] - q[0]) / (u[1] - u[0])
    dn = (q[-1] - q[-2]) / (u[-1] - u[-2])
    return make_interp_spline(u, q, k=3, bc_type=([(1, d0)], [(1, dn)]))


@settings(max_examples=60, deadline=None)
@given(pts=points, par=st.sampled_from(PARS))
def test_each_parametrization_is_scipy_s_interpolation(pts: list, par: str) -> None:
    q = np.array(pts)
    gaps = np.linalg.norm(np.diff(q, axis=0), axis=1)
    assume(bool(np.all(gaps > 1.0)))
    u = own_params(q, par)
    np.testing.assert_allclose(parameters(q, par), u, rtol=1e-12)  # type: ignore[arg-type]
    traj = interpolate_knots(q, None if par == "uniform" else u)
    spl = scipy_interp(q, u)
    np.testing.assert_allclose(traj.knots, spl.t, rtol=1e-12, atol=1e-9)
    scale = 1.0 + float(np.abs(q).max())
    np.testing.assert_allclose(traj.control_points_xy_m, spl.c, atol=1e-7 * scale)
    np.testing.assert_allclose(traj.evaluate(u), q, atol=1e-7 * scale)
    mid = 0.5 * (u[:-1] + u[1:])
    np.testing.assert_allclose(traj.evaluate(mid), spl(mid), atol=1e-7 * scale)
    assert traj.n_ctrl == len(q) + 2


@settings(max_examples=40, deadline=None)
@given(pts=points, heading=st.floats(-math.pi, math.pi))
def test_start_tangent_is_the_heading(pts: list, heading: float) -> None:
    q = np.array(pts)
    assume(bool(np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) > 1.0)))
    u = own_params(q, "chord")
    d0 = np.array([math.cos(heading), math.sin(heading)])  # chord: unit speed at the start
    traj = interpolate_knots(q, u, start_tangent=d0)
    spl = scipy_interp(q, u, d0)
    scale = 1.0 + float(np.abs(q).max())
    np.testing.assert_allclose(traj.control_points_xy_m, spl.c, atol=1e-7 * scale)
    v = traj.derivative([0.0])[0]
    assert math.atan2(v[1], v[0]) == pytest.approx(heading, abs=1e-6) or \
        abs(abs(heading) - math.pi) < 1e-6
    # approximation: the heading point sits a third of the first leg along it
    a = approximate_points(q if len(q) >= 4 else np.vstack([q, q[-1] + 10.0]),
                           start_heading_rad=heading)
    v = a.derivative([a.u_min])[0]
    assert np.dot(v / np.linalg.norm(v), d0) == pytest.approx(1.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4)), min_size=4,
                    max_size=30))
def test_approximation_is_scipy_s_bspline_on_the_points(pts: list) -> None:
    p = np.array(pts)
    traj = approximate_points(p)
    m = len(p)
    # eq. 12 with u_hat_j = j over the m - 3 spans: ends of multiplicity four
    t = np.concatenate([[0.0] * 4, np.arange(1.0, m - 3), [float(m - 3)] * 4])
    spl = BSpline(t, p, 3)
    np.testing.assert_array_equal(traj.control_points_xy_m, p)
    np.testing.assert_array_equal(traj.knots, t)
    u = np.linspace(0.0, m - 3.0, 7 * m)
    scale = 1.0 + float(np.abs(p).max())
    np.testing.assert_allclose(traj.evaluate(u), spl(u), atol=1e-9 * scale)


def test_all_readings_are_distinct_and_cover_the_options() -> None:
    rs = all_readings()
    assert len(rs) == len({r.label for r in rs}) == 8
    assert {(r.fit, r.vertices) for r in rs} == {(f, v) for f in ("interpolate", "approximate")
                                                 for v in (True, False)}
    assert {r.parametrization for r in rs if r.fit == "interpolate"} == set(PARS)
    assert AS_CODED in rs
    assert PaperReading() in all_readings(smoothing_knots=PaperReading().smoothing_knots)


def seeded(seed: int) -> tuple | None:
    cell = (30.0, 60.0, 90.0)[seed % 3]
    t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, 1 + seed % 4,
                                      seed % 2 == 0)
    se = corners(passable)
    if se is None:
        return None
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    if xy is None or len(xy) < 3:
        return None
    return t, risk, passable, lim, xy, cell


def scipy_sampled(spl: BSpline, lo: float, hi: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and |curvature| of a scipy spline at n parameters over [lo, hi]."""
    u = np.linspace(lo, hi, n)
    p, v, a = spl(u), spl.derivative(1)(u), spl.derivative(2)(u)
    kappa = np.abs(v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.hypot(v[:, 0], v[:, 1]) ** 3
    return p, kappa


@pytest.mark.parametrize("seed", [1, 4, 16])
def test_each_reading_on_a_seeded_scenario_is_the_independent_construction(seed: int) -> None:
    """Every reading: the fitted points are the located knots (all, or without the interior
    vertices), the curve is scipy's from those points, and the verdict agrees with scipy's
    sampling of that curve: flyable means no cell or turn fault there; a turn-radius
    violation is a turn scipy finds tighter than R_min; a scipy turn tighter than R_min
    (with 2 % to spare) is reported."""
    got = seeded(seed)
    assert got is not None
    t, risk, passable, lim, xy, cell = got
    r_min = lim.min_turn_radius_m
    for reading in all_readings():
        res = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                    reading=reading)
        assert res.reading == reading
        located = res.knots_xy_m
        assert len(located) == 3 * (len(res.edges_xy_m) - 1) + 1
        np.testing.assert_array_equal(located[::3], res.edges_xy_m)
        want = located if reading.vertices else np.vstack(
            [located[0]] + [located[i] for i in range(1, len(located) - 1) if i % 3]
            + [located[-1]])
        np.testing.assert_array_equal(res.fit_points_xy_m, want)
        traj = res.trajectory
        if reading.fit == "interpolate":
            u = own_params(want, reading.parametrization)
            spl = scipy_interp(want, u)
            np.testing.assert_allclose(traj.knots, spl.t, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(traj.control_points_xy_m, spl.c, atol=1e-6)
            np.testing.assert_allclose(traj.evaluate(u), want, atol=1e-6)
            lo, hi = u[0], u[-1]
        else:
            m = len(want)
            spl = BSpline(np.concatenate([[0.0] * 4, np.arange(1.0, m - 3),
                                          [float(m - 3)] * 4]), want, 3)
            lo, hi = 0.0, m - 3.0
        n = int(min(4e5, max(2e4, traj.length_m / (cell / 20.0) * 4)))
        pts, kappa = scipy_sampled(spl, lo, hi, n)
        np.testing.assert_allclose(traj.evaluate(np.linspace(lo, hi, 50)),
                                   spl(np.linspace(lo, hi, 50)), atol=1e-6)
        rows, cols = passable.shape
        r = np.floor(rows - pts[:, 1] / cell).astype(int)
        k = np.floor(pts[:, 0] / cell).astype(int)
        inside = (r >= 0) & (r < rows) & (k >= 0) & (k < cols)
        cells_ok = bool(inside.all()) and bool(passable[r[inside], k[inside]].all())
        kinds = {v.kind for v in res.violations}
        if res.flyable:
            assert cells_ok, reading
            assert kappa.max() * r_min <= 1.0 + 1e-6, reading
        if kappa.max() * r_min > 1.02:
            assert "turn_radius" in kinds, reading
        for v in res.violations:
            if v.kind == "turn_radius":
                near = np.hypot(pts[:, 0] - v.x_m, pts[:, 1] - v.y_m) < 2.0 * cell
                assert near.any() and (kappa[near].max() * r_min > 1.0 - 1e-6), reading
        if not cells_ok:
            assert kinds & {"terrain", "high_risk", "impassable", "off_grid"}, reading
        assert res.report.control_points == traj.n_ctrl
        assert res.report.control_points == (len(want) + 2 if reading.fit == "interpolate"
                                             else len(want))


def test_smoothing_knots_are_midpoints_added_where_the_check_fails() -> None:
    got = seeded(1)
    assert got is not None
    t, risk, passable, lim, xy, _ = got
    base = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                 reading=AS_CODED)
    assert not base.flyable  # the as-coded reading fails here (the cause)
    sm = PaperReading(fit="interpolate", parametrization="uniform", vertices=True,
                      smoothing_knots=True)
    res = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                reading=sm)
    pts = res.fit_points_xy_m
    assert res.smoothing_knots > 0 and len(pts) == len(base.fit_points_xy_m) + \
        res.smoothing_knots
    # the original points in order, each added one the midpoint of its neighbours that are
    # either original or added before it (so: on the original polyline)
    orig = base.fit_points_xy_m
    keep = [int(np.argmin(np.hypot(*(pts - o).T))) for o in orig]
    assert keep == sorted(keep)
    np.testing.assert_array_equal(pts[keep], orig)
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        seg = pts[a:b + 1]
        d = np.diff(seg, axis=0)
        cross = d[:, 0] * (orig[keep.index(b)] - orig[keep.index(a)])[1] - \
            d[:, 1] * (orig[keep.index(b)] - orig[keep.index(a)])[0]
        assert np.allclose(cross, 0.0, atol=1e-6 * (1 + np.abs(d).max()) * 1e4)
    # the curve is still the plain interpolation of its points
    u = own_params(pts, "uniform")
    spl = scipy_interp(pts, u)
    np.testing.assert_allclose(res.trajectory.control_points_xy_m, spl.c, atol=1e-6)
    # a reading that flies without them gets none
    fine = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                 reading=PaperReading(smoothing_knots=True))
    plain = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                  reading=PaperReading(smoothing_knots=False))
    if plain.flyable:
        assert fine.smoothing_knots == 0
        np.testing.assert_array_equal(fine.trajectory.control_points_xy_m,
                                      plain.trajectory.control_points_xy_m)


def test_start_heading_turns_the_paper_curve(tmp_path: Path) -> None:
    got = seeded(16)
    assert got is not None
    t, risk, passable, lim, xy, _ = got
    for reading in (PaperReading(), AS_CODED,
                    PaperReading(fit="approximate", vertices=True)):
        heading = math.atan2(*(xy[1] - xy[0])[::-1]) + 0.4
        res = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                    reading=reading, start_heading_rad=heading)
        v = res.trajectory.derivative([res.trajectory.u_min])[0]
        assert math.atan2(v[1], v[0]) == pytest.approx(heading, abs=1e-9)
        np.testing.assert_allclose(res.trajectory.evaluate([res.trajectory.u_min])[0], xy[0],
                                   atol=1e-9)


BASE = """
name = "t"
[terrain]
synthetic = "hills"
size = [20, 20]
cell_size_m = 50.0
[flight]
threshold_altitude_m = 560.0
clearance_m = 20.0
speed_mps = 20.0
max_bank_deg = 35.0
[start]
x_m = 100.0
y_m = 100.0
[goal]
x_m = 900.0
y_m = 900.0
[trajectory]
method = "paper"
"""


def parse(extra: str):  # type: ignore[no-untyped-def]
    import tomllib

    return parse_scenario(tomllib.loads(BASE + extra), source="m.toml", base_dir=Path("."))


def test_scenario_keys() -> None:
    sc = parse("")
    assert sc.trajectory.paper == PaperReading()
    sc = parse('paper_fit = "approximate"\npaper_parametrization = "centripetal"\n'
               "paper_vertices = true\npaper_smoothing_knots = true\n")
    assert sc.trajectory.paper == PaperReading(fit="approximate",
                                               parametrization="centripetal", vertices=True,
                                               smoothing_knots=True)
    assert sc.trajectory.paper.as_fields()["paper_parametrization"] is None
    for extra, key in (('paper_fit = "spline"\n', "trajectory.paper_fit"),
                       ('paper_parametrization = "arc"\n', "trajectory.paper_parametrization"),
                       ('paper_vertices = "yes"\n', "trajectory.paper_vertices"),
                       ("paper_smoothing_knots = 1\n", "trajectory.paper_smoothing_knots"),
                       ("paper_knots = true\n", "trajectory.paper_knots")):
        with pytest.raises(ScenarioError) as exc:
            parse(extra)
        assert key in str(exc.value), str(exc.value)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000))
def test_uniform_reading_is_unchanged_by_the_options(seed: int) -> None:
    """AS_CODED is the first coded method bit for bit: interpolate_knots without u_hat."""
    rng = np.random.default_rng(seed)
    q = np.cumsum(rng.normal(size=(int(rng.integers(2, 20)), 2)) * 500.0, axis=0)
    assume(bool(np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) > 1.0)))
    a = interpolate_knots(q)
    b = interpolate_knots(q, np.arange(len(q), dtype=float))
    np.testing.assert_allclose(a.control_points_xy_m, b.control_points_xy_m, atol=1e-6)
    np.testing.assert_array_equal(a.knots, b.knots)


def test_run_method_passes_the_reading_and_the_heading() -> None:
    """The pipeline's run_method (plan, compare, the re-plan) plans the reading it is given,
    leaving along the heading where one is known; fair ignores both."""
    from stealthplan.pipeline import run_method

    got = seeded(4)
    assert got is not None
    t, risk, passable, lim, xy, _ = got
    heading = math.atan2(*(xy[1] - xy[0])[::-1]) - 0.3
    for reading in all_readings():
        out = run_method(xy, method="paper", terrain=t, risk=risk, passable=passable,
                         limits=lim, paper=reading, start_heading_rad=heading)
        assert out.reading == reading and out.trajectory is not None
        v = out.trajectory.derivative([out.trajectory.u_min])[0]
        assert math.atan2(v[1], v[0]) == pytest.approx(heading, abs=1e-9)
        direct = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable,
                                       limits=lim, reading=reading, start_heading_rad=heading,
                                       track_margin_m=out.track_margin_m)
        np.testing.assert_array_equal(out.trajectory.control_points_xy_m,
                                      direct.trajectory.control_points_xy_m)
        assert (out.problem is None) == direct.flyable
