"""Issue 4 end to end: on random scenarios the exported polyline, read back from the written
.waypoints file, stays over flyable terrain, out of high-risk cells and within tolerance_m of
the spline, checked independently of the planner's own checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pymavlink import mavwp

from stealthplan.errors import NoPathError, ScenarioError
from stealthplan.outputs import write_plan_outputs
from stealthplan.pipeline import plan_mission
from stealthplan.scenario import load_scenario

KINDS = ("hills", "ridges", "valley")
SEEDS = range(12)


def scenario_text(seed: int) -> str:
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % 3]
    cell = float(rng.choice([30.0, 60.0, 90.0]))
    n = 70
    size = n * cell
    radars = []
    for i in range(int(rng.integers(0, 4))):
        x, y = rng.uniform(0.3, 0.7, 2) * size
        r_max = rng.uniform(0.05, 0.15) * size
        radars.append(f"[[radar]]\nname = \"r{i}\"\nx_m = {x:.1f}\ny_m = {y:.1f}\n"
                      f"height_agl_m = 12.0\ndetection_range_m = {r_max:.1f}\n"
                      f"masking = {'true' if rng.random() < 0.7 else 'false'}\n")
    tol = float(rng.choice([2.0, 5.0, 10.0]))
    # start and goal: the lowest cells of the south-west and north-east quarters
    from stealthplan.geodesy import LocalFrame
    from stealthplan.terrain import synthetic_terrain

    t = synthetic_terrain(kind, seed=seed, size=(n, n), cell_size_m=cell,
                          frame=LocalFrame.centred(0.0, 0.0))
    q = n // 4
    ends = []
    for rs, cs in ((slice(n - q, n - 2), slice(2, q)), (slice(2, q), slice(n - q, n - 2))):
        sub = t.elevation_m[rs, cs]
        i, j = np.unravel_index(np.argmin(sub), sub.shape)
        ends.append(t.cell_centre(rs.start + i, cs.start + j))
    (sx, sy), (gx, gy) = ends
    return f"""
name = "rand{seed}"
[terrain]
synthetic = "{kind}"
seed = {seed}
size = [{n}, {n}]
cell_size_m = {cell}
origin = {{ lat = {rng.uniform(-60, 60):.4f}, lon = {rng.uniform(-179, 179):.4f} }}
[flight]
threshold_altitude_m = {200 + 500 * rng.uniform(0.65, 0.9):.1f}
clearance_m = 20.0
speed_mps = {rng.uniform(15, 30):.1f}
max_bank_deg = {rng.uniform(25, 45):.1f}
[start]
x_m = {float(sx):.1f}
y_m = {float(sy):.1f}
[goal]
x_m = {float(gx):.1f}
y_m = {float(gy):.1f}
[mission]
tolerance_m = {tol}
max_spacing_m = {rng.uniform(300, 1500):.0f}
{"".join(radars)}
"""


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (N, 2) to each segment a[k]-b[k]; returns (N, K)."""
    ab = b - a
    l2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / l2, 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.asarray(np.hypot(*(p[:, None, :] - proj).transpose(2, 0, 1)))


def exported_polyline_case(seed: int, tmp_path: Path) -> str:
    """Plan random scenario ``seed``, export it and check the written .waypoints file
    independently; returns "planned", or the error of an infeasible scenario (never
    exported): "NoPathError", or "ScenarioError" for an end on unflyable ground (exit 2)."""
    sc_path = tmp_path / "s.toml"
    sc_path.write_text(scenario_text(seed))
    sc = load_scenario(sc_path)
    try:
        result = plan_mission(sc)
    except (NoPathError, ScenarioError) as exc:
        return type(exc).__name__
    out = tmp_path / "out"
    out.mkdir()
    write_plan_outputs(result, out, plot=False)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out / "mission.waypoints"))
    items = [loader.wp(i) for i in range(n)]
    home = items[0]
    nav = [w for w in items[1:] if w.command == 16]
    assert nav
    w = result.world
    frame = w.terrain.frame
    lat = np.array([home.x] + [it.x for it in nav])
    lon = np.array([home.y] + [it.y for it in nav])
    x, y = frame.from_wgs84(lat, lon)
    poly = np.column_stack([x, y])
    assert np.hypot(*(poly[0] - w.start_xy_m)) < 0.05
    assert np.hypot(*(poly[-1] - w.goal_xy_m)) < 0.05
    # every leg no longer than max_spacing_m
    legs = np.hypot(*np.diff(poly, axis=0).T)
    assert legs.max() <= sc.mission.max_spacing_m + 0.05
    # sample the polyline at 1/20 cell: every point's cell passable (flyable, not high-risk)
    cell = w.terrain.cell_size_m
    pts = []
    for a, b in zip(poly[:-1], poly[1:], strict=True):
        k = max(2, int(np.ceil(np.hypot(*(b - a)) / (cell / 20))))
        pts.append(a + np.linspace(0, 1, k)[:, None] * (b - a))
    p = np.concatenate(pts)
    rows, cols = w.terrain.shape
    r = np.floor(rows - p[:, 1] / cell).astype(int).clip(0, rows - 1)
    c = np.floor(p[:, 0] / cell).astype(int).clip(0, cols - 1)
    assert w.flyable[r, c].all(), "polyline over unflyable terrain"
    assert not w.risk.high_risk[r, c].any(), "polyline inside radar coverage"
    # deviation from the spline <= tolerance, both ways
    spline = result.trajectory.sample(0.5)
    d1 = _seg_dist(spline[::4], poly[:-1], poly[1:]).min(axis=1)
    assert d1.max() <= sc.mission.tolerance_m + 0.05
    d2 = _seg_dist(p[::3], spline[:-1], spline[1:]).min(axis=1)
    assert d2.max() <= sc.mission.tolerance_m + 0.05
    # altitude: the threshold in frame 0
    assert all(it.frame == 0 and abs(it.z - sc.flight.threshold_altitude_m) < 0.01 for it in nav)
    return "planned"


def test_exported_polylines_are_safe_and_close(tmp_path: Path) -> None:
    """Every random scenario that plans exports a safe polyline close to its spline, and
    enough of them plan for that to mean something. A scenario whose start or goal lies on
    unflyable ground (ScenarioError) is assumed away. Measured: of the 12 seeds 6 plan, 4 end
    in NoPathError, 2 in ScenarioError (of seeds 12-23: 7, 4, 1); the floor, half of the
    cases that reach the planner, leaves room for one to turn infeasible."""
    outcomes = {}
    for seed in SEEDS:
        d = tmp_path / f"seed{seed}"
        d.mkdir()
        outcomes[seed] = exported_polyline_case(seed, d)
    cases = sum(v != "ScenarioError" for v in outcomes.values())
    planned = sum(v == "planned" for v in outcomes.values())
    assert cases >= 8 and planned >= 0.5 * cases, outcomes
