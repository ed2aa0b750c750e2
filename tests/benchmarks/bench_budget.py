"""Benchmark: the P_detect budget plan against the exposure plan of the same mission (issue
28's goal: the budget route within 2x the exposure plan's warm time).

Usage: ``PYTHONPATH=src python3 tests/benchmarks/bench_budget.py [--mission missions/unseen.toml]
[--repeat 3]``

Plans the mission as shipped (``p_detect_max``) and with ``objective = "exposure"`` and no
budget, interleaved, after one warm-up of each (numba cache loads, first compiles), and prints
the best wall time of each (plan_mission, terrain to report), P_detect, length and the ratio.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from stealthplan.pipeline import plan_mission
from stealthplan.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="missions/unseen.toml")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    budget = load_scenario(args.mission)
    exposure = replace(budget, search=replace(budget.search, objective="exposure",
                                              p_detect_max=None))
    best: dict[str, float] = {}
    figures: dict[str, tuple[float, float]] = {}
    for k in range(args.repeat + 1):
        for name, sc in (("budget", budget), ("exposure", exposure)):
            t = time.perf_counter()
            res = plan_mission(sc)
            dt = time.perf_counter() - t
            assert res.detection is not None
            figures[name] = (res.detection.p_detect, res.trajectory_report.length_m)
            if k > 0:  # the first round warms up
                best[name] = min(best.get(name, dt), dt)
    for name in ("budget", "exposure"):
        p, length = figures[name]
        print(f"{name:>8}: best {best[name]:.2f} s, P_detect {p:.4f}, length {length:.0f} m")
    print(f"ratio = budget / exposure = {best['budget'] / best['exposure']:.2f} "
          f"(goal <= 2), best of {args.repeat} interleaved, after a warm-up")


if __name__ == "__main__":
    main()
