"""Issue 6: every bad input gets one clear error line and the right exit code, nothing is
lost (--out untouched), degenerate-but-valid scenarios work, interrupts and SIGKILL leave no
partial output, and an oversized grid is refused before it is allocated.

The corpus lives in tests/data/bad/: ``scenario_*.toml`` start with ``# expect: CODE TEXT``
(TEXT must appear in the error line), ``terrain_*``, ``rcs_*`` and ``faults_*`` files are fed
to their readers (through a scenario and the CLI where the CLI reads them).
"""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from harness.events import EventedRun
from stealthplan.errors import InputError
from stealthplan.formats import plan as plan_format
from stealthplan.formats import read_mission
from stealthplan.formats import waypoints as wp_format
from stealthplan.vehicle.faults import load_script

BAD = Path(__file__).parent / "data" / "bad"
PREFIX = "stealthplan: error: "
RunCli = Callable[..., tuple[int, str, str]]

SMALL = """\
name = "small"
[terrain]
synthetic = "hills"
seed = 3
size = [30, 30]
cell_size_m = 50.0
origin = { lat = 36.5, lon = -84.4 }
[flight]
threshold_altitude_m = 2000.0
speed_mps = 20.0
max_bank_deg = 35.0
[start]
x_m = 200.0
y_m = 200.0
[goal]
x_m = 1300.0
y_m = 1300.0
"""


# ------------------------------------------------------------------------------ helpers

def snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (relative name -> bytes)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    """An existing --out directory holding a sentinel file (it must survive every failure)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "sentinel.txt").write_text("keep me")
    return out


def assert_one_error(code: int, err: str, *, want: int, culprit: str, out: Path | None,
                     before: dict[str, bytes] | None = None) -> str:
    """Exit ``want``, no traceback, exactly one ``stealthplan: error: ...`` line naming
    ``culprit``, and (if given) ``out`` exactly as it was; returns the line."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert code == want, line
    assert line.startswith(PREFIX), line
    assert culprit in line, (culprit, line)
    if out is not None:
        assert snapshot(out) == (before if before is not None else {"sentinel.txt": b"keep me"})
        assert not [p for p in out.parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    return line


def plan_cli(run_cli: RunCli, scenario: Path, out: Path, *extra: str) -> tuple[int, str]:
    code, _, err = run_cli("plan", scenario, "--out", out, "--no-plot", "-q", *extra)
    return code, err


# ------------------------------------------------------------------------------ scenario corpus

def _corpus_expectation(p: Path) -> tuple[int, str]:
    special = {"scenario_binary.toml": (2, "not UTF-8"), "scenario_empty.toml": (2, "terrain")}
    if p.name in special:
        return special[p.name]
    first = p.read_text().splitlines()[0]
    assert first.startswith("# expect: "), p
    code, _, text = first.removeprefix("# expect: ").partition(" ")
    return int(code), text


@pytest.mark.parametrize("path", sorted(BAD.glob("scenario_*.toml")), ids=lambda p: p.stem)
def test_scenario_corpus(path: Path, run_cli: RunCli, out_dir: Path) -> None:
    want, text = _corpus_expectation(path)
    code, err = plan_cli(run_cli, path, out_dir)
    line = assert_one_error(code, err, want=want, culprit=text, out=out_dir)
    if want == 2:
        assert path.name in line or any(s in line for s in (".asc", ".csv", ".tif"))


def test_scenario_is_a_directory(run_cli: RunCli, tmp_path: Path, out_dir: Path) -> None:
    d = tmp_path / "dir.toml"
    d.mkdir()
    code, err = plan_cli(run_cli, d, out_dir)
    assert_one_error(code, err, want=2, culprit="dir.toml", out=out_dir)


def test_scenario_missing_file(run_cli: RunCli, tmp_path: Path, out_dir: Path) -> None:
    code, err = plan_cli(run_cli, tmp_path / "nope.toml", out_dir)
    assert_one_error(code, err, want=2, culprit="nope.toml: no such file", out=out_dir)


def test_scenario_with_bom_is_read(run_cli: RunCli, write_scenario, tmp_path: Path) -> None:
    # Windows editors write a UTF-8 BOM; it is not a TOML error
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + SMALL.encode())
    code, _, err = run_cli("sweep", p, "--w", "0.5", "--format", "json")
    assert code == 0, err


