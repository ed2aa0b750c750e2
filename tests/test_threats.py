"""Threats and no-fly zones from GIS files (issue 26): the readers against files as Google
Earth, QGIS, GDAL (shapefile) and a spreadsheet write them (tests/data/threats/README.md),
the same plan inline or from files, a route forced round a zone, and every bad input as
exit 2 naming the file and the feature."""

from __future__ import annotations

import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from stealthplan.cli import main
from stealthplan.pipeline import PlanResult, plan_mission
from stealthplan.scenario import Scenario, ZoneSpec, load_scenario

DATA = Path(__file__).resolve().parent / "data" / "threats"

TERRAIN = """\
name = "zones"
[terrain]
synthetic = "hills"
seed = 3
size = [60, 60]
cell_size_m = 100.0
origin = { lat = 36.50, lon = -84.40 }
base_m = 100.0
relief_m = 50.0
[flight]
threshold_altitude_m = 600.0
clearance_m = 20.0
speed_mps = 25.0
max_bank_deg = 30.0
[start]
x_m = 500.0
y_m = 500.0
[goal]
x_m = 5500.0
y_m = 5500.0
"""

INLINE_RADARS = """
[[radar]]
name = "SR-1"
lat = 36.54686
lon = -84.396649
height_agl_m = 12.0
detection_range_m = 1200.0

[[radar]]
name = "SR-2"
lat = 36.507196
lon = -84.344186
height_agl_m = 15.0
detection_range_m = 1000.0
"""

AIRBASE = [[36.540551, -84.383249], [36.513514, -84.372091], [36.522518, -84.349757],
           [36.540546, -84.360913]]
RANGE_1 = [[36.522529, -84.392184], [36.522528, -84.389951], [36.524331, -84.389951]]
RANGE_2 = [[36.536033, -84.344165], [36.536031, -84.339698], [36.539636, -84.339695]]

INLINE_ZONES = f"""
[[no_fly]]
name = "Airbase"
polygon = {AIRBASE}

[[no_fly]]
name = "Range part 1"
floor_m = 0.0
ceiling_m = 2000.0
polygon = {RANGE_1}

[[no_fly]]
name = "Range part 2"
floor_m = 0.0
ceiling_m = 2000.0
polygon = {RANGE_2}
"""

RENAME = """
[threats.rename]
range_km = "detection_range_km"
height_ft = "height_agl_ft"
site = "name"
"""


def scenario_in(tmp: Path, body: str, files: tuple[str, ...] = ()) -> Path:
    """A scenario file in ``tmp`` with ``body`` after the terrain, the fixtures copied."""
    for f in DATA.iterdir():
        shutil.copy(f, tmp / f.name)
    p = tmp / "scenario.toml"
    p.write_text(TERRAIN + body)
    return p


def files_block(*files: str) -> str:
    return "\n[threats]\nfiles = [" + ", ".join(f'"{f}"' for f in files) + "]\n"


# ------------------------------------------------------------------------ the independent test

def seg_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    ab = b - a
    t = 0.0 if not ab.any() else min(max(float(np.dot(p - a, ab) / np.dot(ab, ab)), 0.0), 1.0)
    return float(np.hypot(*(a + t * ab - p)))


def segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return (o1 * o2 <= 0) and (o3 * o4 <= 0)


def point_in_ring(p: np.ndarray, ring: np.ndarray) -> bool:
    inside = False
    k = len(ring)
    for i in range(k):
        a, b = ring[i], ring[(i + 1) % k]
        if (a[1] > p[1]) != (b[1] > p[1]):
            x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if p[0] < x:
                inside = not inside
    return inside


