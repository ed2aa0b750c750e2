"""End-to-end benchmark (issue 7, bar 3): `stealthplan plan` on an SRTM1-sized tile.

Writes a 3601 x 3601 EPSG:4326 GeoTIFF (1 arc-second, seeded fractal terrain; resampled by
the loader to a ~4000 x 3300 grid of 27.6 m cells, the same 13 M cells) and a scenario with 20
terrain-masked radars and a start and goal at opposite corners (a ~160 km route), then runs the
real CLI (``stealthplan plan``, all default outputs incl. plot.png) in a subprocess with a fresh
numba cache directory: the first run pays the JIT compilation, the next ``--repeat`` runs use
the cache (best shown). Prints wall time, per-stage timings from report.json, the rest of the
wall (interpreter start, imports, writing the files), peak RSS, the ratios to the bars, and the
share of trajectory + export (+ writing) in the wall time (bar 4).

    python3 tests/benchmarks/bench_plan.py [--size 3601] [--radars 20] [--threshold 820]
        [--repeat 2] [--workdir DIR] [--rcs-table CSV]   # DIR keeps the tile between runs

``--threshold 760`` makes 13 % of the tile unflyable, a maze of fractal ridges (it failed
with NoPathError after ~50 s before the second session; figures in tests/benchmarks/README.md).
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
from pathlib import Path

import numpy as np

BAR_S = 15.0
BAR_RSS_GB = 2.0


def make_tile(path: Path, n: int, seed: int) -> None:
    import rasterio
    from rasterio.transform import from_origin
    from scipy.ndimage import zoom

    rng = np.random.default_rng(seed)
    z = np.zeros((n, n))
    for octave, amp in ((6, 1.0), (24, 0.45), (96, 0.18), (384, 0.06)):
        coarse = rng.normal(size=(octave + 1, octave + 1))
        z += amp * zoom(coarse, n / (octave + 1), order=1)[:n, :n]
    z = 150.0 + 900.0 * (z - z.min()) / np.ptp(z)
    half = 0.5 / 3600
    t = from_origin(-84.5 - half, 37.0 + half, 1 / 3600, 1 / 3600)
    with rasterio.open(path, "w", driver="GTiff", height=n, width=n, count=1, dtype="int16",
                       crs="EPSG:4326", transform=t, nodata=-32768, compress="deflate",
                       tiled=True) as ds:
        ds.write(z.astype(np.int16), 1)


def make_scenario(path: Path, tif: Path, radars: int, seed: int, threshold_m: float,
                  rcs_table: Path | None = None) -> None:
    rng = np.random.default_rng(seed + 1)
    lines = [f'name = "bench-{radars}"', "[terrain]", f'file = "{tif.name}"',
             "[flight]", f"threshold_altitude_m = {threshold_m:.1f}", "clearance_m = 30.0",
             "speed_mps = 25.0", "max_bank_deg = 30.0",
             "[start]", "lat = 36.03", "lon = -84.47", "[goal]", "lat = 36.97", "lon = -83.53"]
    for i in range(radars):
        lat, lon = rng.uniform(36.15, 36.85), rng.uniform(-84.35, -83.65)
        lines += ["[[radar]]", f'name = "r{i}"', f"lat = {lat:.5f}", f"lon = {lon:.5f}",
                  "height_agl_m = 20.0", f"detection_range_m = {rng.uniform(3000, 8000):.0f}"]
    if rcs_table is not None:  # aspect-aware search and exposure (eqs. 2-4)
        lines += ["[aircraft]", f'rcs_table = "{rcs_table.resolve()}"']
    path.write_text("\n".join(lines) + "\n")


def run(scenario: Path, out: Path, cache: Path) -> tuple[float, int, dict[str, float], float]:
    # benchmark this checkout's code, whatever an installed copy points at
    src = str(Path(__file__).resolve().parents[2] / "src")
    path = os.pathsep.join([src, os.environ["PYTHONPATH"]]) if os.environ.get("PYTHONPATH") else src
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": path}
    cmd = [sys.executable, "-c",
           "import resource, sys; from stealthplan.cli import main; rc = main(sys.argv[1:]); "
           "u = resource.getrusage(resource.RUSAGE_SELF); "
           "print(u.ru_utime + u.ru_stime, file=sys.stderr); "
           "print(u.ru_maxrss, file=sys.stderr); "
           "sys.exit(rc)", "plan", str(scenario), "--out", str(out), "-q"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"plan failed ({p.returncode}):\n{p.stderr}")
    lines = p.stderr.strip().splitlines()
    rss_kb = int(lines[-1])
    cpu_s = float(lines[-2])
    report = json.loads((out / "report.json").read_text())
    return wall, rss_kb, report["timings_s"], cpu_s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=3601)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--threshold", type=float, default=820.0,
                    help="flight threshold altitude, m AMSL (terrain spans 150..1050 m)")
    ap.add_argument("--repeat", type=int, default=2, help="warm runs (best is reported)")
    ap.add_argument("--rcs-table", type=Path, default=None,
                    help="an RCS table CSV for [aircraft] rcs_table (aspect-aware search)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="keep the tile here (reused when present) instead of a temp dir")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        work = a.workdir or tmp
        work.mkdir(parents=True, exist_ok=True)
        tif = work / f"tile-{a.size}-{a.seed}.tif"
        if not tif.exists():
            make_tile(tif, a.size, a.seed)
        sc = work / "bench.toml"
        make_scenario(sc, tif, a.radars, a.seed, a.threshold, a.rcs_table)
        cache = tmp / "numba-cache"  # always fresh: the first run compiles
        print(f"tile {a.size} x {a.size} (EPSG:4326, 1 arc-second), {a.radars} masked radars, "
              f"threshold {a.threshold:g} m, {os.cpu_count()} cores")
        runs = []
        for k in range(1 + a.repeat):
            label = "cold (JIT compile + cache write)" if k == 0 else f"warm #{k} (cached JIT)"
            wall, rss_kb, t, cpu_s = run(sc, tmp / "out", cache)
            rest = wall - sum(t.values())
            stages = ", ".join(f"{key} {v:.2f}" for key, v in t.items())
            print(f"{label:34s} wall {wall:6.2f} s  CPU {cpu_s:6.2f} s  peak RSS "
                  f"{rss_kb / 2**20:5.2f} GiB  [{stages}, start+imports+writing files "
                  f"{rest:.2f}]")
            if k > 0:
                runs.append((wall, rss_kb, t))
        wall, rss_kb, t = min(runs, key=lambda r: r[0])
        print(f"best warm wall / {BAR_S:.0f} s bar = {wall / BAR_S:.2f}; "
              f"peak RSS / {BAR_RSS_GB:.0f} GiB bar = {rss_kb / 2**20 / BAR_RSS_GB:.2f}")
        traj_export = t.get("trajectory", 0.0) + t.get("export", 0.0)
        rest = wall - sum(t.values())
        print(f"bar 4: trajectory + export {traj_export:.2f} s = "
              f"{100 * traj_export / wall:.0f} % of the wall time; with writing the files "
              f"(and interpreter start) {100 * (traj_export + rest) / wall:.0f} %")
        _ = resource  # the child reports its own peak RSS


if __name__ == "__main__":
    main()
