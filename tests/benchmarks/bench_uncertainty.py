"""Uncertainty draws benchmark (issue 15): 32 draws x 20 uncertain radars on the 3601² tile.

Uses bench_plan.py's tile and scenario (``--workdir`` keeps them between runs) with every radar
uncertain (position 300 m, R_max 400 m, 1-sigma). Measures, each in a fresh process so that
peak RSS is the run's own:

* local: ``uncertainty.run_draws`` in process (the viewsheds' two threads), wall and peak RSS
  against the bars (60 s, 2 GiB), and the route's P_detect over the draws;
* cluster: the same draws on a loopback ``dask scheduler`` with two ``dask worker`` processes
  (one thread each, ``--memory-limit 8GiB``): wall, ratio to local, each worker's peak RSS,
  and that the sums are bitwise the local ones;
* the reference: one nominal risk field of the same 20 radars (what a plan computes once),
  so the per-draw cost is given in risk fields.

    PYTHONPATH=src python3 tests/benchmarks/bench_uncertainty.py [--draws 32] [--radars 20]
        [--workdir /work/wt/benchtile] [--no-cluster]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import make_scenario, make_tile

BAR_S = 60.0
BAR_RSS_GB = 2.0

CHILD = r"""
import hashlib, json, resource, sys, time
import numpy as np
from stealthplan import distributed
from stealthplan.pipeline import build_radars, flight_altitude, load_terrain
from stealthplan.radar import risk_field
from stealthplan.scenario import load_scenario
from stealthplan.uncertainty.stage import load_grid
from stealthplan.uncertainty import DrawPlan, RadarUncertainty, run_draws

path, draws, sigma_p, sigma_r, address = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), \
    float(sys.argv[4]), sys.argv[5]
t0 = time.perf_counter()
sc = load_scenario(path)
grid = load_grid(path)
distributed.prime(load_grid, path, grid)
radars = build_radars(sc, grid.terrain)
t_load = time.perf_counter() - t0
t0, c0 = time.perf_counter(), time.process_time()
nominal = risk_field(grid.terrain, radars, grid.altitude_m)
t_field, c_field = time.perf_counter() - t0, time.process_time() - c0
plan = DrawPlan(radars=radars, uncertainties=(RadarUncertainty(sigma_p, sigma_r),) * len(radars),
                seed=1, samples=draws)
runner = distributed.runner_for(address or None, timeout_s=60.0)
t0, c0 = time.perf_counter(), time.process_time()
ens = run_draws(plan, grid_key=path, loader=load_grid, runner=runner, shape=grid.terrain.shape)
t_draws, c_draws = time.perf_counter() - t0, time.process_time() - c0
from stealthplan.pipeline import _local
a, b = _local(grid.terrain.frame, sc.start), _local(grid.terrain.frame, sc.goal)
route = np.array([a, (b[0], a[1]), b])  # along the south and east edges, round the radars
t0 = time.perf_counter()
p = ens.route_p_detect(route, nominal, speed_mps=sc.flight.speed_mps)
t_route = time.perf_counter() - t0
workers = {}
if address:
    rss = runner.client.run(lambda: __import__("resource").getrusage(
        __import__("resource").RUSAGE_SELF).ru_maxrss)
    workers = {k: v for k, v in rss.items()}
    runner.close()
u = resource.getrusage(resource.RUSAGE_SELF)
bits = sum(len(z) for r in ens.records for z in r.visible_z)
print(json.dumps({"load_s": t_load, "field_s": t_field, "draws_s": t_draws, "route_s": t_route,
                  "field_cpu_s": c_field, "draws_cpu_s": c_draws,
                  "rss_kb": u.ru_maxrss, "cpu_s": u.ru_utime + u.ru_stime,
                  "digest": hashlib.sha256(ens.rho_sum.tobytes() + ens.seen_count.tobytes()
                                           + ens.high_count.tobytes()).hexdigest(),
                  "p_mean": float(np.mean(p)), "p95": float(np.percentile(p, 95)),
                  "p_digest": hashlib.sha256(p.tobytes()).hexdigest(),
                  "workers_rss_kb": workers, "pieces_on": sorted(set(ens.workers)),
                  "records_mb": bits / 1e6}))
