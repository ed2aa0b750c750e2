"""QGroundControl .plan: structure QGC expects, exact round trips, malformed input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan.errors import InputError
from stealthplan.formats import plan, read_mission
from stealthplan.mission import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_MISSION_TYPE_FENCE,
    Mission,
    MissionItem,
    MissionSettings,
    build_mission,
    fence_items,
)

BAD = Path(__file__).parent / "data" / "bad"


def sample_mission(autopilot="ardupilot", frame="relative", end="loiter"):
    wp = np.array([[36.52, -84.38], [36.5312345, -84.3712345], [-0.00000006, 179.9999999]])
    polys = [np.array([[36.6, -84.3], [36.61, -84.3], [36.61, -84.29]]),
             np.array([[36.7, -84.3], [36.71, -84.3], [36.71, -84.29], [36.7, -84.29]])]
    s = MissionSettings(altitude_frame=frame, threshold_altitude_m=520.5, speed_mps=23.5, end=end,
                        autopilot=autopilot, takeoff_alt_m=35.0,
                        terrain_agl_m=60.0 if frame == "terrain" else None)
    return build_mission(wp, home_lat_deg=36.52, home_lon_deg=-84.38, home_ground_m=301.25,
                         waypoint_ground_m=[301.25, 320.0, 0.0],
                         acceptance_radii_m=[10.0, 37.5, 10.0], settings=s,
                         fence_polygons_latlon=polys)


@pytest.mark.parametrize("autopilot, frames", [
    ("ardupilot", ["amsl", "relative", "terrain"]), ("px4", ["amsl", "relative"])])
@pytest.mark.parametrize("end", ["rtl", "loiter", "land", "none"])
def test_round_trip(tmp_path, autopilot, frames, end):
    for frame in frames:
        m = sample_mission(autopilot, frame, end)
        p = tmp_path / "mission.plan"
        plan.write(p, m)
        assert plan.read(p) == m
        assert read_mission(p) == m


def test_structure_matches_qgc(tmp_path):
    m = sample_mission()
    p = tmp_path / "mission.plan"
    plan.write(p, m)
    d = json.loads(p.read_text())
    assert (d["fileType"], d["version"], d["groundStation"]) == ("Plan", 1, "QGroundControl")
    mis = d["mission"]
    assert (mis["version"], mis["firmwareType"], mis["vehicleType"]) == (2, 3, 1)
    assert mis["cruiseSpeed"] == 23.5 and mis["hoverSpeed"] > 0
    assert mis["plannedHomePosition"] == [36.52, -84.38, 301.25]
    items = mis["items"]
    assert len(items) == len(m.items) - 1  # home is plannedHomePosition, not an item
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    for it, src in zip(items, m.items[1:], strict=True):
        assert it["type"] == "SimpleItem" and len(it["params"]) == 7
        assert (it["command"], it["frame"], it["autoContinue"]) == (
            src.command, src.frame, True)
    wp = items[2]
    assert wp["command"] == 16 and wp["AltitudeMode"] == 1 and wp["Altitude"] == 219.25
    assert wp["AMSLAltAboveTerrain"] is None
    speed = items[1]
    assert speed["command"] == 178 and "AltitudeMode" not in speed
    assert speed["params"][:3] == [0.0, 23.5, -1.0]
    gf = d["geoFence"]
    assert gf["version"] == 2 and gf["circles"] == []
    assert [len(pg["polygon"]) for pg in gf["polygons"]] == [3, 4]
    assert all(pg["inclusion"] is False and pg["version"] == 1 for pg in gf["polygons"])
    assert d["rallyPoints"] == {"points": [], "version": 2}


def test_sections_present_even_when_empty_and_px4_has_no_home_item(tmp_path):
    m = replace(sample_mission("px4"), fence=())
    p = tmp_path / "px4.plan"
    plan.write(p, m)
    d = json.loads(p.read_text())
    assert d["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert d["rallyPoints"] == {"points": [], "version": 2}
    assert d["mission"]["firmwareType"] == 12
    assert len(d["mission"]["items"]) == len(m.items)
    assert plan.read(p) == m


def test_nan_params_are_null(tmp_path):
    m = sample_mission()
    items = list(m.items)
    items[3] = replace(items[3], param4=float("nan"))
    m = replace(m, items=tuple(items))
    p = tmp_path / "nan.plan"
    plan.write(p, m)
    assert "NaN" not in p.read_text()
    assert json.loads(p.read_text())["mission"]["items"][2]["params"][3] is None
    back = plan.read(p)
    assert np.isnan(back.items[3].param4)
    assert replace(back.items[3], param4=0.0) == replace(m.items[3], param4=0.0)


def test_circles_and_rally_round_trip(tmp_path):
    m = sample_mission()
    circle = MissionItem(seq=len(m.fence), command=MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                         param1=250.0, lat_e7=366000000, lon_e7=-843000000, autocontinue=0,
                         mission_type=MAV_MISSION_TYPE_FENCE)
    rally = (MissionItem(seq=0, command=5100, frame=3, lat_e7=365000000, lon_e7=-843500000,
                         alt_m=80.0, mission_type=2),)
    m = replace(m, fence=m.fence + (circle,), rally=rally)
    p = tmp_path / "c.plan"
    plan.write(p, m)
    assert plan.read(p) == m


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e9, max_value=1e9)


@st.composite
def missions(draw):
    autopilot = draw(st.sampled_from(["ardupilot", "px4"]))
    lat = draw(st.integers(-900_000_000, 900_000_000))
    lon = draw(st.integers(-1_800_000_000, 1_800_000_000))
    home_alt = draw(finite)
    items = []
    if autopilot == "ardupilot":
        items.append(MissionItem(seq=0, command=16, lat_e7=lat, lon_e7=lon, alt_m=home_alt))
    for _ in range(draw(st.integers(0, 8))):
        frame = draw(st.sampled_from([0, 2, 3, 10]))
        glob = frame != 2
        items.append(MissionItem(
            seq=len(items), command=draw(st.sampled_from([16, 17, 21, 22, 178, 20, 31000])),
            frame=frame, param1=draw(finite), param2=draw(finite), param3=draw(finite),
            param4=draw(finite),
            lat_e7=draw(st.integers(-900_000_000, 900_000_000)) if glob else 0,
            lon_e7=draw(st.integers(-1_800_000_000, 1_800_000_000)) if glob else 0,
            alt_m=draw(finite), autocontinue=draw(st.integers(0, 1))))
    polys = draw(st.lists(st.lists(st.tuples(st.floats(-90, 90), st.floats(-180, 180)),
                                   min_size=3, max_size=6), max_size=3))
    return Mission(items=tuple(items), home_lat_deg=lat / 1e7, home_lon_deg=lon / 1e7,
                   home_alt_m=home_alt, fence=fence_items(polys), autopilot=autopilot)


@settings(max_examples=60, deadline=None)
@given(m=missions())
def test_hypothesis_round_trip(tmp_path_factory, m):
    p = tmp_path_factory.mktemp("plan") / "m.plan"
    plan.write(p, m)
    assert plan.read(p) == m


BAD_CASES = {
    "empty.plan": "line 1",
    "not_json.plan": "line 3",
    "nan_literal.plan": None,
    "array_root.plan": "(root)",
    "wrong_filetype.plan": "fileType",
    "wrong_version.plan": "version",
    "missing_mission.plan": "mission",
    "missing_geofence.plan": "geoFence",
    "missing_rally.plan": "rallyPoints",
    "items_not_list.plan": "mission.items",
    "bad_firmware.plan": "mission.firmwareType",
    "home_short.plan": "mission.plannedHomePosition",
    "home_out_of_range.plan": "mission.plannedHomePosition",
    "params_short.plan": "mission.items[0].params",
    "param_string.plan": "mission.items[0].params[0]",
    "lat_null.plan": "mission.items[0].params[4]",
    "lat_out_of_range.plan": "mission.items[0].params",
    "command_bool.plan": "mission.items[0].command",
    "command_float.plan": "mission.items[0].command",
    "autocontinue_int.plan": "mission.items[0].autoContinue",
    "missing_frame.plan": "mission.items[0].frame",
    "complex_item.plan": "mission.items[0].type",
    "fence_two_vertices.plan": "geoFence.polygons[0].polygon",
    "fence_vertex_string.plan": "geoFence.polygons[0].polygon[1]",
    "fence_inclusion_missing.plan": "geoFence.polygons[0].inclusion",
    "rally_short.plan": "rallyPoints.points[0]",
    "circle_negative_radius.plan": "geoFence.circles[0].circle.radius",
}


@pytest.mark.parametrize("name, key", sorted(BAD_CASES.items()))
def test_malformed_files_are_input_errors(name, key):
    path = BAD / name
    with pytest.raises(InputError) as exc:
        plan.read(path)
    assert exc.value.file == str(path)
    assert exc.value.key == key


def test_every_bad_plan_file_is_listed():
    assert {p.name for p in BAD.glob("*.plan")} == set(BAD_CASES)