def polyline_zone_distance(line: np.ndarray, ring: np.ndarray) -> float:
    """Distance of a polyline from a polygon (0 if it enters), by brute force."""
    best = math.inf
    for i in range(len(line) - 1):
        a, b = line[i], line[i + 1]
        if point_in_ring(a, ring) or point_in_ring(b, ring):
            return 0.0
        for j in range(len(ring)):
            c, d = ring[j], ring[(j + 1) % len(ring)]
            if segments_cross(a, b, c, d):
                return 0.0
            best = min(best, seg_point_distance(a, b, c), seg_point_distance(c, d, a),
                       seg_point_distance(c, d, b))
    return best


def local_ring(result: PlanResult, latlon: list[list[float]]) -> np.ndarray:
    ll = np.asarray(latlon)
    x, y = result.world.terrain.frame.from_wgs84(ll[:, 0], ll[:, 1])
    return np.column_stack([x, y])


# ------------------------------------------------------------------------ readers

def zone_key(z: ZoneSpec) -> tuple:
    return (z.name, z.floor_m, z.ceiling_m, z.centre, z.radius_m,
            tuple((v.lat_deg, v.lon_deg) for v in z.vertices))


def rotate_to(z: ZoneSpec, first: tuple[float, float]) -> list[tuple[float, float]]:
    """The ring as (lat, lon), counter-clockwise in lat/lon order-free form from ``first``."""
    pts = [(v.lat_deg, v.lon_deg) for v in z.vertices]
    if polygon_area(pts) < 0:
        pts = pts[::-1]
    k = min(range(len(pts)), key=lambda i: math.dist(pts[i], first))
    return pts[k:] + pts[:k]


def polygon_area(pts: list[tuple[float, float]]) -> float:
    return 0.5 * sum(a[1] * b[0] - b[1] * a[0] for a, b in zip(pts, pts[1:] + pts[:1],
                                                              strict=True))


@pytest.fixture
def inline(tmp_path: Path) -> Scenario:
    return load_scenario(scenario_in(tmp_path, INLINE_RADARS + INLINE_ZONES))


def test_kml_as_google_earth_writes_it(tmp_path: Path, inline: Scenario) -> None:
    sc = load_scenario(scenario_in(tmp_path, files_block("intel.kml")))
    assert sc.radars == inline.radars  # every field, SchemaData and Data alike
    assert [r.source for r in sc.radars] == ["intel.kml#SR-1", "intel.kml#SR-2"]
    assert [zone_key(z) for z in sc.zones] == [zone_key(z) for z in inline.zones]
    assert [z.source for z in sc.zones] == ["intel.kml#Airbase", "intel.kml#Range part 1",
                                            "intel.kml#Range part 2"]


def test_kmz_reads_as_its_kml(tmp_path: Path, inline: Scenario) -> None:
    scenario_in(tmp_path, "")
    with zipfile.ZipFile(tmp_path / "intel.kmz", "w") as z:
        z.write(tmp_path / "intel.kml", "doc.kml")
    sc = load_scenario(scenario_in(tmp_path, files_block("intel.kmz")))
    assert sc.radars == inline.radars
    assert [zone_key(z) for z in sc.zones] == [zone_key(z) for z in inline.zones]


def test_qgis_geojson_and_csv(tmp_path: Path, inline: Scenario) -> None:
    sc = load_scenario(scenario_in(tmp_path, files_block("radars.csv", "zones.geojson")))
    assert sc.radars == inline.radars
    assert [r.source for r in sc.radars] == ["radars.csv#SR-1", "radars.csv#SR-2"]
    assert [zone_key(z) for z in sc.zones] == [zone_key(z) for z in inline.zones]


