"""Golden files: a fixed Mission written by every writer must match tests/data/golden/ byte
for byte. After an intended format change, regenerate with
``STEALTHPLAN_REGEN_GOLDEN=1 PYTHONPATH=src python3 -m pytest tests/test_formats_golden.py``
(it fails, naming the files it rewrote) and review the diff.

These are regression locks: the bytes are our own writers' output, so by themselves they say
only that nothing changed, not that it was right. Beside each lock is an independent oracle
that reads the golden file without our readers: pymavlink's own mission loader
(``mavwp.MAVWPLoader``) for the .waypoints files, a JSON schema of the QGroundControl plan
format (its documented fields and types) plus plain ``json`` for the .plan files, and the
RFC 7946 structure for path.geojson; each checks the values against the fixed Mission."""

from __future__ import annotations

import json
import os
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from pymavlink import mavwp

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
    """The writers' output now against the golden files as committed. With
    STEALTHPLAN_REGEN_GOLDEN=1 the files that differ are rewritten and the test still fails,
    naming them, so a regeneration is never a green run: review the diff, rerun without it."""
    names = write_all(tmp_path)
    differ = [name for name in names
              if not (GOLDEN / name).exists()
              or (tmp_path / name).read_bytes() != (GOLDEN / name).read_bytes()]
    if REGEN:
        for name in differ:
            (GOLDEN / name).write_bytes((tmp_path / name).read_bytes())
    assert not differ, (f"{', '.join(differ)} differ from tests/data/golden/"
                        + (" (rewritten: review the diff)" if REGEN else ""))


@pytest.mark.parametrize("name, autopilot", [("ardupilot.waypoints", "ardupilot"),
                                             ("px4.waypoints", "px4")])
def test_golden_files_read_back(name, autopilot):
    m = fixed_mission(autopilot)
    back = waypoints.read(GOLDEN / name, autopilot=autopilot)
    assert back.items == m.items
    assert plan.read(GOLDEN / f"{autopilot}.plan") == m
    assert waypoints.read_fence(GOLDEN / "ardupilot.fence.waypoints") == m.fence


# ------------------------------------------------------------------- independent oracles


@pytest.mark.parametrize("name, autopilot", [("ardupilot.waypoints", "ardupilot"),
                                             ("px4.waypoints", "px4"),
                                             ("ardupilot.fence.waypoints", "fence")])
def test_golden_waypoints_by_pymavlink_loader(name: str, autopilot: str) -> None:
    """pymavlink's MAVWPLoader (MAVProxy's) reads each golden .waypoints file into the fixed
    mission's items, field by field."""
    m = fixed_mission("ardupilot" if autopilot == "fence" else autopilot)
    want = m.fence if autopilot == "fence" else m.items
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(GOLDEN / name))
    got = [loader.wp(i) for i in range(n)]
    if autopilot == "px4":  # its line 0 is the planned home, not an item (QGC does the same)
        got = got[1:]
    assert len(got) == len(want)
    for w, it in zip(got, want, strict=True):
        assert (w.frame, w.command, w.autocontinue) == (it.frame, it.command, it.autocontinue)
        assert [w.param1, w.param2, w.param3, w.param4] == pytest.approx(
            [it.param1, it.param2, it.param3, it.param4], abs=1e-6)
        assert w.x == pytest.approx(it.lat_e7 / 1e7, abs=1e-9)
        assert w.y == pytest.approx(it.lon_e7 / 1e7, abs=1e-9)
        assert w.z == pytest.approx(it.alt_m, abs=1e-4)