@pytest.mark.parametrize(("old", "new", "key"), [
    ("speed_mps = 20.0", "speed_mps = 1" + "0" * 400, "flight.speed_mps"),
    ("x_m = 200.0", "x_m = 1e300", "start.x_m"),
    ("threshold_altitude_m = 2000.0", "threshold_altitude_m = 1e300",
     "flight.threshold_altitude_m"),
    ("cell_size_m = 50.0", "cell_size_m = 1e300", "terrain.cell_size_m"),
    ("seed = 3", "seed = 3\nrelief_m = 1e300", "terrain.relief_m"),
])
def test_huge_numbers_are_out_of_range(run_cli: RunCli, write_scenario, out_dir: Path,
                                       old: str, new: str, key: str) -> None:
    assert old in SMALL
    code, err = plan_cli(run_cli, write_scenario(SMALL.replace(old, new)), out_dir)
    line = assert_one_error(code, err, want=2, culprit=f"scenario.toml: {key}: ", out=out_dir)
    assert len(line) < 200  # no 300-digit numbers echoed back


@pytest.mark.parametrize("radar", [
    "detection_range_m = 1e300",
    "weight = 1e300\ndetection_range_m = 100.0",
    "height_agl_m = 1e300\ndetection_range_m = 100.0",
    "power_w = 1e300\ngain = 1e300\naperture_m2 = 1e300\ndwell_s = 1.0\n"
    "min_signal_j = 1e-300\nrcs_m2 = 1.0",
])
def test_huge_radar_numbers(run_cli: RunCli, write_scenario, out_dir: Path, radar: str) -> None:
    text = SMALL + f"[[radar]]\nx_m = 750.0\ny_m = 750.0\n{radar}\n"
    code, err = plan_cli(run_cli, write_scenario(text), out_dir)
    assert_one_error(code, err, want=2, culprit="scenario.toml: radar[0].", out=out_dir)


# ------------------------------------------------------------------------------ terrain files

def _terrain_scenario(tmp_path: Path, dem: Path, *, origin: bool = True) -> Path:
    text = SMALL.replace('synthetic = "hills"\nseed = 3\nsize = [30, 30]\ncell_size_m = 50.0\n',
                         f'file = "{dem}"\n')
    if not origin:
        text = text.replace("origin = { lat = 36.5, lon = -84.4 }\n", "")
    text = text.replace("x_m = 200.0\ny_m = 200.0", "x_m = 20.0\ny_m = 20.0")
    text = text.replace("x_m = 1300.0\ny_m = 1300.0", "x_m = 70.0\ny_m = 70.0")
    p = tmp_path / "terrain_case.toml"
    p.write_text(text)
    return p


ASC_CASES = {
    "terrain_nan_nrows.asc": "nrows", "terrain_inf_nrows.asc": "nrows",
    "terrain_frac_nrows.asc": "nrows", "terrain_huge_nrows.asc": "nrows",
    "terrain_nan_cellsize.asc": "cellsize", "terrain_negative_cellsize.asc": "cellsize",
    "terrain_huge_cellsize.asc": "extent", "terrain_short.asc": "expected 16 values",
    "terrain_all_nodata.asc": "NODATA", "terrain_1x1.asc": "2x2",
    "terrain_not_numbers.asc": "not all numbers", "terrain_no_header.asc": "ncols",
    "terrain_bad_header.asc": "line 1", "terrain_empty.asc": "ncols",
    "terrain_bad_prj.asc": "terrain_bad_prj.prj", "terrain_geographic_prj.asc": "metres",
    "terrain_nan_corner.asc": "xllcorner", "terrain_not_ascii.asc": "ESRI ASCII",
}


def test_asc_corpus_is_complete() -> None:
    assert {p.name for p in BAD.glob("terrain_*.asc")} == set(ASC_CASES)


@pytest.mark.parametrize(("name", "culprit"), sorted(ASC_CASES.items()))
def test_bad_asc(run_cli: RunCli, tmp_path: Path, out_dir: Path, name: str,
                 culprit: str) -> None:
    code, err = plan_cli(run_cli, _terrain_scenario(tmp_path, BAD / name), out_dir)
    assert_one_error(code, err, want=2, culprit=f"{name}: ", out=out_dir)
    assert culprit in err


def _npz(path: Path, **arrays: object) -> Path:
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