def test_shapefile_in_utm_reprojected_with_renamed_columns(tmp_path: Path,
                                                           inline: Scenario) -> None:
    sc = load_scenario(scenario_in(
        tmp_path, files_block("sites_utm.shp", "restricted_utm.shp") + RENAME))
    assert [r.name for r in sc.radars] == ["SR-1", "SR-2"]
    for got, want in zip(sc.radars, inline.radars, strict=True):
        assert got.position.lat_deg == pytest.approx(want.position.lat_deg, abs=1e-9)
        assert got.position.lon_deg == pytest.approx(want.position.lon_deg, abs=1e-9)
        assert got.detection_range_m == pytest.approx(want.detection_range_m, rel=1e-12)
        assert got.height_agl_m == pytest.approx(want.height_agl_m, rel=1e-12)
    (zone,) = sc.zones
    assert zone.name == "Airbase" and zone.source == "restricted_utm.shp#Airbase"
    want_ring = [tuple(p) for p in AIRBASE]
    got_ring = rotate_to(zone, want_ring[0])
    ref = rotate_to(inline.zones[0], want_ring[0])
    assert np.allclose(got_ring, ref, atol=1e-9)


def test_geopackage_layers_in_web_mercator(tmp_path: Path, inline: Scenario) -> None:
    import pyogrio.raw
    import shapely
    from pyproj import Transformer

    tf = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    path = tmp_path / "intel.gpkg"
    pts = [shapely.Point(*tf.transform(r.position.lon_deg, r.position.lat_deg))
           for r in inline.radars]
    pyogrio.raw.write(path, np.array(shapely.to_wkb(pts), dtype=object),
                      [np.array(["SR-1", "SR-2"], dtype=object), np.array([1200.0, 1000.0]),
                       np.array([12.0, 15.0])],
                      fields=["name", "detection_range_m", "height_agl_m"], layer="radars",
                      geometry_type="Point", crs="EPSG:3857", driver="GPKG")
    poly = shapely.Polygon([tf.transform(lo, la) for la, lo in AIRBASE])
    pyogrio.raw.write(path, np.array([shapely.to_wkb(poly)], dtype=object),
                      [np.array(["Airbase"], dtype=object)], fields=["name"], layer="zones",
                      geometry_type="Polygon", crs="EPSG:3857", driver="GPKG", append=True)
    scenario_in(tmp_path, "")
    sc = load_scenario(scenario_in(tmp_path, files_block("intel.gpkg")))
    assert [r.name for r in sc.radars] == ["SR-1", "SR-2"]
    assert [r.source for r in sc.radars] == ["intel.gpkg#SR-1", "intel.gpkg#SR-2"]
    for got, want in zip(sc.radars, inline.radars, strict=True):
        assert got.position.lat_deg == pytest.approx(want.position.lat_deg, abs=1e-9)
        assert got.position.lon_deg == pytest.approx(want.position.lon_deg, abs=1e-9)
    assert [z.name for z in sc.zones] == ["Airbase"]
    assert np.allclose(rotate_to(sc.zones[0], tuple(AIRBASE[0])),
                       rotate_to(inline.zones[0], tuple(AIRBASE[0])), atol=1e-9)


def test_defaults_fill_and_attributes_win(tmp_path: Path) -> None:
    p = tmp_path / "pts.csv"
    p.write_text("lat,lon,detection_range_m\n36.52,-84.38,\n36.53,-84.37,900\n")
    sc = load_scenario(scenario_in(tmp_path, files_block("pts.csv")
                                   + "defaults = { detection_range_m = 700.0, "
                                     "height_agl_m = 25.0, masking = false }\n"))
    assert [r.detection_range_m for r in sc.radars] == [700.0, 900.0]
    assert all(r.height_agl_m == 25.0 and not r.masking for r in sc.radars)
    assert [r.name for r in sc.radars] == ["pts 1", "pts 2"]
    assert [r.source for r in sc.radars] == ["pts.csv#1", "pts.csv#2"]


def test_file_radars_follow_the_radar_tables(tmp_path: Path) -> None:
    sc = load_scenario(scenario_in(tmp_path, """
[[radar]]
name = "own"
x_m = 100.0
y_m = 100.0
detection_range_m = 300.0
""" + files_block("radars.csv", "intel.kml")))
    assert [r.name for r in sc.radars] == ["own", "SR-1", "SR-2", "SR-1", "SR-2"]
    assert [r.source for r in sc.radars][:2] == ["", "radars.csv#SR-1"]


