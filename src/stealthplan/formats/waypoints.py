"""QGC WPL 110 ``.waypoints`` files (Mission Planner / QGroundControl / MAVProxy text format).

One header line ``QGC WPL 110``, then one item per line, 12 tab-separated columns:
INDEX CURRENT_WP COORD_FRAME COMMAND PARAM1 PARAM2 PARAM3 PARAM4 LAT LON ALT AUTOCONTINUE,
LF line ends. Line 0 is the home position (ArduPilot transfers it as seq 0; for PX4 it is
the planned home only and the transferred list starts at line 1). Latitude and longitude
are written from the int32 degE7 values with 8 decimals, so they round-trip exactly. The
params and the altitude are float32 in MAVLink: each is written as the shortest text that reads
back to the same float32 (as QGC writes them), so a mission downloaded from a vehicle shows
``360.84``, not ``360.8399963378906``.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

from ..errors import InputError
from ..mission import (
    GLOBAL_FRAMES,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    Autopilot,
    Mission,
    MissionItem,
    deg_to_e7,
)
from ..scenario.spec import AUTOPILOTS
from .text import atomic_write_bytes, format_float32, read_text

HEADER = "QGC WPL 110"
_INT32_MAX = 2**31 - 1


def format_e7(value: int) -> str:
    """degE7 integer as decimal degrees with 8 decimals, exactly (no float rounding)."""
    sign = "-" if value < 0 else ""
    a = abs(int(value))
    return f"{sign}{a // 10**7}.{a % 10**7:07d}0"


def _line(index: int, it: MissionItem) -> str:
    cols = [
        str(index), str(it.current), str(it.frame), str(it.command),
        format_float32(it.param1), format_float32(it.param2), format_float32(it.param3),
        format_float32(it.param4), format_e7(it.lat_e7), format_e7(it.lon_e7),
        format_float32(it.alt_m), str(it.autocontinue),
    ]
    return "\t".join(cols)


def dumps(items: tuple[MissionItem, ...] | list[MissionItem], *, first_index: int = 0,
          home: MissionItem | None = None) -> str:
    """The text of a QGC WPL 110 file holding ``items`` (after ``home`` if given)."""
    lines = [HEADER]
    if home is not None:
        lines.append(_line(0, home))
    for k, it in enumerate(items):
        lines.append(_line(first_index + k, it))
    return "\n".join(lines) + "\n"


def _home_item(m: Mission) -> MissionItem:
    return MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL,
                       lat_e7=deg_to_e7(m.home_lat_deg), lon_e7=deg_to_e7(m.home_lon_deg),
                       alt_m=m.home_alt_m)


def write(path: str | os.PathLike[str], mission: Mission) -> None:
    """Write the mission list (ArduPilot: as transferred, home at line 0; PX4: the planned
    home at line 0, then the transferred items). Fences go to :func:`write_fence`."""
    if mission.autopilot == "px4":
        text = dumps(mission.items, first_index=1, home=_home_item(mission))
    else:
        text = dumps(mission.items)
    atomic_write_bytes(path, text.encode("ascii"))


def write_fence(path: str | os.PathLike[str], mission: Mission) -> None:
    """Write the fence list (MAV_MISSION_TYPE_FENCE items, seq from 0) in the same format,
    e.g. ``mission.fence.waypoints``, for upload as a fence (pymavlink's
    ``MissionItemProtocol_Fence`` loads it)."""
    atomic_write_bytes(path, dumps(mission.fence).encode("ascii"))


# --------------------------------------------------------------------------- reading

def _parse_int(tok: str, *, lo: int, hi: int, what: str, file: str, key: str) -> int:
    try:
        v = int(tok)
    except ValueError:
        raise InputError(f"{what}: expected an integer, got {tok!r}", file=file, key=key) from None
    if not lo <= v <= hi:
        raise InputError(f"{what}: must be in [{lo}, {hi}], got {v}", file=file, key=key)
    return v


def _parse_float(tok: str, *, allow_nan: bool, what: str, file: str, key: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise InputError(f"{what}: expected a number, got {tok!r}", file=file, key=key) from None
    if math.isinf(v) or (math.isnan(v) and not allow_nan):
        raise InputError(f"{what}: must be finite, got {tok!r}", file=file, key=key)
    return v


def parse_items(text: str, *, file: str, mission_type: int) -> list[MissionItem]:
    """Items of a QGC WPL 110 text (INDEX kept as seq); :class:`InputError` on any defect."""
    lines = text.split("\n")
    if lines[0].strip() != HEADER:
        raise InputError(f"expected header {HEADER!r}, got {lines[0].strip()[:40]!r}",
                         file=file, key="line 1")
    items: list[MissionItem] = []
    for n, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        key = f"line {n}"
        cols = line.split()
        if len(cols) != 12:
            raise InputError(f"expected 12 columns, got {len(cols)}", file=file, key=key)
        index = _parse_int(cols[0], lo=0, hi=65535, what="INDEX", file=file, key=key)
        if index != len(items):
            raise InputError(f"INDEX {index} out of sequence (expected {len(items)})",
                             file=file, key=key)
        current = _parse_int(cols[1], lo=0, hi=1, what="CURRENT_WP", file=file, key=key)
        frame = _parse_int(cols[2], lo=0, hi=255, what="COORD_FRAME", file=file, key=key)
        command = _parse_int(cols[3], lo=0, hi=65535, what="COMMAND", file=file, key=key)
        params = [_parse_float(cols[4 + k], allow_nan=True, what=f"PARAM{k + 1}", file=file,
                               key=key) for k in range(4)]
        lat = _parse_float(cols[8], allow_nan=False, what="LAT", file=file, key=key)
        lon = _parse_float(cols[9], allow_nan=False, what="LON", file=file, key=key)
        alt = _parse_float(cols[10], allow_nan=False, what="ALT", file=file, key=key)
        auto = _parse_int(cols[11], lo=0, hi=1, what="AUTOCONTINUE", file=file, key=key)
        if frame in GLOBAL_FRAMES and (abs(lat) > 90.0 or abs(lon) > 180.0):
            raise InputError(f"latitude/longitude out of range: {lat}, {lon}", file=file, key=key)
        lat_e7, lon_e7 = deg_to_e7(lat), deg_to_e7(lon)
        if abs(lat_e7) > _INT32_MAX or abs(lon_e7) > _INT32_MAX:
            raise InputError(f"x/y do not fit MISSION_ITEM_INT: {lat}, {lon}", file=file, key=key)
        items.append(MissionItem(
            seq=index, command=command, frame=frame, param1=params[0], param2=params[1],
            param3=params[2], param4=params[3], lat_e7=lat_e7, lon_e7=lon_e7, alt_m=alt,
            current=current, autocontinue=auto, mission_type=mission_type))
    return items


def read(path: str | os.PathLike[str], *, autopilot: Autopilot = "ardupilot") -> Mission:
    """Read a mission written by :func:`write` (or any QGC WPL 110 file) back into a
    :class:`Mission`; ``autopilot`` says whether line 0 is transferred ("ardupilot") or
    only the planned home ("px4")."""
    name = str(path)
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot must be 'ardupilot' or 'px4', got {autopilot!r}")
    items = parse_items(read_text(path), file=name, mission_type=MAV_MISSION_TYPE_MISSION)
    if not items:
        raise InputError("no mission items (the home line is missing)", file=name, key="line 2")
    home = items[0]
    if home.frame not in GLOBAL_FRAMES:
        raise InputError(f"the home line (INDEX 0) must have a global frame, got {home.frame}",
                         file=name, key="line 2")
    if autopilot == "px4":
        items = [replace(it, seq=it.seq - 1) for it in items[1:]]
    return Mission(items=tuple(items), home_lat_deg=home.lat_e7 / 1e7,
                   home_lon_deg=home.lon_e7 / 1e7, home_alt_m=home.alt_m, autopilot=autopilot)


def read_fence(path: str | os.PathLike[str]) -> tuple[MissionItem, ...]:
    """Fence items (mission_type FENCE) from a file written by :func:`write_fence`."""
    return tuple(parse_items(read_text(path), file=str(path),
                             mission_type=MAV_MISSION_TYPE_FENCE))
