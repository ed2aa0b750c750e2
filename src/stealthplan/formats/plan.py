"""QGroundControl ``.plan`` files (JSON; fileType "Plan", version 1, mission version 2).

The mission's ``items`` are SimpleItems without the home item: QGC carries home as
``plannedHomePosition`` [lat, lon, alt AMSL] and numbers items from 1 (``doJumpId``). For
ArduPilot, reading rebuilds the transferred seq-0 home item from it. ``geoFence`` holds the
fence list as polygons (and circles), ``rallyPoints`` the rally list; both are always
written. NaN params are written as null, as QGC does. Keys are sorted and indented by four
spaces like QGC's own output.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from typing import Any

from ..errors import InputError
from ..mission import (
    GLOBAL_FRAMES,
    LOCATION_COMMANDS,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_RALLY,
    MAV_TYPE_FIXED_WING,
    MAV_TYPE_QUADROTOR,
    MAV_TYPE_VTOL_QUADROTOR,
    Autopilot,
    Mission,
    MissionItem,
    deg_to_e7,
    fence_items,
)
from .text import atomic_write_bytes, read_text

#: .plan firmwareType: a MAV_AUTOPILOT.
FIRMWARE_TYPE: dict[Autopilot, int] = {"ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       "px4": MAV_AUTOPILOT_PX4}
#: .plan vehicleType: a MAV_TYPE.
VEHICLE_TYPE = {"fixed_wing": MAV_TYPE_FIXED_WING, "quadrotor": MAV_TYPE_QUADROTOR,
                "vtol": MAV_TYPE_VTOL_QUADROTOR}
#: QGroundControlQmlGlobal::AltMode by MAV_FRAME: 1 relative, 2 absolute, 4 terrain frame.
ALTITUDE_MODE = {MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_INT: 2, MAV_FRAME_GLOBAL_RELATIVE_ALT: 1,
                 MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 1, MAV_FRAME_GLOBAL_TERRAIN_ALT: 4,
                 MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: 4}
DEFAULT_HOVER_SPEED_MPS = 5.0
DEFAULT_CRUISE_SPEED_MPS = 15.0
_INT32_MAX = 2**31 - 1


def _num(x: float) -> float | int | None:
    """JSON number for ``x``: null for NaN (QGC's convention), ints for integral values."""
    if math.isnan(x):
        return None
    return float(x)


def _item_json(it: MissionItem, jump_id: int) -> dict[str, Any]:
    obj: dict[str, Any] = {
        "autoContinue": bool(it.autocontinue),
        "command": it.command,
        "doJumpId": jump_id,
        "frame": it.frame,
        "params": [_num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                   it.lat_e7 / 1e7, it.lon_e7 / 1e7, _num(it.alt_m)],
        "type": "SimpleItem",
    }
    if it.command in LOCATION_COMMANDS and it.frame in ALTITUDE_MODE:
        obj["AMSLAltAboveTerrain"] = None
        obj["Altitude"] = _num(it.alt_m)
        obj["AltitudeMode"] = ALTITUDE_MODE[it.frame]
    return obj


def _fence_json(fence: tuple[MissionItem, ...]) -> dict[str, Any]:
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    k = 0
    while k < len(fence):
        it = fence[k]
        if it.command in (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                          MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
            count = int(it.param1)
            group = fence[k:k + count]
            if count < 3 or len(group) != count or any(g.command != it.command for g in group):
                raise ValueError(f"fence item {k}: polygon of {it.param1} vertices is malformed")
            polygons.append({
                "inclusion": it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                "polygon": [[g.lat_e7 / 1e7, g.lon_e7 / 1e7] for g in group],
                "version": 1,
            })
            k += count
        elif it.command in (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                            MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION):
            circles.append({
                "circle": {"center": [it.lat_e7 / 1e7, it.lon_e7 / 1e7], "radius": it.param1},
                "inclusion": it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                "version": 1,
            })
            k += 1
        else:
            raise ValueError(f"fence item {k}: command {it.command} has no .plan form")
    return {"circles": circles, "polygons": polygons, "version": 2}


def to_json(mission: Mission) -> dict[str, Any]:
    """The .plan document for ``mission`` as a JSON-ready dict."""
    if mission.autopilot not in FIRMWARE_TYPE:
        raise ValueError(f"unknown autopilot {mission.autopilot!r}")
    items = list(mission.items)
    if mission.autopilot == "ardupilot":
        if not items or items[0].seq != 0:
            raise ValueError("an ArduPilot mission starts with the home item at seq 0")
        items = items[1:]
    speeds = [it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    cruise = speeds[0] if speeds else DEFAULT_CRUISE_SPEED_MPS
    home = [mission.home_lat_deg, mission.home_lon_deg, mission.home_alt_m]
    return {
        "fileType": "Plan",
        "geoFence": _fence_json(mission.fence),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": cruise,
            "firmwareType": FIRMWARE_TYPE[mission.autopilot],
            "globalPlanAltitudeMode": 0,
            "hoverSpeed": DEFAULT_HOVER_SPEED_MPS,
            "items": [_item_json(it, k + 1) for k, it in enumerate(items)],
            "plannedHomePosition": home,
            "vehicleType": VEHICLE_TYPE.get(mission.vehicle, 1),
            "version": 2,
        },
        "rallyPoints": {
            "points": [[r.lat_e7 / 1e7, r.lon_e7 / 1e7, r.alt_m] for r in mission.rally],
            "version": 2,
        },
        "version": 1,
    }


def dumps(mission: Mission) -> str:
    """The .plan text for ``mission``."""
    return json.dumps(to_json(mission), indent=4, sort_keys=True, allow_nan=False) + "\n"


def write(path: str | os.PathLike[str], mission: Mission) -> None:
    """Write ``mission`` as a QGroundControl .plan file (atomically)."""
    atomic_write_bytes(path, dumps(mission).encode("utf-8"))


# --------------------------------------------------------------------------- reading

class _Doc:
    """Typed access to the parsed JSON, naming the JSON key path in every error."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, key: str, msg: str) -> InputError:
        return InputError(msg, file=self.file, key=key)

    def obj(self, parent: Any, name: str, key: str) -> dict[str, Any]:
        v = self.get(parent, name, key)
        if not isinstance(v, dict):
            raise self.fail(key, f"expected an object, got {type(v).__name__}")
        return v

    def arr(self, parent: Any, name: str | int, key: str) -> list[Any]:
        v = self.get(parent, name, key)
        if not isinstance(v, list):
            raise self.fail(key, f"expected an array, got {type(v).__name__}")
        return v

    def get(self, parent: Any, name: str | int, key: str) -> Any:
        if isinstance(name, int):
            return parent[name]
        if name not in parent:
            raise self.fail(key, "missing key")
        return parent[name]

    def number(self, v: Any, key: str, *, nullable: bool = False) -> float:
        if v is None and nullable:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(key, f"expected a number, got {json.dumps(v)[:30]}")
        f = float(v)
        if not math.isfinite(f):
            raise self.fail(key, f"must be finite, got {v}")
        return f

    def integer(self, v: Any, key: str, lo: int, hi: int) -> int:
        f = self.number(v, key)
        if f != int(f) or not lo <= f <= hi:
            raise self.fail(key, f"expected an integer in [{lo}, {hi}], got {v}")
        return int(f)

    def boolean(self, v: Any, key: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(key, f"expected true or false, got {json.dumps(v)[:30]}")
        return v

    def latlon(self, lat: float, lon: float, key: str) -> tuple[int, int]:
        if abs(lat) > 90.0 or abs(lon) > 180.0:
            raise self.fail(key, f"latitude/longitude out of range: {lat}, {lon}")
        return deg_to_e7(lat), deg_to_e7(lon)


def _read_item(doc: _Doc, raw: Any, key: str, seq: int) -> MissionItem:
    if not isinstance(raw, dict):
        raise doc.fail(key, f"expected an object, got {type(raw).__name__}")
    kind = doc.get(raw, "type", f"{key}.type")
    if kind != "SimpleItem":
        raise doc.fail(f"{key}.type", f"only SimpleItem is supported, got {json.dumps(kind)}")
    command = doc.integer(doc.get(raw, "command", f"{key}.command"), f"{key}.command", 0, 65535)
    frame = doc.integer(doc.get(raw, "frame", f"{key}.frame"), f"{key}.frame", 0, 255)
    auto = doc.boolean(doc.get(raw, "autoContinue", f"{key}.autoContinue"),
                       f"{key}.autoContinue")
    if "doJumpId" in raw:
        doc.integer(raw["doJumpId"], f"{key}.doJumpId", 0, 65535)
    params = doc.arr(raw, "params", f"{key}.params")
    if len(params) != 7:
        raise doc.fail(f"{key}.params", f"expected 7 params, got {len(params)}")
    p = [doc.number(params[k], f"{key}.params[{k}]", nullable=True) for k in range(4)]
    # Position params may be null only where they are not a position (QGC writes 0 there).
    positional = frame in GLOBAL_FRAMES
    xyz = [doc.number(params[k], f"{key}.params[{k}]", nullable=not positional)
           for k in range(4, 7)]
    xyz = [0.0 if math.isnan(v) else v for v in xyz]
    if positional:
        lat_e7, lon_e7 = doc.latlon(xyz[0], xyz[1], f"{key}.params")
    else:
        lat_e7, lon_e7 = deg_to_e7(xyz[0]), deg_to_e7(xyz[1])
        if abs(lat_e7) > _INT32_MAX or abs(lon_e7) > _INT32_MAX:
            raise doc.fail(f"{key}.params", "params[4]/params[5] do not fit MISSION_ITEM_INT")
    return MissionItem(seq=seq, command=command, frame=frame, param1=p[0], param2=p[1],
                       param3=p[2], param4=p[3], lat_e7=lat_e7, lon_e7=lon_e7, alt_m=xyz[2],
                       autocontinue=int(auto))


def _inclusion(doc: _Doc, shape: Any, key: str) -> bool:
    """The ``inclusion`` flag of the geoFence polygon or circle object ``shape`` at ``key``."""
    if not isinstance(shape, dict):
        raise doc.fail(key, f"expected an object, got {type(shape).__name__}")
    return doc.boolean(doc.get(shape, "inclusion", f"{key}.inclusion"), f"{key}.inclusion")


def _read_fence(doc: _Doc, root: dict[str, Any]) -> tuple[MissionItem, ...]:
    fence = doc.obj(root, "geoFence", "geoFence")
    items: list[MissionItem] = []
    for k, poly in enumerate(doc.arr(fence, "polygons", "geoFence.polygons")):
        key = f"geoFence.polygons[{k}]"
        inclusion = _inclusion(doc, poly, key)
        verts = doc.arr(poly, "polygon", f"{key}.polygon")
        if len(verts) < 3:
            raise doc.fail(f"{key}.polygon", f"a polygon needs >= 3 vertices, got {len(verts)}")
        ll: list[tuple[float, float]] = []
        for v, vert in enumerate(verts):
            vk = f"{key}.polygon[{v}]"
            if not isinstance(vert, list) or len(vert) != 2:
                raise doc.fail(vk, "expected [lat, lon]")
            lat, lon = doc.number(vert[0], vk), doc.number(vert[1], vk)
            doc.latlon(lat, lon, vk)
            ll.append((lat, lon))
        for it in fence_items([ll], inclusion=inclusion):
            items.append(replace(it, seq=len(items)))
    for k, circ in enumerate(doc.arr(fence, "circles", "geoFence.circles")):
        key = f"geoFence.circles[{k}]"
        inclusion = _inclusion(doc, circ, key)
        c = doc.obj(circ, "circle", f"{key}.circle")
        centre = doc.arr(c, "center", f"{key}.circle.center")
        if len(centre) != 2:
            raise doc.fail(f"{key}.circle.center", "expected [lat, lon]")
        lat = doc.number(centre[0], f"{key}.circle.center")
        lon = doc.number(centre[1], f"{key}.circle.center")
        lat_e7, lon_e7 = doc.latlon(lat, lon, f"{key}.circle.center")
        radius = doc.number(doc.get(c, "radius", f"{key}.circle.radius"), f"{key}.circle.radius")
        if radius <= 0:
            raise doc.fail(f"{key}.circle.radius", f"must be > 0, got {radius}")
        cmd = (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion
               else MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
        items.append(MissionItem(seq=len(items), command=cmd, frame=MAV_FRAME_GLOBAL,
                                 param1=radius, lat_e7=lat_e7, lon_e7=lon_e7, autocontinue=0,
                                 mission_type=MAV_MISSION_TYPE_FENCE))
    return tuple(items)


def _read_rally(doc: _Doc, root: dict[str, Any]) -> tuple[MissionItem, ...]:
    rally = doc.obj(root, "rallyPoints", "rallyPoints")
    items: list[MissionItem] = []
    for k, pt in enumerate(doc.arr(rally, "points", "rallyPoints.points")):
        key = f"rallyPoints.points[{k}]"
        if not isinstance(pt, list) or len(pt) != 3:
            raise doc.fail(key, "expected [lat, lon, alt]")
        lat, lon, alt = (doc.number(v, key) for v in pt)
        lat_e7, lon_e7 = doc.latlon(lat, lon, key)
        items.append(MissionItem(seq=k, command=MAV_CMD_NAV_RALLY_POINT,
                                 frame=MAV_FRAME_GLOBAL_RELATIVE_ALT, lat_e7=lat_e7,
                                 lon_e7=lon_e7, alt_m=alt, mission_type=MAV_MISSION_TYPE_RALLY))
    return tuple(items)


def _parse(doc: _Doc, root: Any) -> Mission:
    if not isinstance(root, dict):
        raise doc.fail("(root)", f"expected a JSON object, got {type(root).__name__}")
    if doc.get(root, "fileType", "fileType") != "Plan":
        raise doc.fail("fileType", f"expected \"Plan\", got {json.dumps(root['fileType'])[:30]}")
    if doc.integer(doc.get(root, "version", "version"), "version", 0, 1000) != 1:
        raise doc.fail("version", f"only version 1 is supported, got {root['version']}")
    mis = doc.obj(root, "mission", "mission")
    if doc.integer(doc.get(mis, "version", "mission.version"), "mission.version", 0, 1000) != 2:
        raise doc.fail("mission.version", f"only version 2 is supported, got {mis['version']}")
    fw = doc.integer(doc.get(mis, "firmwareType", "mission.firmwareType"),
                     "mission.firmwareType", 0, 1000)
    autopilot = {v: k for k, v in FIRMWARE_TYPE.items()}.get(fw)
    if autopilot is None:
        raise doc.fail("mission.firmwareType",
                       f"expected 3 (ArduPilot) or 12 (PX4), got {fw}")
    vehicle = "fixed_wing"
    if "vehicleType" in mis:
        vt = doc.integer(mis["vehicleType"], "mission.vehicleType", 0, 1000)
        vehicle = {v: k for k, v in VEHICLE_TYPE.items()}.get(vt, "fixed_wing")
    for opt in ("cruiseSpeed", "hoverSpeed"):
        if opt in mis:
            doc.number(mis[opt], f"mission.{opt}")
    home = doc.arr(mis, "plannedHomePosition", "mission.plannedHomePosition")
    if len(home) != 3:
        raise doc.fail("mission.plannedHomePosition", "expected [lat, lon, alt]")
    h_lat, h_lon, h_alt = (doc.number(v, "mission.plannedHomePosition") for v in home)
    h_lat_e7, h_lon_e7 = doc.latlon(h_lat, h_lon, "mission.plannedHomePosition")
    raw_items = doc.arr(mis, "items", "mission.items")
    first = 1 if autopilot == "ardupilot" else 0
    items = [_read_item(doc, raw, f"mission.items[{k}]", first + k)
             for k, raw in enumerate(raw_items)]
    if autopilot == "ardupilot":
        items.insert(0, MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL,
                                    lat_e7=h_lat_e7, lon_e7=h_lon_e7, alt_m=h_alt))
    return Mission(items=tuple(items), home_lat_deg=h_lat, home_lon_deg=h_lon, home_alt_m=h_alt,
                   fence=_read_fence(doc, root), rally=_read_rally(doc, root),
                   autopilot=autopilot, vehicle=vehicle)


def read(path: str | os.PathLike[str]) -> Mission:
    """Read a .plan file into a :class:`Mission` (ArduPilot: home rebuilt as seq 0)."""
    name = str(path)
    text = read_text(path)
    try:
        root = json.loads(text, parse_constant=lambda c: _bad_constant(name, c))
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", file=name,
                         key=f"line {exc.lineno}") from None
    except RecursionError:
        raise InputError("invalid JSON: nested too deeply", file=name) from None
    except InputError:
        raise
    except ValueError as exc:  # e.g. an integer literal beyond int_max_str_digits
        raise InputError(f"invalid JSON: {exc}", file=name) from None
    doc = _Doc(name)
    return _parse(doc, root)


def _bad_constant(file: str, name: str) -> Any:
    raise InputError(f"{name} is not valid JSON (use null for NaN)", file=file)
