"""path.geojson: RFC 7946 order and structure, round trip, malformed input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stealthplan.errors import InputError
from stealthplan.formats import geojson
from stealthplan.formats.geojson import PathLayers, RadarMark

BAD = Path(__file__).parent / "data" / "bad"


def layers():
    line = np.column_stack([np.linspace(36.5, 36.6, 7), np.linspace(-84.4, -84.2, 7)])
    return PathLayers(
        name="demo", grid_path_latlon=line, spline_latlon=line[::2],
        waypoints_latlon=line[[0, 3, 6]], waypoint_seq=(3, 4, 5),
        waypoint_alt_m=(520.0, 520.0, 520.0), start_latlon=(36.5, -84.4),
        goal_latlon=(36.6, -84.2), radars=(RadarMark(36.55, -84.3, 6000.0, "r1"),),
        high_risk_polygons_latlon=(np.array([[36.55, -84.31], [36.55, -84.29],
                                             [36.56, -84.30]]),))


def test_structure_and_lonlat_order(tmp_path):
    p = tmp_path / "path.geojson"
    geojson.write(p, layers())
    d = json.loads(p.read_text())
    assert d["type"] == "FeatureCollection"
    names = [f["properties"]["name"] for f in d["features"]]
    assert names == ["grid_path", "spline", "waypoint", "waypoint", "waypoint", "start", "goal",
                     "radar", "high_risk"]
    start = d["features"][5]["geometry"]
    assert start == {"type": "Point", "coordinates": [-84.4, 36.5]}  # [lon, lat]
    wp = d["features"][3]["properties"]
    assert wp["seq"] == 4 and wp["alt_m"] == 520.0
    assert d["features"][7]["properties"]["range_m"] == 6000.0
    ring = d["features"][8]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 4
    area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring[:-1], ring[1:],
                                                                   strict=True))
    assert area2 > 0  # RFC 7946 right-hand rule: exterior rings counter-clockwise


def test_round_trip(tmp_path):
    p = tmp_path / "path.geojson"
    a = layers()
    geojson.write(p, a)
    b = geojson.read(p)
    for name in ("grid_path_latlon", "spline_latlon", "waypoints_latlon"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (b.waypoint_seq, b.waypoint_alt_m) == (a.waypoint_seq, a.waypoint_alt_m)
    assert (b.start_latlon, b.goal_latlon, b.radars, b.name) == (
        a.start_latlon, a.goal_latlon, a.radars, a.name)
    assert len(b.high_risk_polygons_latlon) == 1
    assert {tuple(v) for v in b.high_risk_polygons_latlon[0]} == {
        tuple(v) for v in a.high_risk_polygons_latlon[0]}


@pytest.mark.parametrize("name, key", [
    ("empty.geojson", "line 1"), ("not_collection.geojson", "type"),
    ("lonlat_out_of_range.geojson", "features[0].geometry.coordinates[0]"),
    ("open_ring.geojson", "features[0].geometry.coordinates[0]")])
def test_malformed(name, key):
    with pytest.raises(InputError) as exc:
        geojson.read(BAD / name)
    assert exc.value.key == key and exc.value.file == str(BAD / name)
