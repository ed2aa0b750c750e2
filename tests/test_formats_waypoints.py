"""QGC WPL 110 .waypoints: exact round trips, pymavlink's own loader, malformed input."""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from decimal import ROUND_FLOOR, Decimal
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from stealthplan.errors import InputError
from stealthplan.formats import format_float32, read_mission, waypoints
from stealthplan.mavlink import mavutil  # fence items need MAVLink 2 (mission_type)
from stealthplan.mission import (
    MAV_MISSION_TYPE_FENCE,
    Mission,
    MissionItem,
    MissionSettings,
    build_mission,
)

BAD = Path(__file__).parent / "data" / "bad"


def test_mavlink2_is_loaded():
    # the project's bootstrap sets MAVLINK20 and the dialect together: mavwp builds
    # MAVLink 2 items (with mission_type) from the dialect that matches
    assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "2.0"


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


def wire_f32(x: float) -> float:
    """The float32 MAVLink carries for ``x``: what pymavlink packs ('<f') when it sends."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def float_fields(it) -> tuple[float, ...]:
    z = it.alt_m if isinstance(it, MissionItem) else it.z
    return (it.param1, it.param2, it.param3, it.param4, z)


def same_f32(a: float, b: float) -> bool:
    return wire_f32(a) == wire_f32(b) or (math.isnan(a) and math.isnan(b))


def assert_same_as_pymavlink(path: Path, items: tuple[MissionItem, ...], *, offset: int = 0,
                             loader=None) -> None:
    """pymavlink's own loader reads every item back; the float fields (float32 on the wire)
    are the float32 values the items hold."""
    loader = loader or mavwp.MAVWPLoader()
    n = loader.load(str(path))
    assert n == len(items) + offset
    for it in items:
        w = loader.wp(it.seq + offset)
        assert (w.seq, w.frame, w.command, w.current, w.autocontinue) == (
            it.seq + offset, it.frame, it.command, it.current, it.autocontinue)
        for a, b in zip(float_fields(w), float_fields(it), strict=True):
            assert same_f32(a, b), (a, b)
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
    """Equal items, the float fields compared as the float32 MAVLink carries."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if not all(same_f32(p, q) for p, q in zip(float_fields(x), float_fields(y),
                                                  strict=True)):
            return False
        floats = dict.fromkeys(("param1", "param2", "param3", "param4", "alt_m"), 0.0)
        if replace(x, **floats) != replace(y, **floats):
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
    assert (back.home_lat_deg, back.home_lon_deg) == (m.home_lat_deg, m.home_lon_deg)
    assert same_f32(back.home_alt_m, m.home_alt_m)
    assert_same_as_pymavlink(p, m.items, offset=1 if px4 else 0)


def significant_digits(text: str) -> int:
    d = Decimal(text)
    return 0 if d == 0 else len(d.normalize().as_tuple().digits)


def assert_shortest_f32(text: str, x: float) -> None:
    """``text`` reads back (a double, then float32, as pymavlink does) to x's float32, and
    no decimal with fewer significant digits does."""
    if math.isnan(x):
        assert text == "nan"
        return
    assert "e" not in text.lower()
    frac = text.split(".")[1]
    assert frac == "0" or not frac.endswith("0"), text  # no padding: "25.0", "360.84"
    v = wire_f32(x)
    assert wire_f32(float(text)) == v, (text, x)
    k = significant_digits(text)
    if k < 2:
        return
    # the two (k-1)-digit decimals either side of v: the set reading back to v is an
    # interval around v, so if neither is in it, no shorter decimal is
    e = Decimal(v).adjusted()
    quantum = Decimal(1).scaleb(e - (k - 1) + 1)
    lo = Decimal(v).quantize(quantum, rounding=ROUND_FLOOR)
    for cand in (lo, lo + quantum):
        try:
            assert wire_f32(float(cand)) != v, (text, str(cand))
        except OverflowError:  # beyond the float32 range: cannot read back to v
            pass


@settings(max_examples=300, deadline=None)
@given(x=st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32),
                   st.floats(allow_nan=False, allow_infinity=False, width=64,
                             min_value=-1e12, max_value=1e12),
                   st.decimals(min_value=-100000, max_value=100000, places=2,
                               allow_nan=False, allow_infinity=False).map(float)))
def test_float_columns_are_the_shortest_text_of_the_float32(x):
    # the altitude as the vehicle reports it back (a float32 widened to a double) and the
    # value planned (a double) give the same column
    text = format_float32(x)
    assert_shortest_f32(text, x)
    assert format_float32(wire_f32(x)) == text


@settings(max_examples=40, deadline=None)
@given(items=items_strategy())
def test_hypothesis_written_columns_are_shortest(tmp_path_factory, items):
    m = Mission(items=items, autopilot="px4")
    p = tmp_path_factory.mktemp("wp") / "m.waypoints"
    waypoints.write(p, m)
    rows = [line.split("\t") for line in p.read_text().splitlines()[2:]]
    assert len(rows) == len(items)
    for row, it in zip(rows, items, strict=True):
        for col, x in zip([*row[4:8], row[10]], float_fields(it), strict=True):
            assert_shortest_f32(col, x)
    assert_same_as_pymavlink(p, items, offset=1)


def test_downloaded_float32_altitude_is_written_short(tmp_path):
    # what a vehicle sends back for 360.84 m and a 37.3 m radius
    alt, radius = wire_f32(360.84), wire_f32(37.3)
    assert (alt, radius) == (360.8399963378906, 37.29999923706055)
    it = MissionItem(seq=0, command=16, frame=0, param2=radius, lat_e7=365000000,
                     lon_e7=-843000000, alt_m=alt)
    m = Mission(items=(it,))
    p = tmp_path / "down.waypoints"
    waypoints.write(p, m)
    cols = p.read_text().splitlines()[1].split("\t")
    assert (cols[5], cols[10]) == ("37.3", "360.84")
    back = waypoints.read(p)
    assert (back.items[0].alt_m, back.items[0].param2) == (360.84, 37.3)
    assert_same_as_pymavlink(p, m.items)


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
