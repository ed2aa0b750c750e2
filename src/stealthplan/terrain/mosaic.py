"""Terrain from many files (SPEC section 2, ``[terrain] file`` as a list, glob or ``.vrt``).

The files form one mosaic: each may be in its own CRS (those unlike the first are warped to the
first's by a :class:`rasterio.vrt.WarpedVRT`, bilinear, nodata kept), tiles may share their
edge rows (SRTM's overlap: the earlier file wins, identical values anyway), voids are NODATA
(never flyable) and the resolutions may differ: the mosaic takes the finest, and where tiles
overlap the finer tile's values win. ``rasterio.merge.merge`` reads each tile by window into one
array of the tiles' own dtype (int16 for SRTM: 2 bytes a cell, never float64), which is then
planned exactly as a single file of that grid would be (:func:`.io.load_raster_dataset`): tiles
cut from one GeoTIFF plan what the GeoTIFF plans, bit for bit.
"""

from __future__ import annotations

import glob
import math
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TerrainError
from .grid import Terrain

#: progress callback: (what, done, total), e.g. ("tiles read", 3, 9)
ProgressCallback = Callable[[str, int, int], None]


def has_magic(pattern: str) -> bool:
    """True when ``pattern`` is a glob pattern (``*``, ``?`` or ``[...]``)."""
    return glob.has_magic(pattern)


def expand_terrain_files(base: Path, patterns: Sequence[str]) -> tuple[list[Path], str | None]:
    """The files named by ``patterns`` (relative to ``base``; globs expanded, sorted, each file
    once, in the order given). Returns (files, problem): problem names the first entry that
    is missing or matches nothing, else None."""
    out: list[Path] = []
    seen: set[Path] = set()
    for pat in patterns:
        full = str(base / pat)
        if has_magic(pat):
            hits = sorted(Path(h).resolve() for h in glob.glob(full, recursive=True)
                          if Path(h).is_file())
            if not hits:
                return [], f"no file matches {pat!r}"
        else:
            p = Path(full).resolve()
            if not p.is_file():
                return [], f"no such file: {pat}"
            hits = [p]
        for h in hits:
            if h not in seen:
                seen.add(h)
                out.append(h)
    return out, None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def mosaic_label(paths: Sequence[Path]) -> str:
    """How messages name a mosaic: its first file and the count."""
    return f"{paths[0]} (+{len(paths) - 1} more)" if len(paths) > 1 else str(paths[0])


def load_mosaic(paths: Sequence[Path], *, origin: tuple[float, float] | None = None,
                cell_size_m: float | None = None, max_cells: int | None = None,
                on_progress: ProgressCallback | None = None) -> Terrain:
    """One :class:`Terrain` from the rasters ``paths`` (GeoTIFF, ``.hgt``, ``.vrt``, any
    format GDAL reads). A file that does not open, has no CRS or no bands is a
    :class:`TerrainError` naming it; ``max_cells`` refuses a mosaic (or its planning grid)
    larger than that before anything is read."""
    import rasterio
    from rasterio.io import MemoryFile

    from .io import load_raster_dataset

    if not paths:
        raise TerrainError("no terrain files given")
    if len(paths) == 1:
        from .io import load_terrain_file

        return load_terrain_file(paths[0], origin=origin, cell_size_m=cell_size_m,
                                 max_cells=max_cells)
    label = mosaic_label(paths)
    with MemoryFile() as mem:
        _merge_into(mem, paths, label, max_cells=max_cells, on_progress=on_progress)
        # the tiles are closed by now (GDAL drops their cached blocks); the warp's block
        # cache is capped at 256 MB (by default 5 % of RAM: it would keep the merged
        # raster's decoded blocks beside the planning grid; at 64 MB reads slow down)
        with rasterio.Env(GDAL_CACHEMAX=256), mem.open() as merged:
            return load_raster_dataset(Path(label), merged, origin=origin,
                                       cell_size_m=cell_size_m, max_cells=max_cells)