def test_lines_and_label_pins_are_left_out_and_said(tmp_path: Path) -> None:
    (tmp_path / "mixed.geojson").write_text(
        '{"type": "FeatureCollection", "features": ['
        '{"type": "Feature", "properties": {"name": "road"}, "geometry": {"type": '
        '"LineString", "coordinates": [[-84.38, 36.52], [-84.37, 36.53]]}},'
        '{"type": "Feature", "properties": {"name": "zone"}, "geometry": {"type": '
        '"GeometryCollection", "geometries": [{"type": "Point", "coordinates": [-84.375, '
        '36.525]}, {"type": "Polygon", "coordinates": [[[-84.38, 36.52], [-84.37, 36.52], '
        '[-84.37, 36.53], [-84.38, 36.52]]]}]}}]}')
    sc = load_scenario(scenario_in(tmp_path, files_block("mixed.geojson")
                                   + "\n[[no_fly]]\nfile = \"intel.kml\"\n"))
    assert sc.radars == ()  # the pin is no radar, and neither are intel.kml's points here
    assert [z.name for z in sc.zones] == ["Airbase", "Range part 1", "Range part 2", "zone"]
    notes = "\n".join(sc.threat_notes)
    assert 'mixed.geojson: feature "road": LineString ignored' in notes
    assert 'mixed.geojson: feature "zone": its point ignored' in notes
    assert 'intel.kml: placemark "SR-1": a point in a no-fly file ignored' in notes


def test_no_fly_file_and_circle(tmp_path: Path) -> None:
    sc = load_scenario(scenario_in(tmp_path, """
[[no_fly]]
file = "zones.geojson"
ceiling_m = 3000.0

[[no_fly]]
name = "town"
circle = { x_m = 3000.0, y_m = 800.0, radius_m = 300.0 }
"""))
    assert [z.name for z in sc.zones] == ["Airbase", "Range part 1", "Range part 2", "town"]
    assert sc.zones[0].ceiling_m == 3000.0  # the table's band fills the file's nulls
    assert sc.zones[1].ceiling_m == 2000.0  # the file's own wins
    assert sc.zones[3].is_circle and sc.zones[3].radius_m == 300.0


# ------------------------------------------------------------------------ plans

@pytest.fixture(scope="module")
def plans(tmp_path_factory: pytest.TempPathFactory) -> tuple[PlanResult, PlanResult]:
    a = tmp_path_factory.mktemp("inline")
    b = tmp_path_factory.mktemp("files")
    inline = plan_mission(load_scenario(scenario_in(a, INLINE_RADARS + INLINE_ZONES)))
    files = plan_mission(load_scenario(scenario_in(b, files_block("intel.kml"))))
    return inline, files


@pytest.mark.slow
def test_same_plan_inline_or_from_files(plans: tuple[PlanResult, PlanResult]) -> None:
    inline, files = plans
    assert files.mission.items == inline.mission.items
    assert files.mission.fence == inline.mission.fence
    assert np.array_equal(files.waypoints_xy_m, inline.waypoints_xy_m)
    assert np.array_equal(files.world.passable, inline.world.passable)
    rep = files.report.as_dict()["threats"]
    assert [r["source"] for r in rep["radars"]] == ["intel.kml#SR-1", "intel.kml#SR-2"]
    assert [z["source"] for z in rep["zones"]] == [
        "intel.kml#Airbase", "intel.kml#Range part 1", "intel.kml#Range part 2"]
    assert [z["source"] for z in inline.report.as_dict()["threats"]["zones"]] == ["inline"] * 3


