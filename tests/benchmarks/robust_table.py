"""Robust vs nominal routes on seeded scenarios (issue 15): the README's table.

Each seed makes a synthetic "hills" scenario (240 x 240 cells of 30 m) with four masked radars
whose sites are known to ``--sigma`` m (1-sigma, each axis) and R_max to 10 %, start and goal
at opposite corners. The scenario is planned twice, ``robust = "nominal"`` and
``robust = "mean"``, with the same ``search.seed`` and ``samples``: both routes are then flown
through the same draws, so their mean P_detect compare like for like.

    PYTHONPATH=src python3 tests/benchmarks/robust_table.py [--seeds 1-8] [--samples 32]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from stealthplan.errors import StealthplanError
from stealthplan.pipeline import plan_mission
from stealthplan.scenario import load_scenario


def scenario_text(seed: int, robust: str, samples: int, sigma_m: float) -> str:
    rng = np.random.default_rng(seed)
    lines = [f'name = "robust-{seed}"', "[terrain]", 'synthetic = "hills"', f"seed = {seed}",
             "size = [240, 240]", "cell_size_m = 30.0", "origin = { lat = 36.5, lon = -84.4 }",
             "[flight]", "threshold_altitude_m = 520.0", "clearance_m = 30.0",
             "speed_mps = 25.0", "max_bank_deg = 30.0",
             "[start]", "x_m = 400.0", "y_m = 400.0", "[goal]", "x_m = 6800.0", "y_m = 6800.0"]
    for i in range(4):
        x, y = rng.uniform(1500, 5700, size=2)
        r_max = rng.uniform(700, 1300)
        lines += ["[[radar]]", f'name = "r{i}"', f"x_m = {x:.0f}", f"y_m = {y:.0f}",
                  "height_agl_m = 15.0", f"detection_range_m = {r_max:.0f}",
                  f"position_sigma_m = {sigma_m:g}",
                  f"detection_range_sigma_m = {0.1 * r_max:.0f}"]
    lines += ["[search]", f'robust = "{robust}"', f"samples = {samples}", "seed = 11",
              "[mission]", 'end = "loiter"']
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1-8")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--sigma", type=float, default=300.0)
    a = ap.parse_args()
    lo, _, hi = a.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    print("| seed | nominal: P mean / p95 | robust: P mean / p95 | nominal length (km) | "
          "robust length (km) | length cost |")
    print("|---|---|---|---|---|---|")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for seed in seeds:
            out = {}
            for robust in ("nominal", "mean"):
                p = Path(d) / f"s{seed}-{robust}.toml"
                p.write_text(scenario_text(seed, robust, a.samples, a.sigma))
                try:
                    r = plan_mission(load_scenario(p)).report.as_dict()
                except StealthplanError as exc:
                    out[robust] = None
                    print(f"seed {seed} {robust}: {exc}")
                    continue
                u = r["detection"]["uncertain"]
                out[robust] = (u["p_detect_mean"], u["p_detect_p95"],
                               r["trajectory"]["length_m"] / 1000)
            if out.get("nominal") is None or out.get("mean") is None:
                continue
            n, m = out["nominal"], out["mean"]
            rows.append((n, m))
            print(f"| {seed} | {n[0]:.3f} / {n[1]:.3f} | {m[0]:.3f} / {m[1]:.3f} | "
                  f"{n[2]:.2f} | {m[2]:.2f} | {100 * (m[2] / n[2] - 1):+.1f} % |")
    if rows:
        n = np.array([r[0] for r in rows])
        m = np.array([r[1] for r in rows])
        print(f"| mean | {n[:, 0].mean():.3f} / {n[:, 1].mean():.3f} | {m[:, 0].mean():.3f} / "
              f"{m[:, 1].mean():.3f} | {n[:, 2].mean():.2f} | {m[:, 2].mean():.2f} | "
              f"{100 * (m[:, 2].mean() / n[:, 2].mean() - 1):+.1f} % |")
        print(f"robust mean P_detect lower in {int(np.sum(m[:, 0] < n[:, 0]))} of {len(rows)}")


if __name__ == "__main__":
    main()
