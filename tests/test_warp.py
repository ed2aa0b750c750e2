"""terrain.warp: the large grid's bilinear resampling against an independent computation
(pyproj's exact transform at every cell and a numpy bilinear), and its fallback to GDAL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from rasterio.transform import from_origin

from harness.bilinear import NODATA, independent
from stealthplan.geodesy import aeqd_crs
from stealthplan.terrain import grid as grid_mod
from stealthplan.terrain import warp

DEM = Path(__file__).resolve().parents[1] / "missions" / "terrain" / "jacksboro.tif"


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), lat=st.floats(-65.0, 65.0), lon=st.floats(-179.0, 179.0),
       ratio=st.floats(0.5, 2.0), voids=st.booleans())
def test_warp_is_exact_bilinear_at_the_cell_centres(seed: int, lat: float, lon: float,
                                                    ratio: float, voids: bool) -> None:
    """Random int16 geographic rasters (with voids or not) onto an AEQD grid of cells from
    half to twice the posts' spacing: the kernel's values are the independent bilinear's to
    float32 rounding and the lattice's MAX_ERROR_PX, with the same no-data cells. Points within
    0.01 px of the raster's edge, and with voids of a post line, are left out: the rule jumps
    there."""
    rng = np.random.default_rng(seed)
    sr, sc = int(rng.integers(12, 40)), int(rng.integers(12, 40))
    step = 1.0 / 1200
    src = rng.integers(-50, 3000, (sr, sc)).astype(np.int16)
    if voids:
        src[rng.random((sr, sc)) < 0.1] = np.int16(NODATA)
    src_t = from_origin(lon, lat + sr * step, step, step)
    dst_crs = aeqd_crs(lat + sr * step / 2, lon + sc * step / 2)
    cell = ratio * 80.0
    half_w, half_h = sc * step * 111_320 * np.cos(np.radians(lat)) / 2, sr * step * 110_574 / 2
    rows, cols = int(2 * half_h // cell) + 2, int(2 * half_w // cell) + 2
    dst_t = from_origin(-cols * cell / 2, rows * cell / 2, cell, cell)
    got = warp.warp_bilinear(src, NODATA, src_t, "EPSG:4326", (rows, cols), dst_t, dst_crs)
    assert got is not None and got.dtype == np.float32
    want, fr, fc, weight = independent(src, src_t, (rows, cols), dst_t, dst_crs)
    near_edge = ((np.abs(fr + 0.5) < 0.01) | (np.abs(fr - (sr - 0.5)) < 0.01)
                 | (np.abs(fc + 0.5) < 0.01) | (np.abs(fc - (sc - 0.5)) < 0.01))
    near_line = voids & ((np.abs(fr - np.round(fr)) < 0.01) | (np.abs(fc - np.round(fc)) < 0.01))
    keep = ~(near_edge | near_line)
    assert np.array_equal(np.isnan(got)[keep], np.isnan(want)[keep])
    both = keep & ~np.isnan(want)
    assume(both.any())  # with voids, cells that each sit on a post line (cell = post spacing)
    # value error: float32 rounding plus the lattice's position error times the slope, which
    # renormalising over the valid posts' weight w multiplies by up to 1 / w
    slope = 2.0 * float(np.ptp(src[src != NODATA])) / weight[both]
    tol = warp.MAX_ERROR_PX * slope + 4e-4 * np.abs(want[both]) + 1e-3
    assert np.all(np.abs(got[both] - want[both]) <= tol)


def test_the_lattice_departs_less_than_its_bound_over_a_mosaic_s_extent() -> None:
    """On a 3 x 3 degree mosaic's grid (the benchmark's, 12009 x 9969 cells of 27.8 m),
    the interpolated transform is within MAX_ERROR_PX of the exact one; a lattice 8 times
    coarser is not (so the measure can fail)."""
    step = 1.0 / 3600
    src_t = from_origin(-85.0, 37.0, step, step)
    dst_crs = aeqd_crs(35.5, -83.5)
    dst_t = from_origin(-138600.85, 167514.42, 27.807, 27.807)
    shape = (12009, 9969)
    assert warp.lattice_error_px(shape, dst_t, dst_crs, src_t, "EPSG:4326") <= warp.MAX_ERROR_PX
    assert warp.lattice_error_px(shape, dst_t, dst_crs, src_t, "EPSG:4326",
                                 warp.LATTICE_PX * 8) > warp.MAX_ERROR_PX


def test_a_lattice_too_coarse_for_its_bound_falls_back_to_gdal(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With no error allowed the kernel declines (None) and the large grid is GDAL's warp of
    the band, as before: GDAL's float64 grid (below COMPACT_MIN_CELLS) to float32 rounding.
    Ours is an exact bilinear (the test above); GDAL's is not where the posts are finer than
    the cells (here east-west): 3.2 m apart on this crop of a real DEM."""
    from stealthplan.terrain import load_terrain_file

    with rasterio.open(DEM) as ds:
        data = ds.read(1)[:90, :120].astype(np.int16)
    p = tmp_path / "dem.tif"
    with rasterio.open(p, "w", driver="GTiff", height=90, width=120, count=1, dtype="int16",
                       crs="EPSG:4326", transform=from_origin(-84.5, 36.6, 1 / 1200, 1 / 1200),
                       nodata=NODATA) as out:
        out.write(data, 1)
    wide = load_terrain_file(p)
    monkeypatch.setattr(grid_mod, "COMPACT_MIN_CELLS", 0)
    ours = load_terrain_file(p)
    calls: list[object] = []
    real = warp.warp_bilinear

    def declining(*a: object, **k: object) -> None:
        calls.append(real(*a, **k))  # type: ignore[arg-type]
        return None

    monkeypatch.setattr(warp, "MAX_ERROR_PX", 0.0)
    monkeypatch.setattr(warp, "warp_bilinear", declining)
    gdal = load_terrain_file(p)
    assert calls == [None]
    assert gdal.elevation_m.dtype == np.float32 and gdal.shape == ours.shape == wide.shape
    assert np.array_equal(np.isnan(gdal.elevation_m), np.isnan(wide.elevation_m))
    fin = ~np.isnan(wide.elevation_m)
    assert np.max(np.abs(gdal.elevation_m[fin] - wide.elevation_m[fin])) < 1e-3
    assert np.max(np.abs(ours.elevation_m[fin] - wide.elevation_m[fin])) > 1.0