E5 = np.full((5, 5), 100.0)
NPZ_CASES: dict[str, tuple[dict[str, object], str]] = {
    "one_d": ({"elevation_m": np.arange(5.0), "cell_size_m": 30.0}, "elevation_m"),
    "one_by_one": ({"elevation_m": np.ones((1, 1)), "cell_size_m": 30.0}, "2x2"),
    "three_d": ({"elevation_m": np.ones((2, 3, 3)), "cell_size_m": 30.0}, "elevation_m"),
    "all_nan": ({"elevation_m": E5 * np.nan, "cell_size_m": 30.0}, "NODATA"),
    "all_nodata": ({"elevation_m": E5, "cell_size_m": 30.0, "nodata": 100.0}, "NODATA"),
    "nan_cell": ({"elevation_m": E5, "cell_size_m": np.nan}, "cell_size_m"),
    "no_cell": ({"elevation_m": E5}, "cell_size_m"),
    "cell_pair": ({"elevation_m": E5, "cell_size_m": np.array([1.0, 2.0])}, "cell_size_m"),
    "complex_cell": ({"elevation_m": E5, "cell_size_m": np.array(1 + 2j)}, "cell_size_m"),
    "huge_cell": ({"elevation_m": E5, "cell_size_m": 1e300}, "extent"),
    "nodata_pair": ({"elevation_m": E5, "cell_size_m": 30.0, "nodata": np.array([1.0, 2.0])},
                    "nodata"),
    "nodata_text": ({"elevation_m": E5, "cell_size_m": 30.0, "nodata": np.array("x")},
                    "nodata"),
    "complex_elev": ({"elevation_m": E5.astype(complex), "cell_size_m": 30.0}, "elevation_m"),
    "bool_elev": ({"elevation_m": E5 > 0, "cell_size_m": 30.0}, "elevation_m"),
    "text_elev": ({"elevation_m": np.array([["a", "b"], ["c", "d"]]), "cell_size_m": 30.0},
                  "elevation_m"),
    "no_elev": ({"dem": E5, "cell_size_m": 30.0}, "elevation_m"),
}


@pytest.mark.parametrize("case", sorted(NPZ_CASES))
def test_bad_npz(run_cli: RunCli, tmp_path: Path, out_dir: Path, case: str) -> None:
    arrays, culprit = NPZ_CASES[case]
    dem = _npz(tmp_path / f"{case}.npz", **arrays)
    code, err = plan_cli(run_cli, _terrain_scenario(tmp_path, dem), out_dir)
    assert_one_error(code, err, want=2, culprit=f"{case}.npz: ", out=out_dir)
    assert culprit in err


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04garbage", bytes(range(256)), "object",
                                     "truncated", "directory"])
def test_corrupt_npz(run_cli: RunCli, tmp_path: Path, out_dir: Path,
                     content: bytes | str) -> None:
    dem = tmp_path / "dem.npz"
    if content == "object":
        np.savez(dem, elevation_m=np.array([[None, 1], [2, 3]], dtype=object), cell_size_m=1.0)
    elif content == "truncated":
        _npz(dem, elevation_m=E5, cell_size_m=30.0)
        dem.write_bytes(dem.read_bytes()[:200])
    elif content == "directory":
        dem.mkdir()
    else:
        assert isinstance(content, bytes)
        dem.write_bytes(content)
    code, err = plan_cli(run_cli, _terrain_scenario(tmp_path, dem), out_dir)
    if content == "directory":  # the scenario reader already refuses it
        assert_one_error(code, err, want=2, culprit="terrain.file", out=out_dir)
    else:
        assert_one_error(code, err, want=2, culprit="dem.npz: ", out=out_dir)


def test_npz_bomb_refused_before_decompressing(tmp_path: Path) -> None:
    """A small compressed .npz holding a huge array is refused from its header alone."""
    import tracemalloc

    from stealthplan.errors import ResourceError
    from stealthplan.terrain import load_terrain_file

    dem = tmp_path / "bomb.npz"
    np.savez_compressed(dem, elevation_m=np.zeros((4000, 4000), dtype=np.float64),
                        cell_size_m=1.0)
    assert dem.stat().st_size < 1_000_000  # 128 MB of zeros in well under 1 MB
    tracemalloc.start()
    try:
        with pytest.raises(ResourceError) as info:
            load_terrain_file(dem, origin=(36.5, -84.4), max_cells=10_000)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "4000 x 4000" in str(info.value)
    assert peak < 20 * 2**20, peak


