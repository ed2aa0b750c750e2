"""Where the tightest turn of the paper's curve sits, and why (docs/paper-readings.md, "the cause
of the failures").

For each random scenario of compare_methods.py (and the shipped missions), the reading first
coded (uniform u_hat, every vertex interpolated) is planned; on its dense samples the tightest
turn is found, and the script prints where it is: the fitted-point interval (Q_j, Q_{j+1})
holding it and its chord, the chords either side, the string-pulled edge it lies on (its
length, and whether it is the last edge), the speed |C'| there against the interval's mean
(a near-cusp has the speed near zero), and R_required / R_min; then the same route's tightest
turn under chord-length u_hat (the same points).

Usage: ``PYTHONPATH=src:tests python3 tests/benchmarks/paper_cusps.py [--seeds 30]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from stealthplan.pipeline import grid_route, prepare, run_search
from stealthplan.scenario import load_scenario
from stealthplan.scenario.spec import PaperReading
from stealthplan.trajectory.paper import AS_CODED, plan_paper_trajectory
from test_trajectory import corners, grid_path, scenario

ROOT = Path(__file__).resolve().parents[2]
CHORD = PaperReading(fit="interpolate", parametrization="chord", vertices=True,
                     smoothing_knots=False)


def where(name: str, xy: np.ndarray, kw: dict, r_min: float) -> dict[str, float] | None:
    res = plan_paper_trajectory(xy, reading=AS_CODED, **kw)
    traj = res.trajectory
    u = np.linspace(traj.u_min, traj.u_max, 200 * int(traj.u_max) + 1)
    kappa = np.abs(traj.curvature(u))
    i = int(np.argmax(kappa))
    us = u[i]
    q = res.fit_points_xy_m
    chords = np.hypot(*np.diff(q, axis=0).T)
    j = min(int(np.floor(us)), len(chords) - 1)
    if us - j > 0.5 and j + 1 < len(chords):
        near = j + 1  # the knot nearer the turn
    else:
        near = j
    side = [chords[k] for k in (j - 1, j + 1) if 0 <= k < len(chords)]
    speed = np.hypot(*traj.derivative(u[(u >= j) & (u <= j + 1)]).T)
    sp = float(np.hypot(*traj.derivative([us])[0]))
    edge = min(j // 3, len(res.edges_xy_m) - 2)
    e_len = float(np.hypot(*(res.edges_xy_m[edge + 1] - res.edges_xy_m[edge])))
    e_prev = (float(np.hypot(*(res.edges_xy_m[edge] - res.edges_xy_m[edge - 1])))
              if edge > 0 else float("nan"))
    chord_res = plan_paper_trajectory(xy, reading=CHORD, **kw)
    out = {"r_ratio": 1.0 / kappa[i] / r_min, "chord_m": float(chords[j]),
           "side_max_m": float(max(side)) if side else float("nan"),
           "edge_m": e_len, "prev_edge_m": e_prev,
           "last_edge": float(edge == len(res.edges_xy_m) - 2),
           "speed_ratio": sp / float(np.mean(speed)),
           "at_vertex": float(near % 3 == 0),
           "chord_r_ratio": chord_res.report.required_turn_radius_m / r_min,
           "flyable": float(res.flyable)}
    print(f"| {name} | {out['r_ratio']:.3g} | {j}/{len(chords)} | {out['chord_m']:.0f} | "
          f"{out['side_max_m']:.0f} | {e_len:.0f} | {e_prev:.0f} | "
          f"{'yes' if out['last_edge'] else 'no'} | {out['speed_ratio']:.2g} | "
          f"{out['chord_r_ratio']:.3g} |", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--no-missions", action="store_true")
    a = ap.parse_args()
    print("| case | R_req / R_min (uniform) | interval j / n | its chord (m) | longer "
          "neighbour chord (m) | edge (m) | previous edge (m) | last edge | speed / span mean "
          "| R_req / R_min (chord u_hat) |")
    print("|---|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    found = []
    if not a.no_missions:
        for name in ("demo.toml", "table1.toml"):
            sc = load_scenario(ROOT / "missions" / name)
            world = prepare(sc)
            route = grid_route(world, run_search(world))
            kw = dict(terrain=world.terrain, risk=world.risk, passable=world.passable,
                      limits=sc.flight, risk_weight=sc.search.risk_weight,
                      rcs=sc.aircraft.table)
            where(name, route, kw, sc.flight.min_turn_radius_m)
    for seed in range(a.seeds):
        cell = (30.0, 60.0, 90.0)[seed % 3]
        t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, 1 + seed % 4,
                                          seed % 2 == 0)
        se = corners(passable)
        if se is None:
            continue
        xy = grid_path(passable, risk.rho.astype(float), cell, *se)
        if xy is None or len(xy) < 3:
            continue
        kw = dict(terrain=t, risk=risk, passable=passable, limits=lim, risk_weight=50.0)
        got = where(f"seed {seed} ({cell:.0f} m)", xy, kw, lim.min_turn_radius_m)
        if got is not None and not got["flyable"]:
            found.append(got)
    if found:
        r = np.array([f["r_ratio"] for f in found])
        short = np.array([f["chord_m"] < 0.2 * f["side_max_m"] for f in found])
        last = np.array([f["last_edge"] for f in found])
        sp = np.array([f["speed_ratio"] for f in found])
        cr = np.array([f["chord_r_ratio"] for f in found])
        print(f"\nunflyable under uniform u_hat: {len(found)}; median R_req/R_min "
              f"{np.median(r):.3g}; tightest interval's chord < 1/5 of a neighbour's in "
              f"{int(short.sum())}; on the last edge in {int(last.sum())}; median speed there "
              f"/ span mean {np.median(sp):.2g}; the same points under chord u_hat: median "
              f"R_req/R_min {np.median(cr):.3g}")


if __name__ == "__main__":
    main()
