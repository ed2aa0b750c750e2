"""The paper's section 5.2 method, as first coded (``AS_CODED``; the other readings are in
test_paper_readings.py): interpolation on the eq. 12 knots against scipy, Listing 2 on
its spans, the middle-knot graph search against scipy's Dijkstra on the same graph built
independently, and the method end to end on a gentle route and the seeded scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline, make_interp_spline
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from harness.worlds import corners, flat, grid_path, independent_check, scenario
from stealthplan.envelope import FlightEnvelope
from stealthplan.radar import Radar, risk_field
from stealthplan.trajectory import BLENDING, edge_risk_cost
from stealthplan.trajectory.paper import (
    AS_CODED,
    MAX_OFFSET_CELLS,
    eq11_costs,
    interpolate_knots,
    middle_knot_layers,
    plan_paper_trajectory,
    search_knots,
)

points = st.lists(st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4)), min_size=2,
                  max_size=40)


@settings(max_examples=60, deadline=None)
@given(pts=points)
def test_interpolation_passes_through_its_knots_and_is_scipy_s(pts: list) -> None:
    q = np.array(pts)
    n = len(q) - 1
    traj = interpolate_knots(q)
    # n + 1 knots (data points) -> eq. 12's n + 7 knot values -> n + 3 control points
    assert traj.n_ctrl == n + 3 == len(q) + 2
    assert len(traj.knots) == n + 7
    assert np.array_equal(traj.knots, np.concatenate([[0.0] * 3, np.arange(n + 1.0),
                                                      [float(n)] * 3]))
    scale = 1.0 + float(np.abs(q).max())
    np.testing.assert_allclose(traj.evaluate(np.arange(n + 1.0)), q, atol=1e-9 * scale)
    spl = make_interp_spline(np.arange(n + 1.0), q, k=3,
                             bc_type=([(1, q[1] - q[0])], [(1, q[-1] - q[-2])]))
    np.testing.assert_array_equal(spl.t, traj.knots)
    np.testing.assert_allclose(traj.control_points_xy_m, spl.c, atol=1e-9 * scale)
    # C^2: the second derivative is continuous at the interior knots
    for k in range(1, n):
        lo, hi = traj.derivative([k - 1e-9], 2)[0], traj.derivative([k + 1e-9], 2)[0]
        assert np.allclose(lo, hi, atol=1e-5 * scale)


def test_listing2_evaluates_the_uniform_spans() -> None:
    rng = np.random.default_rng(3)
    q = np.cumsum(rng.normal(size=(12, 2)) * 300.0, axis=0)
    traj = interpolate_knots(q)
    ref = BSpline(traj.knots, traj.control_points_xy_m, 3)
    k = traj.knots
    checked = 0
    for s in range(3, traj.n_ctrl):
        if not np.allclose(np.diff(k[s - 2:s + 4]), 1.0):
            continue  # a span touching the clamped ends: not Listing 2's uniform case
        for t in (0.0, 0.3, 0.75):
            by_listing2 = np.array([t**3, t**2, t, 1.0]) @ BLENDING \
                @ traj.control_points_xy_m[s - 3:s + 1]
            got = traj.evaluate([k[s] + t])[0]
            np.testing.assert_allclose(got, by_listing2, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(got, ref(k[s] + t), rtol=1e-12, atol=1e-9)
        checked += 1
    assert checked == traj.n_ctrl - 3 - 4  # every span but the two at each clamped end


def test_layers_are_the_thirds_with_bounded_offsets() -> None:
    edges = np.array([[0.0, 0.0], [3000.0, 0.0], [3000.0, 120.0]])
    layers = middle_knot_layers(edges, 30.0)
    assert [len(x) for x in layers] == [1, 9, 9, 1, 1, 1, 1]  # 120 m edge: L/6 < one cell
    np.testing.assert_allclose(layers[1][0], [1000.0, 0.0])
    np.testing.assert_allclose(layers[2][0], [2000.0, 0.0])
    assert np.allclose(layers[1][:, 0], 1000.0)
    assert np.abs(layers[1][:, 1]).max() == pytest.approx(MAX_OFFSET_CELLS * 30.0)
    np.testing.assert_allclose(layers[4][0], [3000.0, 40.0])


def test_knot_search_is_dijkstra_on_the_layered_graph() -> None:
    """The DP's knots cost what scipy's Dijkstra finds on the same graph, built here from
    trajectory.edge_risk_cost and a dense cell test of each arc."""
    t = flat(100, 30.0)
    radars = [Radar(x_m=1400.0, y_m=800.0, range_m=500.0, masking=False),
              Radar(x_m=2200.0, y_m=2250.0, range_m=400.0, masking=False)]
    risk = risk_field(t, radars, np.full(t.shape, 300.0))
    passable = ~risk.high_risk
    passable[40:48, 60:63] = False  # a block some arcs must avoid
    edges = np.array([[300.0, 1500.0], [1500.0, 1560.0], [2700.0, 1500.0]])
    layers = middle_knot_layers(edges, 30.0)
    knots, cost = search_knots(layers, risk=risk, passable=passable, risk_weight=200.0)
    assert math.isfinite(cost)
    ids = np.cumsum([0] + [len(x) for x in layers])
    src, dst, w = [], [], []
    for li in range(len(layers) - 1):
        for i, a in enumerate(layers[li]):
            for j, b in enumerate(layers[li + 1]):
                s = np.linspace(0.0, 1.0, 400)[:, None]
                p = a + s * (b - a)
                r, c = t.cell_of(p[:, 0], p[:, 1])
                if not passable[r, c].all():
                    continue
                src.append(ids[li] + i)
                dst.append(ids[li + 1] + j)
                w.append(edge_risk_cost(a, b, risk, risk_weight=200.0))
    g = coo_matrix((w, (src, dst)), shape=(ids[-1], ids[-1])).tocsr()
    dist = dijkstra(g, directed=True, indices=0)
    assert cost == pytest.approx(dist[ids[-1] - 1], rel=1e-9)
    poly = eq11_costs(knots[:-1], knots[1:], risk=risk, risk_weight=200.0)
    assert float(poly.sum()) == pytest.approx(cost, rel=1e-12)
    straight = sum(edge_risk_cost(a, b, risk, risk_weight=200.0)
                   for a, b in zip(edges[:-1], edges[1:], strict=True))
    assert cost < straight  # the knots moved off the radars' side of the edges


def gentle() -> tuple:
    """A route along a radar's coverage: its knots move away from the radar, gently."""
    t = flat(100, 30.0)
    radar = Radar(x_m=1500.0, y_m=2700.0, range_m=500.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 300.0))
    lim = FlightEnvelope(speed_mps=25.0, max_bank_deg=30.0, threshold_altitude_m=300.0,
                         clearance_m=30.0)
    passable = ~risk.high_risk
    xy = grid_path(passable, risk.rho.astype(float), 30.0, (50, 5), (50, 95), lam=5.0)
    assert xy is not None
    return t, risk, passable, lim, xy