def _tif(path: Path, arr: np.ndarray, crs: str | None, transform: object = None,
         nodata: float | None = None) -> Path:
    import rasterio
    from rasterio.transform import from_origin

    with rasterio.open(path, "w", driver="GTiff", width=arr.shape[1], height=arr.shape[0],
                       count=1, dtype=arr.dtype, crs=crs, nodata=nodata,
                       transform=transform or from_origin(500000, 4000000, 30, 30)) as ds:
        ds.write(arr, 1)
    return path


Z = np.full((6, 6), 100.0, dtype=np.float32)


def _tif_case(case: str, path: Path) -> tuple[Path, str]:
    from rasterio.transform import from_origin

    if case == "no_crs":
        return _tif(path, Z, None), "no CRS"
    if case == "one_by_one":
        return _tif(path, Z[:1, :1], "EPSG:32617"), "2x2"
    if case == "all_nodata":
        return _tif(path, Z, "EPSG:32617", nodata=100.0), "NODATA"
    if case == "engineering_crs":
        return _tif(path, Z, 'LOCAL_CS["arbitrary",UNIT["metre",1]]'), "WGS84"
    if case == "moon_crs":
        moon = ('GEOGCS["Moon",DATUM["Moon",SPHEROID["Moon",1737400,0]],PRIMEM["Greenwich",0],'
                'UNIT["degree",0.0174532925199433]]')
        return _tif(path, Z, moon, from_origin(10, 10, 0.01, 0.01)), "WGS84"
    if case == "whole_world":
        return _tif(path, Z, "EPSG:4326", from_origin(-180, 90, 60, 30)), "crop"
    if case == "beyond_the_pole":
        return _tif(path, Z, "EPSG:4326", from_origin(170, 100, 10, 40)), "crop"
    if case == "complex_band":
        return _tif(path, Z.astype(np.complex64), "EPSG:32617"), "real numbers"
    good = _tif(path, Z, "EPSG:32617").read_bytes()
    if case == "truncated":
        path.write_bytes(good[: len(good) - 50])
        return path, "band 1"
    if case == "header_only":
        path.write_bytes(good[:8])
        return path, "raster"
    if case == "garbage":
        path.write_bytes(bytes(range(256)) * 4)
        return path, "raster"
    assert case == "empty"
    path.write_bytes(b"")
    return path, "raster"


TIF_CASES = ["no_crs", "one_by_one", "all_nodata", "engineering_crs", "moon_crs",
             "whole_world", "beyond_the_pole", "complex_band", "truncated", "header_only",
             "garbage", "empty"]


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")
@pytest.mark.parametrize("case", TIF_CASES)
def test_bad_geotiff(run_cli: RunCli, tmp_path: Path, out_dir: Path, case: str) -> None:
    dem, culprit = _tif_case(case, tmp_path / f"{case}.tif")
    code, err = plan_cli(run_cli, _terrain_scenario(tmp_path, dem), out_dir)
    assert_one_error(code, err, want=2, culprit=f"{case}.tif: ", out=out_dir)
    assert culprit in err


# ------------------------------------------------------------------------------ rcs tables

RCS_CASES = {
    "rcs_bad_header.csv": "line 1", "rcs_one_row.csv": "two data rows",
    "rcs_nan.csv": "line 3", "rcs_negative.csv": "line 3", "rcs_huge.csv": "line 3",
    "rcs_not_number.csv": "line 3", "rcs_extra_column.csv": "line 3",
    "rcs_duplicate.csv": "line 3", "rcs_incomplete_grid.csv": "incomplete",
    "rcs_bank_out_of_range.csv": "line 3", "rcs_aspect_out_of_range.csv": "line 3",
    "rcs_empty.csv": "no header", "rcs_binary.csv": "UTF-8",
}


def test_rcs_corpus_is_complete() -> None:
    assert {p.name for p in BAD.glob("rcs_*.csv")} == set(RCS_CASES)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(("name", "culprit"), sorted(RCS_CASES.items()))
