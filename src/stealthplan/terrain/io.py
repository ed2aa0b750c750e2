"""Terrain files: GeoTIFF (any CRS), ESRI ASCII ``.asc`` and ``.npz`` (SPEC section 2)."""


from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..geodesy import LocalFrame
from .grid import MAX_EXTENT_M, FloatArray, Terrain, is_compact


def load_terrain_file(
    path: str | Path, *, origin: tuple[float, float] | None = None,
    cell_size_m: float | None = None, max_cells: int | None = None,
) -> Terrain:
    """Load a DEM: GeoTIFF (any CRS), ESRI ASCII ``.asc`` or ``.npz``.

    ``origin`` (lat, lon) of the south-west corner is required for unreferenced grids.
    ``max_cells`` refuses a grid larger than that before its elevations are read.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        return _load_npz(p, origin=origin, cell_size_m=cell_size_m, max_cells=max_cells)
    if suffix == ".asc":
        return _load_asc(p, origin=origin, max_cells=max_cells)
    return _load_raster(p, origin=origin, cell_size_m=cell_size_m, max_cells=max_cells)


def _one_line(exc: BaseException) -> str:
    """An exception's text on one line (PROJ and GDAL echo multi-line input back)."""
    return " ".join(str(exc).split())


def check_cells(p: Path, rows: int, cols: int, max_cells: int | None) -> None:
    """ResourceError when a rows x cols grid exceeds ``max_cells``."""
    if max_cells is not None and rows * cols > max_cells:
        from ..errors import ResourceError

        err = ResourceError(
            f"{p}: grid of {rows} x {cols} = {rows * cols:,} cells exceeds the memory limit "
            f"({max_cells:,} cells); coarsen the DEM (e.g. gdalwarp -tr with a larger cell "
            "size) or raise --max-memory"
        )
        err.grid_shape = (rows, cols)  # type: ignore[attr-defined]  # the caller's estimate
        raise err


def _finish(p: Path, elev: FloatArray, cell: float, frame: LocalFrame) -> Terrain:
    from ..errors import TerrainError

    if elev.ndim != 2 or min(elev.shape) < 2:
        raise TerrainError(f"elevation grid must be 2-D with at least 2x2 cells, got shape "
                           f"{elev.shape}", file=str(p))
    if not np.isfinite(elev).any():
        raise TerrainError("every cell is NODATA", file=str(p))
    if not (math.isfinite(cell) and cell > 0):
        raise TerrainError(f"cell size must be > 0, got {cell}", file=str(p))
    extent = max(elev.shape) * cell
    if extent > MAX_EXTENT_M:
        raise TerrainError(f"grid extent {extent:.3g} m exceeds {MAX_EXTENT_M:.0f} m (half the "
                           f"Earth's circumference); check the cell size ({cell:g} m)",
                           file=str(p))
    return Terrain(elevation_m=elev, cell_size_m=float(cell), frame=frame)


def _is_real(dtype: np.dtype[Any]) -> bool:
    """Integer or floating point, not bool and not complex."""
    return bool(np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating))


def _npz_shape(p: Path, name: str) -> tuple[int, ...] | None:
    """Shape of array ``name`` in an .npz, read from its .npy header without loading it (an
    .npz is a zip: a small compressed file can hold a huge array). None if absent."""
    import zipfile

    with zipfile.ZipFile(p) as zf:
        member = f"{name}.npy"
        if member not in zf.namelist():
            return None
        with zf.open(member) as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _, _ = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, _, _ = np.lib.format.read_array_header_2_0(fh)
    return tuple(int(n) for n in shape)


def _npz_scalar(p: Path, data: np.lib.npyio.NpzFile, name: str) -> float:
    """One real number stored as array ``name`` of an .npz."""
    from ..errors import TerrainError

    c = data[name]
    if c.size != 1 or not _is_real(c.dtype):
        raise TerrainError(f"must be one real number, got {c.dtype} array of shape {c.shape}",
                           file=str(p), key=name)
    return float(c.reshape(()))


