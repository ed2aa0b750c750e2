"""Benchmark: the eq. 10 search (w = 1, a full optimal search) against scikit-image's MCP.

Usage: ``PYTHONPATH=src python3 tests/benchmarks/bench_search.py [--sizes 500,1000,2000,4000]``

Per size, a seeded synthetic grid: smooth-noise obstacle blobs (~25 %) plus four radars with a
1/R^4 risk field whose high-risk cores (rho >= 1) are excluded too; start and goal are the
passable cells of the largest 4-connected region nearest two opposite corners.

Fairness: scikit-image's ``route_through_array(costs, start, goal, fully_connected=True,
geometric=True)`` runs MCP_Geometric, whose edge cost is ``L * (cost_a + cost_b) / 2``. With
``costs = cell * (1 + risk_weight * rho)`` on passable cells and ``inf`` (MCP's "impassable")
elsewhere that is exactly our eq. 11 axis-edge cost; its diagonals differ slightly (no side
cells in the mean, and MCP cuts corners, so it does a little less work per diagonal). Both stop
when the goal is settled and both trace the path back; both timings include that (ours also
includes its input checks and padded working copy; MCP's excludes building its cost array).
Timings are in this process, best of ``--repeat`` interleaved runs, ours after a JIT warm-up
shown separately. Peak extra memory is measured in a child process per method (VmHWM minus
the RSS after loading the grid from .npy).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy import ndimage

from stealthplan.search import search

CELL_M = 30.0
RISK_WEIGHT = 20.0


def make_grid(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, tuple[int, int],
                                               tuple[int, int]]:
    """Seeded synthetic (passable, rho float32, start, goal) on an n x n grid."""
    rng = np.random.default_rng(seed)
    noise = ndimage.gaussian_filter(rng.standard_normal((n, n)).astype(np.float32), sigma=6.0)
    passable = noise < np.quantile(noise[:: max(1, n // 500), :: max(1, n // 500)], 0.75)
    del noise
    rho = np.zeros((n, n), dtype=np.float32)
    r = np.arange(n, dtype=np.float32)[:, None]
    c = np.arange(n, dtype=np.float32)[None, :]
    for _ in range(4):
        rr, rc = rng.uniform(0.2, 0.8, 2) * n
        r_max = rng.uniform(0.05, 0.12) * n
        rho += (r_max / (np.hypot(r - rr, c - rc) + 1.0)) ** 4
    passable &= rho < 1.0
    labels, _ = ndimage.label(passable)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    del labels
    rows, cols = np.nonzero(main)
    d0 = rows + cols
    d1 = (n - 1 - rows) + (n - 1 - cols)
    start = (int(rows[np.argmin(d0)]), int(cols[np.argmin(d0)]))
    goal = (int(rows[np.argmin(d1)]), int(cols[np.argmin(d1)]))
    return passable, rho, start, goal


def mcp_costs(passable: np.ndarray, rho: np.ndarray) -> np.ndarray:
    return np.where(passable, CELL_M * (1.0 + RISK_WEIGHT * rho.astype(np.float64)), np.inf)


def run_ours(passable: np.ndarray, rho: np.ndarray, start: tuple[int, int],
             goal: tuple[int, int]) -> tuple[float, dict[str, float]]:
    t = time.perf_counter()
    path = search(passable, rho, CELL_M, start, goal, w=1.0, risk_weight=RISK_WEIGHT,
                  node_risk_weight=0.0)
    dt = time.perf_counter() - t
    return dt, {"explored": path.explored_nodes, "cost": path.path_cost, "cells": len(path.cells)}


def run_mcp(costs: np.ndarray, start: tuple[int, int],
            goal: tuple[int, int]) -> tuple[float, dict[str, float]]:
    from skimage.graph import route_through_array

    t = time.perf_counter()
    route, cost = route_through_array(costs, start, goal, fully_connected=True, geometric=True)
    dt = time.perf_counter() - t
    return dt, {"cost": float(cost), "cells": len(route)}


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak_rss_bytes() -> int:
    # VmHWM is this process's own high-water mark; ru_maxrss would also count the parent's
    # RSS at fork time, which exec does not reset.
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(method: str, folder: str) -> None:
    """Run one method on the saved grid; print its peak memory above the loaded grid."""
    passable = np.load(os.path.join(folder, "passable.npy"))
    rho = np.load(os.path.join(folder, "rho.npy"))
    ends = np.load(os.path.join(folder, "ends.npy"))
    start, goal = (int(ends[0]), int(ends[1])), (int(ends[2]), int(ends[3]))
    if method == "ours":
        # JIT cache load on a tiny grid first, so its memory is not counted
        search(np.ones((2, 2), bool), np.zeros((2, 2), np.float32), 1.0, (0, 0), (1, 1), w=1.0,
               risk_weight=1.0, node_risk_weight=0.0)
        rss0 = _rss_bytes()
        run_ours(passable, rho, start, goal)
    else:
        import skimage.graph  # noqa: F401  - import cost not counted

        rss0 = _rss_bytes()
        run_mcp(mcp_costs(passable, rho), start, goal)  # includes building its cost array
    peak = _peak_rss_bytes()
    print(json.dumps({"peak_extra_mb": (peak - rss0) / 2**20}))


def child_memory(method: str, folder: str) -> float:
    out = subprocess.run(
        [sys.executable, __file__, "--child", method, "--folder", folder],
        check=True, capture_output=True, text=True, env=os.environ,
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1])["peak_extra_mb"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="500,1000,2000,4000")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed runs per method, interleaved; the best is reported (default 3)")
    ap.add_argument("--no-memory", action="store_true", help="skip the child-process RSS runs")
    ap.add_argument("--child", choices=["ours", "mcp"], help=argparse.SUPPRESS)
    ap.add_argument("--folder", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.folder)
        return

    t = time.perf_counter()
    for dtype in (np.float32, np.float64):  # both kernel specialisations (compile or cache load)
        search(np.ones((2, 2), bool), np.zeros((2, 2), dtype), 1.0, (0, 0), (1, 1), w=1.0,
               risk_weight=1.0, node_risk_weight=0.0)
    print(f"JIT warm-up (compile or on-disk cache load, both rho dtypes): "
          f"{time.perf_counter() - t:.2f} s")
    header = (f"{'size':>6} {'cells':>10} {'explored':>10} {'ours_s':>8} {'ns/node':>8} "
              f"{'mcp_s':>8} {'ratio':>6} {'ours_MB':>8} {'mcp_MB':>8} {'cost_ours':>12} "
              f"{'cost_mcp':>12}")
    print(header)
    for n in (int(s) for s in args.sizes.split(",")):
        passable, rho, start, goal = make_grid(n)
        ours_s = mcp_s = float("inf")
        for _ in range(args.repeat):  # interleaved, best of: this machine may be shared
            dt, ours = run_ours(passable, rho, start, goal)
            ours_s = min(ours_s, dt)
            t = time.perf_counter()
            costs = mcp_costs(passable, rho)
            build_s = time.perf_counter() - t
            dt, mcp = run_mcp(costs, start, goal)
            mcp_s = min(mcp_s, dt)
            del costs
        ours_mb = mcp_mb = float("nan")
        if not args.no_memory:
            with tempfile.TemporaryDirectory() as folder:
                np.save(os.path.join(folder, "passable.npy"), passable)
                np.save(os.path.join(folder, "rho.npy"), rho)
                np.save(os.path.join(folder, "ends.npy"), np.array([*start, *goal]))
                ours_mb = child_memory("ours", folder)
                mcp_mb = child_memory("mcp", folder)
        print(f"{n:>6} {n * n:>10} {ours['explored']:>10} {ours_s:>8.3f} "
              f"{1e9 * ours_s / ours['explored']:>8.0f} {mcp_s:>8.3f} {ours_s / mcp_s:>6.3f} "
              f"{ours_mb:>8.0f} {mcp_mb:>8.0f} {ours['cost']:>12.1f} {mcp['cost']:>12.1f}",
              flush=True)
    print(f"ratio = ours / MCP time (target <= 0.5), best of {args.repeat}; MCP's time excludes "
          f"building its cost array (last: {build_s:.3f} s). MB = peak RSS above the loaded grid "
          "(MCP's includes its float64 cost array). Costs differ only by MCP's diagonal rule.")


if __name__ == "__main__":
    main()
