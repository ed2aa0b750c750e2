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
    assert r.report.trajectory.figures.length_m == pytest.approx(straight, rel=0.02)
    assert r.report.trajectory.figures.exposure == 0.0
    assert r.report.mission.items >= 4


def test_nearby_start_and_goal(base_scenario: str, write_scenario) -> None:
    text = base_scenario.replace("threshold_altitude_m = 560.0", "threshold_altitude_m = 2000.0")
    text = text.replace("x_m = 2700.0\ny_m = 2700.0", "x_m = 400.0\ny_m = 300.0")
    r = plan_mission(load_scenario(write_scenario(text)))
    assert len(r.grid_path.cells) <= 3
    assert r.report.trajectory.figures.length_m == pytest.approx(100.0, rel=0.05)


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
    t0, t1 = plain.report.trajectory.figures, with_rcs.report.trajectory.figures
    assert t0.exposure_rcs is None
    assert t1.exposure_rcs is not None and t1.exposure_rcs > 0
    # the aspect/bank-scaled figure differs from the uniform one; and the search priced its
    # edges with the table (eqs. 2-4: tests/test_search.py), so its path cost is another
    assert t1.exposure_rcs != pytest.approx(t1.exposure, rel=1e-3)
    assert with_rcs.grid_path.path_cost != pytest.approx(plain.grid_path.path_cost, rel=1e-6)


SPEC5_KEYS = {
    "search": ["w", "explored_nodes", "path_cost", "path_length_m", "cells", "grid_shape",
               "cell_size_m", "passable_cells", "high_risk_cells", "levels"],
    "mission": ["items", "waypoints", "frame", "altitude_m", "autopilot", "fence_items",
                "max_leg_m", "tolerance_m"],
}
RTL_KEYS = ["rtl_leg_exposure", "rtl_leg_exposure_m", "rtl_leg_intrudes_high_risk",
            "rtl_leg_over_unflyable_terrain"]


@pytest.mark.parametrize("end", ["rtl", "loiter"])
def test_report_serialises_typed_sections_in_spec_order(base_scenario: str, write_scenario,
                                                         end: str) -> None:
    import dataclasses
    import json

    from conftest import RADARS

    text = base_scenario + RADARS + f"[mission]\nend = \"{end}\"\nfence = true\n"
    r = plan_mission(load_scenario(write_scenario(text)))
    d = json.loads(r.report.to_json())
    assert d == r.report.as_dict()
    assert list(d) == ["scenario", "search", "trajectory", "mission", "detection", "timings_s"]
    # no uncertain radar here; SPEC section 5's keys, per_radar by name
    assert list(d["detection"]) == ["p_detect", "per_radar", "objective", "p_detect_max", "mu"]
    assert d["detection"]["p_detect"] == r.detection.p_detect
    assert [e["name"] for e in d["detection"]["per_radar"]] == [
        x.name for x in r.world.risk.radars]
    assert [e["p_detect"] for e in d["detection"]["per_radar"]] == list(r.detection.per_radar)
    assert (d["detection"]["objective"], d["detection"]["p_detect_max"],
            d["detection"]["mu"]) == ("exposure", None, None)
    assert list(d["search"]) == SPEC5_KEYS["search"]
    assert list(d["mission"]) == (SPEC5_KEYS["mission"] + (RTL_KEYS if end == "rtl" else [])
                                  + ["fence_polygons", "fence_skipped_regions"])
    traj = list(r.trajectory_report.as_dict())
    # each exposure (a length, eq. 9) also with its unit (issue 16)
    twins = [f"{k}_m" for k in traj if "exposure" in k]
    assert twins == ["exposure_m", "straight_line_exposure_m", "grid_path_exposure_m",
                     "exposure_rcs_m"]
    assert list(d["trajectory"]) == [*traj, *twins, "track_margin_m", "method"]
    assert d["trajectory"]["method"] == "fair"
    assert all(d["trajectory"][k] == d["trajectory"][k[:-2]] for k in twins)
    # the typed values are the serialised ones, and agree with the plan they describe
    m = r.report.mission
    assert d["mission"]["items"] == m.items == len(r.mission.items)
    assert m.fence_items == len(r.mission.fence) > 0
    assert m.fence_polygons == len(r.fence_polygons_xy_m) > 0
    assert (m.rtl_leg is not None) == (end == "rtl")
    if m.rtl_leg is not None:
        assert d["mission"]["rtl_leg_exposure"] == m.rtl_leg.exposure_m >= 0.0
    assert d["search"]["grid_shape"] == list(r.world.terrain.shape)
    assert d["search"]["explored_nodes"] == r.grid_path.explored_nodes
    assert set(d["timings_s"]) == {"terrain", "risk", "search", "trajectory", "export",
                                   "detection"}
    # the optional sections serialise where they are set, in the SPEC's order

    @dataclasses.dataclass(frozen=True)
    class Detection:
        p_detect: float

        def as_dict(self) -> dict[str, float]:
            return {"p_detect": self.p_detect}

    more = dataclasses.replace(
        r.report, trajectory=dataclasses.replace(r.report.trajectory, method="fair"),
        detection=Detection(0.25)).as_dict()
    assert more["trajectory"]["method"] == "fair"
    assert list(more) == ["scenario", "search", "trajectory", "mission", "detection",
                          "timings_s"]
    assert more["detection"] == {"p_detect": 0.25}