def _load_npz(p: Path, *, origin: tuple[float, float] | None, cell_size_m: float | None,
              max_cells: int | None) -> Terrain:
    import zipfile

    from ..errors import TerrainError

    try:
        shape = _npz_shape(p, "elevation_m")
        if shape is not None and len(shape) == 2:  # refuse before decompressing the array
            check_cells(p, shape[0], shape[1], max_cells)
        with np.load(p, allow_pickle=False) as data:
            if "elevation_m" not in data.files:
                raise TerrainError("missing array 'elevation_m' (an .npz terrain holds "
                                   "elevation_m, rows north to south, and cell_size_m: "
                                   "docs/scenario.md#terrain-files)", file=str(p),
                                   key="elevation_m")
            arr = data["elevation_m"]
            if arr.ndim != 2:
                raise TerrainError(f"must be 2-D (rows, cols), got shape {arr.shape}",
                                   file=str(p), key="elevation_m")
            check_cells(p, int(arr.shape[0]), int(arr.shape[1]), max_cells)
            if not _is_real(arr.dtype):
                raise TerrainError(f"must be real numbers, got {arr.dtype}", file=str(p),
                                   key="elevation_m")
            elev = np.asarray(arr, dtype=np.float64)
            cell = cell_size_m
            if "cell_size_m" in data.files:
                cell = _npz_scalar(p, data, "cell_size_m")
            nodata = _npz_scalar(p, data, "nodata") if "nodata" in data.files else None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        if isinstance(exc, TerrainError):
            raise
        raise TerrainError(f"not a readable .npz archive ({_one_line(exc)})", file=str(p)) from None
    if cell is None:
        raise TerrainError("missing 'cell_size_m' (in the archive or terrain.cell_size_m)",
                           file=str(p), key="cell_size_m")
    if not (math.isfinite(cell) and cell > 0):
        raise TerrainError(f"must be > 0, got {cell}", file=str(p), key="cell_size_m")
    if nodata is not None:
        elev[elev == nodata] = np.nan
    elev[~np.isfinite(elev)] = np.nan
    if origin is None:
        raise TerrainError("an .npz grid has no geographic reference: set terrain.origin "
                           "= { lat = ..., lon = ... } (its south-west corner)", file=str(p))
    return _finish(p, elev, cell, LocalFrame.centred(*origin))


