"""QGC WPL 110 .waypoints: exact round trips, pymavlink's own loader, malformed input."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")  # fence items need MAVLink 2 (mission_type)
from pymavlink import mavutil, mavwp

from stealthplan.errors import InputError
from stealthplan.formats import read_mission, waypoints
from stealthplan.mission import (
    MAV_MISSION_TYPE_FENCE,
    Mission,
    MissionItem,
    MissionSettings,
    build_mission,
)

BAD = Path(__file__).parent / "data" / "bad"


@pytest.fixture(scope="module", autouse=True)
def mavlink2():
    if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")
    yield


def sample_mission(autopilot="ardupilot", frame="relative", end="rtl"):
    wp = np.array([[36.52, -84.38], [36.5312345, -84.3712345], [-0.00000006, 179.9999999],
                   [-89.9999999, -180.0]])
    poly = np.array([[36.6, -84.3], [36.61, -84.3], [36.61, -84.29]])
    s = MissionSettings(altitude_frame=frame, threshold_altitude_m=520.5, speed_mps=23.5, end=end,
                        autopilot=autopilot, takeoff_alt_m=35.0,
                        terrain_agl_m=60.0 if frame == "terrain" else None)
    return build_mission(wp, home_lat_deg=36.52, home_lon_deg=-84.38, home_ground_m=301.25,
                         waypoint_ground_m=[301.25, 320.0, 0.0, 0.0],
                         acceptance_radii_m=[10.0, 37.5, 12.25, 10.0], settings=s,
                         fence_polygons_latlon=[poly])


def no_fence(m: Mission) -> Mission:
    return replace(m, fence=(), rally=())


def assert_same_as_pymavlink(path: Path, items: tuple[MissionItem, ...], *, offset: int = 0,
                             loader=None) -> None:
    loader = loader or mavwp.MAVWPLoader()
    n = loader.load(str(path))
    assert n == len(items) + offset
    for it in items:
        w = loader.wp(it.seq + offset)
        assert (w.seq, w.frame, w.command, w.current, w.autocontinue) == (
            it.seq + offset, it.frame, it.command, it.current, it.autocontinue)
        for a, b in ((w.param1, it.param1), (w.param2, it.param2), (w.param3, it.param3),
                     (w.param4, it.param4), (w.z, it.alt_m)):
            assert a == b or (np.isnan(a) and np.isnan(b))
        assert round(w.x * 1e7) == it.lat_e7 and round(w.y * 1e7) == it.lon_e7


@pytest.mark.parametrize("frame", ["amsl", "relative", "terrain"])
@pytest.mark.parametrize("end", ["rtl", "loiter", "land", "none"])
def test_ardupilot_round_trip_and_pymavlink(tmp_path, frame, end):
    m = sample_mission(frame=frame, end=end)
    p = tmp_path / "mission.waypoints"
    waypoints.write(p, m)
    assert waypoints.read(p) == no_fence(m)
    assert read_mission(p) == no_fence(m)
    assert_same_as_pymavlink(p, m.items)
    text = p.read_bytes()
    assert b"\r" not in text and text.startswith(b"QGC WPL 110\n")
    for line in text.decode().splitlines()[1:]:
        cols = line.split("\t")
        assert len(cols) == 12
        assert len(cols[8].split(".")[1]) >= 8 and len(cols[9].split(".")[1]) >= 8


def test_px4_file_has_planned_home_line(tmp_path):
    m = sample_mission(autopilot="px4")
    p = tmp_path / "px4.waypoints"
    waypoints.write(p, m)
    lines = p.read_text().splitlines()
    assert len(lines) == 1 + 1 + len(m.items)
    assert lines[1].split("\t")[8:11] == ["36.52000000", "-84.38000000", "301.25"]
    assert waypoints.read(p, autopilot="px4") == no_fence(m)
    assert_same_as_pymavlink(p, m.items, offset=1)


def test_fence_file_round_trip_and_pymavlink_fence_loader(tmp_path):
    m = sample_mission()
    p = tmp_path / "mission.fence.waypoints"
    waypoints.write_fence(p, m)
    assert waypoints.read_fence(p) == m.fence
    assert all(f.mission_type == MAV_MISSION_TYPE_FENCE for f in waypoints.read_fence(p))
    loader = mavwp.MissionItemProtocol_Fence()
    assert_same_as_pymavlink(p, m.fence, loader=loader)
    assert all(loader.wp(k).mission_type == MAV_MISSION_TYPE_FENCE for k in range(3))


def test_write_is_atomic_and_leaves_no_temp_files(tmp_path):
    p = tmp_path / "m.waypoints"
    p.write_text("old")
    waypoints.write(p, sample_mission())
    assert sorted(x.name for x in tmp_path.iterdir()) == ["m.waypoints"]
    with pytest.raises(FileNotFoundError):
        waypoints.write(tmp_path / "missing_dir" / "m.waypoints", sample_mission())


lat_e7 = st.integers(-900_000_000, 900_000_000)
lon_e7 = st.integers(-1_800_000_000, 1_800_000_000)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64,
                   min_value=-1e12, max_value=1e12)


@st.composite
def items_strategy(draw):
    n = draw(st.integers(1, 12))
    out = []
    for k in range(n):
        frame = draw(st.sampled_from([0, 2, 3, 5, 6, 10, 11]))
        out.append(MissionItem(
            seq=k, command=draw(st.sampled_from([16, 17, 20, 21, 22, 178, 5002, 31000])),
            frame=frame, param1=draw(finite), param2=draw(finite),
            param3=draw(st.one_of(finite, st.just(float("nan")))), param4=draw(finite),
            lat_e7=draw(lat_e7), lon_e7=draw(lon_e7), alt_m=draw(finite),
            current=draw(st.integers(0, 1)), autocontinue=draw(st.integers(0, 1))))
    return tuple(out)


def items_equal(a, b):
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if np.isnan(x.param3) and np.isnan(y.param3):
            x, y = replace(x, param3=0.0), replace(y, param3=0.0)
        if x != y:
            return False
    return True


@settings(max_examples=60, deadline=None)
@given(items=items_strategy(), px4=st.booleans())
def test_hypothesis_round_trip(tmp_path_factory, items, px4):
    home = items[0]
    m = Mission(items=items, home_lat_deg=home.lat_e7 / 1e7, home_lon_deg=home.lon_e7 / 1e7,
                home_alt_m=home.alt_m, autopilot="px4" if px4 else "ardupilot")
    if not px4:
        items = (replace(home, frame=0),) + items[1:]
        m = replace(m, items=items)
    p = tmp_path_factory.mktemp("wp") / "m.waypoints"
    waypoints.write(p, m)
    back = waypoints.read(p, autopilot=m.autopilot)
    assert items_equal(back.items, m.items)
    assert (back.home_lat_deg, back.home_lon_deg, back.home_alt_m) == (
        m.home_lat_deg, m.home_lon_deg, m.home_alt_m)
    assert_same_as_pymavlink(p, m.items, offset=1 if px4 else 0)


BAD_CASES = {
    "empty.waypoints": "line 1",
    "wrong_header.waypoints": "line 1",
    "header_only.waypoints": "line 2",
    "columns_11.waypoints": "line 3",
    "non_numeric.waypoints": "line 3",
    "nan_lat.waypoints": "line 3",
    "inf_param.waypoints": "line 3",
    "lat_out_of_range.waypoints": "line 3",
    "lon_out_of_range.waypoints": "line 3",
    "index_gap.waypoints": "line 3",
    "float_command.waypoints": "line 3",
    "autocontinue_2.waypoints": "line 3",
    "not_utf8.waypoints": None,
}


@pytest.mark.parametrize("name, key", sorted(BAD_CASES.items()))
def test_malformed_files_are_input_errors(name, key):
    path = BAD / name
    with pytest.raises(InputError) as exc:
        waypoints.read(path)
    assert exc.value.file == str(path)
    assert exc.value.key == key
    assert exc.value.exit_code == 2


def test_every_bad_waypoints_file_is_listed():
    assert {p.name for p in BAD.glob("*.waypoints")} == set(BAD_CASES)


def test_missing_file_is_input_error(tmp_path):
    with pytest.raises(InputError):
        waypoints.read(tmp_path / "nope.waypoints")
    with pytest.raises(InputError):
        read_mission(tmp_path / "nope.kml")
