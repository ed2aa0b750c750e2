"""pipeline: positions, semantic checks of SPEC section 2, degenerate but valid scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from stealthplan.errors import ScenarioError
from stealthplan.pipeline import plan_mission, prepare
from stealthplan.scenario import load_scenario

OFF_GRID_RADAR = """
[[radar]]
x_m = -2000.0
y_m = 1500.0
detection_range_m = 800.0
"""


def test_off_grid_radar_needs_masking_off(base_scenario: str, write_scenario) -> None:
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(write_scenario(base_scenario + OFF_GRID_RADAR)))
    assert info.value.key == "radar[0]" and "masking" in str(info.value)
    world = prepare(load_scenario(write_scenario(base_scenario + OFF_GRID_RADAR
                                                 + "masking = false\n")))
    # an off-grid radar still lights up the west edge of the grid
    assert world.risk.rho[:, 0].mean() > world.risk.rho[:, -1].mean() > 0


def test_lat_lon_and_local_positions_agree(base_scenario: str, write_scenario) -> None:
    local = base_scenario.replace("x_m = 2700.0\ny_m = 2700.0", "x_m = 2712.0\ny_m = 2688.0")
    world = prepare(load_scenario(write_scenario(local)))
    lat, lon = world.terrain.frame.point_to_wgs84(2712.0, 2688.0)
    text = base_scenario.replace("[goal]\nx_m = 2700.0\ny_m = 2700.0",
                                 f"[goal]\nlat = {lat:.10f}\nlon = {lon:.10f}")
    world2 = prepare(load_scenario(write_scenario(text)))
    assert np.allclose(world2.goal_xy_m, (2712.0, 2688.0), atol=1e-3)
    assert world2.goal_cell == world.goal_cell


@pytest.mark.parametrize(("key", "old", "new", "words"), [
    ("start", "x_m = 300.0\ny_m = 300.0", "x_m = -30.0\ny_m = 300.0", "outside"),
    ("goal", "x_m = 2700.0\ny_m = 2700.0", "x_m = 2700.0\ny_m = 3100.0", "outside"),
])
def test_endpoints_outside_grid(base_scenario: str, write_scenario, key: str, old: str,
                                new: str, words: str) -> None:
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(write_scenario(base_scenario.replace(old, new))))
    assert info.value.key == key and words in str(info.value)


def test_start_on_unflyable_terrain(base_scenario: str, write_scenario) -> None:
    text = base_scenario.replace("threshold_altitude_m = 560.0", "threshold_altitude_m = 215.0")
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(write_scenario(text)))
    assert info.value.key in ("start", "goal") and "unflyable" in str(info.value)


def test_no_radars_plans_straightish(base_scenario: str, write_scenario) -> None:
    text = base_scenario.replace("threshold_altitude_m = 560.0", "threshold_altitude_m = 2000.0")
    r = plan_mission(load_scenario(write_scenario(text)))
    straight = float(np.hypot(2400.0, 2400.0))
    assert r.report["trajectory"]["length_m"] == pytest.approx(straight, rel=0.02)
    assert r.report["trajectory"]["exposure"] == 0.0
    assert r.report["mission"]["items"] >= 4


def test_nearby_start_and_goal(base_scenario: str, write_scenario) -> None:
    text = base_scenario.replace("threshold_altitude_m = 560.0", "threshold_altitude_m = 2000.0")
    text = text.replace("x_m = 2700.0\ny_m = 2700.0", "x_m = 400.0\ny_m = 300.0")
    r = plan_mission(load_scenario(write_scenario(text)))
    assert len(r.grid_path.cells) <= 3
    assert r.report["trajectory"]["length_m"] == pytest.approx(100.0, rel=0.05)


def test_rcs_table_gives_second_exposure(base_scenario: str, write_scenario,
                                         tmp_path) -> None:
    import shutil
    from pathlib import Path

    src = Path(__file__).parent / "data" / "rcs" / "aspect_bank.csv"
    shutil.copy(src, tmp_path / "rcs.csv")
    radar = ("[[radar]]\nx_m = 1500.0\ny_m = 2500.0\ndetection_range_m = 400.0\n"
             "masking = false\n")
    plain = plan_mission(load_scenario(write_scenario(base_scenario + radar, "a.toml")))
    with_rcs = plan_mission(load_scenario(write_scenario(
        base_scenario + radar + "[aircraft]\nrcs_m2 = 1.0\nrcs_table = \"rcs.csv\"\n",
        "b.toml")))
    t0, t1 = plain.report["trajectory"], with_rcs.report["trajectory"]
    assert t0["exposure_rcs"] is None
    assert t1["exposure_rcs"] is not None and t1["exposure_rcs"] > 0
    # same path, same nominal exposure; the aspect/bank-scaled figure differs
    assert t1["exposure"] == pytest.approx(t0["exposure"], rel=1e-9)
    assert t1["exposure_rcs"] != pytest.approx(t1["exposure"], rel=1e-3)
