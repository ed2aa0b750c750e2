"""Long-range benchmark (issue 24): a 3 x 3 mosaic of DEM tiles, 100 masked radars, ~440 km.

Usage::

    PYTHONPATH=src nice python3 tests/benchmarks/bench_longrange.py [--tile 3601]
        [--radars 100] [--repeat 1] [--workdir DIR] [--no-mcp] [--no-gdal]

Builds a 3 x 3 mosaic of EPSG:4326 GeoTIFF tiles of ``--tile`` posts (3601 = SRTM1: 1.17e8
cells in all) from the shipped DEM ``missions/terrain/jacksboro.tif``, mirrored over and over
(numpy ``symmetric`` padding) so that the terrain runs on across the tiles and neighbours
share their edge rows as SRTM tiles do; ``--radars`` masked radars (R_max 3-15 km, seeded)
and a start and goal at opposite corners (a ~440 km route over 3 x 3 degrees). Then, in one
run:

- ``stealthplan plan`` on the glob of the tiles (subprocess; a cold run, then ``--repeat``
  warm ones with the numba cache): wall and CPU time, peak RSS, report.json's stage times
  and search levels;
- ``gdalbuildvrt`` + ``gdal_viewshed`` for every radar (same height, R_max as the maximum
  distance), where gdal-bin is installed;
- scikit-image's ``MCP_Geometric`` (Dijkstra, 8-connected) on the full-resolution cost
  ``1 + risk_weight * rho`` of the same risk field (a child process that prepares the world
  itself and refines its rho everywhere, corridor_rho.py: the one-pass field), with the
  cost of our route on the same field: our corridor route against the full-resolution
  optimum.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DEM = ROOT / "missions" / "terrain" / "jacksboro.tif"
GOAL_S, GOAL_RSS_GB = 30.0, 2.0


def make_mosaic(work: Path, tile: int) -> list[Path]:
    """3 x 3 tiles of ``tile`` posts, one degree each, from the mirrored shipped DEM."""
    import rasterio
    from rasterio.transform import from_origin

    with rasterio.open(DEM) as ds:
        dem = ds.read(1).astype(np.int16)
    n = 3 * (tile - 1) + 1
    reps_r, reps_c = -(-n // dem.shape[0]), -(-n // dem.shape[1])
    big = np.pad(dem, ((0, dem.shape[0] * reps_r), (0, dem.shape[1] * reps_c)),
                 mode="symmetric")[:n, :n]
    step = 1.0 / (tile - 1)
    paths = []
    for i in range(3):
        for j in range(3):
            r0, c0 = i * (tile - 1), j * (tile - 1)
            north, west = 37.0 - i, -85.0 + j
            t = from_origin(west - step / 2, north + step / 2, step, step)
            p = work / f"N{int(north) - 1:02d}W{-int(west):03d}_{tile}.tif"
            with rasterio.open(p, "w", driver="GTiff", height=tile, width=tile, count=1,
                               dtype="int16", crs="EPSG:4326", transform=t, nodata=-32768,
                               compress="deflate", tiled=True) as out:
                out.write(big[r0:r0 + tile, c0:c0 + tile], 1)
            paths.append(p)
    return paths


def low_point(tiles: list[Path], lat: float, lon: float, span_deg: float = 0.05
              ) -> tuple[float, float]:
    """The lowest post of the mosaic within ``span_deg`` of (lat, lon), on a 21 x 21 lattice:
    a flyable start or goal near a corner whatever the mirrored terrain puts there."""
    import rasterio

    best = (np.inf, lat, lon)
    for p in tiles:
        with rasterio.open(p) as ds:
            w, s, e, n = ds.bounds
            if not (w <= lon <= e and s <= lat <= n):
                continue
            pts = [(lo, la) for la in np.linspace(lat - span_deg, lat + span_deg, 21)
                   for lo in np.linspace(lon - span_deg, lon + span_deg, 21)
                   if w < lo < e and s < la < n]
            for (lo, la), v in zip(pts, ds.sample(pts), strict=True):
                if v[0] != ds.nodata and v[0] < best[0]:
                    best = (float(v[0]), la, lo)
    return best[1], best[2]


def make_scenario(path: Path, glob_pat: str, radars: int, seed: int,
                  tiles: list[Path]) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    s_lat, s_lon = low_point(tiles, 34.08, -84.92)
    g_lat, g_lon = low_point(tiles, 36.92, -82.08)
    lines = ['name = "longrange"', "[terrain]", f'file = "{glob_pat}"', "[flight]",
             "threshold_altitude_m = 900.0", "clearance_m = 30.0", "speed_mps = 30.0",
             "max_bank_deg = 30.0", "[start]", f"lat = {s_lat:.5f}", f"lon = {s_lon:.5f}",
             "[goal]", f"lat = {g_lat:.5f}", f"lon = {g_lon:.5f}",
             # plain A* (w = 0.5, no node term): the optimum, comparable with MCP's
             "[search]", "w = 0.5", "node_risk_weight = 0.0"]
    sites = []
    for i in range(radars):
        lat, lon = rng.uniform(34.2, 36.8), rng.uniform(-84.8, -82.2)
        rmax = rng.uniform(3000.0, 15000.0)
        sites.append({"lat": lat, "lon": lon, "range_m": rmax})
        lines += ["[[radar]]", f'name = "r{i}"', f"lat = {lat:.5f}", f"lon = {lon:.5f}",
                  "height_agl_m = 20.0", f"detection_range_m = {rmax:.0f}"]
    path.write_text("\n".join(lines) + "\n")
    return sites


def child_env(cache: Path) -> dict[str, str]:
    src = str(ROOT / "src")
    pp = os.environ.get("PYTHONPATH")
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache),
            "PYTHONPATH": os.pathsep.join([src, pp]) if pp else src}


def run_plan(sc: Path, out: Path, cache: Path) -> tuple[float, float, int, dict[str, object]]:
    cmd = [sys.executable, "-c",
           "import resource, sys; from stealthplan.cli import main; rc = main(sys.argv[1:]); "
           "u = resource.getrusage(resource.RUSAGE_SELF); "
           "print(u.ru_utime + u.ru_stime, file=sys.stderr); "
           "print(u.ru_maxrss, file=sys.stderr); sys.exit(rc)",
           "plan", str(sc), "--out", str(out), "-q"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=child_env(cache), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"plan failed ({p.returncode}):\n{p.stderr}")
    lines = p.stderr.strip().splitlines()
    report = json.loads((out / "report.json").read_text())
    return wall, float(lines[-2]), int(lines[-1]), report


MCP_CHILD = r"""
import json, resource, sys, time
import numpy as np
from skimage.graph import MCP_Geometric
from stealthplan.pipeline import prepare
from stealthplan.scenario import load_scenario
from stealthplan.trajectory import exposure
sc = load_scenario(sys.argv[1])
t0 = time.perf_counter()
w = prepare(sc)
if w.risk.rho_levels is not None:  # MCP's optimum on the full-resolution field
    w.risk.rho_levels.refine_all()