@pytest.mark.slow
def test_route_forced_round_the_zone_by_the_margin(plans: tuple[PlanResult, PlanResult]
                                                   ) -> None:
    result = plans[0]
    w = result.world
    margin = w.scenario.mission.track_margin_m
    airbase = local_ring(result, AIRBASE)
    straight = np.array([w.start_xy_m, w.goal_xy_m])
    assert polyline_zone_distance(straight, airbase) == 0.0  # the zone lies across it
    route = result.waypoints_xy_m
    for ring in (airbase, local_ring(result, RANGE_1), local_ring(result, RANGE_2)):
        d = polyline_zone_distance(route, ring)
        assert d >= margin, f"the route passes {d:.1f} m from a zone (margin {margin} m)"
    # the grid path and the spline too
    dense = result.trajectory.sample(5.0)
    assert polyline_zone_distance(dense, airbase) >= margin
    # the straight RTL leg home, which nobody plans, crosses the Airbase: said
    assert result.report.as_dict()["threats"]["rtl_leg_zones"] == ["Airbase"]


# ------------------------------------------------------------------------ bad input

KML_BAD = (DATA / "intel.kml").read_text().replace(
    "<SimpleData name=\"detection_range_m\">1000</SimpleData>",
    "<SimpleData name=\"detection_range_m\">five km</SimpleData>")

BAD_CASES: list[tuple[str, str, dict[str, str], str]] = [
    # (scenario body, message expected, extra files, name)
    (files_block("intel.kml"), "intel.kml: placemark \"SR-2\": detection_range_m: not a "
     "number: 'five km'", {"intel.kml": KML_BAD}, "kml-not-a-number"),
    (files_block("r.csv"), "r.csv: row \"A\": detection_range_m: must be > 0, got -5",
     {"r.csv": "name,lat,lon,detection_range_m\nA,36.52,-84.38,-5\n"}, "csv-negative"),
    (files_block("r.csv"), "r.csv: row 2: lon: not a number: 'x'",
     {"r.csv": "lat,lon,detection_range_m\n36.52,-84.38,5\n36.5,x,5\n"}, "csv-bad-lon"),
    (files_block("r.csv"), "r.csv: a threats CSV needs the columns lat,lon or x_m,y_m",
     {"r.csv": "name,range\nA,5\n"}, "csv-no-position"),
    (files_block("p.geojson"), "p.geojson: feature \"P\": detection_range_m: missing",
     {"p.geojson": '{"type": "FeatureCollection", "features": [{"type": "Feature", '
      '"properties": {"name": "P"}, "geometry": {"type": "Point", "coordinates": '
      '[-84.38, 36.52]}}]}'}, "geojson-missing-range"),
    (files_block("p.geojson"), "p.geojson: feature 1: masking: not true/false: 'maybe'",
     {"p.geojson": '{"type": "FeatureCollection", "features": [{"type": "Feature", '
      '"properties": {"masking": "maybe", "detection_range_m": 5}, "geometry": {"type": '
      '"Point", "coordinates": [-84.38, 36.52]}}]}'}, "geojson-bad-bool"),
    (files_block("z.geojson"), "z.geojson: feature \"Z\": ceiling_m: must be > floor_m",
     {"z.geojson": '{"type": "FeatureCollection", "features": [{"type": "Feature", '
      '"properties": {"name": "Z", "floor_m": 500, "ceiling_m": 100}, "geometry": {"type": '
      '"Polygon", "coordinates": [[[-84.38, 36.52], [-84.37, 36.52], [-84.37, 36.53], '
      '[-84.38, 36.52]]]}}]}'}, "geojson-band"),
    (files_block("bow.geojson"), "bow.geojson: feature \"bow\": no-fly zone 'bow' is not a "
     "simple polygon", {"bow.geojson": '{"type": "FeatureCollection", "features": [{"type": '
                        '"Feature", "properties": {"name": "bow"}, "geometry": {"type": '
                        '"Polygon", "coordinates": [[[-84.38, 36.52], [-84.37, 36.53], '
                        '[-84.37, 36.52], [-84.38, 36.53], [-84.38, 36.52]]]}}]}'},
     "self-intersecting"),
    (files_block("gone.kml"), "threats.files[0]: no such file: gone.kml", {}, "missing-file"),
    (files_block("a.txt"), "threats.files[0]: a.txt: not a supported file", {"a.txt": "x"},
     "suffix"),
    (files_block("broken.kml"), "broken.kml: cannot read", {"broken.kml": "<kml><Docu"},
     "corrupt-kml"),
    (files_block("intel.kml") + "rename = { Range = \"range_parsecs\" }\n",
     "threats.rename.Range: 'range_parsecs' is not a [[radar]] or zone key", {}, "rename"),
    (files_block("intel.kml") + "colour = 1\n", "threats.colour: unknown key", {},
     "unknown-key"),
    ("\n[[no_fly]]\nfile = \"radars.csv\"\n", "no_fly[0].file: radars.csv: not a supported "
     "file", {}, "no-fly-csv"),
    ("\n[[no_fly]]\npolygon = [[36.52, -84.38], [36.53, -84.37]]\n",
     "no_fly[0].polygon: must be an array of >= 3", {}, "two-vertices"),
    ("\n[[no_fly]]\npolygon = [[36.52, -84.38], [36.53, -84.37], [136.5, 1.0]]\n",
     "no_fly[0].polygon[2]: latitude must be in [-90, 90]", {}, "bad-latitude"),
    ("\n[[no_fly]]\ncircle = { x_m = 1.0, y_m = 1.0, radius_m = -3.0 }\n",
     "no_fly[0].circle.radius_m: must be > 0, got -3", {}, "bad-radius"),
    ("\n[[no_fly]]\ncircle = { x_m = 1.0, y_m = 1.0, radius_m = 3.0 }\nfile = \"x.kml\"\n",
     "no_fly[0].file: give exactly one of polygon, circle or file", {}, "two-kinds"),
    ("\n[[no_fly]]\nname = \"home\"\ncircle = { x_m = 600.0, y_m = 500.0, radius_m = 300.0 }\n",
     "start: inside no-fly zone 'home'", {}, "start-inside"),
    ("\n[[no_fly]]\nname = \"near\"\ncircle = { x_m = 5530.0, y_m = 5500.0, radius_m = 10.0 }"
     "\n", "goal: 20 m from no-fly zone 'near'", {}, "goal-in-margin"),
    ("\n[[no_fly]]\nfloor_m = 500.0\nceiling_m = 400.0\n"
     "circle = { x_m = 1.0, y_m = 1.0, radius_m = 3.0 }\n",
     "no_fly[0].ceiling_m: must be > floor_m (500), got 400", {}, "inline-band"),
]


