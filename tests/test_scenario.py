"""SPEC section 2: every validation rule exits 2 with one line naming the file and the key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from conftest import BASE_SCENARIO
from stealthplan.errors import ScenarioError
from stealthplan.scenario import load_scenario


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


RADAR = """
[[radar]]
x_m = 1500.0
y_m = 1500.0
height_agl_m = 15.0
detection_range_m = 400.0
"""

# (description, transform of the base scenario, key the message must name)
CASES: list[tuple[str, str, str, str]] = [
    ("unknown top-level key", "name = \"t\"", "name = \"t\"\nnmae = 1", "nmae"),
    ("unknown flight key", "speed_mps = 20.0", "speed_mps = 20.0\nspeeed = 3", "flight.speeed"),
    ("negative speed", "speed_mps = 20.0", "speed_mps = -3", "flight.speed_mps"),
    ("zero speed", "speed_mps = 20.0", "speed_mps = 0", "flight.speed_mps"),
    ("string speed", "speed_mps = 20.0", "speed_mps = \"fast\"", "flight.speed_mps"),
    ("bool speed", "speed_mps = 20.0", "speed_mps = true", "flight.speed_mps"),
    ("nan speed", "speed_mps = 20.0", "speed_mps = nan", "flight.speed_mps"),
    ("inf threshold", "threshold_altitude_m = 560.0", "threshold_altitude_m = inf",
     "flight.threshold_altitude_m"),
    ("missing threshold", "threshold_altitude_m = 560.0\n", "", "flight.threshold_altitude_m"),
    ("bank 90", "max_bank_deg = 35.0", "max_bank_deg = 90.0", "flight.max_bank_deg"),
    ("bank 0", "max_bank_deg = 35.0", "max_bank_deg = 0.0", "flight.max_bank_deg"),
    ("negative clearance", "clearance_m = 20.0", "clearance_m = -1.0", "flight.clearance_m"),
    ("bad frame", "clearance_m = 20.0", "clearance_m = 20.0\naltitude_frame = \"agl\"",
     "flight.altitude_frame"),
    ("terrain frame without agl", "clearance_m = 20.0",
     "clearance_m = 20.0\naltitude_frame = \"terrain\"", "flight.terrain_agl_m"),
    ("agl without terrain frame", "clearance_m = 20.0",
     "clearance_m = 20.0\nterrain_agl_m = 50.0", "flight.terrain_agl_m"),
    ("both file and synthetic", "synthetic = \"hills\"",
     "synthetic = \"hills\"\nfile = \"x.tif\"", "terrain.file"),
    ("unknown synthetic", "synthetic = \"hills\"", "synthetic = \"mountains\"",
     "terrain.synthetic"),
    ("missing terrain file", "synthetic = \"hills\"\nseed = 3\nsize = [60, 60]",
     "file = \"nope.tif\"", "terrain.file"),
    ("bad size", "size = [60, 60]", "size = [60]", "terrain.size"),
    ("tiny size", "size = [60, 60]", "size = [1, 60]", "terrain.size"),
    ("negative seed", "seed = 3", "seed = -3", "terrain.seed"),
    ("zero cell size", "cell_size_m = 50.0", "cell_size_m = 0.0", "terrain.cell_size_m"),
    ("origin lat out of range", "lat = 36.5, lon = -84.4", "lat = 96.5, lon = -84.4",
     "terrain.origin.lat"),
    ("origin unknown key", "lat = 36.5, lon = -84.4", "lat = 36.5, lon = -84.4, alt = 3",
     "terrain.origin.alt"),
    ("start both forms", "x_m = 300.0\ny_m = 300.0", "x_m = 300.0\ny_m = 300.0\nlat = 36.5",
     "start.lat"),
    ("start missing y", "x_m = 300.0\ny_m = 300.0", "x_m = 300.0", "start.y_m"),
    ("start lat out of range", "x_m = 300.0\ny_m = 300.0", "lat = -91.0\nlon = 0.0",
     "start.lat"),
    ("missing goal", "[goal]\nx_m = 2700.0\ny_m = 2700.0\n", "", "goal"),
    ("w above 1", "y_m = 2700.0\n", "y_m = 2700.0\n[search]\nw = 1.5\n", "search.w"),
    ("negative risk weight", "y_m = 2700.0\n", "y_m = 2700.0\n[search]\nrisk_weight = -1\n",
     "search.risk_weight"),
    ("zero high risk ratio", "y_m = 2700.0\n",
     "y_m = 2700.0\n[search]\nhigh_risk_ratio = 0\n", "search.high_risk_ratio"),
    ("unknown search key", "y_m = 2700.0\n", "y_m = 2700.0\n[search]\nbeta = 1\n",
     "search.beta"),
    ("zero tolerance", "y_m = 2700.0\n", "y_m = 2700.0\n[mission]\ntolerance_m = 0\n",
     "mission.tolerance_m"),
    ("spacing below tolerance", "y_m = 2700.0\n",
     "y_m = 2700.0\n[mission]\ntolerance_m = 10\nmax_spacing_m = 5\n", "mission.max_spacing_m"),
    ("bad end", "y_m = 2700.0\n", "y_m = 2700.0\n[mission]\nend = \"crash\"\n", "mission.end"),
    ("bad autopilot", "y_m = 2700.0\n", "y_m = 2700.0\n[mission]\nautopilot = \"inav\"\n",
     "mission.autopilot"),
    ("radar without range", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\n", "radar[0].detection_range_m"),
    ("radar negative range", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_range_m = -5\n",
     "radar[0].detection_range_m"),
    ("radar partial eq7", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\npower_w = 1000.0\n", "radar[0].gain"),
    ("radar both range and eq7", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_range_m = 5\npower_w = 1.0\n",
     "radar[0].power_w"),
    ("radar masking not bool", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_range_m = 5\nmasking = 1\n",
     "radar[0].masking"),
    ("radar unknown key", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_range_m = 5\nrange = 1\n",
     "radar[0].range"),
    ("radar negative height", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_range_m = 5\n"
     "height_agl_m = -2\n", "radar[0].height_agl_m"),
    ("radar not array", "y_m = 2700.0\n", "y_m = 2700.0\n[radar]\nx_m = 1.0\n", "radar"),
    ("lat/lon without origin", "origin = { lat = 36.5, lon = -84.4 }\n", "",
     "terrain.origin"),
    ("aircraft bad rcs", "y_m = 2700.0\n", "y_m = 2700.0\n[aircraft]\nrcs_m2 = 0\n",
     "aircraft.rcs_m2"),
    ("aircraft missing table", "y_m = 2700.0\n",
     "y_m = 2700.0\n[aircraft]\nrcs_table = \"none.csv\"\n", "aircraft.rcs_table"),
    ("wind as fast as the aircraft", "speed_mps = 20.0\n", "speed_mps = 20.0\nwind_mps = 20.0\n",
     "flight.wind_mps"),
    ("wind plus gust too fast", "speed_mps = 20.0\n",
     "speed_mps = 20.0\nwind_mps = 12.0\ngust_mps = 9.0\n", "flight.gust_mps"),
    ("negative wind", "speed_mps = 20.0\n", "speed_mps = 20.0\nwind_mps = -1.0\n",
     "flight.wind_mps"),
    ("wind direction out of range", "speed_mps = 20.0\n",
     "speed_mps = 20.0\nwind_mps = 5.0\nwind_from_deg = 400.0\n", "flight.wind_from_deg"),
]


def _origin_case(text: str) -> str:
    # lat/lon without origin needs a geographic position to trigger the rule
    return text.replace("[start]\nx_m = 300.0\ny_m = 300.0", "[start]\nlat = 36.5\nlon = -84.4")


@pytest.mark.parametrize(("desc", "old", "new", "key"), CASES, ids=[c[0] for c in CASES])
def test_rule_names_file_and_key(desc: str, old: str, new: str, key: str, write_scenario,
                                 run_cli, tmp_path: Path) -> None:
    text = _replace(BASE_SCENARIO, old, new)
    if desc == "lat/lon without origin":
        text = _origin_case(text)
    path = write_scenario(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert info.value.file == str(path)
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("plan", path, "--out", out)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"stealthplan: error: {path}: {key}: "), lines[0]
    assert "Traceback" not in stderr
    assert not out.exists()
    assert not any(p.name.startswith(".out.tmp") for p in tmp_path.iterdir())


def test_spec_example_message(write_scenario) -> None:
    path = write_scenario(_replace(BASE_SCENARIO, "speed_mps = 20.0", "speed_mps = -3"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: flight.speed_mps: must be > 0, got -3"


def test_invalid_toml_and_missing_file(write_scenario, tmp_path: Path, run_cli) -> None:
    path = write_scenario("name = \n")
    code, _, err = run_cli("plan", path, "--out", tmp_path / "o")
    assert code == 2 and re.match(rf"stealthplan: error: {re.escape(str(path))}: invalid TOML",
                                  err)
    code, _, err = run_cli("plan", tmp_path / "missing.toml", "--out", tmp_path / "o")
    assert code == 2 and "no such file" in err


def test_valid_scenario_parses(write_scenario) -> None:
    sc = load_scenario(write_scenario(BASE_SCENARIO + RADAR))
    assert sc.flight.speed_mps == 20.0
    assert sc.terrain.size == (60, 60)
    assert sc.radars[0].detection_range_m == 400.0
    assert sc.radars[0].name == "radar 1"
    assert sc.search.w == 0.2 and sc.mission.end == "rtl"


def test_eq7_parameters_give_range(write_scenario) -> None:
    import math

    text = BASE_SCENARIO + ("[[radar]]\nx_m = 1.0\ny_m = 1.0\npower_w = 1000.0\ngain = 1000.0\n"
                            "aperture_m2 = 1.0\ndwell_s = 0.01\nmin_signal_j = 1e-18\n"
                            "rcs_m2 = 1.0\n")
    sc = load_scenario(write_scenario(text))
    expect = (1000.0 * 1000.0 * 1.0 * 1.0 * 0.01 / ((4 * math.pi) ** 2 * 1e-18)) ** 0.25
    assert sc.radars[0].detection_range_m == pytest.approx(expect, rel=1e-12)


# issue 29: an unknown key is named before a missing one, with the nearest valid key, and the
# message points at the reference page that documents the table
MISSPELT: list[tuple[str, str, str, str]] = [
    ("radar range misspelt", "y_m = 2700.0\n",
     "y_m = 2700.0\n[[radar]]\nx_m = 1.0\ny_m = 1.0\ndetection_rnage_m = 500\n",
     "radar[0].detection_rnage_m", "detection_range_m"),
    ("start table misspelt", "[start]", "[strat]", "strat", "[start]"),
    ("threshold misspelt", "threshold_altitude_m = 560.0", "threshold_altitud_m = 560.0",
     "flight.threshold_altitud_m", "threshold_altitude_m"),
    ("threshold without unit", "threshold_altitude_m = 560.0", "threshold_altitude = 560.0",
     "flight.threshold_altitude", "threshold_altitude_m"),
    ("position misspelt", "[goal]\nx_m = 2700.0", "[goal]\nxm = 2700.0", "goal.xm", "x_m"),
    ("terrain file misspelt", "synthetic = \"hills\"", "synthtic = \"hills\"",
     "terrain.synthtic", "synthetic"),
    ("optional key misspelt", "speed_mps = 20.0", "speed_mps = 20.0\nmax_bank = 30.0",
     "flight.max_bank", "max_bank_deg"),
    ("search key misspelt", "y_m = 2700.0\n", "y_m = 2700.0\n[search]\nrisk_wieght = 3\n",
     "search.risk_wieght", "risk_weight"),
    ("mission key misspelt", "y_m = 2700.0\n", "y_m = 2700.0\n[mission]\ntolerence_m = 3\n",
     "mission.tolerence_m", "tolerance_m"),
]


@pytest.mark.parametrize(("desc", "old", "new", "key", "guess"), MISSPELT,
                         ids=[c[0] for c in MISSPELT])
def test_misspelt_key_is_unknown_with_a_suggestion(desc: str, old: str, new: str, key: str,
                                                   guess: str, write_scenario) -> None:
    path = write_scenario(_replace(BASE_SCENARIO, old, new))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert "unknown" in info.value.detail and "missing" not in info.value.detail
    assert f"did you mean {guess}?" in info.value.detail


def test_docs_named_by_errors_exist(write_scenario) -> None:
    """Every reference page and anchor an error names is in the repository."""
    root = Path(__file__).resolve().parents[1]
    texts = [_replace(BASE_SCENARIO, old, new) for _, old, new, _, _ in MISSPELT]
    texts.append(_replace(BASE_SCENARIO, "[goal]\nx_m = 2700.0\ny_m = 2700.0\n", ""))
    texts.append(_replace(BASE_SCENARIO, "x_m = 300.0\ny_m = 300.0", "z = 1"))
    seen = set()
    for text in texts:
        with pytest.raises(ScenarioError) as info:
            load_scenario(write_scenario(text))
        for page, anchor in re.findall(r"(docs/[\w/]+\.md)#([\w-]+)", str(info.value)):
            doc = (root / page).read_text()
            headings = {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
                        for h in re.findall(r"^#+ (.+)$", doc, flags=re.M)}
            assert anchor in headings, (page, anchor, str(info.value))
            seen.add(anchor)
    assert {"radar", "flight", "top-level", "goal"} <= seen


def test_threats_file_misspelt_key(tmp_path: Path) -> None:
    from stealthplan.scenario import load_radar_file

    p = tmp_path / "popup.toml"
    p.write_text("[[radar]]\nlat = 36.5\nlon = -84.4\ndetection_rang_m = 3000\n")
    with pytest.raises(ScenarioError) as info:
        load_radar_file(p)
    assert info.value.key == "radar[0].detection_rang_m"
    assert "did you mean detection_range_m?" in info.value.detail


def test_npz_without_elevation_points_at_the_format(tmp_path: Path) -> None:
    """matplotlib's own DEM npz names its array 'elevation': the error says what is expected
    and where it is documented (an anchor that exists)."""
    import numpy as np

    from stealthplan.errors import TerrainError
    from stealthplan.terrain.io import load_terrain_file

    p = tmp_path / "dem.npz"
    np.savez(p, elevation=np.ones((10, 10)), dx=np.float64(0.001))
    with pytest.raises(TerrainError) as info:
        load_terrain_file(p, origin=(36.5, -84.4))
    msg = str(info.value)
    assert "elevation_m" in msg and "cell_size_m" in msg
    assert "docs/scenario.md#terrain-files" in msg
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenario.md").read_text()
    assert "### Terrain files" in doc


@given(data=st.data())
def test_one_typo_of_a_key_suggests_that_key(data: st.DataObject) -> None:
    """The nearest valid key (difflib, a unit suffix optional) is the one a single deleted,
    doubled or swapped character came from, where no other key is as close."""
    import difflib

    from stealthplan.scenario.keys import _UNIT, KEYS, nearest

    table = data.draw(st.sampled_from(sorted(
        t for t, ks in KEYS.items() if len(ks) > 1 and any(len(k) >= 4 for k in ks))))
    keys = KEYS[table]
    key = data.draw(st.sampled_from([k for k in keys if len(k) >= 4]))
    i = data.draw(st.integers(0, len(key) - 2))
    kind = data.draw(st.sampled_from(["delete", "double", "swap"]))
    typo = {"delete": key[:i] + key[i + 1:], "double": key[:i] + key[i] + key[i:],
            "swap": key[:i] + key[i + 1] + key[i] + key[i + 2:]}[kind]
    assume(typo not in keys and typo != key)

    def score(k: str) -> float:
        return max(difflib.SequenceMatcher(None, typo, k).ratio(),
                   difflib.SequenceMatcher(None, typo, _UNIT.sub("", k)).ratio())

    assume(all(score(key) > score(k) for k in keys if k != key))
    assert nearest(typo, keys) == key
