"""``--save-fields``: fields.tif and fields.npz put every cell where it is on the earth.

The oracle is independent of the planner's frame code: the written GeoTIFF is read with
rasterio, cells are mapped to lon/lat by the file's own transform and CRS (pyproj), and the
source DEM is sampled at those lon/lat by rasterio (its own transform and CRS); for a projected
(UTM) input and for an EPSG:4326 input, which the loader resamples to a local azimuthal
equidistant grid (issue 16: the transform once left out the frame's offset, putting the grid
tens of kilometres off).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from rasterio.transform import from_origin

UTM = "EPSG:32616"
E0, N0 = 735_000.0, 4_040_000.0  # near 36.47 N, 84.37 W


def write_dem(path: Path, z: np.ndarray, crs: str, transform: object) -> None:
    with rasterio.open(path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1,
                       dtype="float32", crs=crs, transform=transform) as ds:
        ds.write(z.astype(np.float32), 1)


def utm_dem(path: Path) -> tuple[float, float]:
    """A 90 x 100 cell, 30 m UTM DEM: a tilted plane with ridges. Returns the elevation's
    largest change across one cell (m)."""
    rows, cols, c = 90, 100, 30.0
    e = E0 + (np.arange(cols) + 0.5) * c
    n = N0 + rows * c - (np.arange(rows) + 0.5) * c
    z = 300.0 + 0.02 * (e[None, :] - E0) + 0.01 * (n[:, None] - N0) \
        + 15.0 * np.sin((e[None, :] - E0) / 400.0) * np.cos((n[:, None] - N0) / 300.0)
    write_dem(path, z, UTM, from_origin(E0, N0 + rows * c, c, c))
    return float(np.abs(np.diff(z, axis=1)).max()), float(np.abs(np.diff(z, axis=0)).max())


RES = 1 / 1200  # 3 arc-seconds, SRTM3
WEST, NORTH = -84.40, 36.58


def geographic_elevation(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """A plane in lon/lat (what bilinear resampling keeps exactly): 20 m per pixel east,
    12 m per pixel north."""
    return 300.0 + 20.0 * (lon - WEST) / RES + 12.0 * (lat - (NORTH - 70 * RES)) / RES


def geographic_dem(path: Path) -> tuple[float, float]:
    rows, cols = 70, 80
    lon = WEST + (np.arange(cols) + 0.5) * RES
    lat = NORTH - (np.arange(rows) + 0.5) * RES
    lo, la = np.meshgrid(lon, lat)
    write_dem(path, geographic_elevation(lo, la), "EPSG:4326", from_origin(WEST, NORTH, RES, RES))
    return 20.0, 12.0


SCENARIO = """\
name = "georef"
[terrain]
file = "{dem}"
[flight]
threshold_altitude_m = 3000.0
clearance_m = 20.0
speed_mps = 20.0
max_bank_deg = 35.0
[start]
lat = {start_lat}
lon = {start_lon}
[goal]
lat = {goal_lat}
lon = {goal_lon}
[[radar]]
name = "r"
lat = {radar_lat}
lon = {radar_lon}
height_agl_m = 15.0
detection_range_m = 300.0
masking = false
"""


def dem_wgs84_bounds(dem: Path) -> tuple[float, float, float, float]:
    with rasterio.open(dem) as src:
        to_ll = Transformer.from_crs(src.crs.to_wkt(), "EPSG:4326", always_xy=True)
        b = src.bounds
        lon, lat = to_ll.transform([b.left, b.right], [b.bottom, b.top])
    return float(min(lon)), float(min(lat)), float(max(lon)), float(max(lat))


def plan_with_fields(run_cli, tmp_path: Path, dem: Path) -> tuple[Path, tuple[float, float]]:
    w, s, e, n = dem_wgs84_bounds(dem)
    at = lambda fx, fy: (s + fy * (n - s), w + fx * (e - w))  # noqa: E731
    (sla, slo), (gla, glo), (rla, rlo) = at(0.15, 0.15), at(0.85, 0.85), at(0.3, 0.7)
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO.format(dem=dem, start_lat=sla, start_lon=slo, goal_lat=gla,
                                  goal_lon=glo, radar_lat=rla, radar_lon=rlo))
    out = tmp_path / "out"
    code, _, err = run_cli("plan", sc, "--out", out, "--save-fields", "--no-plot", "-q")
    assert code == 0, err
    return out, (rla, rlo)


def check_fields(out: Path, dem: Path, step_m: tuple[float, float], radar: tuple[float, float],
                 *, exact: bool) -> None:
    rng = np.random.default_rng(7)
    with rasterio.open(out / "fields.tif") as f, rasterio.open(dem) as src:
        assert f.count == 4
        assert f.descriptions == ("elevation_m", "flyable", "rho", "visible 0: r")
        assert f.units[0] == "m"
        assert f.dtypes[0] == "float32" and math.isnan(f.nodata)
        elev = f.read(1)
        rows = rng.integers(0, f.height, 300)
        cols = rng.integers(0, f.width, 300)
        keep = np.isfinite(elev[rows, cols])  # resampled edges can be nodata
        assert keep.mean() > 0.8
        rows, cols = rows[keep], cols[keep]
        xs, ys = rasterio.transform.xy(f.transform, rows, cols)  # cell centres, file CRS
        lon, lat = Transformer.from_crs(f.crs.to_wkt(), "EPSG:4326",
                                        always_xy=True).transform(xs, ys)
        sx, sy = Transformer.from_crs("EPSG:4326", src.crs.to_wkt(),
                                      always_xy=True).transform(lon, lat)
        inside = ((sx > src.bounds.left) & (sx < src.bounds.right)
                  & (sy > src.bounds.bottom) & (sy < src.bounds.top))
        assert inside.all(), f"{(~inside).sum()} cells map outside the source DEM"
        source = np.array([v[0] for v in src.sample(zip(sx, sy, strict=True))])
        got = elev[rows, cols]
        if exact:  # same grid as the source: the very pixel
            assert np.array_equal(got, source)
        else:  # resampled: within the nearest pixel's half-step of the source sample ...
            tol = 0.5 * (step_m[0] + step_m[1]) + 0.05
            assert np.abs(got - source).max() <= tol
            # ... and on the plane the source samples, at the cell's own lon/lat: GDAL's
            # bilinear kernel widens where it downsamples, which costs up to ~0.1 pixel of
            # gradient here, without bias; half a cell off would be a ~10 m bias
            err = got - geographic_elevation(np.asarray(lon), np.asarray(lat))
            assert np.abs(err).max() < 0.1 * (step_m[0] + step_m[1])
            assert abs(err.mean()) < 0.5
        # the risk peaks at the radar's lon/lat
        rx, ry = Transformer.from_crs("EPSG:4326", f.crs.to_wkt(),
                                      always_xy=True).transform(radar[1], radar[0])
        r, c = rasterio.transform.rowcol(f.transform, rx, ry)
        rho = f.read(3)
        pr, pc = np.unravel_index(np.nanargmax(rho), rho.shape)
        assert max(abs(pr - r), abs(pc - c)) <= 1, ((pr, pc), (r, c))
        visible = f.read(4)
        assert visible[r, c] == 1.0
        assert set(np.unique(visible)) <= {0.0, 1.0}
        assert set(np.unique(f.read(2))) <= {0.0, 1.0}
        tif_gt = f.transform.to_gdal()
        tif_crs = f.crs
    with np.load(out / "fields.npz") as npz:
        # the npz's transform and CRS are the GeoTIFF's (SPEC section 4)
        assert tuple(npz["transform"]) == pytest.approx(tif_gt, rel=0, abs=1e-6)
        assert rasterio.crs.CRS.from_wkt(str(npz["crs_wkt"])) == tif_crs
        assert np.array_equal(npz["elevation_m"].astype(np.float32), elev, equal_nan=True)


def test_fields_of_a_utm_dem_are_where_the_dem_is(run_cli, tmp_path: Path) -> None:
    dem = tmp_path / "utm.tif"
    step = utm_dem(dem)
    out, radar = plan_with_fields(run_cli, tmp_path, dem)
    check_fields(out, dem, step, radar, exact=True)
    with rasterio.open(out / "fields.tif") as f, rasterio.open(dem) as src:
        assert f.crs == src.crs and f.transform.almost_equals(src.transform)


def test_fields_of_an_epsg4326_dem_are_where_the_dem_is(run_cli, tmp_path: Path) -> None:
    dem = tmp_path / "geo.tif"
    step = geographic_dem(dem)
    out, radar = plan_with_fields(run_cli, tmp_path, dem)
    check_fields(out, dem, step, radar, exact=False)


def test_fields_of_a_synthetic_grid_are_around_its_origin(run_cli, write_scenario,
                                                          tmp_path: Path) -> None:
    """A synthetic grid's frame is centred on terrain.origin: the GeoTIFF's corners map
    around that lat/lon, by the file's own transform and CRS."""
    from conftest import BASE_SCENARIO

    out = tmp_path / "out"
    code, _, err = run_cli("plan", write_scenario(BASE_SCENARIO), "--out", out,
                           "--save-fields", "--no-plot", "-q")
    assert code == 0, err
    with rasterio.open(out / "fields.tif") as f:
        to_ll = Transformer.from_crs(f.crs.to_wkt(), "EPSG:4326", always_xy=True)
        b = f.bounds
        lon, lat = to_ll.transform([b.left, b.right], [b.bottom, b.top])
        assert f.count == 3  # no radars
    # BASE_SCENARIO: a 3 km square, origin 36.5 N 84.4 W
    assert min(lat) < 36.5 + 0.03 and max(lat) > 36.5 - 0.03
    assert -84.4 - 0.04 < min(lon) < max(lon) < -84.4 + 0.04
