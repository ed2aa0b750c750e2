"""No-fly zone fences (issue 26): the outward simplification always contains the zone
(hypothesis), the autopilots' fence budgets, and the fence of a planned .plan uploaded to the
fake vehicle and to MAVSDK's vehicle, read back, checked to cover every zone by a polygon test
written here; the fake vehicle records a breach in its track."""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harness.mavsdk_vehicle import MavsdkVehicle, free_udp_port
from stealthplan import link
from stealthplan.cli import main
from stealthplan.mission import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_MISSION_TYPE_FENCE,
    Mission,
    MissionItem,
    deg_to_e7,
)
from stealthplan.mission.zone_fence import FENCE_BUDGET, outward_simplify, zone_fences
from stealthplan.pipeline import PlanResult, plan_mission
from stealthplan.scenario import ZoneSpec, load_scenario
from stealthplan.vehicle import FakeVehicle, FlightParams
from stealthplan.zones import Zone
from test_threats import INLINE_RADARS, INLINE_ZONES, scenario_in, segments_cross

# ------------------------------------------------------------------ independent geometry


def inside(p: np.ndarray, ring: np.ndarray) -> bool:
    """Even-odd rule, strict (a point on the boundary may go either way)."""
    hit = False
    for i in range(len(ring)):
        a, b = ring[i], ring[(i + 1) % len(ring)]
        if (a[1] > p[1]) != (b[1] > p[1]):
            if p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]):
                hit = not hit
    return hit


def ring_contains_ring(outer: np.ndarray, inner: np.ndarray) -> bool:
    """Every vertex of ``inner`` inside ``outer`` and no edges crossing."""
    if not all(inside(p, outer) for p in inner):
        return False
    for i in range(len(inner)):
        a, b = inner[i], inner[(i + 1) % len(inner)]
        for j in range(len(outer)):
            if segments_cross(a, b, outer[j], outer[(j + 1) % len(outer)]):
                return False
    return True


def star(n: int, radii: list[float], jitter: list[float]) -> np.ndarray:
    ang = (np.arange(n) + 0.45 * np.asarray(jitter[:n])) * 2.0 * math.pi / n
    r = np.asarray(radii[:n])
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)]) * 1000.0


@settings(max_examples=60, deadline=None)
@given(n=st.integers(5, 150),
       radii=st.lists(st.floats(0.15, 1.0), min_size=150, max_size=150),
       jitter=st.lists(st.floats(-1.0, 1.0), min_size=150, max_size=150),
       budget=st.integers(4, 40), offset=st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4)))
def test_outward_simplification_contains_the_zone(n: int, radii: list[float],
                                                  jitter: list[float], budget: int,
                                                  offset: tuple[float, float]) -> None:
    ring = star(n, radii, jitter) + np.asarray(offset)
    import shapely

    assume(shapely.Polygon(ring).is_valid)
    fence, grown = outward_simplify(ring, budget)
    assert 3 <= len(fence) <= budget
    assert shapely.Polygon(fence).is_valid
    assert ring_contains_ring(fence, ring)
    if n <= budget:
        # no needless vertices: the mitred offset only, where a corner sharper than the
        # mitre limit (4) is bevelled into two (a star of 0.5/1.0 radii, n = 29, gave 32:
        # "n + 2" held on gentler shapes only)
        assert len(fence) <= 2 * n
    # the bound it reports holds: no fence vertex farther than that from the zone
    zone = shapely.Polygon(ring)
    assert max(zone.exterior.distance(shapely.Point(p)) for p in fence) <= grown + 1e-6


def circle_zone(name: str, n: int, centre: tuple[float, float], r: float) -> Zone:
    ang = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.column_stack([centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)])
    return Zone(spec=ZoneSpec(name=name), ring_xy_m=ring)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_budget_simplifies_outward_and_says_so(autopilot: str) -> None:
    zones = (circle_zone("a", 200, (2000.0, 2000.0), 500.0),
             circle_zone("b", 90, (5000.0, 1000.0), 300.0))
    route = np.array([[0.0, 0.0], [0.0, 6000.0], [6000.0, 6000.0]])
    budget = FENCE_BUDGET[autopilot]
    fences = zone_fences(zones, budget=budget, route_xy_m=route, altitude_m=np.zeros(3))
    assert sum(f.vertices for f in fences) <= budget
    for z, f in zip(zones, fences, strict=True):
        assert f.kind == "polygon" and f.simplified
        assert "simplified outward" in f.note
        assert f.ring_xy_m is not None and z.ring_xy_m is not None
        assert ring_contains_ring(f.ring_xy_m, z.ring_xy_m)


