"""The coarse-to-fine guarantee (issue 24): corridor path cost against the full-resolution
optimum (w = 1), over seeded scenarios on one SRTM-sized tile.

Usage: ``PYTHONPATH=src nice python3 tests/benchmarks/bench_levels.py [--size 1201]
[--scenarios 20] [--radars 20] [--workdir DIR]``

Builds bench_plan.py's fractal terrain as an EPSG:4326 tile (``--size`` posts over one
degree: 3601 = SRTM1, 1201 = SRTM3), and per seed a scenario with ``--radars`` masked radars
(R_max 3-8 km) and a start and goal on opposite edges; prepares the world through the real
pipeline (loader, masked risk field), then runs the eq. 10 search with w = 1 on the whole
grid and through search/levels.py forced to two levels (min_cells = 0), and prints per seed:
both costs, the ratio, explored nodes and CPU times, then the worst and mean ratio (a
Markdown table). The levels run as the pipeline's plans do, on rho in two levels
(corridor_rho.py: the coarse level estimated on a lattice, rho refined only in the corridor
and its margin: "refined share" of the blocks); "ratio, coarse mean" is the same search on
the coarse mean of the full-resolution field (search/levels.py's coarsen), for comparison.
"levels CPU s" includes the two-level rho's construction. Seeds whose start or goal is
unflyable are skipped (and said so) until ``--scenarios`` ran. ``--coarse-factor 11`` uses
the block side the 3x3 mosaic of 3601^2 tiles gets.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def make_tile(path: Path, n: int, seed: int) -> None:
    """bench_plan.py's seeded fractal terrain, ``n`` posts over one degree (as SRTM)."""
    import rasterio
    from rasterio.transform import from_origin
    from scipy.ndimage import zoom

    rng = np.random.default_rng(seed)
    z = np.zeros((n, n))
    for octave, amp in ((6, 1.0), (24, 0.45), (96, 0.18), (384, 0.06)):
        coarse = rng.normal(size=(octave + 1, octave + 1))
        z += amp * zoom(coarse, n / (octave + 1), order=1)[:n, :n]
    z = 150.0 + 900.0 * (z - z.min()) / np.ptp(z)
    step = 1.0 / (n - 1)
    t = from_origin(-84.5 - step / 2, 37.0 + step / 2, step, step)
    with rasterio.open(path, "w", driver="GTiff", height=n, width=n, count=1, dtype="int16",
                       crs="EPSG:4326", transform=t, nodata=-32768, compress="deflate",
                       tiled=True) as ds:
        ds.write(z.astype(np.int16), 1)


def write_scenario(path: Path, tif: Path, radars: int, seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    side = seed % 2
    a = (36.03, rng.uniform(-84.45, -83.55)) if side else (rng.uniform(36.05, 36.95), -84.47)
    b = (36.97, rng.uniform(-84.45, -83.55)) if side else (rng.uniform(36.05, 36.95), -83.53)
    lines = [f'name = "levels-{seed}"', "[terrain]", f'file = "{tif.name}"', "[flight]",
             "threshold_altitude_m = 820.0", "clearance_m = 30.0", "speed_mps = 25.0",
             "max_bank_deg = 30.0", "[start]", f"lat = {a[0]:.5f}", f"lon = {a[1]:.5f}",
             "[goal]", f"lat = {b[0]:.5f}", f"lon = {b[1]:.5f}", "[search]", "w = 1.0"]
    for i in range(radars):
        lat, lon = rng.uniform(36.1, 36.9), rng.uniform(-84.4, -83.6)
        lines += ["[[radar]]", f'name = "r{i}"', f"lat = {lat:.5f}", f"lon = {lon:.5f}",
                  "height_agl_m = 20.0", f"detection_range_m = {rng.uniform(3000, 8000):.0f}"]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=1201)
    ap.add_argument("--scenarios", type=int, default=20)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--coarse-factor", type=int, default=0,
                    help="block side k of the coarse level (default: the module's choice, "
                         "about 10^6 blocks)")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/bench_levels"))
    args = ap.parse_args()

    from dataclasses import replace

    from stealthplan.corridor_rho import CorridorRho
    from stealthplan.errors import NoPathError, ScenarioError
    from stealthplan.pipeline import prepare
    from stealthplan.scenario import load_scenario
    from stealthplan.search import search
    from stealthplan.search.levels import coarse_factor, search_levels

    args.workdir.mkdir(parents=True, exist_ok=True)
    tif = args.workdir / f"tile_{args.size}.tif"
    if not tif.exists():
        make_tile(tif, args.size, seed=7)
    print("| seed | grid | full cost (m) | corridor cost (m) | ratio | ratio, coarse mean | "
          "full explored | levels explored (coarse + fine) | refined share | full CPU s | "
          "levels CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    ratios: list[float] = []
    ratios_mean: list[float] = []
    for seed in range(3 * args.scenarios):
        if len(ratios) >= args.scenarios:
            break
        sc_path = args.workdir / f"s{seed}.toml"
        write_scenario(sc_path, tif, args.radars, seed)
        try:
            world = prepare(load_scenario(sc_path))
        except ScenarioError as exc:  # an endpoint on high ground or in coverage
            print(f"| {seed} | skipped: {exc} |")
            continue
        s = world.scenario.search
        kw = dict(w=1.0, risk_weight=s.risk_weight, node_risk_weight=s.node_risk_weight)
        args_ = (world.passable, world.risk.rho, world.terrain.cell_size_m,
                 world.start_cell, world.goal_cell)
        try:
            t0 = time.process_time()
            full = search(*args_, **kw)
            t1 = time.process_time()
            cells = world.passable.size
            target = cells // args.coarse_factor**2 if args.coarse_factor else None
            # the pipeline's two-level rho (corridor_rho): the coarse level estimated on
            # its lattice, full resolution only where refined; on a copy of the field
            k = coarse_factor(cells, target)
            two = replace(world.risk, rho=np.zeros_like(world.risk.rho))
            levels = CorridorRho(two, world.passable, k)
            lv = search_levels(world.passable, two.rho, *args_[2:], min_cells=0,
                               coarse_target_cells=target, rho_levels=levels, **kw)
            t2 = time.process_time()
            mean = search_levels(*args_, min_cells=0, coarse_target_cells=target, **kw)
        except NoPathError as exc:
            print(f"| {seed} | no path: {exc} |")
            continue
        ratio = lv.path_cost / full.path_cost
        ratios.append(ratio)
        ratios_mean.append(mean.path_cost / full.path_cost)
        rows, cols = world.terrain.shape
        print(f"| {seed} | {rows}x{cols} | {full.path_cost:.0f} | {lv.path_cost:.0f} | "
              f"{ratio:.5f} | {ratios_mean[-1]:.5f} | {full.explored_nodes:,} | "
              f"{' + '.join(f'{x.explored_nodes:,}' for x in lv.levels)} | "
              f"{levels.refined.mean():.3f} | {t1 - t0:.2f} | {t2 - t1:.2f} |", flush=True)
    if ratios:
        for name, rs in (("two-level rho", ratios), ("coarse mean of the full field",
                                                      ratios_mean)):
            r = np.array(rs)
            print(f"\n{len(r)} scenarios, {name}: worst ratio {r.max():.5f}, mean "
                  f"{r.mean():.5f}, within 1 %: {int((r <= 1.01).sum())}/{len(r)}")


if __name__ == "__main__":
    main()