t1 = time.perf_counter()
lam = sc.search.risk_weight
cost = (1.0 + lam * w.risk.rho.astype(np.float64)) * w.terrain.cell_size_m
cost[~w.passable] = np.inf
mcp = MCP_Geometric(cost, fully_connected=True)
cum, _ = mcp.find_costs([w.start_cell], [w.goal_cell])
t2 = time.perf_counter()
cells = np.array(json.load(open(sys.argv[2])))
ours = 0.0
for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:]):
    ours += 0.5 * (cost[r0, c0] + cost[r1, c1]) * np.hypot(r1 - r0, c1 - c0)
u = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"prepare_s": t1 - t0, "mcp_s": t2 - t1, "mcp_cost": float(cum[w.goal_cell]),
                  "ours_on_mcp_cost": ours, "rss_kb": u.ru_maxrss}))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tile", type=int, default=3601)
    ap.add_argument("--radars", type=int, default=100)
    ap.add_argument("--seed", type=int, default=24)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--no-mcp", action="store_true")
    ap.add_argument("--no-gdal", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        work = a.workdir or tmp
        work.mkdir(parents=True, exist_ok=True)
        tiles = sorted(work.glob(f"N*_{a.tile}.tif"))
        if len(tiles) != 9:
            t0 = time.perf_counter()
            tiles = make_mosaic(work, a.tile)
            print(f"built 9 tiles in {time.perf_counter() - t0:.1f} s")
        sc = work / "longrange.toml"
        sites = make_scenario(sc, f"{work}/N*_{a.tile}.tif", a.radars, a.seed, tiles)
        n = 3 * (a.tile - 1) + 1
        print(f"mosaic 3 x 3 tiles of {a.tile}^2 posts ({n}^2 = {n * n:.3g} posts, EPSG:4326),"
              f" {a.radars} masked radars (R_max 3-15 km), {os.cpu_count()} cores")
        cache = tmp / "numba-cache"
        best = None
        for k in range(1 + a.repeat):
            out = tmp / f"out{k}"
            wall, cpu, rss, rep = run_plan(sc, out, cache)
            t = rep["timings_s"]
            assert isinstance(t, dict)
            label = "cold" if k == 0 else f"warm #{k}"
            print(f"plan {label:8s} wall {wall:6.1f} s  CPU {cpu:6.1f} s  peak RSS "
                  f"{rss / 2**20:5.2f} GiB  [" + ", ".join(f"{s} {v:.1f}" for s, v in t.items())
                  + "]")
            if k > 0 or a.repeat == 0:
                if best is None or wall < best[0]:
                    best = (wall, rss, rep, out)
        assert best is not None
        wall, rss, rep, out = best
        srch = rep["search"]
        assert isinstance(srch, dict)
        print(f"grid {srch['grid_shape']} at {srch['cell_size_m']:.1f} m; levels "
              + "; ".join(f"{lv['cell_size_m']:.0f} m: {lv['cells']:,} cells, "
                          f"{lv['explored_nodes']:,} explored" for lv in srch["levels"]))
        traj = rep["trajectory"]
        assert isinstance(traj, dict)
        print(f"route {traj['length_m'] / 1000:.0f} km; best warm wall {wall:.1f} s "
              f"(goal {GOAL_S:.0f} s), peak RSS {rss / 2**20:.2f} GiB (goal {GOAL_RSS_GB:.0f})")
        gdal_s = None
        if not a.no_gdal and shutil.which("gdal_viewshed") and shutil.which("gdalbuildvrt"):
            gdal_s = run_gdal(work, tiles, sites)
        if not a.no_mcp:
            cells_json = tmp / "cells.json"
            # the grid path of our plan, from the plan's own search (report has no cells)
            cells_json.write_text(json.dumps(plan_cells(sc, cache)))
            p = subprocess.run([sys.executable, "-c", MCP_CHILD, str(sc), str(cells_json)],
                               env=child_env(cache), capture_output=True, text=True)
            if p.returncode != 0:
                print(f"MCP failed:\n{p.stderr[-2000:]}")
            else:
                m = json.loads(p.stdout.strip().splitlines()[-1])
                ratio = m["ours_on_mcp_cost"] / m["mcp_cost"]
                print(f"scikit-image MCP_Geometric on the full grid: {m['mcp_s']:.1f} s "
                      f"(+ {m['prepare_s']:.1f} s our terrain and risk), peak RSS "
                      f"{m['rss_kb'] / 2**20:.2f} GiB; cost of our grid route on MCP's field"
                      f" / MCP optimum = {ratio:.4f}")
                ref = (gdal_s or 0.0) + m["mcp_s"]
                print(f"reference (gdal_viewshed x {len(sites)} + MCP) {ref:.1f} s; ours "
                      f"{wall:.1f} s = {wall / ref:.2f} of it")


def plan_cells(sc: Path, cache: Path) -> list[list[int]]:
    code = ("import json, sys; from stealthplan.pipeline import prepare, run_search; "
            "from stealthplan.scenario import load_scenario; "
            "w = prepare(load_scenario(sys.argv[1])); p = run_search(w); "
            "print(json.dumps(p.cells.tolist()))")
    p = subprocess.run([sys.executable, "-c", code, str(sc)], env=child_env(cache),
                       capture_output=True, text=True, check=True)
    out: list[list[int]] = json.loads(p.stdout.strip().splitlines()[-1])
    return out


def run_gdal(work: Path, tiles: list[Path], sites: list[dict[str, float]]) -> float:
    vrt = work / "mosaic.vrt"
    t0 = time.perf_counter()
    subprocess.run(["gdalbuildvrt", "-q", str(vrt), *map(str, tiles)], check=True)
    # gdal_viewshed wants a projected grid: gdalwarp the mosaic to one UTM zone first
    utm = work / "mosaic_utm.tif"
    kept = utm.exists()
    if not kept:
        subprocess.run(["gdalwarp", "-q", "-t_srs", "EPSG:32617", "-r", "bilinear", "-co",
                        "TILED=YES", "-multi", str(vrt), str(utm)], check=True)
    t1 = time.perf_counter()
    from pyproj import Transformer

    tr = Transformer.from_crs(4326, 32617, always_xy=True)
    for i, s in enumerate(sites):
        x, y = tr.transform(s["lon"], s["lat"])
        subprocess.run(["gdal_viewshed", "-q", "-oz", "20", "-tz", "0", "-md",
                        f"{s['range_m']:.0f}", "-ox", f"{x:.1f}", "-oy", f"{y:.1f}",
                        str(utm), str(work / f"vs{i}.tif")], check=True)
    t2 = time.perf_counter()
    warp = ("gdalbuildvrt (gdalwarp's UTM grid kept from an earlier run in the workdir: "
            "the reference is the smaller for it)" if kept else "gdalbuildvrt + gdalwarp to UTM")
    print(f"GDAL: {warp} {t1 - t0:.1f} s, {len(sites)} x gdal_viewshed "
          f"(R_max as max distance) {t2 - t1:.1f} s")
    return t2 - t0


if __name__ == "__main__":
    main()