def test_fence_that_would_touch_the_route_is_left_out() -> None:
    z = circle_zone("tight", 300, (1000.0, 1000.0), 500.0)
    route = np.array([[0.0, 1530.0], [2000.0, 1530.0]])  # 30 m north of the zone
    (f,) = zone_fences((z,), budget=8, route_xy_m=route, altitude_m=np.zeros(2))
    assert f.kind is None and "touch the route" in f.note


# ------------------------------------------------------------------ planned fence on vehicles

FENCED = INLINE_RADARS + INLINE_ZONES + """
[[no_fly]]
name = "mast"
circle = { x_m = 1500.0, y_m = 500.0, radius_m = 250.0 }

[mission]
fence = true
"""


@pytest.fixture(scope="module")
def fenced(tmp_path_factory: pytest.TempPathFactory) -> tuple[PlanResult, Path]:
    d = tmp_path_factory.mktemp("fenced")
    sc = scenario_in(d, FENCED)
    result = plan_mission(load_scenario(sc))
    out = d / "out"
    assert main(["plan", str(sc), "--out", str(out), "-q"]) == 0
    return result, out / "mission.plan"


def zones_latlon(result: PlanResult) -> list[tuple[str, np.ndarray | None, tuple | None]]:
    """Each zone as (name, lat/lon ring or None, (lat, lon, radius_m) or None)."""
    out = []
    frame = result.world.terrain.frame
    for z in result.world.zones:
        if z.ring_xy_m is not None:
            lat, lon = frame.to_wgs84(z.ring_xy_m[:, 0], z.ring_xy_m[:, 1])
            out.append((z.name, np.column_stack([lat, lon]), None))
        else:
            assert z.centre_xy_m is not None
            out.append((z.name, None, (*frame.point_to_wgs84(*z.centre_xy_m), z.radius_m)))
    return out


def fence_shapes(items: list[MissionItem]) -> tuple[list[np.ndarray], list[tuple]]:
    """Exclusion polygons (lat/lon) and circles read from a fence list, here."""
    polys, circles, k = [], [], 0
    while k < len(items):
        it = items[k]
        if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION:
            n = int(it.param1)
            polys.append(np.array([[g.lat_e7 / 1e7, g.lon_e7 / 1e7] for g in items[k:k + n]]))
            k += n
        else:
            assert it.command == MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            circles.append((it.lat_e7 / 1e7, it.lon_e7 / 1e7, float(it.param1)))
            k += 1
    return polys, circles


def metres(lat0: float, lon0: float, ll: np.ndarray) -> np.ndarray:
    """Equirectangular metres about (lat0, lon0): enough over a few km for a 1 m slack."""
    r = 6371008.8
    return np.column_stack([np.radians(ll[:, 1] - lon0) * r * math.cos(math.radians(lat0)),
                            np.radians(ll[:, 0] - lat0) * r])


def assert_fence_covers_zones(result: PlanResult, items: list[MissionItem]) -> None:
    polys, circles = fence_shapes(items)
    lat0, lon0 = result.world.terrain.frame.point_to_wgs84(0.0, 0.0)
    for name, ring, circle in zones_latlon(result):
        if ring is not None:
            zr = metres(lat0, lon0, ring)
            assert any(ring_contains_ring(metres(lat0, lon0, p), zr) for p in polys), \
                f"no fence polygon covers zone {name!r}"
        else:
            assert circle is not None
            c = metres(lat0, lon0, np.array([circle[:2]]))[0]
            assert any(rf >= circle[2] + float(np.hypot(*(metres(lat0, lon0, np.array(
                [[la, lo]]))[0] - c))) for la, lo, rf in circles), \
                f"no fence circle covers zone {name!r}"


@pytest.mark.slow
def test_plan_fence_uploaded_from_the_plan_file_and_read_back(
        fenced: tuple[PlanResult, Path], tmp_path: Path) -> None:
    result, plan = fenced
    rep = result.report.as_dict()["threats"]["zones"]
    assert [z["fence"]["kind"] for z in rep] == ["polygon", "polygon", "polygon", "circle"]
    assert all(z["fence"]["uploaded"] for z in rep)
    # within ArduPilot's fence storage, the zones first
    assert len(result.mission.fence) <= FENCE_BUDGET["ardupilot"]
    port = free_udp_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}") as vehicle:
        assert main(["upload", str(plan), "--connect", f"udpout:127.0.0.1:{port}", "-q"]) == 0
        stored = vehicle.mission(MAV_MISSION_TYPE_FENCE)
        got = link.download_mission(f"udpout:127.0.0.1:{port}")
        back = tmp_path / "back.plan"
        assert main(["download", "--connect", f"udpout:127.0.0.1:{port}", "--out", str(back),
                     "-q"]) == 0
    assert list(got.fence) == stored
    from stealthplan.formats import plan as plan_format

    assert link.compare_items(list(plan_format.read(back).fence), stored) is None
    assert link.compare_items(list(result.mission.fence), list(got.fence)) is None
    assert_fence_covers_zones(result, list(got.fence))


