"""Benchmark: the aspect-aware search's added cost (issue 13), on bench_plan.py's tile.

Usage: ``PYTHONPATH=src python3 tests/benchmarks/bench_aspect.py [--workdir DIR] [--repeat 3]``

Builds (or reuses, in ``--workdir``) bench_plan.py's 3601 x 3601 SRTM1-sized tile and its
scenario with 20 masked radars plus ``[aircraft] rcs_table`` (a nose-on-small, abeam-large
aspect table, sigma_ref its mean), prepares the world once, then runs the scenario's search
with uniform sigma and with the table in turn, ``--repeat`` times each, and prints wall and
CPU time (the search is one thread: CPU time is the figure to trust on a loaded machine),
explored nodes and path cost; then the peak RSS of a child process that prepares and runs
only one kind of search, for each kind. End-to-end: ``bench_plan.py --rcs-table CSV``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import make_scenario, make_tile

TABLE = ("aspect_deg,rcs_m2\n0,0.01\n30,0.05\n60,0.6\n90,1.0\n120,0.6\n150,0.05\n"
         "180,0.01\n")


def child(scenario: Path, kind: str, repeat: int) -> dict[str, object]:
    from stealthplan.pipeline import prepare
    from stealthplan.scenario import load_scenario
    from stealthplan.search import aspect_field, search

    sc = load_scenario(scenario)
    w = prepare(sc)
    assert sc.aircraft.table is not None
    af = aspect_field(w.risk, sc.aircraft.table)
    s = sc.search
    runs = []
    for _ in range(repeat):
        for k in (["uniform", "aspect"] if kind == "both" else [kind]):
            t0, c0 = time.perf_counter(), time.process_time()
            p = search(w.passable, w.risk.rho, w.terrain.cell_size_m, w.start_cell,
                       w.goal_cell, w=s.w, risk_weight=s.risk_weight,
                       node_risk_weight=s.node_risk_weight,
                       aspect=af if k == "aspect" else None)
            runs.append([k, time.perf_counter() - t0, time.process_time() - c0,
                         p.explored_nodes, p.path_cost])
    hwm = next(int(line.split()[1]) for line in open("/proc/self/status")
               if line.startswith("VmHWM"))
    return {"runs": runs, "hwm_gib": hwm / 2**20, "shape": list(w.terrain.shape)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/bench_work"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("SCENARIO", "KIND"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(Path(a.child[0]), a.child[1], a.repeat)))
        return
    a.workdir.mkdir(parents=True, exist_ok=True)
    tif = a.workdir / "tile-3601-7.tif"
    if not tif.exists():
        make_tile(tif, 3601, 7)
    table = a.workdir / "nose.csv"
    table.write_text(TABLE)
    sc = a.workdir / "bench-aspect.toml"
    make_scenario(sc, tif, 20, 7, 820.0, table)
    env = dict(os.environ)

    def run(kind: str, repeat: int) -> dict[str, object]:
        out = subprocess.run([sys.executable, __file__, "--child", str(sc), kind,
                              "--repeat", str(repeat)], env=env, capture_output=True,
                             text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    both = run("both", a.repeat)
    print(f"grid {both['shape']}, 20 masked radars")
    for k, wall, cpu, nodes, cost in both["runs"]:  # type: ignore[misc]
        print(f"{k:8s} wall {wall:6.2f} s  CPU {cpu:6.2f} s  explored {nodes:8d}  "
              f"cost {cost:.1f}")
    for kind in ("uniform", "aspect"):
        print(f"peak RSS, prepare + {kind} search: {run(kind, 1)['hwm_gib']:.3f} GiB")


if __name__ == "__main__":
    main()