def test_gentle_route_is_the_paper_curve_through_its_knots() -> None:
    t, risk, passable, lim, xy = gentle()
    res = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                risk_weight=5.0, reading=AS_CODED)
    traj = res.trajectory
    n_edges = len(res.edges_xy_m) - 1
    assert len(res.knots_xy_m) == 3 * n_edges + 1
    assert traj.n_ctrl == len(res.knots_xy_m) + 2 == res.report.control_points
    np.testing.assert_allclose(traj.evaluate(np.arange(len(res.knots_xy_m), dtype=float)),
                               res.knots_xy_m, atol=1e-8)
    np.testing.assert_allclose(res.knots_xy_m[::3], res.edges_xy_m)  # vertices fixed
    assert res.flyable, res.violations
    assert independent_check(traj, passable, 30.0, lim.min_turn_radius_m, 1.5) == []
    assert res.report.exposure > 0 and res.report.control_points < 40
    # the middle knots moved south, away from the radar, and that lowered eq. 11
    assert np.all(res.knots_xy_m[1:-1, 1] < xy[0, 1])
    straight = sum(edge_risk_cost(a, b, risk, risk_weight=5.0)
                   for a, b in zip(res.edges_xy_m[:-1], res.edges_xy_m[1:], strict=True))
    assert res.knot_cost < straight
    assert res.report.exposure < res.report.grid_path_exposure


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n_radars=st.integers(1, 3), masking=st.booleans())
def test_seeded_scenarios_are_checked_honestly(seed: int, n_radars: int,
                                               masking: bool) -> None:
    """Flyable or not, the reported verdict is the independent check's, and the knots are
    interpolated."""
    cell = 60.0
    t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, n_radars, masking)
    se = corners(passable)
    assume(se is not None)
    assert se is not None
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    assume(xy is not None and len(xy) >= 3)
    assert xy is not None
    res = plan_paper_trajectory(xy, terrain=t, risk=risk, passable=passable, limits=lim,
                                reading=AS_CODED)
    traj = res.trajectory
    np.testing.assert_allclose(traj.evaluate(np.arange(len(res.knots_xy_m), dtype=float)),
                               res.knots_xy_m, atol=1e-6)
    problems = independent_check(traj, passable, cell, lim.min_turn_radius_m, cell / 20.0)
    if res.flyable:
        assert problems == []
    kinds = {v.kind for v in res.violations}
    if any(p.startswith("turn radius") for p in problems):
        # the independent sampling found a turn too tight: the check saw it too
        assert "turn_radius" in kinds
    assert math.isfinite(res.knot_cost)