def test_bad_rcs_table(run_cli: RunCli, write_scenario, out_dir: Path, name: str,
                       culprit: str) -> None:
    text = SMALL + f'[aircraft]\nrcs_table = "{BAD / name}"\n'
    code, err = plan_cli(run_cli, write_scenario(text), out_dir)
    assert_one_error(code, err, want=2, culprit=f"{name}: ", out=out_dir)
    assert culprit in err


def test_rcs_table_with_bom(tmp_path: Path) -> None:
    from stealthplan.rcs import read_rcs_csv

    p = tmp_path / "excel.csv"
    p.write_bytes(b"\xef\xbb\xbfaspect_deg,rcs_m2\r\n0,1\r\n180,3\r\n")
    t = read_rcs_csv(p)
    assert t.sigma(90.0) == pytest.approx(2.0)


# ------------------------------------------------------------------------------ fault scripts

FAULT_CASES = {
    "faults_drop_over_1.toml": "link.drop", "faults_drop_nan.toml": "link.drop",
    "faults_unknown_link_key.toml": "link.dorp", "faults_unknown_nack.toml": "vehicle.nack_code",
    "faults_negative_max_items.toml": "vehicle.max_items",
    "faults_reboot_inf.toml": "vehicle.reboot_s", "faults_storage.toml": "vehicle.storage",
    "faults_link_not_table.toml": "link", "faults_broken_toml.toml": "TOML",
    "faults_unknown_key.toml": "colour", "faults_silent_string.toml": "vehicle.silent",
}


def test_fault_corpus_is_complete() -> None:
    assert {p.name for p in BAD.glob("faults_*.toml")} == set(FAULT_CASES)


@pytest.mark.parametrize(("name", "culprit"), sorted(FAULT_CASES.items()))
def test_bad_fault_script(name: str, culprit: str) -> None:
    with pytest.raises(InputError) as info:
        load_script(BAD / name)
    assert info.value.file == str(BAD / name)
    assert culprit in str(info.value) and "\n" not in str(info.value).strip()


def test_fault_script_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        load_script(tmp_path)
    assert info.value.file == str(tmp_path)


# ------------------------------------------------------------------------------ mission files

def test_mission_files_that_are_directories_or_unknown(tmp_path: Path) -> None:
    for name in ("d.plan", "d.waypoints"):
        (tmp_path / name).mkdir()
        with pytest.raises(InputError) as info:
            read_mission(tmp_path / name)
        assert info.value.file == str(tmp_path / name)
    (tmp_path / "m.kml").write_text("<kml/>")
    with pytest.raises(InputError, match="unknown mission file type"):
        read_mission(tmp_path / "m.kml")


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000,
                                  '{"fileType": "Plan", "version": 1' + "0" * 5000 + "}",
                                  '{"fileType": "Plan", "version": 1e400}'])
def test_plan_json_pathologies(tmp_path: Path, text: str) -> None:
    p = tmp_path / "x.plan"
    p.write_text(text)
    with pytest.raises(InputError) as info:
        plan_format.read(p)
    assert info.value.file == str(p)


# ------------------------------------------------------------------------------ valid degenerate

# Flying 10 m above the ground with the antenna 10 m above its (cell-centre) site: at that
# node the UAV and the antenna coincide, R -> 0.
LOW = """threshold_altitude_m = 2000.0
altitude_frame = "terrain"
terrain_agl_m = 10.0"""
RADAR_ON_NODE = """
[[radar]]
name = "on-node"
x_m = 775.0
y_m = 775.0
height_agl_m = 10.0
detection_range_m = 150.0
masking = {masking}
"""


