"""Golden files: a fixed Mission written by every writer must match tests/data/golden/ byte
for byte. After an intended format change, regenerate with
``STEALTHPLAN_REGEN_GOLDEN=1 PYTHONPATH=src python3 -m pytest tests/test_formats_golden.py``
and review the diff."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from stealthplan.formats import geojson, plan, waypoints
from stealthplan.formats.geojson import PathLayers, RadarMark
from stealthplan.mission import MissionSettings, build_mission

GOLDEN = Path(__file__).parent / "data" / "golden"
REGEN = os.environ.get("STEALTHPLAN_REGEN_GOLDEN") == "1"

WP = np.array([[36.52, -84.38], [36.5312345, -84.3712345], [36.5400001, -84.3500009],
               [-0.00000006, 179.9999999]])
POLY = np.array([[36.6, -84.3], [36.61, -84.3], [36.61, -84.29], [36.6, -84.29]])


def fixed_mission(autopilot: str):
    s = MissionSettings(altitude_frame="relative", threshold_altitude_m=520.5, speed_mps=23.5,
                        end="land", autopilot=autopilot, takeoff_alt_m=35.0)
    return build_mission(WP, home_lat_deg=36.52, home_lon_deg=-84.38, home_ground_m=301.25,
                         waypoint_ground_m=[301.25, 320.0, 315.5, 0.0],
                         acceptance_radii_m=[10.0, 37.5, 22.125, 10.0], settings=s,
                         fence_polygons_latlon=[POLY])


def write_all(out: Path) -> list[str]:
    ap, px4 = fixed_mission("ardupilot"), fixed_mission("px4")
    waypoints.write(out / "ardupilot.waypoints", ap)
    waypoints.write_fence(out / "ardupilot.fence.waypoints", ap)
    waypoints.write(out / "px4.waypoints", px4)
    plan.write(out / "ardupilot.plan", ap)
    plan.write(out / "px4.plan", px4)
    geojson.write(out / "path.geojson", PathLayers(
        name="golden", grid_path_latlon=WP, spline_latlon=WP, waypoints_latlon=WP,
        waypoint_seq=(3, 4, 5, 6), waypoint_alt_m=(219.25,) * 4, waypoint_frame=3,
        start_latlon=(36.52, -84.38), goal_latlon=(-0.00000006, 179.9999999),
        radars=(RadarMark(36.55, -84.3, 6000.0, "r1"),), high_risk_polygons_latlon=(POLY,)))
    return ["ardupilot.waypoints", "ardupilot.fence.waypoints", "px4.waypoints",
            "ardupilot.plan", "px4.plan", "path.geojson"]


def test_golden_files_byte_for_byte(tmp_path):
    names = write_all(GOLDEN if REGEN else tmp_path)
    for name in names:
        want = (GOLDEN / name).read_bytes()
        got = (tmp_path / name).read_bytes() if not REGEN else want
        assert got == want, f"{name} differs from tests/data/golden/{name}"


@pytest.mark.parametrize("name, autopilot", [("ardupilot.waypoints", "ardupilot"),
                                             ("px4.waypoints", "px4")])
def test_golden_files_read_back(name, autopilot):
    m = fixed_mission(autopilot)
    back = waypoints.read(GOLDEN / name, autopilot=autopilot)
    assert back.items == m.items
    assert plan.read(GOLDEN / f"{autopilot}.plan") == m
    assert waypoints.read_fence(GOLDEN / "ardupilot.fence.waypoints") == m.fence
