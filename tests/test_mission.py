"""Waypoint sampling, acceptance radii, mission items and fences (issue 4 items 1-2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from stealthplan.errors import NoPathError, ScenarioError
from stealthplan.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_MISSION_TYPE_FENCE,
    MissionSettings,
    acceptance_radii,
    build_mission,
    deg_to_e7,
    sample_indices,
    sample_waypoints,
)
from stealthplan.mission.fence import fence_polygons
from stealthplan.mission.polygon import clear_of, contains_cells, is_simple
from stealthplan.mission.sampling import _pseudo_angle

# --------------------------------------------------------------------------- helpers


def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (K, 2) to segment ab, computed independently of the module."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.zeros(len(p)) if L2 == 0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.hypot(*(p - a - t[:, None] * ab).T)


def chord_ok(xy: np.ndarray, i: int, j: int, tol: float, spacing: float) -> bool:
    if np.hypot(*(xy[j] - xy[i])) > spacing:
        return False
    return bool(np.all(seg_dist(xy[i:j + 1], xy[i], xy[j]) <= tol))


def brute_min_legs(xy: np.ndarray, tol: float, spacing: float, ok=None) -> int:
    """True minimum by O(n^3) DP over every chord."""
    n = len(xy)
    best = [math.inf] * n
    best[0] = 0
    for j in range(1, n):
        for i in range(j):
            if best[i] + 1 < best[j] and chord_ok(xy, i, j, tol, spacing) and (
                    ok is None or ok(xy[i], xy[j])):
                best[j] = best[i] + 1
    return int(best[-1])


def greedy_legs(xy: np.ndarray, tol: float, spacing: float) -> int:
    """Greedy farthest-reachable (what a simpler sampler would do)."""
    i, legs, n = 0, 0, len(xy)
    while i < n - 1:
        j = max(j for j in range(i + 1, n) if chord_ok(xy, i, j, tol, spacing))
        i, legs = j, legs + 1
    return legs


def smooth_curve(seed: int, n: int, length: float = 200.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    y = np.zeros(n)
    for k in range(1, 5):
        y += rng.normal() * length / (6 * k) * np.sin(k * np.pi * t * rng.uniform(0.5, 3)
                                                      + rng.uniform(0, 6))
    xy = np.column_stack([t * length, y])
    ang = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    return xy @ rot.T + rng.uniform(-1e4, 1e4, size=2)


def check_polyline(xy, idx, tol, spacing):
    assert idx[0] == 0 and idx[-1] == len(xy) - 1
    assert all(b > a for a, b in zip(idx[:-1], idx[1:], strict=True))
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        assert np.hypot(*(xy[b] - xy[a])) <= spacing + 1e-9
        assert seg_dist(xy[a:b + 1], xy[a], xy[b]).max() <= tol + 1e-9


# --------------------------------------------------------------------------- sampling


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 45), tol=st.floats(0.2, 8.0),
       spacing=st.floats(15.0, 120.0))
def test_sampling_is_exact_minimum_on_small_curves(seed, n, tol, spacing):
    xy = smooth_curve(seed, n, length=min(200.0, spacing * (n - 1) * 0.5))
    assume(np.hypot(*np.diff(xy, axis=0).T).max() <= spacing)
    idx = sample_indices(xy, tolerance_m=tol, max_spacing_m=spacing)
    check_polyline(xy, idx, tol, spacing)
    assert len(idx) - 1 == brute_min_legs(xy, tol, spacing)
    assert len(idx) - 1 <= greedy_legs(xy, tol, spacing)


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-math.pi, math.pi), b=st.floats(-math.pi, math.pi),
       ra=st.floats(1e-6, 1e6), rb=st.floats(1e-6, 1e6))
def test_pseudo_angle_orders_rays_as_their_angles(a: float, b: float, ra: float,
                                                  rb: float) -> None:
    """The DP's wedge compares rays by pseudo-angle: it must order them as atan2 does
    (any lengths), span (-2, 2] and put the half-turn at 2."""
    pa = _pseudo_angle(ra * math.cos(a), ra * math.sin(a))
    pb = _pseudo_angle(rb * math.cos(b), rb * math.sin(b))
    ta = math.atan2(ra * math.sin(a), ra * math.cos(a))
    tb = math.atan2(rb * math.sin(b), rb * math.cos(b))
    assert -2.0 < pa <= 2.0
    if abs(ta - tb) > 1e-9:
        assert (pa < pb) == (ta < tb)
    assert _pseudo_angle(-1.0, 0.0) == 2.0 and _pseudo_angle(1.0, 0.0) == 0.0


def test_dp_beats_greedy_somewhere():
    """Non-monotone validity makes greedy suboptimal on some curves; the DP never is."""
    wins = 0
    for seed in range(150):
        xy = smooth_curve(seed, 40)
        dp = len(sample_indices(xy, tolerance_m=3.0, max_spacing_m=150.0)) - 1
        gr = greedy_legs(xy, 3.0, 150.0)
        assert dp <= gr
        wins += dp < gr
    assert wins >= 1


def test_sampling_dense_curve_tolerance_and_spacing():
    s = np.arange(0.0, 20_000.0, 1.0)
    xy = np.column_stack([s, 800.0 * np.sin(s / 1500.0) + 300.0 * np.sin(s / 430.0)])
    for tol, spacing in ((1.0, 1000.0), (5.0, 1000.0), (20.0, 400.0)):
        wp = sample_waypoints(xy, tolerance_m=tol, max_spacing_m=spacing)
        idx = [int(np.flatnonzero((xy == w).all(axis=1))[0]) for w in wp]
        check_polyline(xy, idx, tol, spacing)
        # independent: every curve sample is within tol of the polyline
        d = np.full(len(xy), np.inf)
        for a, b in zip(wp[:-1], wp[1:], strict=True):
            d = np.minimum(d, seg_dist(xy, a, b))
        assert d.max() <= tol + 1e-9
    counts = [len(sample_waypoints(xy, tolerance_m=t, max_spacing_m=1e5)) for t in (1, 4, 16)]
    assert counts[0] > counts[1] > counts[2]  # looser tolerance, fewer waypoints


def test_sampling_straight_line_uses_spacing():
    xy = np.column_stack([np.arange(0.0, 5001.0), np.zeros(5001)])
    wp = sample_waypoints(xy, tolerance_m=1.0, max_spacing_m=1000.0)
    assert len(wp) == 6
    assert np.allclose(np.diff(wp[:, 0]), 1000.0)


def test_sampling_honours_segment_ok_with_forbidden_disc():
    # A half-circle arc around a forbidden disc: with a loose tolerance the chords would cut
    # through the disc; segment_ok must push waypoints back around it.
    th = np.linspace(np.pi, 0.0, 600)
    xy = np.column_stack([100.0 * np.cos(th), 100.0 * np.sin(th)])
    centre, radius = np.array([0.0, 40.0]), 55.0
    calls = []

    def ok(a, b):
        calls.append(1)
        return bool(seg_dist(np.array([centre]), a, b)[0] > radius)

    tol = 80.0
    free = sample_waypoints(xy, tolerance_m=tol, max_spacing_m=1000.0)
    assert not all(ok(a, b) for a, b in zip(free[:-1], free[1:], strict=True))
    wp = sample_waypoints(xy, tolerance_m=tol, max_spacing_m=1000.0, segment_ok=ok)
    for a, b in zip(wp[:-1], wp[1:], strict=True):
        assert seg_dist(np.array([centre]), a, b)[0] > radius  # independent re-check
    assert len(wp) > len(free)
    # minimal among polylines that honour the check (brute force on a thinned curve)
    sub = xy[::20]
    idx = sample_indices(sub, tolerance_m=tol, max_spacing_m=1000.0, segment_ok=ok)
    assert len(idx) - 1 == brute_min_legs(sub, tol, 1000.0, ok)


def test_whole_path_check_confirms_what_the_leg_checks_would():
    """With ``path_ok`` (all legs at once) the answer is the one the per-leg checks give,
    and a passing answer costs one call instead of one per leg."""
    t = np.linspace(0.0, 6.0, 3000)
    xy = np.column_stack([t * 1000.0, 300.0 * np.sin(t)])
    # inside the bend, 75 m off the curve: the unconstrained answer cuts through it
    centre, radius = np.array([1500.0, 300.0 * np.sin(1.5) - 75.0]), 40.0
    leg_calls, path_calls = [], []

    def ok(a, b):
        leg_calls.append(1)
        return bool(seg_dist(np.array([centre]), a, b)[0] > radius)

    def all_ok(poly):
        path_calls.append(1)
        return all(seg_dist(np.array([centre]), a, b)[0] > radius
                   for a, b in zip(poly[:-1], poly[1:], strict=True))

    free = sample_waypoints(xy, tolerance_m=80.0, max_spacing_m=1000.0)
    assert not all_ok(free)
    path_calls.clear()
    want = sample_waypoints(xy, tolerance_m=80.0, max_spacing_m=1000.0, segment_ok=ok)
    leg_calls.clear()
    got = sample_waypoints(xy, tolerance_m=80.0, max_spacing_m=1000.0, segment_ok=ok,
                           path_ok=all_ok)
    assert np.array_equal(got, want)
    assert path_calls and len(leg_calls) <= len(want) * len(path_calls)
    # a clear curve: one whole-path call, no leg calls
    leg_calls.clear()
    path_calls.clear()
    far = xy + np.array([0.0, 5000.0])
    sample_waypoints(far, tolerance_m=80.0, max_spacing_m=1000.0, segment_ok=ok,
                     path_ok=all_ok)
    assert path_calls == [1] and leg_calls == []


def test_sampling_raises_when_the_curve_itself_fails():
    xy = np.column_stack([np.arange(0.0, 50.0), np.zeros(50)])
    with pytest.raises(NoPathError):
        sample_waypoints(xy, tolerance_m=1.0, max_spacing_m=100.0,
                         segment_ok=lambda a, b: not (a[0] <= 20.5 <= b[0]))


def test_sampling_degenerate_inputs():
    assert sample_indices(np.zeros((1, 2)), tolerance_m=1, max_spacing_m=10) == [0]
    assert sample_indices(np.zeros((5, 2)), tolerance_m=1, max_spacing_m=10) == [0, 4]
    with pytest.raises(ValueError):
        sample_indices(np.array([[0.0, 0.0], [50.0, 0.0]]), tolerance_m=1, max_spacing_m=10)
    with pytest.raises(ValueError):
        sample_indices(np.array([[0.0, np.nan]]), tolerance_m=1, max_spacing_m=10)


# --------------------------------------------------------------------------- radii


def test_acceptance_radii_follow_turn_angle():
    R = 100.0
    wp = np.array([[0, 0], [1000, 0], [2000, 0], [2000, 1000], [1000, 1000 + 1e-9]])
    r = acceptance_radii(wp, min_turn_radius_m=R, min_radius_m=5.0, max_radius_m=500.0)
    assert r[0] == 5.0 and r[-1] == 5.0
    assert r[1] == 5.0  # straight through: no lead needed
    assert r[2] == pytest.approx(R * math.tan(math.radians(90) / 2))  # 90 deg turn
    assert r[3] == pytest.approx(R * math.tan(math.radians(90) / 2))
    sharp = np.array([[0, 0], [1000, 0], [0, 10]])
    r = acceptance_radii(sharp, min_turn_radius_m=R, max_radius_m=150.0)
    assert r[1] == 150.0  # clamped
    short = np.array([[0, 0], [30, 0], [30, 30]])
    r = acceptance_radii(short, min_turn_radius_m=R)
    assert r[1] <= 15.0  # never more than half of an adjacent leg


# --------------------------------------------------------------------------- items

WP = np.array([[36.52, -84.38], [36.53, -84.37], [36.5412345, -84.3598765]])
GROUND = np.array([300.0, 320.0, 310.0])
RADII = np.array([10.0, 35.0, 10.0])


def build(**kw):
    fence = kw.pop("fence", ())
    s = MissionSettings(**{"threshold_altitude_m": 520.0, "speed_mps": 22.0, "takeoff_alt_m": 40.0,
                           **kw})
    return build_mission(WP, home_lat_deg=36.52, home_lon_deg=-84.38, home_ground_m=300.0,
                         waypoint_ground_m=GROUND, acceptance_radii_m=RADII, settings=s,
                         fence_polygons_latlon=fence)


@pytest.mark.parametrize("frame_name, frame, cruise, takeoff", [
    ("amsl", 0, 520.0, 340.0), ("relative", 3, 220.0, 40.0), ("terrain", 10, 60.0, 40.0)])
def test_ardupilot_items(frame_name, frame, cruise, takeoff):
    m = build(altitude_frame=frame_name, terrain_agl_m=60.0 if frame_name == "terrain" else None)
    it = m.items
    assert [i.seq for i in it] == list(range(len(it)))
    assert it[0].command == MAV_CMD_NAV_WAYPOINT and it[0].frame == 0
    assert it[0].alt_m == 300.0 and (it[0].lat_e7, it[0].lon_e7) == (365200000, -843800000)
    assert it[1].command == MAV_CMD_NAV_TAKEOFF and it[1].frame == frame
    assert it[1].alt_m == pytest.approx(takeoff)
    assert it[2].command == MAV_CMD_DO_CHANGE_SPEED
    assert (it[2].param1, it[2].param2, it[2].param3) == (0.0, 22.0, -1.0)
    wps = it[3:6]
    assert all(w.command == MAV_CMD_NAV_WAYPOINT and w.frame == frame for w in wps)
    assert [w.alt_m for w in wps] == [pytest.approx(cruise)] * 3
    assert [w.param2 for w in wps] == list(RADII)
    assert wps[2].lat_e7 == 365412345 and wps[2].lon_e7 == -843598765
    assert it[6].command == MAV_CMD_NAV_RETURN_TO_LAUNCH and len(it) == 7
    assert m.home_alt_m == 300.0 and m.autopilot == "ardupilot"


def test_px4_has_no_home_item_and_refuses_terrain_frame():
    m = build(autopilot="px4", altitude_frame="relative")
    assert m.items[0].seq == 0 and m.items[0].command == MAV_CMD_NAV_TAKEOFF
    assert len(m.items) == 6
    with pytest.raises(ScenarioError) as exc:
        build(autopilot="px4", altitude_frame="terrain", terrain_agl_m=50.0)
    assert exc.value.key == "flight.altitude_frame" and exc.value.file is None
    assert exc.value.exit_code == 2


@pytest.mark.parametrize("end, cmd", [("loiter", MAV_CMD_NAV_LOITER_UNLIM),
                                      ("land", MAV_CMD_NAV_LAND)])
def test_end_items_at_goal(end, cmd):
    m = build(end=end, altitude_frame="relative", loiter_radius_m=80.0)
    last = m.items[-1]
    assert last.command == cmd
    assert (last.lat_e7, last.lon_e7) == (m.items[-2].lat_e7, m.items[-2].lon_e7)
    if end == "land":
        assert last.alt_m == pytest.approx(GROUND[-1] - 300.0)
    else:
        assert last.param3 == 80.0 and last.alt_m == pytest.approx(220.0)
    assert len(build(end="none").items) == 6


@pytest.mark.parametrize("kw, key", [
    ({"altitude_frame": "agl"}, "flight.altitude_frame"),
    ({"end": "crash"}, "mission.end"),
    ({"autopilot": "inav"}, "mission.autopilot"),
    ({"speed_mps": -3.0}, "flight.speed_mps"),
    ({"altitude_frame": "terrain"}, "flight.terrain_agl_m"),
    # terrain at a waypoint above it
    ({"threshold_altitude_m": 310.0}, "flight.threshold_altitude_m"),
])
def test_bad_settings_name_the_key(kw, key):
    with pytest.raises(ScenarioError) as exc:
        build(**kw)
    assert exc.value.key == key


@pytest.mark.parametrize("deg, e7", [(-0.00000006, -1), (0.00000006, 1), (0.00000004, 0),
                                     (-0.00000004, 0), (-0.00000009, -1),
                                     (179.99999996, 1800000000),
                                     (179.99999994, 1799999999), (-180.0, -1800000000),
                                     (47.3759999999999977, 473760000)])
def test_deg_to_e7_rounds_not_truncates(deg, e7):
    assert deg_to_e7(deg) == e7
    # and build_mission uses it for every position
    assert build_mission(np.array([[max(min(deg, 90.0), -90.0), deg]]), home_lat_deg=0.0,
                         home_lon_deg=deg, home_ground_m=0.0, waypoint_ground_m=[0.0],
                         acceptance_radii_m=[5.0],
                         settings=MissionSettings(threshold_altitude_m=100.0)).items[3].lon_e7 == e7


def test_fence_items_in_mission():
    poly = np.array([[36.6, -84.3], [36.61, -84.3], [36.61, -84.29], [36.6, -84.29]])
    m = build(fence=[poly, poly[:3]])
    assert len(m.fence) == 7
    assert [f.seq for f in m.fence] == list(range(7))
    assert all(f.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION for f in m.fence)
    assert all(f.mission_type == MAV_MISSION_TYPE_FENCE for f in m.fence)
    assert [f.param1 for f in m.fence] == [4.0] * 4 + [3.0] * 3


# --------------------------------------------------------------------------- fence


def disc_mask(rows, cols, discs):
    yy, xx = np.mgrid[0:rows, 0:cols]
    m = np.zeros((rows, cols), dtype=bool)
    for r, c, rad in discs:
        m |= (yy - r) ** 2 + (xx - c) ** 2 <= rad**2
    return m


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), tol=st.sampled_from([5.0, 30.0, 90.0]))
def test_fence_contains_every_high_risk_cell(seed, tol):
    rng = np.random.default_rng(seed)
    discs = [(rng.integers(0, 120), rng.integers(0, 150), rng.uniform(0.5, 30))
             for _ in range(rng.integers(1, 5))]
    mask = disc_mask(120, 150, discs)
    mask |= rng.random(mask.shape) < 0.002  # isolated single cells too
    cs = 30.0
    res = fence_polygons(mask, cell_size_m=cs, tolerance_m=tol, max_vertices=40)
    assert res.skipped_regions == 0
    assert all(3 <= len(p) <= 40 and is_simple(p) for p in res.polygons_xy_m)
    # independent check: sample points inside every high-risk cell lie in some polygon
    from matplotlib.path import Path

    rr, cc = np.nonzero(mask)
    inside = np.zeros(len(rr), dtype=bool)
    for fx in (0.001, 0.5, 0.999):
        for fy in (0.001, 0.5, 0.999):
            pts = np.column_stack([(cc + fx) * cs, (120 - rr - 1 + fy) * cs])
            hit = np.zeros(len(rr), dtype=bool)
            for p in res.polygons_xy_m:
                hit |= Path(p).contains_points(pts)
            assert hit.all()
            inside |= hit
    assert inside.all()


def test_fence_keeps_clear_of_the_path_and_bounds_vertices():
    cs = 30.0
    mask = disc_mask(300, 300, [(150, 100, 60)])  # east edge at col 160 -> x = 4830 m
    path = np.array([[4830.0 + 10.0, 0.0], [4830.0 + 10.0, 9000.0]])
    loose = fence_polygons(mask, cell_size_m=cs, tolerance_m=200.0)
    assert not clear_of(loose.polygons_xy_m[0], path)  # a loose fence would block the path
    res = fence_polygons(mask, cell_size_m=cs, tolerance_m=200.0, keep_clear_xy=path,
                         max_vertices=64)
    assert len(res.polygons_xy_m) == 1 and res.skipped_regions == 0
    assert clear_of(res.polygons_xy_m[0], path) and res.tolerances_m[0] < 200.0
    rr, cc = np.nonzero(mask)
    assert contains_cells(res.polygons_xy_m[0], rr, cc, n_rows=300, cell_size_m=cs)
    # a path through a hole of the region cannot be fenced: reported, not blocked
    ring = disc_mask(100, 100, [(50, 50, 30)]) & ~disc_mask(100, 100, [(50, 50, 15)])
    through = np.array([[50 * cs, 50 * cs], [50.5 * cs, 50.5 * cs]])
    res = fence_polygons(ring, cell_size_m=cs, tolerance_m=30.0, keep_clear_xy=through)
    assert res.polygons_xy_m == () and res.skipped_regions == 1


def test_fence_total_vertex_budget():
    mask = disc_mask(200, 200, [(50, 50, 30), (150, 150, 30), (50, 150, 30)])
    res = fence_polygons(mask, cell_size_m=30.0, tolerance_m=5.0, max_total_vertices=30)
    assert sum(map(len, res.polygons_xy_m)) <= 30 and len(res.polygons_xy_m) == 3