def _check_outputs(out: Path) -> dict:  # type: ignore[type-arg]
    """Every file of SPEC section 4 is there and parses back; returns report.json."""
    report = json.loads((out / "report.json").read_text())
    assert report["scenario"] and report["search"]["explored_nodes"] >= 1
    mission = read_mission(out / "mission.plan")
    assert mission.items
    ap = mission.autopilot
    wps = wp_format.read(out / "mission.waypoints", autopilot=ap)
    assert len(wps.items) == len(mission.items) == report["mission"]["items"]
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out / "mission.waypoints"))
    assert n == len(mission.items) + (1 if ap == "px4" else 0)
    gj = json.loads((out / "path.geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    return report  # type: ignore[no-any-return]


def _replace(text: str, *pairs: tuple[str, str]) -> str:
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new)
    return text


START = "x_m = 200.0\ny_m = 200.0"
GOAL = "x_m = 1300.0\ny_m = 1300.0"
DEGENERATE: dict[str, str] = {
    "no_radars_all_flyable": SMALL,
    "nearby_across_cell_edge": _replace(SMALL, (GOAL, "x_m = 210.0\ny_m = 215.0")),
    "adjacent_cells": _replace(SMALL, (GOAL, "x_m = 250.0\ny_m = 200.0")),
    "two_cell_diagonal": _replace(SMALL, (GOAL, "x_m = 260.0\ny_m = 260.0")),
    "radar_on_node_masked": SMALL.replace("threshold_altitude_m = 2000.0", LOW)
    + RADAR_ON_NODE.format(masking="true"),
    "radar_on_node_unmasked": SMALL.replace("threshold_altitude_m = 2000.0", LOW)
    + RADAR_ON_NODE.format(masking="false"),
    "tiny_cells": _replace(SMALL, ("cell_size_m = 50.0", "cell_size_m = 1.0"),
                           (START, "x_m = 3.0\ny_m = 3.0"), (GOAL, "x_m = 26.0\ny_m = 27.0")),
    "huge_cells": _replace(SMALL, ("cell_size_m = 50.0", "cell_size_m = 2000.0"),
                           (START, "x_m = 3000.0\ny_m = 3000.0"),
                           (GOAL, "x_m = 50000.0\ny_m = 52000.0")),
    "antimeridian": _replace(SMALL, ("lon = -84.4", "lon = 179.99")),
    "high_latitude": _replace(SMALL, ("lat = 36.5", "lat = 78.0")),
    "relative_frame": _replace(SMALL, ("max_bank_deg = 35.0",
                                       'max_bank_deg = 35.0\naltitude_frame = "relative"')),
    "terrain_frame": _replace(SMALL, ("max_bank_deg = 35.0", 'max_bank_deg = 35.0\n'
                                      'altitude_frame = "terrain"\nterrain_agl_m = 80.0')),
    "px4_fence_land": SMALL.replace("threshold_altitude_m = 2000.0",
                                    'threshold_altitude_m = 800.0\naltitude_frame = "relative"')
    + RADAR_ON_NODE.format(masking="false").replace("150.0", "600.0")
    + '[mission]\nautopilot = "px4"\nfence = true\nend = "land"\n',
    "fence_loiter": SMALL.replace("threshold_altitude_m = 2000.0", LOW)
    + RADAR_ON_NODE.format(masking="true")
    + '[mission]\nfence = true\nend = "loiter"\n',
    "end_none": SMALL + '[mission]\nend = "none"\n',
}


@pytest.mark.parametrize("case", sorted(DEGENERATE))
def test_degenerate_but_valid(run_cli: RunCli, write_scenario, tmp_path: Path,
                              case: str) -> None:
    out = tmp_path / "out"
    code, _, err = run_cli("plan", write_scenario(DEGENERATE[case]), "--out", out, "-q",
                           "--no-plot")
    assert code == 0, err
    report = _check_outputs(out)
    if case.startswith("radar_on_node"):
        assert report["search"]["high_risk_cells"] >= 1
        assert report["trajectory"]["intrudes_high_risk"] is False
        assert all(v is None or np.isfinite(v) for v in report["trajectory"].values()
                   if isinstance(v, float))
    if case == "antimeridian":
        mission = read_mission(out / "mission.plan")
        lons = [it.lon_e7 / 1e7 for it in mission.items if it.command == 16]
        assert lons and all(-180.0 <= x <= 180.0 for x in lons)
        assert any(x > 179.9 for x in lons) or any(x < -179.9 for x in lons)
    if case in ("px4_fence_land", "fence_loiter"):
        assert report["mission"]["fence_items"] >= 3
        assert (out / "mission.fence.waypoints").is_file()
        mission = read_mission(out / "mission.plan")
        assert mission.fence
    if case == "px4_fence_land":
        assert read_mission(out / "mission.plan").autopilot == "px4"
        assert read_mission(out / "mission.plan").items[-1].command == 21  # NAV_LAND
    if case == "fence_loiter":
        assert read_mission(out / "mission.plan").items[-1].command == 17  # LOITER_UNLIM


def test_degenerate_with_plot_and_fields(run_cli: RunCli, write_scenario,
                                         tmp_path: Path) -> None:
    out = tmp_path / "out"
    sc = write_scenario(DEGENERATE["nearby_across_cell_edge"])
    code, _, err = run_cli("plan", sc, "--out", out, "-q", "--save-fields", "--kml")
    assert code == 0, err
    _check_outputs(out)
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(out / "fields.npz") as f:
        assert f["elevation_m"].shape == (30, 30)


# ------------------------------------------------------------------------------ signals

def _run(sc: Path, out: Path) -> EventedRun:
    return EventedRun("plan", sc, "--out", out)


@pytest.mark.slow
def test_sigterm_mid_plan_leaves_output_as_it_was(tmp_path: Path) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text(SMALL)
    out = tmp_path / "out"
    out.mkdir()
    (out / "sentinel.txt").write_text("keep me")
    run = _run(sc, out)
    run.run_to("stage trajectory")
    run.signal(signal.SIGTERM)
    run.resume()
    code, err = run.finish()
    assert code == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == PREFIX + "interrupted; nothing was written"
    assert snapshot(out) == {"sentinel.txt": b"keep me"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["stage search", "file report.json"])
def test_sigkill_never_leaves_a_partial_out_dir(tmp_path: Path, moment: str) -> None:
    """SIGKILL cannot be caught: a temp dir may remain, but --out is absent."""
    sc = tmp_path / "s.toml"
    sc.write_text(SMALL)
    fresh = tmp_path / "fresh"
    run = _run(sc, fresh)
    run.run_to(moment)
    run.proc.kill()
    code, _ = run.finish()
    assert code == -signal.SIGKILL
    assert not fresh.exists()
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "s.toml"]
    assert all(n.startswith(".fresh.tmp-") for n in leftovers), leftovers
    # killed while writing: the dead run's temp dir is there, with what it had written
    assert bool(leftovers) == moment.startswith("file"), leftovers
    # the next run into the same --out sweeps the dead run's temp dir (its pid is gone)
    from stealthplan.outputs import atomic_dir

    with atomic_dir(fresh) as tmp:
        (tmp / "x").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh", "s.toml"]


