"""Benchmark of plot.png: ``plot.plot_plan`` against its previous version on an SRTM1-sized plan.

Builds (or reuses, with ``--workdir``) bench_plan.py's 3601 x 3601 GeoTIFF and 20-radar
scenario (a ~4000 x 3300 grid of 27.6 m cells, a ~155 km route), plans it in-process once,
then times the plot the way outputs.py calls it (spline sampled every cell/4, waypoints, grid
path): the reference (plot.py as of commit ce5a04e, copied below) and the current one in the
same process, alternating, best of ``--repeat``. Prints both, the ratio and the PNG sizes.

    PYTHONPATH=src python3 tests/benchmarks/bench_plot.py [--repeat 3] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.colors import LogNorm

FloatArray = npt.NDArray[np.float64]

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1] / "src"))  # this checkout, whatever is installed
sys.path.insert(0, str(HERE))


# ---- reference: src/stealthplan/plot.py at ce5a04e ------------------------------------------

def _cumlen(xy: FloatArray) -> FloatArray:
    d = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(d)])


def _densify(xy: FloatArray, step_m: float) -> FloatArray:
    s = _cumlen(xy)
    if s[-1] <= 0:
        return xy
    t = np.linspace(0.0, s[-1], max(2, int(s[-1] / step_m) + 1))
    return np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])


def _thin(xy: FloatArray, step_m: float) -> FloatArray:
    """Every k-th vertex (ends kept) so consecutive ones are about ``step_m`` apart: a drawn
    line needs no more than a few vertices per pixel, and legend placement and drawing cost
    grow with the vertex count (a 150 km route sampled every 7 m has 20 000)."""
    if len(xy) < 3:
        return xy
    mean = float(_cumlen(xy)[-1]) / (len(xy) - 1)
    k = int(step_m / mean) if mean > 0 else 1
    if k <= 1:
        return xy
    return np.vstack([xy[::k], xy[-1:]])


def reference_plot_plan(path: str | Path, *, world: Any, grid_xy_m: FloatArray,
              spline_xy_m: FloatArray | None = None, waypoints_xy_m: FloatArray | None = None,
              title: str = "") -> None:
    """plot.plot_plan as of commit ce5a04e (verbatim but for the name)."""
    terrain = world.terrain
    risk = world.risk
    km = 1e-3
    rows, cols = terrain.shape
    extent = (0.0, terrain.width_m * km, 0.0, terrain.height_m * km)
    fig = plt.figure(figsize=(11, 11.5))
    gs = fig.add_gridspec(2, 1, height_ratios=[3.2, 1.0], hspace=0.18)
    ax = fig.add_subplot(gs[0])
    # Display grids at most ~1200 cells across: a full SRTM tile would take minutes to draw
    # at full resolution and looks the same at this size.
    k = max(1, int(np.ceil(max(rows, cols) / 1200)))
    elev = terrain.elevation_m[::k, ::k]
    ax.imshow(np.ma.masked_invalid(elev), extent=extent, cmap="terrain", origin="upper",
              alpha=0.55, interpolation="nearest")
    x = (np.arange(cols)[::k] + 0.5) * terrain.cell_size_m * km
    y = (rows - np.arange(rows)[::k] - 0.5) * terrain.cell_size_m * km
    # Contours from at most ~600 cells across: on rough terrain a finer grid only adds tiny
    # closed loops, each labelled, which costs seconds and clutters the map.
    kc = max(1, int(np.ceil(max(rows, cols) / 600)))
    elev_c = terrain.elevation_m[::kc, ::kc]
    finite = np.isfinite(elev_c)
    if finite.any():
        lo, hi = np.nanmin(elev_c), np.nanmax(elev_c)
        if hi > lo:
            xc = (np.arange(cols)[::kc] + 0.5) * terrain.cell_size_m * km
            yc = (rows - np.arange(rows)[::kc] - 0.5) * terrain.cell_size_m * km
            cs = ax.contour(xc, yc, np.where(finite, elev_c, lo), levels=12, colors="0.35",
                            linewidths=0.5)
            ax.clabel(cs, fontsize=6, fmt="%.0f")
    unfly = ~world.flyable[::k, ::k]
    ax.imshow(np.ma.masked_where(~unfly, unfly.astype(float)), extent=extent, origin="upper",
              cmap="Greys", vmin=0, vmax=2.5, alpha=0.45, interpolation="nearest")
    rho = np.asarray(risk.rho[::k, ::k], dtype=float)
    if risk.radars and np.any(rho > 0):
        pos = rho[rho > 0]
        vmin = max(float(np.percentile(pos, 5)), 1e-4)
        im = ax.imshow(np.ma.masked_less_equal(rho, vmin), extent=extent, origin="upper",
                       cmap="Reds", norm=LogNorm(vmin=vmin, vmax=max(float(rho.max()), vmin * 10)),
                       alpha=0.45, interpolation="nearest")
        fig.colorbar(im, ax=ax, fraction=0.035, pad=0.01,
                     label="risk rho = sum alpha (R_max/R)^4 (masked)")
        hr = risk.high_risk[::k, ::k]
        if hr.any():
            ax.contour(x, y, hr.astype(float), levels=[0.5], colors="darkred", linewidths=1.0)
    for r in risk.radars:
        ax.plot(r.x_m * km, r.y_m * km, marker="^", ms=11, color="red", mec="k", ls="none")
        ax.annotate(r.name, (r.x_m * km, r.y_m * km), textcoords="offset points",
                    xytext=(6, 6), fontsize=7)
    # vertices ~ a third of a pixel apart at the figure's ~1000 px map width
    px_m = max(terrain.width_m, terrain.height_m) / 3000.0
    grid_xy_m = _thin(np.asarray(grid_xy_m, dtype=float), px_m)
    ax.plot(grid_xy_m[:, 0] * km, grid_xy_m[:, 1] * km, "--", color="royalblue", lw=1.2,
            label=f"grid path (A*, w={world.scenario.search.w:g})")
    if spline_xy_m is not None:
        drawn = _thin(np.asarray(spline_xy_m, dtype=float), px_m)
        ax.plot(drawn[:, 0] * km, drawn[:, 1] * km, "-", color="k", lw=1.8,
                label="B-spline trajectory")
    if waypoints_xy_m is not None and len(waypoints_xy_m):
        ax.plot(waypoints_xy_m[:, 0] * km, waypoints_xy_m[:, 1] * km, "o", ms=3.5,
                mfc="yellow", mec="k", ls="none", label=f"waypoints ({len(waypoints_xy_m)})")
    sx, sy = world.start_xy_m
    gx, gy = world.goal_xy_m
    ax.plot(sx * km, sy * km, "o", ms=13, mfc="none", mec="red", mew=2.2, label="start")
    ax.plot(gx * km, gy * km, "*", ms=17, color="gold", mec="k", label="goal")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    f = world.scenario.flight
    ax.set_title(title or f"{world.scenario.name}: threshold {f.threshold_altitude_m:g} m AMSL "
                 f"(grey: unflyable, red: radar risk, dark red: high-risk outline)", fontsize=10)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)

    prof = fig.add_subplot(gs[1])
    route = spline_xy_m if spline_xy_m is not None else grid_xy_m
    dense = _densify(route, max(terrain.cell_size_m / 3, 1.0))
    s = _cumlen(dense) * km
    ground = terrain.sample(dense[:, 0], dense[:, 1])
    alt = risk.altitude_at(dense[:, 0], dense[:, 1])
    prof.fill_between(s, np.nan_to_num(ground, nan=0.0), color="saddlebrown", alpha=0.35,
                      label="terrain under route")
    prof.plot(s, alt, color="k", lw=1.2, label="flight altitude z(p)")
    prof.axhline(f.threshold_altitude_m, color="0.3", ls=":", lw=1, label="threshold")
    prof.axhline(f.threshold_altitude_m - f.clearance_m, color="orange", ls=":", lw=1,
                 label="threshold - clearance")
    prof.set_xlabel("distance along route (km)")
    prof.set_ylabel("m AMSL")
    prof.set_xlim(0, max(float(s[-1]), 1e-3))
    prof.legend(loc="upper left", fontsize=7, ncol=2)
    if risk.radars:
        tw = prof.twinx()
        tw.plot(s, risk.rho_at(dense[:, 0], dense[:, 1]), color="red", lw=1.0)
        tw.set_ylabel("risk rho", color="red")
        tw.set_ylim(bottom=0)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


# ---- benchmark ------------------------------------------------------------------------------


def _plot_inputs(workdir: Path, *, size: int, radars: int, seed: int) -> dict[str, Any]:
    import bench_plan

    from stealthplan import pipeline
    from stealthplan.scenario import load_scenario

    tif = workdir / f"tile-{size}-{seed}.tif"
    if not tif.exists():
        print(f"writing {tif} ...", flush=True)
        bench_plan.make_tile(tif, size, seed)
    sc = workdir / "bench-plot.toml"
    bench_plan.make_scenario(sc, tif, radars, seed, 820.0)
    t0 = time.perf_counter()
    res = pipeline.plan_mission(load_scenario(sc))
    w = res.world
    spline_xy = res.trajectory.sample(max(w.terrain.cell_size_m / 4.0, 1.0))  # as outputs.py
    print(f"planned in {time.perf_counter() - t0:.1f} s: grid {w.terrain.shape[0]} x "
          f"{w.terrain.shape[1]} cells of {w.terrain.cell_size_m:.1f} m, {len(w.risk.radars)} "
          f"radars, route {_cumlen(spline_xy)[-1] / 1000:.0f} km, {len(spline_xy)} spline "
          f"samples, {len(res.waypoints_xy_m)} waypoints")
    return {"world": w, "grid_xy_m": res.grid_path.xy_m, "spline_xy_m": spline_xy,
            "waypoints_xy_m": res.waypoints_xy_m[1:]}


def main() -> None:
    from stealthplan.plot import plot_plan

    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=3601)
    ap.add_argument("--radars", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of each (best is shown)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="keep the tile here (reused when present) instead of a temp dir")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        work = a.workdir or tmp
        work.mkdir(parents=True, exist_ok=True)
        kw = _plot_inputs(work, size=a.size, radars=a.radars, seed=a.seed)
        fns = {"reference (ce5a04e)": reference_plot_plan, "current": plot_plan}
        for fn in fns.values():  # warm-up: imports, font cache, colormaps
            fn(tmp / "warm.png", **kw)
        best = {name: float("inf") for name in fns}
        for _ in range(a.repeat):
            for name, fn in fns.items():
                t0 = time.perf_counter()
                fn(tmp / f"{name.split()[0]}.png", **kw)
                best[name] = min(best[name], time.perf_counter() - t0)
        from PIL import Image

        for name in fns:
            png = tmp / f"{name.split()[0]}.png"
            with Image.open(png) as im:
                size_px = im.size
            print(f"{name:20s} best of {a.repeat}: {best[name]:6.3f} s   "
                  f"{size_px[0]} x {size_px[1]} px, {png.stat().st_size / 1e6:.2f} MB")
        ref, cur = best["reference (ce5a04e)"], best["current"]
        print(f"ratio current / reference = {cur / ref:.2f} (speed-up {ref / cur:.2f}x)")


if __name__ == "__main__":
    main()
