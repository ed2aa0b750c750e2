"""Benchmark: the one A* kernel (issue 28; issue 23 item 2) against the two kernels it
replaced, on bench_search.py's grids, uniform edge costs (the default search).

Usage: ``PYTHONPATH=src python3 tests/benchmarks/bench_one_kernel.py [--ref e949713]
[--sizes 1000,2000] [--repeat 7]``

The reference is ``src/stealthplan/search/astar.py`` at git revision ``--ref`` (the last one
with a uniform and an aspect-aware copy of the queue loop), loaded from ``git show`` as a
module of the package. Both searches must give the same path, cost and explored nodes; the
timings are CPU seconds (the search is one thread), best of ``--repeat`` interleaved runs,
after a warm-up; the ratio is one kernel / two kernels.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_search import CELL_M, RISK_WEIGHT, make_grid

from stealthplan.search import search


def reference(rev: str, folder: str):  # type: ignore[no-untyped-def]
    root = Path(__file__).resolve().parents[2]
    show = ["git", "-C", str(root), "show", f"{rev}:src/stealthplan/search/astar.py"]
    text = subprocess.run(show, check=True, capture_output=True, text=True).stdout
    path = Path(folder) / "astar_ref.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("stealthplan.search._astar_ref", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.search


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="e949713")
    ap.add_argument("--sizes", default="1000,2000")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        old = reference(args.ref, folder)
        for n in (int(s) for s in args.sizes.split(",")):
            passable, rho, s, g = make_grid(n)
            kw = dict(w=1.0, risk_weight=RISK_WEIGHT, node_risk_weight=0.0)
            a = search(passable, rho, CELL_M, s, g, **kw)
            b = old(passable, rho, CELL_M, s, g, **kw)
            assert np.array_equal(a.cells, b.cells) and a.path_cost == b.path_cost
            assert a.explored_nodes == b.explored_nodes
            tn, to = [], []
            for _ in range(args.repeat):
                t = time.process_time()
                search(passable, rho, CELL_M, s, g, **kw)
                tn.append(time.process_time() - t)
                t = time.process_time()
                old(passable, rho, CELL_M, s, g, **kw)
                to.append(time.process_time() - t)
            print(f"n={n}: explored {a.explored_nodes}, one kernel {min(tn):.3f} s, two kernels "
                  f"{min(to):.3f} s, ratio = {min(tn) / min(to):.3f}")
    print("ratio = one kernel / two kernels, CPU time, best of "
          f"{args.repeat} interleaved; same path, cost and explored nodes")


if __name__ == "__main__":
    main()