"""


def child(path: Path, draws: int, sigma_p: float, sigma_r: float, address: str) -> dict:
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [src, *([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])])}
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, str(path), str(draws), str(sigma_p),
                        str(sigma_r), address], env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"child failed ({p.returncode}):\n{p.stderr[-4000:]}")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["wall_s"] = time.perf_counter() - t0
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_cluster(logs: Path) -> tuple[str, list[subprocess.Popen[bytes]]]:
    from distributed import Client

    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [src, *([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])])}
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=(logs / "s.log").open("wb"), stderr=subprocess.STDOUT,
                              env=env, start_new_session=True)]
    for k in range(2):
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--memory-limit", "8GiB", "--no-dashboard", "--host", "127.0.0.1",
             "--name", f"w{k}"], stdout=(logs / f"w{k}.log").open("wb"),
            stderr=subprocess.STDOUT, env=env, start_new_session=True))
    with Client(address, timeout=120, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=180)
    return address, procs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=32)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--sigma-p", type=float, default=300.0)
    ap.add_argument("--sigma-r", type=float, default=400.0)
    ap.add_argument("--workdir", type=Path, default=Path("/work/wt/benchtile"))
    ap.add_argument("--no-cluster", action="store_true")
    ap.add_argument("--no-local", action="store_true", help="the cluster run only")
    a = ap.parse_args()
    a.workdir.mkdir(parents=True, exist_ok=True)
    tif = a.workdir / "tile-3601-7.tif"
    if not tif.exists():
        make_tile(tif, 3601, 7)
    sc = a.workdir / f"bench-unc-{a.radars}.toml"
    make_scenario(sc, tif, a.radars, 7, 820.0)
    print(f"{a.draws} draws x {a.radars} uncertain radars (sigma {a.sigma_p:g} m position, "
          f"{a.sigma_r:g} m R_max) on {tif.name}, {os.cpu_count()} cores")
    if a.no_local:
        loc = json.loads((a.workdir / "bench-unc-local.json").read_text())
    else:
        loc = child(sc, a.draws, a.sigma_p, a.sigma_r, "")
        (a.workdir / "bench-unc-local.json").write_text(json.dumps(loc))
    per_draw = loc["draws_s"] / a.draws
    print(f"local:   draws {loc['draws_s']:6.1f} s (bar {BAR_S:.0f} s: "
          f"{loc['draws_s'] / BAR_S:.2f})  process wall {loc['wall_s']:.1f} s  CPU "
          f"{loc['cpu_s']:.1f} s  peak RSS {loc['rss_kb'] / 2**20:.2f} GiB (bar "
          f"{BAR_RSS_GB:.0f}: {loc['rss_kb'] / 2**20 / BAR_RSS_GB:.2f})")
    print(f"         one nominal risk field of the {a.radars} radars {loc['field_s']:.2f} s; "
          f"per draw {per_draw:.2f} s = {per_draw / loc['field_s']:.2f} risk fields; "
          f"route P over draws {loc['route_s']:.2f} s; records {loc['records_mb']:.1f} MB")
    cpu_draw = loc["draws_cpu_s"] / a.draws
    print(f"         CPU (all threads, robust to other load): draws {loc['draws_cpu_s']:.1f} s "
          f"(/ {os.cpu_count()} cores = {loc['draws_cpu_s'] / (os.cpu_count() or 1):.1f} s), "
          f"per draw {cpu_draw:.2f} s = {cpu_draw / loc['field_cpu_s']:.2f} risk fields "
          f"({loc['field_cpu_s']:.2f} s CPU each)")
    print(f"         route P_detect mean {loc['p_mean']:.4g}, p95 {loc['p95']:.4g}")
    if a.no_cluster:
        return
    with tempfile.TemporaryDirectory() as d:
        address, procs = start_cluster(Path(d))
        try:
            rem = child(sc, a.draws, a.sigma_p, a.sigma_r, address)
        finally:
            for p in reversed(procs):
                p.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
    same = rem["digest"] == loc["digest"] and rem["p_digest"] == loc["p_digest"]
    w = ", ".join(f"{v / 2**20:.2f}" for v in rem["workers_rss_kb"].values())
    print(f"cluster: draws {rem['draws_s']:6.1f} s  ratio to local "
          f"{rem['draws_s'] / loc['draws_s']:.2f}  client peak RSS "
          f"{rem['rss_kb'] / 2**20:.2f} GiB  workers' peak RSS [{w}] GiB  pieces on "
          f"{len(rem['pieces_on'])} workers; bitwise the local sums and P: {same}")
    _ = (hashlib, resource)


if __name__ == "__main__":
    main()