#: The QGroundControl plan format as its developer guide documents it (file_formats/plan):
#: top level, mission, SimpleItem, geoFence polygons and circles, rally points.
POINT = {"type": "array", "items": {"type": "number"}}
QGC_PLAN_SCHEMA = {
    "type": "object",
    "required": ["fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"],
    "properties": {
        "fileType": {"const": "Plan"},
        "version": {"const": 1},
        "groundStation": {"type": "string"},
        "mission": {
            "type": "object",
            "required": ["version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                         "plannedHomePosition", "items"],
            "properties": {
                "version": {"const": 2},
                "firmwareType": {"type": "integer"},
                "vehicleType": {"type": "integer"},
                "cruiseSpeed": {"type": "number"},
                "hoverSpeed": {"type": "number"},
                "globalPlanAltitudeMode": {"type": "integer"},
                "plannedHomePosition": {**POINT, "minItems": 3, "maxItems": 3},
                "items": {"type": "array", "minItems": 1, "items": {
                    "type": "object",
                    "required": ["type", "command", "frame", "params", "autoContinue",
                                 "doJumpId"],
                    "properties": {
                        "type": {"const": "SimpleItem"},
                        "command": {"type": "integer"},
                        "frame": {"type": "integer"},
                        "params": {"type": "array", "minItems": 7, "maxItems": 7,
                                   "items": {"type": ["number", "null"]}},
                        "autoContinue": {"type": "boolean"},
                        "doJumpId": {"type": "integer", "minimum": 1},
                        "AltitudeMode": {"type": "integer"},
                        "Altitude": {"type": "number"},
                        "AMSLAltAboveTerrain": {"type": ["number", "null"]},
                    },
                }},
            },
        },
        "geoFence": {
            "type": "object", "required": ["version", "polygons", "circles"],
            "properties": {
                "version": {"const": 2},
                "polygons": {"type": "array", "items": {
                    "type": "object", "required": ["polygon", "inclusion", "version"],
                    "properties": {"polygon": {"type": "array", "minItems": 3,
                                               "items": {**POINT, "minItems": 2,
                                                         "maxItems": 2}},
                                   "inclusion": {"type": "boolean"},
                                   "version": {"const": 1}}}},
                "circles": {"type": "array", "items": {
                    "type": "object", "required": ["circle", "inclusion", "version"]}},
            },
        },
        "rallyPoints": {
            "type": "object", "required": ["version", "points"],
            "properties": {"version": {"const": 2},
                           "points": {"type": "array",
                                      "items": {**POINT, "minItems": 3, "maxItems": 3}}},
        },
    },
}


@pytest.mark.parametrize("autopilot, firmware", [("ardupilot", 3), ("px4", 12)])
def test_golden_plan_by_qgc_schema(autopilot: str, firmware: int) -> None:
    """Each golden .plan is valid against the QGC plan schema, and its plain JSON values are
    the fixed mission's: home, every item's command, frame and params, the fence polygon."""
    doc = json.loads((GOLDEN / f"{autopilot}.plan").read_text())
    jsonschema.validate(doc, QGC_PLAN_SCHEMA)
    m = fixed_mission(autopilot)
    mis = doc["mission"]
    assert mis["firmwareType"] == firmware
    assert mis["plannedHomePosition"] == pytest.approx([36.52, -84.38, 301.25])
    items = m.items[1:] if autopilot == "ardupilot" else m.items  # seq 0 home: the planned home
    assert [it["doJumpId"] for it in mis["items"]] == list(range(1, len(items) + 1))
    for got, it in zip(mis["items"], items, strict=True):
        assert (got["command"], got["frame"]) == (it.command, it.frame)
        p = [np.nan if v is None else v for v in got["params"]]
        assert p[:4] == pytest.approx([it.param1, it.param2, it.param3, it.param4], nan_ok=True)
        if it.lat_e7 or it.lon_e7:
            assert p[4:6] == pytest.approx([it.lat_e7 / 1e7, it.lon_e7 / 1e7], abs=1e-9)
        assert p[6] == pytest.approx(it.alt_m, abs=1e-4)
    (poly,) = doc["geoFence"]["polygons"]
    assert poly["inclusion"] is False
    assert np.allclose(poly["polygon"], POLY, atol=1e-9)


def test_golden_geojson_is_rfc7946() -> None:
    """path.geojson: a FeatureCollection of valid geometries, positions [lon, lat] in range,
    polygons closed (RFC 7946 sections 3.1.6, 3.3, 9)."""
    doc = json.loads((GOLDEN / "path.geojson").read_text())
    assert doc["type"] == "FeatureCollection" and doc["features"]
    positions = []
    for f in doc["features"]:
        assert f["type"] == "Feature" and "properties" in f
        g = f["geometry"]
        if g["type"] == "Point":
            positions.append(g["coordinates"])
        elif g["type"] == "LineString":
            assert len(g["coordinates"]) >= 2
            positions += g["coordinates"]
        elif g["type"] == "Polygon":
            for ring in g["coordinates"]:
                assert len(ring) >= 4 and ring[0] == ring[-1]
                positions += ring
        else:
            raise AssertionError(f"unexpected geometry {g['type']}")
    pos = np.array(positions)
    assert np.all(np.abs(pos[:, 0]) <= 180.0) and np.all(np.abs(pos[:, 1]) <= 90.0)
    # the fixed waypoints are there, as [lon, lat]
    for lat, lon in WP:
        assert np.min(np.hypot(pos[:, 0] - lon, pos[:, 1] - lat)) < 1e-7