def _merge_into(mem: Any, paths: Sequence[Path], label: str, *, max_cells: int | None,
                on_progress: ProgressCallback | None) -> None:
    """The tiles ``paths`` merged by window (``rasterio.merge.merge``) into the GeoTIFF
    MemoryFile ``mem``; TerrainError naming a file that does not open or will not merge."""
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.errors import RasterioError
    from rasterio.merge import merge
    from rasterio.vrt import WarpedVRT

    from .io import check_cells

    with ExitStack() as stack:
        opened: list[Any] = []
        for p in paths:
            try:
                ds = stack.enter_context(rasterio.open(p))
            except (RasterioError, OSError) as exc:
                raise TerrainError(f"not a readable raster ({_one_line(exc)})",
                                   file=str(p)) from None
            if ds.count < 1:
                raise TerrainError("raster has no bands", file=str(p))
            if ds.crs is None:
                raise TerrainError("raster has no CRS; assign one (gdal_edit.py -a_srs)",
                                   file=str(p))
            if np.dtype(ds.dtypes[0]).kind not in "iuf":
                raise TerrainError(f"band 1 must hold real numbers, got {ds.dtypes[0]}",
                                   file=str(p))
            t = ds.transform
            if t.b != 0 or t.d != 0:
                raise TerrainError("rotated rasters are not supported; warp it north-up "
                                   "first (gdalwarp)", file=str(p))
            opened.append(ds)
            if on_progress is not None:
                on_progress("tiles opened", len(opened), len(paths))
        crs0 = opened[0].crs
        sources: list[Any] = []
        for p, ds in zip(paths, opened, strict=True):
            if ds.crs == crs0:
                sources.append(ds)
                continue
            try:  # another CRS: warped to the first file's, read by window like the rest
                vrt = stack.enter_context(WarpedVRT(
                    ds, crs=crs0, resampling=Resampling.bilinear,
                    src_nodata=ds.nodata, nodata=ds.nodata))
            except (RasterioError, OSError, ValueError) as exc:
                raise TerrainError(f"cannot warp it to the CRS of {paths[0].name} "
                                   f"({_one_line(exc)})", file=str(p)) from None
            sources.append(vrt)
        res = [(abs(s.transform.a), abs(s.transform.e)) for s in sources]
        finest = (min(r[0] for r in res), min(r[1] for r in res))
        # the finest tiles first: where tiles overlap, merge's "first" keeps the finer values
        order = sorted(range(len(sources)), key=lambda i: (res[i][0] * res[i][1], i))
        sources = [sources[i] for i in order]
        mixed_res = any(abs(r[0] - finest[0]) > 1e-9 * finest[0]
                        or abs(r[1] - finest[1]) > 1e-9 * finest[1] for r in res)
        bounds = [s.bounds for s in sources]
        west = min(b.left for b in bounds)
        east = max(b.right for b in bounds)
        south = min(min(b.bottom, b.top) for b in bounds)
        north = max(max(b.bottom, b.top) for b in bounds)
        cols = int(math.ceil((east - west) / finest[0] - 1e-6))
        rows = int(math.ceil((north - south) / finest[1] - 1e-6))
        check_cells(Path(label), rows, cols, max_cells)
        dtype = np.result_type(*[np.dtype(s.dtypes[0]) for s in sources])
        if mixed_res and dtype.kind in "iu":
            dtype = np.dtype(np.float32)  # bilinear between tiles of another resolution
        nodata = _common_nodata(sources, dtype)
        try:
            arr, transform = merge(
                sources, res=finest if mixed_res else None, nodata=nodata, dtype=dtype.name,
                indexes=[1], resampling=Resampling.bilinear if mixed_res
                else Resampling.nearest, method="first")
        except (RasterioError, OSError, ValueError, MemoryError) as exc:
            raise TerrainError(f"cannot merge the mosaic ({_one_line(exc)})",
                               file=label) from None
        if on_progress is not None:
            on_progress("tiles read", len(paths), len(paths))
        profile = dict(driver="GTiff", height=arr.shape[1], width=arr.shape[2], count=1,
                       dtype=arr.dtype.name, crs=crs0, transform=transform, nodata=nodata)
        with mem.open(**profile) as dst:
            dst.write(arr)




def _common_nodata(sources: Sequence[Any], dtype: np.dtype[Any]) -> float | int:
    """The mosaic's nodata value: the first tile's, else one the dtype holds that no tile
    uses as data (NaN for floats, the dtype's minimum for integers)."""
    for s in sources:
        if s.nodata is not None and np.isfinite(s.nodata):
            v = s.nodata
            if dtype.kind == "f" or np.iinfo(dtype).min <= v <= np.iinfo(dtype).max:
                return float(v) if dtype.kind == "f" else int(v)
    if dtype.kind == "f":
        return float("nan")
    return int(np.iinfo(dtype).min)
