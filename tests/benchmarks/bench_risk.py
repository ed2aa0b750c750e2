"""Benchmark (issue 7, bar 2): the masked risk field of 20 radars on 2000 x 2000 against
gdal_viewshed run for the same 20 observers.

Run: ``python3 tests/benchmarks/bench_risk.py [--size N] [--radars K] [--repeat R]``.
Ours is ``radar.risk_field`` (viewsheds, the rho running sum, high-risk cells and the packed
V_i bits; radars in parallel threads) for a constant flight altitude (the threshold, the
usual case) and for a terrain-following one (per-cell targets, as gdal_viewshed's ``-tz``);
best of ``--repeat`` after a JIT warm-up shown apart. The reference is the wall time of one
``gdal_viewshed`` command per observer on the same DEM as a GeoTIFF (Debian's gdal-bin, for
the benchmark only). Peak RSS is this process's VmHWM (gdal runs in child processes).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_viewshed import ANTENNA_AGL_M, CELL_M, TARGET_AGL_M, fractal_dem, run_gdal

from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, risk_field
from stealthplan.terrain import Terrain


def vm_hwm_mib() -> float:
    """Peak resident set of this process (MiB), from /proc/self/status."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=2000)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.size
    dem = fractal_dem(n, seed=args.seed)
    rng = np.random.default_rng(args.seed + 1)
    sites = [(int(r), int(c)) for r, c in rng.integers(0, n, size=(args.radars, 2))]
    terrain = Terrain(elevation_m=dem.astype(np.float64), cell_size_m=CELL_M,
                      frame=LocalFrame.centred(36.5, -84.4))
    radars = [Radar(x_m=(c + 0.5) * CELL_M, y_m=(n - r - 0.5) * CELL_M, range_m=5000.0,
                    height_agl_m=ANTENNA_AGL_M) for r, c in sites]
    print(f"DEM {n}x{n}, {CELL_M:g} m cells, {len(radars)} masked radars, antenna "
          f"{ANTENNA_AGL_M:g} m AGL; {os.cpu_count()} cores")
    altitudes = {
        "constant altitude (threshold)": np.full(dem.shape, float(np.percentile(dem, 60))),
        f"terrain-following ({TARGET_AGL_M:g} m AGL)": terrain.elevation_m + TARGET_AGL_M,
    }
    t = time.perf_counter()
    risk_field(terrain, radars[:2], next(iter(altitudes.values())))
    print(f"warm-up (JIT compile or cache load + 2 radars): {time.perf_counter() - t:.3f} s")
    ours: dict[str, float] = {}
    for label, alt in altitudes.items():
        best = float("inf")
        for _ in range(args.repeat):
            t = time.perf_counter()
            rf = risk_field(terrain, radars, alt)
            best = min(best, time.perf_counter() - t)
        ours[label] = best
        print(f"stealthplan risk_field, {label}: {best:.3f} s "
              f"({best / len(radars) * 1e3:.1f} ms per radar; high-risk cells "
              f"{rf.high_risk.mean():.3f})")
    print(f"peak RSS (this process): {vm_hwm_mib():.0f} MiB")
    exe = shutil.which("gdal_viewshed")
    if exe is None:
        print("gdal_viewshed not on PATH (apt-get install gdal-bin): no comparison")
        return 0
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    version = version.strip().splitlines()[0] if version.strip() else "version unknown"
    theirs = theirs_cpu = float("inf")
    for _ in range(max(1, args.repeat - 1)):
        with tempfile.TemporaryDirectory() as d:
            wall, cpu, _grids = run_gdal(exe, dem, sites, Path(d))
        theirs = min(theirs, wall)
        theirs_cpu = min(theirs_cpu, cpu)
    print(f"gdal_viewshed ({version}), {len(sites)} observers: {theirs:.3f} s "
          f"({theirs / len(sites) * 1e3:.1f} ms per observer, wall per command incl. start, "
          f"read and write; CPU {theirs_cpu:.3f} s)")
    for label, mine in ours.items():
        print(f"ratio ours / gdal_viewshed, {label}: {mine / theirs:.2f} "
              f"({'meets' if mine <= theirs else 'misses'} bar 2: <= 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
