"""``--save-fields`` on a grid searched coarse to fine (long range, issue 24, SPEC section 4).

A mosaic's fields at full resolution are too large to write as the one-level plan does
(fields.npz holds V_i as radars x rows x cols bools: 12 GB for 100 radars on 1.2e8 cells).
Here:

- ``fields.tif`` is a Cloud Optimized GeoTIFF (GDAL's COG driver: 512 x 512 tiles,
  deflate with the floating-point predictor, overviews by averaging, halving down to one
  tile) on the planning grid: inside the corridor the
  full-resolution search ran in (``search.levels``) each cell's own value, elsewhere the
  mean over its coarse block (k x k cells: the coarse search's level; a plan's rho there
  is already its coarse level, estimated on a lattice: ``corridor_rho``). Bands: elevation_m,
  flyable (0/1; elsewhere the block's flyable share), rho, seen_by (how many radars' lines
  of sight reach the cell) and full_resolution (1 in the corridor, 0 where block means), and
  the dataset's ``STEALTHPLAN_RESOLUTION`` tag says the same in words;
- ``fields.npz`` holds the coarse level: the same layers as block means on the k x k blocks
  (``visible`` as radars x blocks: a block any of whose cells a radar sees), ``corridor``
  (blocks), ``block_cells`` = k, and the coarse grid's ``transform``.

Both are written a strip of blocks at a time: no full-grid float array is made.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray
from ..reach import block_means

if TYPE_CHECKING:
    from ..pipeline import PlanResult

#: GDAL's block cache (MB) while these files are written: its default, 5 % of RAM, held
#: 1.9 GiB more than the plan did on the 3 x 3 mosaic.
CACHE_MB = 256
#: Tile side (cells) of both files.
TILE = 512


def levelled(result: PlanResult) -> tuple[int, BoolArray] | None:
    """(k, corridor blocks) where the plan was searched coarse to fine, else None."""
    from ..search.levels import LevelledPath

    p = result.grid_path
    if isinstance(p, LevelledPath) and p.corridor is not None and p.block > 1:
        return p.block, p.corridor
    return None


def _strip_visibility(result: PlanResult, r0: int, r1: int, k: int, bc: int
                      ) -> tuple[npt.NDArray[np.float64], BoolArray]:
    """Rows r0..r1 - 1: how many radars see each cell, and for each radar whether it sees
    any cell of each block (radars x block columns)."""
    risk = result.world.risk
    cols = risk.terrain.shape[1]
    count = np.zeros((r1 - r0, cols), dtype=np.float64)
    seen = np.zeros((len(risk.radars), bc), dtype=bool)
    wins = risk.los_windows
    pad = np.zeros((r1 - r0, bc * k), dtype=bool)
    for i in range(len(risk.radars)):
        if wins is not None and (wins[i, 1] < r0 or wins[i, 0] >= r1):
            continue
        v = risk.visible_rows(i, r0, r1)
        count += v
        pad[:, :cols] = v
        seen[i] = pad.reshape(r1 - r0, bc, k).any(axis=(0, 2))
    return count, seen


def write_levelled_fields(out: Path, result: PlanResult, k: int, corridor: BoolArray
                          ) -> tuple[Path, Path, str]:
    """fields.tif (COG) and fields.npz of a plan searched coarse to fine (module docstring);
    returns their paths and the line that says which cells are at which resolution."""
    import rasterio
    import rasterio.shutil
    from rasterio.crs import CRS
    from rasterio.enums import Resampling
    from rasterio.transform import Affine
    from rasterio.windows import Window

    w = result.world
    terrain = w.terrain
    rows, cols = terrain.shape
    cell = terrain.cell_size_m
    br, bc = corridor.shape
    n = len(w.risk.radars)
    names = ("elevation_m", "flyable", "rho", "seen_by", "full_resolution")
    coarse = {name: np.zeros((br, bc), dtype=np.float32) for name in names[:4]}
    visible = np.zeros((n, br, bc), dtype=bool)
    says = (f"full resolution ({cell:.1f} m) in the search corridor ({int(corridor.sum()):,} "
            f"of {corridor.size:,} blocks, band full_resolution = 1), elsewhere the means "
            f"over blocks of {k} x {k} cells ({k * cell:.0f} m)")
    tmp = out / "fields.strips.tif"
    crs = CRS.from_wkt(terrain.frame.crs_wkt)
    transform = Affine.from_gdal(*terrain.crs_transform)
    with rasterio.Env(GDAL_CACHEMAX=CACHE_MB), rasterio.open(
            tmp, "w", driver="GTiff", width=cols, height=rows, count=len(names),
            dtype="float32", crs=crs, transform=transform, nodata=float("nan"), tiled=True,
            blockxsize=TILE, blockysize=TILE, interleave="band", BIGTIFF="YES") as ds:
        # one tile row (TILE rows) at a time, each tile written once: the strips of blocks
        # it meets, in order (one on its edge computed once, kept for the next tile row)
        last: tuple[int, dict[str, Any]] | None = None
        for t0 in range(0, rows, TILE):
            t1 = min(t0 + TILE, rows)
            chunk = np.empty((len(names), t1 - t0, cols), dtype=np.float32)
            for i in range(t0 // k, (t1 - 1) // k + 1):
                r0, r1 = i * k, min((i + 1) * k, rows)
                if last is None or last[0] != i:
                    seen_by, visible[:, i] = _strip_visibility(result, r0, r1, k, bc)
                    layers: dict[str, Any] = {
                        "elevation_m": np.asarray(terrain.elevation_m[r0:r1],
                                                  dtype=np.float64),
                        "flyable": w.flyable[r0:r1].astype(np.float64),
                        "rho": np.asarray(w.risk.rho[r0:r1], dtype=np.float64),
                        "seen_by": seen_by,
                    }
                    inside = np.repeat(corridor[i], k)[:cols]
                    for name in names[:4]:
                        means = block_means(layers[name], k)[0]
                        coarse[name][i] = means
                        layers[name] = np.where(inside, layers[name],
                                                np.repeat(means, k)[:cols])
                    layers["full_resolution"] = np.broadcast_to(inside, (r1 - r0, cols))
                    last = (i, layers)
                a0, a1 = max(r0, t0), min(r1, t1)
                for b, name in enumerate(names):
                    chunk[b, a0 - t0:a1 - t0] = last[1][name][a0 - r0:a1 - r0]
            ds.write(chunk, window=Window(0, t0, cols, t1 - t0))
        for b, name in enumerate(names, start=1):
            ds.set_band_description(b, name)
        ds.set_band_unit(1, "m")
        ds.update_tags(STEALTHPLAN_RESOLUTION=says)
        # overviews on the uncompressed band-interleaved strips (7 s on the 3 x 3 mosaic;
        # the COG driver's own, from a compressed or pixel-interleaved source, 85-140 s)
        factors: list[int] = []
        side = max(rows, cols)
        while side > TILE:
            factors.append(2 ** (len(factors) + 1))
            side = -(-side // 2)
        if factors:
            ds.build_overviews(factors, Resampling.average)
    tif = out / "fields.tif"
    try:
        with rasterio.Env(GDAL_CACHEMAX=CACHE_MB):
            rasterio.shutil.copy(tmp, tif, driver="COG", compress="DEFLATE", predictor="YES",
                                 blocksize=TILE, overviews="FORCE_USE_EXISTING",
                                 BIGTIFF="IF_SAFER", num_threads="2")
    finally:
        tmp.unlink(missing_ok=True)
    npz = out / "fields.npz"
    g = terrain.crs_transform
    np.savez_compressed(
        npz, elevation_m=coarse["elevation_m"], flyable=coarse["flyable"],
        rho=coarse["rho"], seen_by=coarse["seen_by"], visible=visible, corridor=corridor,
        block_cells=np.array(k),
        transform=np.array((g[0], g[1] * k, 0.0, g[3], 0.0, g[5] * k), dtype=np.float64),
        crs_wkt=np.array(terrain.frame.crs_wkt), resolution=np.array(says))
    return tif, npz, says
