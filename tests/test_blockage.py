"""An unreachable goal is told in the user's terms (issue 29): the positions as given (lat/lon
and local metres), what separates start from goal (terrain above threshold - clearance with
the lowest threshold that would join them, or a radar's zone by name), what to try; and
``plan --explain PNG`` draws the regions, also when planning fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stealthplan.blockage import find_blockage
from stealthplan.errors import NoPathError
from stealthplan.pipeline import plan_mission, prepare
from stealthplan.scenario import load_scenario

CELL_M = 50.0
ROWS, COLS = 40, 60
WALL_COLS = slice(28, 32)


def _terrain(tmp_path: Path, *, wall_m: float, gap_m: float, gap_rows: slice) -> Path:
    """Flat ground at 100 m with a north-south wall of ``wall_m`` across the grid and a gap
    of ``gap_m`` in it."""
    elev = np.full((ROWS, COLS), 100.0)
    elev[:, WALL_COLS] = wall_m
    elev[gap_rows, WALL_COLS] = gap_m
    p = tmp_path / "wall.npz"
    np.savez(p, elevation_m=elev, cell_size_m=np.float64(CELL_M))
    return p


def _scenario(tmp_path: Path, *, threshold_m: float, radar: str = "",
              geographic: bool = True) -> Path:
    start = "lat = 36.5020\nlon = -84.3980" if geographic else "x_m = 300.0\ny_m = 1000.0"
    text = f"""name = "wall"
[terrain]
file = "wall.npz"
origin = {{ lat = 36.5, lon = -84.4 }}
[flight]
threshold_altitude_m = {threshold_m}
clearance_m = 20.0
speed_mps = 20.0
max_bank_deg = 35.0
[start]
{start}
[goal]
x_m = 2700.0
y_m = 1000.0
{radar}
"""
    p = tmp_path / "wall.toml"
    p.write_text(text)
    return p


def test_terrain_blocks_and_the_lowest_pass_is_named(tmp_path: Path) -> None:
    # the gap (rows 18-21) is at 400 m: a threshold of 400 + clearance 20 joins the two sides
    _terrain(tmp_path, wall_m=900.0, gap_m=400.0, gap_rows=slice(18, 22))
    sc = load_scenario(_scenario(tmp_path, threshold_m=300.0))
    world = prepare(sc)
    b = find_blockage(world)
    assert b is not None and b.kind == "terrain"
    assert b.saddle_threshold_m == pytest.approx(420.0)
    with pytest.raises(NoPathError) as info:
        plan_mission(sc)
    msg = str(info.value)
    assert "(36.50200, -84.39800; local x" in msg  # the start as given, with local metres
    assert "(x 2700, y 1000 m)" in msg  # the goal as given (local)
    assert "terrain above threshold - clearance (300 - 20 = 280 m AMSL)" in msg
    assert "flight.threshold_altitude_m = 420" in msg
    assert "(" + "45, 36" not in msg and "cells does not contain" not in msg  # no bare cells


def test_a_radar_zone_blocks_by_name(tmp_path: Path) -> None:
    # the gap is low and wide open, but a radar sits in it
    _terrain(tmp_path, wall_m=900.0, gap_m=100.0, gap_rows=slice(16, 24))
    radar = """[[radar]]
name = "gatekeeper"
x_m = 1500.0
y_m = 1000.0
height_agl_m = 10.0
detection_range_m = 1000.0
masking = false
[[radar]]
name = "bystander"
x_m = 500.0
y_m = 1900.0
height_agl_m = 10.0
detection_range_m = 100.0
masking = false
"""
    sc = load_scenario(_scenario(tmp_path, threshold_m=500.0, radar=radar, geographic=False))
    world = prepare(sc)
    b = find_blockage(world)
    assert b is not None and b.kind == "radar" and b.radars == ("gatekeeper",)
    with pytest.raises(NoPathError) as info:
        plan_mission(sc)
    msg = str(info.value)
    assert "radar 'gatekeeper' separates them" in msg and "bystander" not in msg
    assert "search.high_risk_ratio" in msg and "(x 300, y 1000 m)" in msg


def test_connected_world_has_no_blockage(tmp_path: Path) -> None:
    _terrain(tmp_path, wall_m=900.0, gap_m=100.0, gap_rows=slice(16, 24))
    world = prepare(load_scenario(_scenario(tmp_path, threshold_m=500.0)))
    assert find_blockage(world) is None


def test_explain_png_is_written_when_planning_fails(tmp_path: Path, run_cli) -> None:
    _terrain(tmp_path, wall_m=900.0, gap_m=400.0, gap_rows=slice(18, 22))
    sc = _scenario(tmp_path, threshold_m=300.0)
    png = tmp_path / "why.png"
    out = tmp_path / "out"
    code, _, err = run_cli("plan", sc, "--out", out, "--explain", png)
    assert code == 3, err
    assert not out.exists()  # --out stays all or nothing
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert f"wrote {png}" in err


def test_start_on_unflyable_terrain_is_named_as_given(tmp_path: Path) -> None:
    from stealthplan.errors import ScenarioError

    _terrain(tmp_path, wall_m=900.0, gap_m=400.0, gap_rows=slice(18, 22))
    p = _scenario(tmp_path, threshold_m=300.0)
    p.write_text(p.read_text().replace("lon = -84.3980", "lon = -84.38324"))  # on the wall
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(p))
    assert info.value.key == "start"
    assert info.value.detail.startswith("(36.50200, -84.38324; local x 1"), info.value.detail
    assert "is on unflyable terrain (terrain 900 m > threshold 300 - clearance 20 m)" in str(
        info.value)