@pytest.mark.slow
def test_plan_fence_on_mavsdks_vehicle_covers_every_zone(
        fenced: tuple[PlanResult, Path]) -> None:
    result, _ = fenced
    with MavsdkVehicle(free_udp_port()) as vehicle, \
            link.connect(vehicle.url, timeout_s=5.0) as conn:
        link.upload_mission(conn, result.mission, verify=False)
        deadline = time.monotonic() + 5.0
        held: tuple[MissionItem, ...] = ()
        while time.monotonic() < deadline and not held:
            for inc in reversed(vehicle.incoming):
                if inc.items and inc.items[0].mission_type == MAV_MISSION_TYPE_FENCE:
                    held = inc.items
                    break
            time.sleep(0.05)
    assert len(held) == len(result.mission.fence)
    assert_fence_covers_zones(result, list(held))


def straight_mission(lat: float, lon: float, lat1: float, lon1: float) -> Mission:
    from stealthplan.mission import MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_WAYPOINT

    home = MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, lat_e7=deg_to_e7(lat),
                       lon_e7=deg_to_e7(lon), alt_m=100.0)
    wps = [MissionItem(seq=k + 1, command=MAV_CMD_NAV_WAYPOINT, frame=3,
                       lat_e7=deg_to_e7(lat + (lat1 - lat) * f),
                       lon_e7=deg_to_e7(lon + (lon1 - lon) * f), alt_m=100.0)
           for k, f in enumerate((0.3, 0.6, 1.0))]
    end = MissionItem(seq=4, command=MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=2)
    return Mission(items=(home, *wps, end), home_lat_deg=lat, home_lon_deg=lon)


@pytest.mark.slow
@pytest.mark.parametrize("through", [True, False])
def test_fake_vehicle_records_a_breach_in_its_track(tmp_path: Path, through: bool) -> None:
    from stealthplan.mission.builder import fence_items

    lat, lon = 36.50, -84.40
    # a 600 m square 1.5 km north of home, on the leg's line or 1 km to its east
    dx = 0.0 if through else 0.011
    sq = np.array([[36.5135, lon - 0.0033 + dx], [36.5135, lon + 0.0033 + dx],
                   [36.5189, lon + 0.0033 + dx], [36.5189, lon - 0.0033 + dx]])
    mission = straight_mission(lat, lon, 36.527, lon)
    mission = Mission(items=mission.items, home_lat_deg=lat, home_lon_deg=lon,
                      fence=fence_items([sq]))
    port = free_udp_port()
    params = FlightParams(speed_mps=25.0, max_bank_deg=30.0, dt_s=0.1)
    with FakeVehicle(f"udpin:127.0.0.1:{port}", fly=True, time_scale=200.0,
                     flight_params=params, track_out=tmp_path / "track") as vehicle:
        link.upload_mission(f"udpout:127.0.0.1:{port}", mission, verify=True,
                            item_timeout_s=0.25, count_timeout_s=1.0)
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5) as conn:
            link.start_mission(conn)
            t_end = time.monotonic() + 60.0
            while time.monotonic() < t_end and not vehicle.flight_done.is_set():
                conn.recv(0.2)
                if vehicle.flight is not None and vehicle.flight.seq >= 4:
                    break  # past the last waypoint: RTL would fly back through it
    rows = list(csv.DictReader((tmp_path / "track.csv").open()))
    flags = [int(r["fence_breach"]) for r in rows]
    assert rows and all(f in (0, 1) for f in flags)
    if through:
        assert vehicle.fence_breaches, "flew through the exclusion fence unrecorded"
        assert any(flags)
        t, la, lo = vehicle.fence_breaches[0]
        assert 36.5130 < la < 36.5195
    else:
        assert not vehicle.fence_breaches and not any(flags)


def test_ardupilot_budget_counts_storage_bytes() -> None:
    from stealthplan.mission.zone_fence import ARDUPILOT_FENCE_BYTES, fence_budget

    # one polygon: 4 + 2 + 8 K <= 672 bytes -> K <= 83, under max_items() = 84
    assert fence_budget("ardupilot", polygons=1, circles=0) == 83
    # every polygon costs 2 bytes of header, every circle 13 bytes for its one item
    for p, c in ((5, 0), (3, 4), (0, 10)):
        items = fence_budget("ardupilot", polygons=p, circles=c)
        vertices = items - c
        assert 4 + 2 * p + 8 * vertices + 13 * c <= ARDUPILOT_FENCE_BYTES
        assert 4 + 2 * p + 8 * (vertices + 1) + 13 * c > ARDUPILOT_FENCE_BYTES or items == 84
    assert fence_budget("px4", polygons=9, circles=9) == 64