def _load_asc(p: Path, *, origin: tuple[float, float] | None, max_cells: int | None) -> Terrain:
    from ..errors import TerrainError

    try:
        text = p.read_text(encoding="ascii", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise TerrainError(f"not a readable ESRI ASCII grid ({_one_line(exc)})",
                           file=str(p)) from None
    lines = text.splitlines()
    header: dict[str, float] = {}
    i = 0
    while i < len(lines) and lines[i].strip() and lines[i].strip()[0].isalpha():
        parts = lines[i].split()
        if len(parts) != 2:
            raise TerrainError(f"malformed header line {lines[i]!r}", file=str(p),
                               key=f"line {i + 1}")
        try:
            header[parts[0].lower()] = float(parts[1])
        except ValueError:
            raise TerrainError(f"header value is not a number: {parts[1]!r}", file=str(p),
                               key=parts[0].lower()) from None
        i += 1
    for k in ("ncols", "nrows", "cellsize"):
        if k not in header:
            raise TerrainError("missing header key", file=str(p), key=k)
    for k, v in header.items():
        if k != "nodata_value" and not math.isfinite(v):
            raise TerrainError(f"must be finite, got {v}", file=str(p), key=k)
    for k in ("ncols", "nrows"):
        if not (header[k] == int(header[k]) and 0 <= header[k] < 2**31):
            raise TerrainError(f"must be an integer in [2, 2^31), got {header[k]:g}",
                               file=str(p), key=k)
    nrows, ncols, cell = int(header["nrows"]), int(header["ncols"]), header["cellsize"]
    if nrows < 2 or ncols < 2:
        raise TerrainError(f"grid must be at least 2x2, got {nrows}x{ncols}", file=str(p),
                           key="nrows")
    if not cell > 0:
        raise TerrainError(f"must be > 0, got {cell:g}", file=str(p), key="cellsize")
    check_cells(p, nrows, ncols, max_cells)
    try:
        values = np.array(" ".join(lines[i:]).split(), dtype=np.float64)
    except ValueError:
        raise TerrainError("grid values are not all numbers", file=str(p),
                           key=f"line {i + 1}") from None
    if values.size != nrows * ncols:
        raise TerrainError(f"expected {nrows * ncols} values ({nrows} x {ncols}), got "
                           f"{values.size}", file=str(p), key="nrows")
    elev = values.reshape(nrows, ncols)
    if "nodata_value" in header:
        elev[elev == header["nodata_value"]] = np.nan
    elev[~np.isfinite(elev)] = np.nan
    prj = p.with_suffix(".prj")
    if prj.is_file():
        from pyproj import CRS

        try:
            crs = CRS.from_user_input(prj.read_text())
        except Exception as exc:  # pyproj raises CRSError and friends
            raise TerrainError(f"unusable CRS in {prj.name}: {_one_line(exc)}",
                               file=str(p)) from None
        from ..geodesy import is_metric_projected

        if not is_metric_projected(crs):
            raise TerrainError(f"the CRS in {prj.name} is not projected in metres; use a "
                               "GeoTIFF for geographic grids", file=str(p))
        x0 = header.get("xllcorner", header.get("xllcenter", 0.0) - cell / 2)
        y0 = header.get("yllcorner", header.get("yllcenter", 0.0) - cell / 2)
        return _finish(p, elev, cell, LocalFrame(crs.to_wkt(), x0, y0))
    if origin is None:
        raise TerrainError("an .asc grid without a .prj has no geographic reference: set "
                           "terrain.origin = { lat = ..., lon = ... }", file=str(p))
    return _finish(p, elev, cell, LocalFrame.centred(*origin))


def _load_raster(p: Path, *, origin: tuple[float, float] | None,
                 cell_size_m: float | None = None, max_cells: int | None) -> Terrain:
    import rasterio
    from rasterio.errors import RasterioError

    from ..errors import TerrainError

    try:
        ds = rasterio.open(p)
    except (RasterioError, OSError) as exc:
        raise TerrainError(f"not a readable raster ({_one_line(exc)})", file=str(p)) from None
    with ds:
        return load_raster_dataset(p, ds, origin=origin, cell_size_m=cell_size_m,
                                   max_cells=max_cells)


def load_raster_dataset(p: Path, ds: Any, *, origin: tuple[float, float] | None,
                        cell_size_m: float | None = None,
                        max_cells: int | None) -> Terrain:
    """The planning grid of an open rasterio dataset ``ds`` (named ``p`` in messages): a
    square-celled metric raster as it is, any other resampled once to a local AEQD grid at
    about its native resolution, or at ``cell_size_m`` where that is given and differs
    from the raster's own metric cell.

    Why one function of ~110 lines: it is one pass over an open dataset, most of it the
    checks that turn each rasterio or GDAL failure into one line naming the file (SPEC
    section 4), in the order a raster is read: bands, transform, CRS, size, the warp."""
    import rasterio
    from rasterio._err import CPLE_BaseError
    from rasterio.errors import RasterioError
    from rasterio.warp import Resampling, reproject, transform_bounds

    from ..errors import TerrainError
    from ..geodesy import aeqd_crs, is_metric_projected

    del origin  # a raster carries its own reference
    if ds.count < 1:
        raise TerrainError("raster has no bands", file=str(p))
    t = ds.transform
    if t.b != 0 or t.d != 0:
        raise TerrainError("rotated rasters are not supported; warp it north-up first "
                           "(gdalwarp)", file=str(p))
    if ds.crs is None:
        raise TerrainError("raster has no CRS; assign one (gdal_edit.py -a_srs) or convert "
                           "it to .asc with terrain.origin", file=str(p))
    from pyproj import CRS

    try:
        src_crs = CRS.from_user_input(ds.crs.to_wkt())
    except Exception as exc:  # pyproj CRSError
        raise TerrainError(f"unusable CRS: {_one_line(exc)}", file=str(p)) from None
    if src_crs.is_geocentric:
        raise TerrainError(f"a geocentric CRS ({src_crs.name}) cannot hold a DEM; warp it to "
                           "a geographic or projected CRS first", file=str(p))
    _check_crs_to_wgs84(p, src_crs, ds.bounds)
    if np.dtype(ds.dtypes[0]).kind not in "iuf":
        raise TerrainError(f"band 1 must hold real numbers, got {ds.dtypes[0]}",
                           file=str(p))
    dx, dy = abs(t.a), abs(t.e)
    square = abs(dx - dy) <= 1e-6 * max(dx, dy)
    keep_cell = (cell_size_m is None
                 or abs(cell_size_m - dx) <= 1e-9 * max(dx, cell_size_m))
    if is_metric_projected(src_crs) and square and keep_cell:
        check_cells(p, ds.height, ds.width, max_cells)
        try:
            elev = (_read_compact(ds) if is_compact(ds.height, ds.width)
                    else np.ma.filled(ds.read(1, masked=True).astype(np.float64), np.nan))
        except (RasterioError, OSError) as exc:
            raise TerrainError(f"cannot read band 1 ({_one_line(exc)})", file=str(p)) from None
        if t.e > 0:  # south-up raster: make rows run north to south
            elev = elev[::-1]
        left, bottom = ds.bounds.left, ds.bounds.bottom
        elev[~np.isfinite(elev)] = np.nan
        return _finish(p, elev, dx, LocalFrame(src_crs.to_wkt(), left, bottom))
    # Geographic (or non-square / non-metre): resample once to a local AEQD grid.
    try:
        w, s, e, n = transform_bounds(ds.crs, "EPSG:4326", *ds.bounds, densify_pts=21)
    except (RasterioError, CPLE_BaseError, ValueError) as exc:
        raise TerrainError(f"cannot convert its bounds to WGS84 ({_one_line(exc)})",
                           file=str(p)) from None
    if not all(map(math.isfinite, (w, s, e, n))):
        raise TerrainError("its bounds do not convert to finite WGS84 coordinates",
                           file=str(p))
    if e < w:  # crosses the antimeridian
        e += 360.0
    lat0, lon0 = (s + n) / 2.0, (w + e) / 2.0
    dst_crs = aeqd_crs(lat0, lon0)
    cell = native_cell_m(src_crs, dx, dy, lat0)
    from rasterio.crs import CRS as RioCRS

    dst_rio = RioCRS.from_wkt(dst_crs.to_wkt())
    try:
        xmin, ymin, xmax, ymax = transform_bounds(ds.crs, dst_rio, *ds.bounds,
                                                  densify_pts=51)
    except (RasterioError, CPLE_BaseError, ValueError) as exc:
        raise TerrainError(f"cannot project its bounds ({_one_line(exc)})",
                           file=str(p)) from None
    if not (all(map(math.isfinite, (xmin, ymin, xmax, ymax, cell))) and cell > 0
            and max(xmax - xmin, ymax - ymin) <= MAX_EXTENT_M):
        raise TerrainError(f"covers too much of the globe to plan on one local metric "
                           f"grid (WGS84 bounds {w:.4g}, {s:.4g}, {e:.4g}, {n:.4g}); crop it",
                           file=str(p))
    if cell_size_m is not None:
        cell = float(cell_size_m)
    cols = max(2, int(math.ceil((xmax - xmin) / cell)))
    rows = max(2, int(math.ceil((ymax - ymin) / cell)))
    check_cells(p, rows, cols, max_cells)
    from rasterio.transform import from_origin

    dst_t = from_origin(xmin, ymin + rows * cell, cell, cell)
    compact = is_compact(rows, cols)
    if compact:  # our compiled bilinear kernel (terrain.warp: GDAL's warper takes 5x longer)
        from .warp import warp_bilinear

        try:
            band = ds.read(1)
        except (RasterioError, OSError) as exc:
            raise TerrainError(f"cannot read band 1 ({_one_line(exc)})", file=str(p)) from None
        from pyproj.exceptions import ProjError

        try:
            warped: Any = warp_bilinear(band, ds.nodata, t, src_crs, (rows, cols), dst_t,
                                        dst_crs)
        except ProjError:  # no exact transform: GDAL's warper below says what is wrong
            warped = None
        del band
        if warped is not None:
            return _finish(p, warped, cell, LocalFrame(dst_crs.to_wkt(), xmin, ymin))
    dst = np.full((rows, cols), np.nan, dtype=np.float32 if compact else np.float64)
    try:
        # compact: GDAL warps from the band by chunks in the file's own dtype (no float copy
        # of the source); else from its float64 copy, as always
        src: Any = (rasterio.band(ds, 1) if compact
                    else np.ma.filled(ds.read(1, masked=True).astype(np.float64), np.nan))
        reproject(
            source=src, destination=dst, src_transform=t, src_crs=ds.crs,
            src_nodata=ds.nodata if compact else np.nan, dst_transform=dst_t, dst_crs=dst_rio,
            dst_nodata=np.nan, resampling=Resampling.bilinear, num_threads=2,
            # exact per-pixel transforms: the default approximation (0.125 px)
            # shifts a 90 m grid by up to ~10 m
            ERROR_THRESHOLD=0,
        )
    except (RasterioError, CPLE_BaseError, OSError, ValueError) as exc:
        raise TerrainError(f"cannot resample to a metric grid ({_one_line(exc)})",
                           file=str(p)) from None
    return _finish(p, dst, cell, LocalFrame(dst_crs.to_wkt(), xmin, ymin))


def native_cell_m(crs: Any, dx: float, dy: float, lat_deg: float) -> float:
    """The square planning cell (m) of a raster of dx x dy pixels in ``crs`` (pyproj) at
    latitude ``lat_deg``: the geometric mean of the pixel's sides in metres."""
    if crs.is_geographic:
        lat_c = math.radians(lat_deg)
        return math.sqrt((dx * 111_320.0 * math.cos(lat_c)) * (dy * 110_574.0))
    unit = crs.axis_info[0].unit_conversion_factor or 1.0
    return float(math.sqrt(dx * dy) * unit)


def planning_cell_m(paths: Sequence[Path]) -> float | None:
    """The planning grid's cell (m) that the rasters ``paths`` load at (the finest; from
    their headers, at each one's own centre), for the memory estimate before reading;
    None where one is not a raster GDAL opens with a CRS (the estimate's bound then)."""
    import rasterio
    from pyproj import CRS

    cells = []
    for p in paths:
        if p.suffix.lower() in (".asc", ".npz"):
            return None
        try:
            with rasterio.open(p) as ds:
                if ds.crs is None:
                    return None
                t, b = ds.transform, ds.bounds
                cells.append(native_cell_m(CRS.from_user_input(ds.crs.to_wkt()), abs(t.a),
                                           abs(t.e), (b.top + b.bottom) / 2.0))
        except Exception:  # any failure: the load that follows names it
            return None
    return min(cells) if cells else None


def _read_compact(ds: Any) -> Any:
    """Band 1 as float32 with NaN for nodata (its values: a large grid's compact elevation)."""
    elev = ds.read(1, out_dtype=np.float32)
    if ds.nodata is not None:
        elev[elev == np.float32(ds.nodata)] = np.nan
    return elev


def _check_crs_to_wgs84(p: Path, crs: object, bounds: tuple[float, float, float, float]) -> None:
    """TerrainError unless the raster's centre converts to a valid WGS84 position (an
    engineering, planetary or broken CRS has no path to WGS84)."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import ProjError

    from ..errors import TerrainError

    left, bottom, right, top = bounds
    try:
        tr = Transformer.from_crs(crs, CRS.from_epsg(4326), always_xy=True)
        lon, lat = tr.transform((left + right) / 2.0, (bottom + top) / 2.0, errcheck=True)
    except ProjError as exc:
        raise TerrainError(f"its CRS cannot be converted to WGS84 ({_one_line(exc)})",
                           file=str(p)) from None
    if not (math.isfinite(lon) and math.isfinite(lat) and abs(lat) <= 90.0):
        raise TerrainError(f"its CRS puts the raster centre at an invalid WGS84 position "
                           f"({lat}, {lon})", file=str(p))