WRITE_MOMENTS = ["stage writing files", "file mission.waypoints", "file mission.plan",
                 "file path.geojson", "file report.json", "file plot.png", "committed"]


@pytest.mark.slow
def test_sigkill_while_writing_keeps_old_output(tmp_path: Path) -> None:
    """Kill a plan at each moment of the writing stage: before the new directory is in place
    the old --out is intact; from then on it is the new one, complete."""
    sc = tmp_path / "s.toml"
    sc.write_text(SMALL)
    out = tmp_path / "out"
    for moment in WRITE_MOMENTS:
        out.mkdir(exist_ok=True)
        (out / "sentinel.txt").write_text("keep me")
        run = _run(sc, out)
        run.run_to(moment)
        run.proc.kill()
        code, _ = run.finish()
        assert code == -signal.SIGKILL, moment
        names = {p.name for p in out.iterdir()}
        if moment != "committed":
            assert snapshot(out) == {"sentinel.txt": b"keep me"}, moment
        else:
            assert {"mission.waypoints", "mission.plan", "path.geojson", "report.json",
                    "plot.png"} <= names and "sentinel.txt" not in names, names
            json.loads((out / "report.json").read_text())
    # killed after the rename, before the old output was deleted: the next run sweeps it
    from stealthplan.outputs import atomic_dir

    with atomic_dir(out):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]


# ------------------------------------------------------------------------------ memory limit

def test_max_memory_refuses_before_allocating(run_cli: RunCli, write_scenario,
                                              out_dir: Path) -> None:
    import tracemalloc

    text = _replace(SMALL, ("size = [30, 30]", "size = [2000, 2000]"))
    sc = write_scenario(text)
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        code, err = plan_cli(run_cli, sc, out_dir, "--max-memory", "1M")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    line = assert_one_error(code, err, want=2, culprit="terrain.size", out=out_dir)
    assert "2000 x 2000" in line and "4,000,000 cells" in line
    assert "cell_size_m" in line  # how to coarsen
    # one float64 grid of 2000 x 2000 is 32 MB; the refusal allocated far less
    assert peak - base < 16 * 2**20, peak - base