@pytest.mark.parametrize(("body", "message", "extra", "case"), BAD_CASES,
                         ids=[c[3] for c in BAD_CASES])
def test_bad_input_is_exit_2_naming_file_and_feature(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, message: str,
        extra: dict[str, str], case: str) -> None:
    sc = scenario_in(tmp_path, body)
    for name, text in extra.items():
        (tmp_path / name).write_text(text)
    out = tmp_path / "out"
    assert main(["plan", str(sc), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert message in err[0], err[0]
    assert not out.exists()


def test_shapefile_without_prj_names_the_file(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    sc = scenario_in(tmp_path, files_block("sites_utm.shp") + RENAME)
    (tmp_path / "sites_utm.prj").unlink()
    assert main(["plan", str(sc), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "sites_utm.shp: layer 'sites_utm' has no coordinate reference system" in err




# ------------------------------------------------------------------------ outputs

@pytest.mark.slow
def test_outputs_carry_the_zones(plans: tuple[PlanResult, PlanResult], tmp_path: Path) -> None:
    import pyogrio
    import pyogrio.raw
    import shapely

    from stealthplan.formats import geojson, gpkg
    from stealthplan.outputs import write_plan_outputs

    result = plans[1]
    out = tmp_path / "out"
    out.mkdir()
    names = {p.name for p in write_plan_outputs(result, out, kml=True)}
    assert {"layers.gpkg", "mission.kml", "plot.png", "path.geojson"} <= names
    # the GeoPackage as GDAL reads it: each layer, the zones with their sources
    layers = {str(n) for n, _ in pyogrio.list_layers(out / "layers.gpkg")}
    assert {"route", "waypoints", "radars", "no_fly"} <= layers
    meta, _, geoms, cols = pyogrio.raw.read(out / "layers.gpkg", layer="no_fly")
    f = dict(zip(meta["fields"], cols, strict=True))
    assert list(f["source"]) == ["intel.kml#Airbase", "intel.kml#Range part 1",
                                 "intel.kml#Range part 2"]
    assert list(f["ceiling_m"])[1:] == [2000.0, 2000.0] and np.isnan(f["ceiling_m"][0])
    airbase = shapely.from_wkb(geoms[0])
    for lat, lon in AIRBASE:
        assert airbase.exterior.distance(shapely.Point(lon, lat)) < 1e-7
    back = gpkg.read(out / "layers.gpkg")
    assert len(back.waypoints_latlon) == len(result.mission.nav_waypoints)
    # mission.kml read by GDAL's LIBKML driver: a folder of the zones
    kml_layers = [str(n) for n, _ in pyogrio.list_layers(out / "mission.kml")]
    assert "no-fly zones" in kml_layers
    meta, _, geoms, cols = pyogrio.raw.read(out / "mission.kml", layer="no-fly zones")
    kf = dict(zip(meta["fields"], cols, strict=True))
    assert list(kf["Name"]) == ["Airbase", "Range part 1", "Range part 2"]
    assert shapely.from_wkb(geoms[0]).buffer(1e-7).covers(airbase)
    # path.geojson round trip
    assert [z.name for z in geojson.read(out / "path.geojson").zones] == list(kf["Name"])


def test_radar_file_for_replan_reads_gis_files(inline: Scenario) -> None:
    from stealthplan.scenario import load_radar_file

    assert load_radar_file(DATA / "intel.kml") == inline.radars
    assert load_radar_file(DATA / "radars.csv") == inline.radars


def test_zones_cutting_every_way_are_named_exit_3(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    sc = scenario_in(tmp_path, """
[[no_fly]]
name = "wall"
frame = "local"
polygon = [[-100.0, 3000.0], [6100.0, 3000.0], [6100.0, 3100.0], [-100.0, 3100.0]]
""")
    assert main(["plan", str(sc), "--out", str(tmp_path / "o"), "-q"]) == 3
    err = capsys.readouterr().err
    assert "without the no-fly zones the goal is reachable: 'wall'" in err


def test_csv_with_semicolons_and_local_positions(tmp_path: Path) -> None:
    (tmp_path / "local.csv").write_text("Name;X_m;Y_m;detection_range_m\nA;1000;2000;300\n")
    sc = load_scenario(scenario_in(tmp_path, files_block("local.csv")))
    (r,) = sc.radars
    assert (r.name, r.position.x_m, r.position.y_m, r.detection_range_m) == \
        ("A", 1000.0, 2000.0, 300.0)


def test_geopackage_holds_layer(tmp_path: Path) -> None:
    import pyogrio.raw

    from stealthplan.formats import gpkg
    from stealthplan.formats.geojson import PathLayers
    from stealthplan.mission import MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_WAYPOINT, MissionItem

    items = [MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, lat_e7=365200000,
                         lon_e7=-843800000),
             MissionItem(seq=2, command=MAV_CMD_NAV_LOITER_UNLIM, lat_e7=365300000,
                         lon_e7=-843700000, param3=80.0)]
    holds = gpkg.holds_of(items)
    assert [(h.seq, h.command, h.radius_m) for h in holds] == [(2, "LOITER_UNLIM", 80.0)]
    gpkg.write(tmp_path / "l.gpkg", PathLayers(name="x"), holds=holds)
    meta, _, geoms, cols = pyogrio.raw.read(tmp_path / "l.gpkg", layer="holds")
    assert list(cols[0]) == [2] and list(cols[2]) == [80.0]
