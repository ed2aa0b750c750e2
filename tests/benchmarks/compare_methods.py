"""The paper's trajectory (section 5.2) against the default fairing, on the three sets of the
README's "The paper's trajectory, rerun": the two shipped missions and seeded random scenarios.

Usage: ``PYTHONPATH=src:tests python3 tests/benchmarks/compare_methods.py [--seeds 30]``

The random scenarios are tests/harness/worlds.py's ``scenario(seed, n, cell, n_radars,
masking)`` (Gaussian hills, threshold at the 70 % quantile + 20 m, radars of 0.1-0.25 x the
grid's width) with its grid path (scipy's Dijkstra on the SPEC graph, lambda 50) between the
passable cells nearest two opposite corners; seed k takes cell (30, 60, 90)[k % 3] m, 1 +
k % 4 radars, masking on even k. Both methods run on the same grid path with the pipeline's
settings (25 m track margin, dropped where too tight; waypoints at 5 m tolerance, 1000 m
spacing). Prints one markdown row per set and method, then the scenarios the paper wins.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from harness.worlds import corners, grid_path, scenario
from stealthplan.comparison import MethodRow, compare_methods, method_row, route_exporter
from stealthplan.pipeline import run_method
from stealthplan.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def random_rows(seed: int) -> list[MethodRow] | None:
    cell = (30.0, 60.0, 90.0)[seed % 3]
    t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, 1 + seed % 4, seed % 2 == 0)
    se = corners(passable)
    if se is None:
        return None
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    if xy is None or len(xy) < 3:
        return None

    export = route_exporter(terrain=t, risk=risk, passable=passable, limits=lim, route=xy)
    rows = []
    for method in ("fair", "paper"):
        t0 = time.perf_counter()
        out = run_method(xy, method=method, terrain=t, risk=risk, passable=passable,
                         limits=lim, risk_weight=50.0, track_margin_m=25.0)
        rows.append(method_row(out, time_s=time.perf_counter() - t0, risk_weight=50.0,
                               export=export))
    return rows


def summary(name: str, sets: list[list[MethodRow]]) -> list[str]:
    """Markdown rows: share flyable; means over the cases where both methods are flyable
    (one scenario: its own figures, flyable or not)."""
    both = sets if len(sets) == 1 else [s for s in sets if all(r.flyable for r in s)]
    lines = []
    for k, method in enumerate(("fair", "paper")):
        fly = sum(s[k].flyable for s in sets)

        def mean(key: str, k: int = k) -> str:
            vals = [getattr(s[k], key) for s in both]
            if not vals or any(v is None for v in vals):
                return "-"
            return f"{np.mean(vals):.4g}"

        lines.append(f"| {name} | {method} | {fly}/{len(sets)} | {mean('exposure')} | "
                     f"{mean('length_m')} | {mean('path_cost')} | {mean('control_points')} | "
                     f"{mean('waypoints')} | {mean('time_s')} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--json", type=Path, help="also dump every row here")
    a = ap.parse_args()
    dump: dict[str, Any] = {}
    print("| set | method | flyable | exposure | length (m) | path cost (m) | control points "
          "| waypoints | time (s) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for name in ("demo.toml", "table1.toml"):
        res = compare_methods(load_scenario(ROOT / "missions" / name))
        dump[name] = [r.as_dict() for r in res.rows]
        print("\n".join(summary(name, [res.rows])), flush=True)
    sets: list[list[MethodRow]] = []
    seeds = []
    for seed in range(a.seeds):
        rows = random_rows(seed)
        if rows is not None:
            sets.append(rows)
            seeds.append(seed)
    dump["random"] = {s: [r.as_dict() for r in rows] for s, rows in zip(seeds, sets,
                                                                         strict=True)}
    print("\n".join(summary(f"random ({len(sets)} seeds)", sets)))
    wins = [(s, rows) for s, rows in zip(seeds, sets, strict=True)
            if rows[1].flyable and (not rows[0].flyable
                                    or rows[1].path_cost < rows[0].path_cost)]  # type: ignore[operator]
    for s, rows in wins:
        f, p = rows
        print(f"paper wins on seed {s}: path cost {p.path_cost:.0f} vs "
              f"{'unflyable' if not f.flyable else f'{f.path_cost:.0f}'}; exposure "
              f"{p.exposure:.4g} vs {f.exposure}; control points {p.control_points} vs "
              f"{f.control_points}")
    if a.json:
        a.json.write_text(json.dumps(dump, indent=1))


if __name__ == "__main__":
    main()