def test_max_memory_refuses_large_dem_file(run_cli: RunCli, tmp_path: Path,
                                           out_dir: Path) -> None:
    import tracemalloc

    from rasterio.transform import from_origin

    dem = _tif(tmp_path / "dem.tif", np.zeros((2000, 2000), dtype=np.float32), "EPSG:32617",
               from_origin(500000, 4000000, 30, 30))
    sc = _terrain_scenario(tmp_path, dem)
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        code, err = plan_cli(run_cli, sc, out_dir, "--max-memory", "1M")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    line = assert_one_error(code, err, want=2, culprit="dem.tif: ", out=out_dir)
    assert "2000 x 2000" in line and "coarsen" in line
    assert peak - base < 16 * 2**20, peak - base


def test_bad_max_memory_argument(run_cli: RunCli, write_scenario, out_dir: Path) -> None:
    code, _, err = run_cli("plan", write_scenario(SMALL), "--out", out_dir, "--max-memory",
                           "lots")
    assert code == 2 and "Traceback" not in err and "--max-memory" in err
    assert snapshot(out_dir) == {"sentinel.txt": b"keep me"}


def test_error_helper_rejects_two_lines() -> None:
    """The helper itself counts lines (so the tests above could fail)."""
    with pytest.raises(AssertionError):
        assert_one_error(2, PREFIX + "a\n" + PREFIX + "b\n", want=2, culprit="a", out=None)


# ------------------------------------------------------------------------------ fixed bugs

@pytest.mark.parametrize(("old", "new", "want"), [
    # a near-zero turn radius once asked for ~1e8 check samples (OOM kill)
    ("speed_mps = 20.0\nmax_bank_deg = 35.0", "speed_mps = 1.0\nmax_bank_deg = 89.0", 0),
    # a turn radius of 75 km once allocated a 5 GiB clearance window
    ("speed_mps = 20.0\nmax_bank_deg = 35.0", "speed_mps = 400.0\nmax_bank_deg = 1.0", 0),
])
def test_extreme_turn_radii(run_cli: RunCli, write_scenario, tmp_path: Path, old: str,
                            new: str, want: int) -> None:
    out = tmp_path / "out"
    code, err = plan_cli(run_cli, write_scenario(SMALL.replace(old, new)), out, "--no-plot")
    assert code == want, err
    report = json.loads((out / "report.json").read_text())
    assert report["trajectory"]["intrudes_high_risk"] is False


def test_start_and_goal_in_one_cell(run_cli: RunCli, write_scenario, tmp_path: Path) -> None:
    text = SMALL.replace("x_m = 200.0\ny_m = 200.0", "x_m = 210.0\ny_m = 210.0").replace(
        "x_m = 1300.0\ny_m = 1300.0", "x_m = 235.0\ny_m = 240.0")
    out = tmp_path / "out"
    code, err = plan_cli(run_cli, write_scenario(text), out, "--no-plot")
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["trajectory"]["length_m"] == pytest.approx(np.hypot(25.0, 30.0), rel=0.02)


@pytest.mark.parametrize(("tol", "spacing"), [(0.5, 0.5), (1.0, 1.0), (0.01, 5.0)])
def test_tiny_tolerance_and_spacing(run_cli: RunCli, write_scenario, tmp_path: Path,
                                    tol: float, spacing: float) -> None:
    text = SMALL + f"[mission]\ntolerance_m = {tol}\nmax_spacing_m = {spacing}\n"
    out = tmp_path / "out"
    code, err = plan_cli(run_cli, write_scenario(text), out, "--no-plot")
    assert code == 0, err
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out / "mission.waypoints"))
    report = json.loads((out / "report.json").read_text())
    assert n == report["mission"]["items"]
    assert report["mission"]["max_leg_m"] <= spacing + 1e-6


@pytest.mark.parametrize(("content", "culprit"), [
    (b"\xff\xfe\x00garbage", "not UTF-8"),
    (b"[link]\ndrop = 1" + b"0" * 400 + b"\n", "link.drop"),
    (b"[vehicle]\nnack_mission_type = [1]\n", "vehicle.nack_mission_type"),
])
def test_fault_script_pathologies(tmp_path: Path, content: bytes, culprit: str) -> None:
    p = tmp_path / "f.toml"
    p.write_bytes(content)
    with pytest.raises(InputError) as info:
        load_script(p)
    assert culprit in str(info.value) and str(p) in str(info.value)
