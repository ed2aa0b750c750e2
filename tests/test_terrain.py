"""Terrain loaders: GeoTIFF in a projected CRS and in EPSG:4326, .asc, .npz, synthetic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Transformer
from rasterio.transform import from_origin

from stealthplan.errors import ResourceError, TerrainError
from stealthplan.geodesy import LocalFrame
from stealthplan.terrain import (
    Terrain,
    bilinear,
    bilinear_at,
    load_terrain_file,
    synthetic_terrain,
)

UTM = "EPSG:32616"  # zone 16N covers lon -90..-84
E0, N0 = 740_000.0, 4_040_000.0  # about 36.5 N, -84.3 E


def plane(e: np.ndarray, n: np.ndarray) -> np.ndarray:
    """A tilted plane in UTM metres: resampling must preserve it (bilinear is exact on it)."""
    return 300.0 + 0.02 * (e - E0) + 0.01 * (n - N0)


def write_tif(path: Path, data: np.ndarray, crs: str, transform, nodata=None) -> None:
    with rasterio.open(path, "w", driver="GTiff", height=data.shape[0], width=data.shape[1],
                       count=1, dtype=data.dtype, crs=crs, transform=transform,
                       nodata=nodata) as ds:
        ds.write(data, 1)


def test_utm_geotiff_planned_on_its_own_grid(tmp_path: Path) -> None:
    rows, cols, c = 40, 50, 30.0
    e = E0 + (np.arange(cols) + 0.5) * c
    n = N0 + rows * c - (np.arange(rows) + 0.5) * c
    z = plane(e[None, :], n[:, None]).astype(np.float32)
    z[0, 0] = -9999.0
    p = tmp_path / "utm.tif"
    write_tif(p, z, UTM, from_origin(E0, N0 + rows * c, c, c), nodata=-9999.0)
    t = load_terrain_file(p)
    assert t.shape == (rows, cols) and t.cell_size_m == c
    assert np.isnan(t.elevation_m[0, 0])
    assert np.allclose(t.elevation_m[1:, 1:], z[1:, 1:])
    # the local origin is the raster's SW corner in its own CRS
    lat, lon = t.frame.point_to_wgs84(0.0, 0.0)
    lon2, lat2 = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True).transform(E0, N0)
    assert abs(lat - lat2) < 1e-9 and abs(lon - lon2) < 1e-9


def test_epsg4326_geotiff_resampled_to_metric_grid(tmp_path: Path) -> None:
    # A geographic tile whose values are the UTM plane: after resampling to the local
    # metric grid, elevation at any local point must equal the plane there.
    to_utm = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    res = 1 / 1200  # 3 arc-seconds, SRTM3
    west, north, rows, cols = -84.35, 36.55, 60, 70
    lon = west + (np.arange(cols) + 0.5) * res
    lat = north - (np.arange(rows) + 0.5) * res
    lo, la = np.meshgrid(lon, lat)
    e, n = to_utm.transform(lo, la)
    z = plane(e, n).astype(np.float32)
    p = tmp_path / "geo.tif"
    write_tif(p, z, "EPSG:4326", from_origin(west, north, res, res))
    t = load_terrain_file(p)
    # about native resolution: 3" is ~ 74 m E-W x 92 m N-S at 36.5 N
    assert 70.0 < t.cell_size_m < 95.0
    assert t.frame.crs.is_projected
    rng = np.random.default_rng(1)
    x = rng.uniform(0.2, 0.8, 200) * t.width_m
    y = rng.uniform(0.2, 0.8, 200) * t.height_m
    la2, lo2 = t.frame.to_wgs84(x, y)
    e2, n2 = to_utm.transform(lo2, la2)
    err = t.sample(x, y) - plane(e2, n2)
    # GDAL's bilinear kernel widens when downsampling, so a plane is kept to ~0.1 m, with no
    # bias; a half-cell shift of the grid would show as a ~0.8 m systematic error here.
    assert np.abs(err).max() < 0.2
    assert abs(err.mean()) < 0.02


def test_lat_lon_and_x_y_positions_agree(tmp_path: Path) -> None:
    rows, cols, c = 20, 20, 50.0
    p = tmp_path / "utm.tif"
    write_tif(p, np.full((rows, cols), 100.0, np.float32), UTM,
              from_origin(E0, N0 + rows * c, c, c))
    t = load_terrain_file(p)
    lon, lat = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True).transform(
        E0 + 321.0, N0 + 654.0)
    x, y = t.frame.point_from_wgs84(lat, lon)
    assert abs(x - 321.0) < 1e-3 and abs(y - 654.0) < 1e-3


def test_asc_with_and_without_prj(tmp_path: Path) -> None:
    p = tmp_path / "g.asc"
    vals = np.arange(12, dtype=float).reshape(3, 4) + 100
    vals[1, 2] = -9999
    body = "\n".join(" ".join(f"{v:g}" for v in row) for row in vals)
    p.write_text(f"ncols 4\nnrows 3\nxllcorner {E0}\nyllcorner {N0}\ncellsize 25\n"
                 f"NODATA_value -9999\n{body}\n")
    with pytest.raises(TerrainError, match="terrain.origin"):
        load_terrain_file(p)
    t = load_terrain_file(p, origin=(36.5, -84.4))
    assert t.shape == (3, 4) and np.isnan(t.elevation_m[1, 2]) and t.elevation_m[0, 0] == 100
    from pyproj import CRS

    p.with_suffix(".prj").write_text(CRS.from_user_input(UTM).to_wkt())
    t2 = load_terrain_file(p)
    assert t2.frame.x0_m == E0 and t2.frame.y0_m == N0


def test_npz_and_max_cells(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    np.savez(p, elevation_m=np.ones((30, 40)), cell_size_m=10.0)
    t = load_terrain_file(p, origin=(10.0, 20.0))
    assert t.shape == (30, 40) and t.cell_size_m == 10.0
    with pytest.raises(ResourceError):
        load_terrain_file(p, origin=(10.0, 20.0), max_cells=100)


@pytest.mark.parametrize("content", [b"", b"not a tiff at all", b"II*\x00garbage"])
def test_corrupt_raster_is_terrain_error(tmp_path: Path, content: bytes) -> None:
    p = tmp_path / "bad.tif"
    p.write_bytes(content)
    with pytest.raises(TerrainError) as info:
        load_terrain_file(p)
    assert info.value.file == str(p)


def test_all_nodata_rejected(tmp_path: Path) -> None:
    p = tmp_path / "nd.tif"
    write_tif(p, np.full((5, 5), -1.0, np.float32), UTM, from_origin(E0, N0, 30, 30),
              nodata=-1.0)
    with pytest.raises(TerrainError, match="NODATA"):
        load_terrain_file(p)


def test_big_raster_refused_before_reading(tmp_path: Path) -> None:
    p = tmp_path / "big.tif"
    # a sparse tiled GeoTIFF header claiming 50k x 50k cells: refused by its size alone
    with rasterio.open(p, "w", driver="GTiff", height=50_000, width=50_000, count=1,
                       dtype="int16", crs=UTM, transform=from_origin(E0, N0, 30, 30),
                       tiled=True, sparse_ok=True) as ds:
        del ds
    with pytest.raises(ResourceError, match="50000 x 50000"):
        load_terrain_file(p, max_cells=10_000_000)


@pytest.mark.parametrize("kind", ["hills", "ridges", "valley"])
def test_synthetic_is_deterministic(kind: str) -> None:
    f = LocalFrame.centred(0.0, 0.0)
    a = synthetic_terrain(kind, seed=5, size=(50, 70), cell_size_m=30, frame=f)
    b = synthetic_terrain(kind, seed=5, size=(50, 70), cell_size_m=30, frame=f)
    c = synthetic_terrain(kind, seed=6, size=(50, 70), cell_size_m=30, frame=f)
    assert np.array_equal(a.elevation_m, b.elevation_m)
    assert not np.array_equal(a.elevation_m, c.elevation_m)
    assert a.shape == (50, 70)
    assert np.nanmin(a.elevation_m) == pytest.approx(200.0)
    assert np.nanmax(a.elevation_m) == pytest.approx(700.0)


def test_cell_geometry_and_bilinear() -> None:
    z = np.array([[0.0, 10.0], [20.0, 30.0]])
    t = Terrain(elevation_m=z, cell_size_m=10.0, frame=LocalFrame.centred(0, 0))
    x, y = t.cell_centre(0, 1)  # north-east cell
    assert (x, y) == (15.0, 15.0)
    assert float(t.sample(10.0, 10.0)) == pytest.approx(15.0)
    assert float(t.sample_max(10.0, 10.0)) == 30.0
    assert t.transform == (0.0, 10.0, 0.0, 20.0, 0.0, -10.0)


def numpy_bilinear(grid: np.ndarray, fr: np.ndarray, fc: np.ndarray) -> np.ndarray:
    """The vectorised numpy formula terrain.bilinear was before it ran the compiled rule."""
    rows, cols = grid.shape
    fr = np.clip(np.asarray(fr, dtype=np.float64), 0.0, rows - 1.0)
    fc = np.clip(np.asarray(fc, dtype=np.float64), 0.0, cols - 1.0)
    r0 = np.minimum(np.floor(fr).astype(np.intp), max(rows - 2, 0))
    c0 = np.minimum(np.floor(fc).astype(np.intp), max(cols - 2, 0))
    r1 = np.minimum(r0 + 1, rows - 1)
    c1 = np.minimum(c0 + 1, cols - 1)
    tr = fr - r0
    tc = fc - c0
    top = grid[r0, c0] * (1.0 - tc) + grid[r0, c1] * tc
    bot = grid[r1, c0] * (1.0 - tc) + grid[r1, c1] * tc
    return np.asarray(top * (1.0 - tr) + bot * tr, dtype=np.float64)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 30), cols=st.integers(1, 30),
       f32=st.booleans(), nodata=st.booleans())
def test_bilinear_is_the_numpy_formula_bitwise(seed: int, rows: int, cols: int, f32: bool,
                                               nodata: bool) -> None:
    """The one compiled bilinear rule gives, bit for bit, the numpy formula it replaced: float32
    grids (rho) and float64 ones, NaN cells, points beyond the edges, 1-row and 1-column grids,
    integer indices (cell centres) and broadcast shapes."""
    rng = np.random.default_rng(seed)
    grid = rng.normal(size=(rows, cols)) * 10.0 ** rng.integers(-3, 4)
    if nodata:
        grid[rng.random(grid.shape) < 0.2] = np.nan
    if f32:
        grid = grid.astype(np.float32)
    fr = rng.uniform(-2.0, rows + 1.0, 200)
    fc = rng.uniform(-2.0, cols + 1.0, 200)
    fr[:40] = np.round(fr[:40])
    fc[20:60] = np.round(fc[20:60])
    want = numpy_bilinear(grid, fr, fc)
    got = bilinear(grid, fr, fc)
    assert got.dtype == np.float64 and got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal([bilinear_at(grid, a, b) for a, b in zip(fr, fc, strict=True)], want,
                          equal_nan=True)
    grid2 = bilinear(grid, fr.reshape(10, 20), fc[0])  # broadcast: one column index
    assert grid2.shape == (10, 20)
    assert np.array_equal(grid2.ravel(), numpy_bilinear(grid, fr, np.full(200, fc[0])),
                          equal_nan=True)
    assert bilinear(grid, np.float64(fr[0]), fc[0]).shape == ()


def test_geocentric_crs_refused_with_reason(tmp_path: Path) -> None:
    p = tmp_path / "ecef.tif"
    write_tif(p, np.full((5, 5), 10.0, np.float32), "EPSG:4978", from_origin(0, 50, 10, 10))
    with pytest.raises(TerrainError, match="geocentric"):
        load_terrain_file(p)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), voids=st.integers(0, 12))
def test_ground_is_bilinear_or_the_holding_cell_next_to_voids(seed: int, voids: int) -> None:
    # a mission's ground under a waypoint (export): the bilinear sample where every cell of
    # its support is known; within half a cell of a void the cell holding the point, so a
    # waypoint in a known cell always has a finite ground
    rng = np.random.default_rng(seed)
    z = rng.uniform(100.0, 900.0, (9, 11))
    z[rng.integers(0, 9, voids), rng.integers(0, 11, voids)] = np.nan
    t = Terrain(elevation_m=z, cell_size_m=30.0, frame=LocalFrame.centred(0, 0))
    x = rng.uniform(0.0, 11 * 30.0, 200)
    y = rng.uniform(0.0, 9 * 30.0, 200)
    got = t.ground_m(x, y)
    bil = t.sample(x, y)
    r = np.floor(9 - y / 30.0).astype(int)
    c = np.floor(x / 30.0).astype(int)
    held = z[r, c]
    ok = np.isfinite(bil)
    assert np.array_equal(got[ok], bil[ok])
    assert np.array_equal(got[~ok], held[~ok], equal_nan=True)
    assert np.all(np.isfinite(got[np.isfinite(held)]))
