"""The paper's trajectory (section 5.2), under each of its readings, against the default
fairing, on the sets of docs/paper-readings.md: the two shipped missions and seeded random
scenarios.

Usage: ``PYTHONPATH=src:tests python3 tests/benchmarks/compare_methods.py [--seeds 30]
[--no-fair] [--smoothing off|on|both] [--no-missions] [--json FILE]``

The random scenarios are tests/harness/worlds.py's ``scenario(seed, n, cell, n_radars,
masking)`` (Gaussian hills, threshold at the 70 % quantile + 20 m, radars of 0.1-0.25 x the
grid's width) with its grid path (scipy's Dijkstra on the SPEC graph, lambda 50) between the
passable cells nearest two opposite corners; seed k takes cell (30, 60, 90)[k % 3] m, 1 +
k % 4 radars, masking on even k. Every method and reading runs on the same grid path with the
pipeline's settings (25 m track margin, dropped where too tight; waypoints at 5 m tolerance,
1000 m spacing). Prints one markdown row per set and reading.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from harness.worlds import corners, grid_path, scenario
from stealthplan.pipeline import run_method
from stealthplan.scenario import load_scenario
from stealthplan.scenario.spec import PaperReading
from stealthplan.studies import MethodRow, compare_methods, method_row, route_exporter
from stealthplan.trajectory.paper import all_readings

ROOT = Path(__file__).resolve().parents[2]


def random_rows(seed: int, readings: list[PaperReading], fair: bool) -> list[MethodRow] | None:
    cell = (30.0, 60.0, 90.0)[seed % 3]
    t, risk, passable, lim = scenario(seed, int(3600 / cell), cell, 1 + seed % 4, seed % 2 == 0)
    se = corners(passable)
    if se is None:
        return None
    xy = grid_path(passable, risk.rho.astype(float), cell, *se)
    if xy is None or len(xy) < 3:
        return None

    export = route_exporter(terrain=t, risk=risk, passable=passable, limits=lim, route=xy)
    runs: list[tuple[str, PaperReading | None]] = [("fair", None)] if fair else []
    runs += [("paper", r) for r in readings]
    rows = []
    for method, reading in runs:
        t0 = time.perf_counter()
        out = run_method(xy, method=method, terrain=t, risk=risk, passable=passable,
                         limits=lim, risk_weight=50.0, track_margin_m=25.0, paper=reading)
        rows.append(method_row(out, time_s=time.perf_counter() - t0, risk_weight=50.0,
                               export=export))
    return rows


def summary(name: str, sets: list[list[MethodRow]]) -> list[str]:
    """Markdown rows, one per method and reading: flyable count, failure kinds (scenarios
    with each), median tightest turn / R_min over the unflyable ones, and means of the
    figures over every scenario (the curve's figures, flyable or not; waypoints over the
    flyable ones)."""
    lines: list[str] = []
    for k in range(len(sets[0]) if sets else 0):
        rows = [s[k] for s in sets]
        fly = sum(r.flyable for r in rows)
        kinds: dict[str, int] = {}
        for r in rows:
            for kind in r.failures:
                kinds[kind] = kinds.get(kind, 0) + 1
        fails = ", ".join(f"{kd} {n}" for kd, n in sorted(kinds.items())) or "-"
        ratio = [r.required_turn_radius_m / r_min(r) for r in rows if not r.flyable
                 and r.required_turn_radius_m is not None]
        med = f"{np.median(ratio):.2g}" if ratio else "-"

        def mean(key: str, rows: list[MethodRow] = rows, only_flyable: bool = False) -> str:
            vals = [getattr(r, key) for r in rows if r.flyable or not only_flyable]
            vals = [v for v in vals if v is not None]
            return f"{np.mean(vals):.4g}" if vals else "-"

        lines.append(f"| {name} | {rows[0].label} | {fly}/{len(rows)} | {fails} | {med} | "
                     f"{mean('exposure')} | {mean('length_m')} | {mean('path_cost')} | "
                     f"{mean('control_points')} | {mean('waypoints', only_flyable=True)} | "
                     f"{mean('time_s')} |")
    return lines


R_MIN: dict[int, float] = {}


def r_min(row: MethodRow) -> float:
    """The row's R_min (kept by id of the row while its scenario is planned)."""
    return R_MIN[id(row)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--no-fair", action="store_true", help="the paper's readings only")
    ap.add_argument("--no-missions", action="store_true", help="the random set only")
    ap.add_argument("--smoothing", choices=("off", "on", "both"), default="off")
    ap.add_argument("--json", type=Path, help="also dump every row here")
    a = ap.parse_args()
    sm = {"off": [False], "on": [True], "both": [False, True]}[a.smoothing]
    readings = [r for s in sm for r in all_readings(smoothing_knots=s)]
    dump: dict[str, Any] = {}
    print("| set | reading | flyable | failures (scenarios) | median R_req / R_min (unflyable) "
          "| exposure | length (m) | path cost (m) | control points | waypoints (flyable) "
          "| time (s) |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    if not a.no_missions:
        for name in ("demo.toml", "table1.toml"):
            sc = load_scenario(ROOT / "missions" / name)
            res = compare_methods(sc, methods=("paper",) if a.no_fair else ("fair", "paper"),
                                  readings=readings)
            for r in res.rows:
                R_MIN[id(r)] = sc.flight.min_turn_radius_m
            dump[name] = [r.as_dict() for r in res.rows]
            print("\n".join(summary(name, [res.rows])), flush=True)
    sets: list[list[MethodRow]] = []
    seeds = []
    for seed in range(a.first, a.first + a.seeds):
        rows = random_rows(seed, readings, not a.no_fair)
        if rows is not None:
            cell = (30.0, 60.0, 90.0)[seed % 3]
            lim = scenario(seed, int(3600 / cell), cell, 1 + seed % 4, seed % 2 == 0)[3]
            for r in rows:
                R_MIN[id(r)] = lim.min_turn_radius_m
            sets.append(rows)
            seeds.append(seed)
    dump["random"] = {s: [r.as_dict() for r in rows] for s, rows in zip(seeds, sets,
                                                                         strict=True)}
    if sets:
        print("\n".join(summary(f"random ({len(sets)} scenarios)", sets)))
    if a.json:
        a.json.write_text(json.dumps(dump, indent=1))


if __name__ == "__main__":
    main()
