"""Benchmark: 20 radar viewsheds on a 2000 x 2000 DEM, ours against gdal_viewshed (issue 7).

Run: ``PYTHONPATH=src python3 tests/benchmarks/bench_viewshed.py [--size N] [--radars K]``.
Prints our time (after a JIT warm-up, shown apart), and when ``gdal_viewshed`` is on PATH
(Debian's gdal-bin; not a dependency) its time for the same observers on the same DEM written
as a GeoTIFF, the ratio, and the fraction of cells where the two viewsheds agree.
gdal_viewshed's figure is wall time of the whole command (start, read, compute, write), as a
user would run it once per radar; ours is the in-process call radar.py makes.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from stealthplan.viewshed import viewshed

CELL_M = 30.0
ANTENNA_AGL_M = 10.0
TARGET_AGL_M = 100.0
K_FACTOR = 4.0 / 3.0


def fractal_dem(n: int, *, seed: int, relief_m: float = 1500.0) -> np.ndarray:
    """Spectral-synthesis fractal terrain (power ~ f^-3.6), float32, 100..100+relief m."""
    rng = np.random.default_rng(seed)
    f = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.rfftfreq(n)[None, :])
    f[0, 0] = 1.0
    spec = (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape)) / f**1.8
    spec[0, 0] = 0.0
    z = np.fft.irfft2(spec, s=(n, n))
    z = (z - z.min()) / (z.max() - z.min()) * relief_m + 100.0
    return z.astype(np.float32)


def run_ours(dem: np.ndarray,
             sites: list[tuple[int, int]]) -> tuple[float, float, float, list]:
    target = dem.astype(np.float64) + TARGET_AGL_M
    r0, c0 = sites[0]
    t = time.perf_counter()
    viewshed(dem, CELL_M, r0, c0, float(dem[r0, c0]) + ANTENNA_AGL_M, target, k_factor=K_FACTOR)
    warm = time.perf_counter() - t
    out = []
    t = time.perf_counter()
    cpu = time.process_time()
    for r, c in sites:
        out.append(viewshed(dem, CELL_M, r, c, float(dem[r, c]) + ANTENNA_AGL_M, target,
                            k_factor=K_FACTOR))
    return warm, time.perf_counter() - t, time.process_time() - cpu, out


def run_gdal(exe: str, dem: np.ndarray, sites: list[tuple[int, int]],
             tmp: Path) -> tuple[float, float, list]:
    import rasterio
    from rasterio.transform import from_origin

    rows, cols = dem.shape
    x0, y0 = 500000.0, 4_000_000.0 + rows * CELL_M  # UTM 33N: a projected, Earth CRS
    src = tmp / "dem.tif"
    with rasterio.open(src, "w", driver="GTiff", height=rows, width=cols, count=1,
                       dtype="float32", crs="EPSG:32633",
                       transform=from_origin(x0, y0, CELL_M, CELL_M)) as ds:
        ds.write(dem, 1)
    # gdal drops apparent height by cc * d^2 / (2 R); ours by d^2 / (2 k R): cc = 1 / k.
    cc = 1.0 / K_FACTOR
    outs = []
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    for n, (r, c) in enumerate(sites):
        dst = tmp / f"vs{n}.tif"
        subprocess.run(
            [exe, "-q", "-ox", f"{x0 + (c + 0.5) * CELL_M}", "-oy", f"{y0 - (r + 0.5) * CELL_M}",
             "-oz", f"{ANTENNA_AGL_M}", "-tz", f"{TARGET_AGL_M}", "-cc", f"{cc}",
             "-vv", "255", "-iv", "0", str(src), str(dst)],
            check=True,
        )
        outs.append(dst)
    elapsed = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    grids = []
    for dst in outs:
        with rasterio.open(dst) as ds:
            grids.append(ds.read(1) == 255)
    return elapsed, cpu, grids


def line_of_sight(dem: np.ndarray, r0: int, c0: int, obs: float, tr: np.ndarray,
                  tc: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Brute-force line of sight to cells (tr, tc): rays sampled every 0.2 cell, bilinear
    terrain, same curvature, the antenna's cell and the target's last cell left out."""
    from stealthplan.terrain import bilinear
    from stealthplan.viewshed import EARTH_RADIUS_M

    curv = 1.0 / (2.0 * K_FACTOR * EARTH_RADIUS_M)
    out = np.empty(tr.size, dtype=bool)
    for k in range(tr.size):
        dr, dc = tr[k] - r0, tc[k] - c0
        length = float(np.hypot(dr, dc))
        t = np.arange(1, int(length / 0.2) + 1) / (int(length / 0.2) + 1)
        t = t[(max(abs(dr), abs(dc)) * (1.0 - t) >= 1.0) & (length * t >= 0.5)]
        z = bilinear(dem, r0 + dr * t, c0 + dc * t) - curv * (length * t * CELL_M) ** 2
        aim = target[k] - curv * (length * CELL_M) ** 2
        out[k] = not np.any(z > obs + (aim - obs) * t)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=2000)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    dem = fractal_dem(args.size, seed=args.seed)
    rng = np.random.default_rng(args.seed + 1)
    sites = [(int(r), int(c)) for r, c in rng.integers(0, args.size, size=(args.radars, 2))]
    print(f"DEM {args.size}x{args.size} float32, {CELL_M:g} m cells, {len(sites)} radars, "
          f"antenna {ANTENNA_AGL_M:g} m AGL, target {TARGET_AGL_M:g} m AGL, k = {K_FACTOR:.4f}")
    warm, ours, ours_cpu, vis = run_ours(dem, sites)
    print(f"stealthplan viewshed: warm-up (JIT compile or cache load + 1 radar) {warm:.3f} s")
    print(f"stealthplan viewshed: {len(sites)} radars {ours:.3f} s "
          f"({ours / len(sites) * 1e3:.1f} ms per radar; CPU {ours_cpu:.3f} s)")
    exe = shutil.which("gdal_viewshed")
    if exe is None:
        print("gdal_viewshed not on PATH (apt-get install gdal-bin): no comparison")
        return 0
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    version = version.strip().splitlines()[0] if version.strip() else "version unknown"
    with tempfile.TemporaryDirectory() as d:
        theirs, theirs_cpu, gvis = run_gdal(exe, dem, sites, Path(d))
    print(f"gdal_viewshed ({version}): {len(sites)} radars {theirs:.3f} s "
          f"({theirs / len(sites) * 1e3:.1f} ms per radar, wall time per command; "
          f"CPU {theirs_cpu:.3f} s)")
    print(f"ratio ours / gdal_viewshed: {ours / theirs:.2f} "
          f"({'meets' if ours <= theirs else 'misses'} the issue 7 target of <= 1)")
    agree = [float(np.mean(a == b)) for a, b in zip(vis, gvis, strict=True)]
    vis_frac = [float(np.mean(a)) for a in vis]
    print(f"agreement with gdal_viewshed: mean {np.mean(agree):.4f}, min {np.min(agree):.4f} "
          f"(cells visible, ours: mean {np.mean(vis_frac):.3f})")
    # Where the two differ, who is right? A brute-force ray on a sample of those cells.
    right = total = 0
    dem64 = dem.astype(np.float64)
    for (r0, c0), a, b in list(zip(sites, vis, gvis, strict=True))[:3]:
        diff = np.flatnonzero(a != b)
        if diff.size == 0:
            continue
        pick = rng.choice(diff, min(diff.size, 200), replace=False)
        tr, tc = pick // dem.shape[1], pick % dem.shape[1]
        los = line_of_sight(dem64, r0, c0, float(dem64[r0, c0]) + ANTENNA_AGL_M, tr, tc,
                            dem64[tr, tc] + TARGET_AGL_M)
        right += int(np.sum(los == a.ravel()[pick]))
        total += pick.size
    if total:
        print(f"cells where they differ (first 3 radars, {total} sampled): brute-force line of "
              f"sight sides with ours in {right / total:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
