"""Terrain from many files (SPEC section 2): a real GeoTIFF cut into tiles with rasterio plans
exactly what the single file plans, as a list, a glob and a .vrt; bad tiles are exit 2."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.windows import Window

from stealthplan.terrain import load_terrain_file
from stealthplan.terrain.mosaic import load_mosaic

ROOT = Path(__file__).resolve().parents[1]
DEM = ROOT / "missions" / "terrain" / "jacksboro.tif"
DEMO = ROOT / "missions" / "demo.toml"


def cut_tiles(src: Path, out: Path, n: int = 3, *, overlap: int = 1) -> list[Path]:
    """``src`` cut into n x n GeoTIFF tiles that share ``overlap`` edge rows and columns
    (SRTM's shared edges); returned row by row."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with rasterio.open(src) as ds:
        h, w = ds.height, ds.width
        rs = [h * i // n for i in range(n + 1)]
        cs = [w * j // n for j in range(n + 1)]
        for i in range(n):
            for j in range(n):
                r0, r1 = rs[i], min(rs[i + 1] + overlap, h)
                c0, c1 = cs[j], min(cs[j + 1] + overlap, w)
                win = Window(c0, r0, c1 - c0, r1 - r0)
                prof = ds.profile.copy()
                prof.update(width=c1 - c0, height=r1 - r0, transform=ds.window_transform(win),
                            tiled=False)
                p = out / f"tile_{i}{j}.tif"
                with rasterio.open(p, "w", **prof) as dst:
                    dst.write(ds.read(1, window=win), 1)
                paths.append(p)
    return paths


def write_vrt(paths: list[Path], vrt: Path) -> None:
    """A GDAL VRT mosaic of same-CRS, same-resolution tiles, written by hand (the format of
    gdalbuildvrt: one SimpleSource per tile)."""
    dss = [rasterio.open(p) for p in paths]
    try:
        t0 = dss[0].transform
        west = min(d.bounds.left for d in dss)
        north = max(d.bounds.top for d in dss)
        east = max(d.bounds.right for d in dss)
        south = min(d.bounds.bottom for d in dss)
        dx, dy = t0.a, -t0.e
        width, height = round((east - west) / dx), round((north - south) / dy)
        srcs = []
        for p, d in zip(paths, dss, strict=True):
            xo = round((d.bounds.left - west) / dx)
            yo = round((north - d.bounds.top) / dy)
            srcs.append(
                f'<SimpleSource><SourceFilename relativeToVRT="0">{p}</SourceFilename>'
                f"<SourceBand>1</SourceBand>"
                f'<SrcRect xOff="0" yOff="0" xSize="{d.width}" ySize="{d.height}"/>'
                f'<DstRect xOff="{xo}" yOff="{yo}" xSize="{d.width}" ySize="{d.height}"/>'
                f"<NODATA>{d.nodata:g}</NODATA></SimpleSource>")
        dtype = {"int16": "Int16", "float32": "Float32"}[dss[0].dtypes[0]]
        vrt.write_text(
            f'<VRTDataset rasterXSize="{width}" rasterYSize="{height}">'
            f"<SRS>{dss[0].crs.to_wkt()}</SRS>"
            f"<GeoTransform>{west!r}, {dx!r}, 0, {north!r}, 0, {-dy!r}</GeoTransform>"
            f'<VRTRasterBand dataType="{dtype}" band="1">'
            f"<NoDataValue>{dss[0].nodata:g}</NoDataValue>{''.join(srcs)}"
            "</VRTRasterBand></VRTDataset>")
    finally:
        for d in dss:
            d.close()


def demo_with(tmp_path: Path, file_value: str, extra: str = "") -> Path:
    """The shipped demo scenario with ``[terrain] file = <file_value>`` (a TOML value)."""
    text = DEMO.read_text().replace('file = "terrain/jacksboro.tif"', f"file = {file_value}"
                                    + extra)
    assert f"file = {file_value}" in text
    p = tmp_path / "demo.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def tiles(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return cut_tiles(DEM, tmp_path_factory.mktemp("tiles"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from stealthplan.cli import main

    out = tmp_path_factory.mktemp("ref") / "out"
    assert main(["plan", str(DEMO), "--out", str(out), "-q", "--save-fields"]) == 0
    return out


def test_tiles_merge_to_the_single_file_bit_for_bit(tiles: list[Path]) -> None:
    one = load_terrain_file(DEM)
    many = load_mosaic(tiles[::-1])  # any order
    assert many.shape == one.shape
    assert many.cell_size_m == one.cell_size_m
    assert many.frame == one.frame
    assert np.array_equal(many.elevation_m, one.elevation_m, equal_nan=True)


def _same_plan(out: Path, reference: Path) -> None:
    for name in ("mission.waypoints", "mission.plan", "path.geojson"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    a, b = np.load(out / "fields.npz"), np.load(reference / "fields.npz")
    for k in ("elevation_m", "flyable", "rho", "transform"):
        assert np.array_equal(a[k], b[k], equal_nan=True), k


@pytest.mark.parametrize("form", ["list", "glob", "vrt", "gdalbuildvrt"])
def test_a_cut_dem_plans_what_the_single_file_plans(form: str, tiles: list[Path],
                                                    reference: Path, tmp_path: Path,
                                                    run_cli) -> None:
    if form == "list":
        value = "[" + ", ".join(f'"{p}"' for p in tiles) + "]"
    elif form == "glob":
        value = f'"{tiles[0].parent}/tile_*.tif"'
    else:
        vrt = tmp_path / "mosaic.vrt"
        if form == "vrt":
            write_vrt(tiles, vrt)
        else:
            exe = shutil.which("gdalbuildvrt")
            if exe is None:
                # .ci/run installs gdal-bin where it is missing: under CI this is a failure
                assert not os.environ.get("CI"), "gdalbuildvrt (gdal-bin) is not installed"
                pytest.skip("gdalbuildvrt (gdal-bin) is not installed")
            subprocess.run([exe, "-q", str(vrt), *map(str, tiles)], check=True)
        value = f'"{vrt}"'
    sc = demo_with(tmp_path, value)
    out = tmp_path / "out"
    code, _, err = run_cli("plan", sc, "--out", out, "-q", "--save-fields")
    assert code == 0, err
    _same_plan(out, reference)
    import json

    report = json.loads((out / "report.json").read_text())
    ref = json.loads((reference / "report.json").read_text())
    assert report["search"]["grid_shape"] == ref["search"]["grid_shape"] == [385, 364]
    assert report["search"]["explored_nodes"] == ref["search"]["explored_nodes"]


def test_missing_tile_in_a_list_is_exit_2_naming_it(tiles: list[Path], tmp_path: Path,
                                                    run_cli) -> None:
    value = f'["{tiles[0]}", "{tmp_path}/nope.tif"]'
    code, _, err = run_cli("plan", demo_with(tmp_path, value), "--out", tmp_path / "o", "-q")
    assert code == 2
    assert "terrain.file" in err and "nope.tif" in err
    assert not (tmp_path / "o").exists()


def test_glob_matching_nothing_is_exit_2(tmp_path: Path, run_cli) -> None:
    code, _, err = run_cli("plan", demo_with(tmp_path, '"none/*.tif"'), "--out",
                           tmp_path / "o", "-q")
    assert code == 2 and "terrain.file" in err and "none/*.tif" in err


def test_wrong_type_is_exit_2(tmp_path: Path, run_cli) -> None:
    code, _, err = run_cli("plan", demo_with(tmp_path, "[1, 2]"), "--out", tmp_path / "o", "-q")
    assert code == 2 and "terrain.file" in err and "list of strings" in err


def test_unreadable_tile_is_exit_2_naming_it(tiles: list[Path], tmp_path: Path,
                                             run_cli) -> None:
    bad = tmp_path / "broken.tif"
    bad.write_bytes(b"II*\x00 this is not a GeoTIFF")
    value = "[" + ", ".join(f'"{p}"' for p in [*tiles[:2], bad]) + "]"
    code, _, err = run_cli("plan", demo_with(tmp_path, value), "--out", tmp_path / "o", "-q")
    assert code == 2
    assert "broken.tif" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def _warp_to_utm(src: Path, dst: Path) -> None:
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    with rasterio.open(src) as ds:
        crs = "EPSG:32616"  # UTM 16N covers Tennessee
        t, w, h = calculate_default_transform(ds.crs, crs, ds.width, ds.height, *ds.bounds)
        prof = ds.profile.copy()
        prof.update(crs=crs, transform=t, width=w, height=h, dtype="float32",
                    nodata=-9999.0)
        with rasterio.open(dst, "w", **prof) as out:
            reproject(rasterio.band(ds, 1), rasterio.band(out, 1), dst_nodata=-9999.0,
                      resampling=Resampling.bilinear)


def test_tiles_in_mixed_crss_are_warped_to_the_first(tiles: list[Path], tmp_path: Path) -> None:
    utm = tmp_path / "tile_11_utm.tif"
    _warp_to_utm(tiles[4], utm)  # the centre tile in another CRS
    mixed = [p for p in tiles if p != tiles[4]] + [utm]
    one = load_terrain_file(DEM)
    many = load_mosaic(mixed)
    # the mosaic covers the single file's area (the warped tile's box is a little larger)
    assert many.width_m >= one.width_m - one.cell_size_m
    with rasterio.open(tiles[4]) as ds:
        w, s, e, n = ds.bounds
    lats, lons = np.meshgrid(np.linspace(s + 0.02, n - 0.02, 12),
                             np.linspace(w + 0.02, e - 0.02, 12))
    pts = [(la, lo) for la, lo in zip(lats.ravel(), lons.ravel(), strict=True)]
    xa = np.array([one.frame.point_from_wgs84(la, lo) for la, lo in pts])
    xb = np.array([many.frame.point_from_wgs84(la, lo) for la, lo in pts])
    za, zb = one.sample(xa[:, 0], xa[:, 1]), many.sample(xb[:, 0], xb[:, 1])
    assert np.isfinite(za).all() and np.isfinite(zb).all()
    # the UTM tile read at the same points: the error of one warp on this steep terrain
    from pyproj import Transformer

    tr = Transformer.from_crs(4326, 32616, always_xy=True)
    with rasterio.open(utm) as u:
        zu = np.array([v[0] for v in u.sample([tr.transform(lo, la) for la, lo in pts])])
    one_warp = float(np.median(np.abs(za - zu)))
    # three bilinear steps (to UTM, back to the first tile's grid, to the planning grid)
    # smooth more than one, but nothing is shifted: no bias, errors of the same order
    assert float(np.median(np.abs(za - zb))) < 3.0 * one_warp + 1.0
    assert abs(float(np.median(za - zb))) < 3.0


def test_voids_stay_nodata_and_never_flyable(tiles: list[Path], tmp_path: Path) -> None:
    holed = tmp_path / "holed.tif"
    with rasterio.open(tiles[4]) as ds:
        prof, band = ds.profile.copy(), ds.read(1)
    band[20:40, 20:40] = prof["nodata"]
    with rasterio.open(holed, "w", **prof) as out:
        out.write(band, 1)
    t = load_mosaic([holed if p == tiles[4] else p for p in tiles])
    one = load_terrain_file(DEM)
    void = np.isnan(t.elevation_m) & np.isfinite(one.elevation_m)
    assert void.sum() > 200  # the 20 x 20 void, resampled
    flyable = t.flyable(threshold_altitude_m=1e4, clearance_m=0.0)
    assert not flyable[void].any()
    assert flyable[np.isfinite(t.elevation_m)].all()


def test_a_missing_tile_is_a_hole_the_route_goes_round_or_exit_3(
        tiles: list[Path], tmp_path: Path, run_cli) -> None:
    value = "[" + ", ".join(f'"{p}"' for p in tiles if p != tiles[4]) + "]"
    out = tmp_path / "o"
    code, _, err = run_cli("plan", demo_with(tmp_path, value), "--out", out, "-q",
                           "--save-fields")
    assert code in (0, 3), err
    if code == 0:
        f = np.load(out / "fields.npz")
        elev = f["elevation_m"]
        assert np.isnan(elev).sum() > 10_000  # the centre tile is a hole
        import json

        rep = json.loads((out / "report.json").read_text())
        assert np.isfinite(rep["trajectory"]["max_terrain_under_path_m"])
    else:
        assert "unreachable" in err or "not passable" in err or "NODATA" in err


def test_finest_resolution_wins(tiles: list[Path], tmp_path: Path) -> None:
    from rasterio.enums import Resampling

    fine = tmp_path / "fine.tif"
    with rasterio.open(tiles[4]) as ds:
        data = ds.read(1, out_shape=(ds.height * 2, ds.width * 2),
                       resampling=Resampling.nearest)
        prof = ds.profile.copy()
        prof.update(height=ds.height * 2, width=ds.width * 2,
                    transform=ds.transform @ ds.transform.scale(0.5, 0.5))
    with rasterio.open(fine, "w", **prof) as out:
        out.write(data, 1)
    one = load_terrain_file(DEM)
    many = load_mosaic([fine if p == tiles[4] else p for p in tiles])
    assert many.cell_size_m == pytest.approx(one.cell_size_m / 2, rel=1e-3)
    assert many.shape[0] == pytest.approx(2 * one.shape[0], abs=3)
    with rasterio.open(DEM) as ds:
        raw = ds.read(1, masked=True)
    # bilinear never leaves the range of the posts
    assert float(np.nanmin(many.elevation_m)) >= float(raw.min())
    assert float(np.nanmax(many.elevation_m)) <= float(raw.max())


def test_cell_size_m_sets_the_mosaic_grid(tiles: list[Path]) -> None:
    t = load_mosaic(tiles, cell_size_m=200.0)
    one = load_terrain_file(DEM)
    assert t.cell_size_m == 200.0
    assert t.width_m == pytest.approx(one.width_m, abs=200.0)


def test_a_mosaic_over_the_memory_limit_is_exit_2_before_reading(
        tiles: list[Path], tmp_path: Path, run_cli) -> None:
    value = "[" + ", ".join(f'"{p}"' for p in tiles) + "]"
    code, _, err = run_cli("plan", demo_with(tmp_path, value), "--out", tmp_path / "o", "-q",
                           "--max-memory", "1M")
    assert code == 2
    assert "memory" in err and "tile_00.tif" in err
    # the estimate of what this plan would hold, against the limit
    assert "would hold about" in err and "(3 radars)" in err and "limit of 0.00 GiB" in err
    assert len(err.strip().splitlines()) == 1


def test_a_re_plan_session_counts_one_more_field(tiles: list[Path], tmp_path: Path,
                                                 run_cli) -> None:
    """``replan`` and ``guard`` keep the briefed field and a pop-up set's
    (``replan.session.Planner``): their guard counts WARM_BYTES_PER_CELL a cell more, on both
    sides of the levels' threshold, so a grid that fits a plan may be refused for a session;
    ``replan --max-memory`` refuses before the terrain is read or the link touched (exit 2,
    one line naming the tile and the session's estimate; a link would have been exit 4)."""
    from stealthplan.memory import WARM_BYTES_PER_CELL, estimate_memory_bytes, memory_limit_cells

    for shape in ((3000, 3000), (6000, 6000)):
        cold = estimate_memory_bytes(*shape, 8)
        assert estimate_memory_bytes(*shape, 8, warm=True) == \
            cold + shape[0] * shape[1] * WARM_BYTES_PER_CELL
    for limit in (2**30, 2**31, 2**33):
        cells = memory_limit_cells(limit, 100, warm=True)
        assert cells < memory_limit_cells(limit, 100)
        side = int(cells**0.5)
        assert estimate_memory_bytes(side, side, 100, warm=True) <= limit
    value = "[" + ", ".join(f'"{p}"' for p in tiles) + "]"
    code, _, err = run_cli("replan", demo_with(tmp_path, value), "--connect",
                           "udpout:127.0.0.1:9", "--out", tmp_path / "o", "--max-memory", "1M")
    assert code == 2, err
    assert "tile_00.tif" in err and "this re-plan session would hold about" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_the_estimate_is_per_cell_by_level() -> None:
    from stealthplan.memory import LEVELLED_BASE_BYTES
    from stealthplan.pipeline import (
        BYTES_PER_CELL,
        BYTES_PER_CELL_LEVELLED,
        estimate_memory_bytes,
        memory_limit_cells,
    )
    from stealthplan.search.levels import LEVELS_MIN_CELLS

    small, big = (3000, 3000), (6000, 6000)
    assert small[0] * small[1] <= LEVELS_MIN_CELLS < big[0] * big[1]
    assert estimate_memory_bytes(*small, 8) == 9_000_000 * (BYTES_PER_CELL + 1)
    assert estimate_memory_bytes(*big, 8) == (LEVELLED_BASE_BYTES
                                              + 36_000_000 * (BYTES_PER_CELL_LEVELLED + 1))
    # every grid up to the limit's cells fits under it, on both sides of the threshold
    for limit in (2**30, 2**31, 2**33):
        cells = memory_limit_cells(limit, 100)
        side = int(cells**0.5)
        assert estimate_memory_bytes(side, side, 100) <= limit
        one_level = min(cells, LEVELS_MIN_CELLS)
        assert one_level * (BYTES_PER_CELL + 100 / 8) <= limit * 1.0001


def test_a_large_grid_s_estimate_counts_its_windows_bits(tiles: list[Path]) -> None:
    """Above WINDOW_MIN_CELLS the bits are each radar's reach window's, at most the grid's:
    on the benchmark's mosaic (12009 x 9969 cells of 27.8 m, 100 radars of 3-15 km) 0.13
    GiB, not the 1.39 GiB of a bit per radar and cell; the limit's grids fit under it; the
    cell a mosaic's headers give is the one it loads at."""
    from stealthplan.memory import los_bits_bytes
    from stealthplan.pipeline import estimate_memory_bytes, memory_limit_cells
    from stealthplan.radar import REACH_RANGES
    from stealthplan.terrain.io import planning_cell_m

    rows, cols, cell = 12009, 9969, 27.807
    ranges = list(np.linspace(3000.0, 15000.0, 100))
    bits = los_bits_bytes(rows * cols, ranges, cell)
    want = sum(min(rows * cols, (2 * int(np.ceil(REACH_RANGES * r / cell)) + 1) ** 2)
               for r in ranges) // 8
    assert bits == want and 0.1 * 2**30 < bits < 0.2 * 2**30
    flat = estimate_memory_bytes(rows, cols, 100)
    windowed = estimate_memory_bytes(rows, cols, 100, ranges_m=ranges, cell_size_m=cell)
    assert flat - windowed == rows * cols * 100 // 8 - bits
    assert windowed < 2.0 * 2**30  # the 1.83 GiB measured fits the estimate's 1.97
    # a radar reaching over the whole grid counts the grid's cells once, not its window
    assert los_bits_bytes(rows * cols, [1e7], cell) == rows * cols // 8
    for limit in (2**31, 2**32, 2**34):
        cells = memory_limit_cells(limit, 100, ranges_m=ranges, cell_size_m=cell)
        assert cells >= memory_limit_cells(limit, 100)
        side = int(cells**0.5)
        assert estimate_memory_bytes(side, side, 100, ranges_m=ranges,
                                     cell_size_m=cell) <= limit
    loaded = load_mosaic(tiles)
    got = planning_cell_m(tiles)
    assert got is not None and got == pytest.approx(loaded.cell_size_m, rel=0.01)


def test_sweep_on_a_mosaic_gives_the_single_files_rows(tiles: list[Path], tmp_path: Path,
                                                      run_cli) -> None:
    import json

    code, ref_out, err = run_cli("sweep", DEMO, "--w", "0,0.2,1", "--format", "json", "-q")
    assert code == 0, err
    sc = demo_with(tmp_path, f'"{tiles[0].parent}/tile_*.tif"')
    code, out, err = run_cli("sweep", sc, "--w", "0,0.2,1", "--format", "json", "-q")
    assert code == 0, err
    rows, ref = json.loads(out), json.loads(ref_out)
    assert len(rows) == 4 and rows == ref


def test_loading_reports_tiles(tiles: list[Path]) -> None:
    got: list[tuple[str, int, int]] = []
    load_mosaic(tiles, on_progress=lambda what, k, n: got.append((what, k, n)))
    assert got == [("tiles opened", k, 9) for k in range(1, 10)] + [("tiles read", 9, 9)]


CROP = """name = "crop"
[terrain]
file = {file}
[flight]
threshold_altitude_m = 900.0
clearance_m = 30.0
speed_mps = 25.0
max_bank_deg = 30.0
[start]
lat = 36.50
lon = -84.27
[goal]
lat = 36.59
lon = -84.16
[[radar]]
name = "mid"
lat = 36.545
lon = -84.215
height_agl_m = 15.0
detection_range_m = 3000.0
[search]
w = 0.2
"""


@pytest.fixture(scope="module")
def crop_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 150 x 180-post crop of the demo's DEM as one file and as 3 x 3 tiles, with a
    scenario on each (a small one: compare and the re-plan run in seconds)."""
    from rasterio.windows import Window

    d = tmp_path_factory.mktemp("crop")
    with rasterio.open(DEM) as ds:
        win = Window(150, 150, 180, 150)
        data = ds.read(1, window=win)
        prof = ds.profile
        prof.update(width=180, height=150, transform=ds.window_transform(win))
    with rasterio.open(d / "crop.tif", "w", **prof) as out:
        out.write(data, 1)
    tiles = cut_tiles(d / "crop.tif", d / "tiles")
    single, mosaic = d / "single.toml", d / "mosaic.toml"
    single.write_text(CROP.format(file=f'"{d / "crop.tif"}"'))
    mosaic.write_text(CROP.format(file=f'"{tiles[0].parent}/tile_*.tif"'))
    return single, mosaic


def test_compare_on_a_mosaic_gives_the_single_files_rows(crop_pair: tuple[Path, Path],
                                                        run_cli) -> None:
    import json

    rows = []
    for sc in crop_pair:
        code, out, err = run_cli("compare", sc, "--format", "json", "-q")
        assert code == 0, err
        rows.append([{k: v for k, v in r.items() if k != "time_s"} for r in json.loads(out)])
    assert len(rows[0]) == 9 and rows[0][0]["flyable"]
    assert rows[0] == rows[1]


def test_a_warm_replan_on_a_mosaic_is_the_single_files(crop_pair: tuple[Path, Path]) -> None:
    """The warm Planner on the tiles: the same briefed plan and the same re-plan round a
    pop-up radar as on the one file, and the same again from the fields it keeps."""
    from harness.popup import departure_and_site
    from stealthplan.pipeline import plan_mission
    from stealthplan.radar import Radar
    from stealthplan.replan.session import Planner
    from stealthplan.scenario import load_scenario

    got = []
    for path in crop_pair:
        sc = load_scenario(path)
        route = np.asarray(plan_mission(sc).waypoints_xy_m)
        dep, (x, y), ahead, _ = departure_and_site(route, 0.2, 0.5)
        popup = Radar(x_m=x, y_m=y, range_m=1500.0, height_agl_m=15.0, name="pop-up")
        planner = Planner(sc, margin_budget_s=None)
        rp = planner.replan(dep, radars=[popup], route_ahead=ahead)
        again = planner.replan(dep, radars=[popup], route_ahead=ahead)
        got.append((route, np.asarray(rp.plan.waypoints_xy_m),
                    np.asarray(again.plan.waypoints_xy_m)))
    (r0, p0, a0), (r1, p1, a1) = got
    assert np.array_equal(r0, r1)
    assert np.array_equal(p0, p1) and np.array_equal(a0, p0) and np.array_equal(a1, p1)
    # the re-plan is a new way (round the pop-up), not the briefed route's rest
    assert all(not np.array_equal(p0, r0[k:]) for k in range(len(r0)))


def test_a_warm_replan_on_a_two_level_field_is_the_one_pass_fields(
        crop_pair: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """The tiles planned as a long-range grid (thresholds lowered): the warm Planner's
    re-plan without a pop-up searches a window of the two-level field (refined there first,
    corridor_rho) and with one sums full-resolution fields; both give the one-pass field's
    waypoints."""
    from harness.popup import departure_and_site
    from stealthplan import pipeline
    from stealthplan import radar as radar_mod
    from stealthplan.radar import Radar
    from stealthplan.replan.session import Planner
    from stealthplan.scenario import load_scenario
    from stealthplan.search import levels as levels_mod

    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "LEVELS_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "COARSE_TARGET_CELLS", 400)
    sc = load_scenario(crop_pair[1])
    got = []
    for blocks in (True, False):
        if not blocks:
            monkeypatch.setattr(pipeline, "_rho_blocks", lambda terrain: False)
        route = np.asarray(pipeline.plan_mission(sc).waypoints_xy_m)
        dep, (x, y), ahead, _ = departure_and_site(route, 0.2, 0.5)
        popup = Radar(x_m=x, y_m=y, range_m=1500.0, height_agl_m=15.0, name="pop-up")
        planner = Planner(sc, margin_budget_s=None)
        levels = planner.world.risk.rho_levels
        plain = planner.replan(dep, route_ahead=ahead)
        rp = planner.replan(dep, radars=[popup], route_ahead=ahead)
        got.append((route, np.asarray(plain.plan.waypoints_xy_m),
                    np.asarray(rp.plan.waypoints_xy_m), levels))
    (r0, q0, p0, lv0), (r1, q1, p1, lv1) = got
    assert lv0 is not None and lv0.refined.any() and lv1 is None
    assert np.array_equal(r0, r1) and np.array_equal(q0, q1) and np.array_equal(p0, p1)
    assert not np.array_equal(q0, p0)  # the pop-up moved the re-plan
