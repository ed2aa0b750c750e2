"""The fake vehicle's flight: paper eq. 1 bank-to-turn model under L1 guidance."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import free_port
from harness.flights import HOME, mission_from_local
from stealthplan import link
from stealthplan.geodesy import LocalFrame
from stealthplan.mission import (
    MissionItem,
)
from stealthplan.vehicle import FakeVehicle, Flight, FlightParams


def fly(items: list[MissionItem], params: FlightParams, limit_s: float = 3600.0) -> Flight:
    f = Flight(items, params)
    while not f.done and f.t_s < limit_s:
        f.step(1.0)
    return f


def test_flies_mission_reaches_last_waypoint_within_bank_limit() -> None:
    # A zig-zag with a 150-degree reversal: the L1 command saturates at the bank limit.
    pts = [(1500.0, 0.0), (1500.0, 1500.0), (200.0, 300.0), (2500.0, 2500.0)]
    params = FlightParams(speed_mps=25.0, max_bank_deg=30.0)
    f = fly(mission_from_local(pts), params)
    assert f.done
    assert f.reached == list(range(1, 7))
    last = f.xy[-1]
    assert last is not None
    r_min = params.turn_radius_m(25.0)
    assert math.hypot(f.x_m - last[0], f.y_m - last[1]) <= r_min + 25.0 * params.dt_s
    assert f.max_bank_deg_seen <= 30.0 + 1e-9
    assert f.max_bank_deg_seen > 29.0  # the limit was reached, so it was what bound the turn
    assert max(abs(p.bank_deg) for p in f.track) <= 30.0 + 1e-9
    # every waypoint was passed within the acceptance radius or crossed its finish line
    assert abs(f.track[-1].alt_m - (300.0 + 80.0)) < 1.0


def test_turn_radius_never_below_minimum() -> None:
    pts = [(800.0, 0.0), (800.0, 800.0), (0.0, 800.0), (0.0, 1600.0)]
    params = FlightParams(speed_mps=30.0, max_bank_deg=20.0, dt_s=0.05)
    f = Flight(mission_from_local(pts, speed_mps=30.0), params)
    xs, ys = [], []
    while not f.done and f.t_s < 2000:
        f.step(0.5)
        xs.append(f.x_m)
        ys.append(f.y_m)
    r_min = params.turn_radius_m(30.0)
    # radius of the circle through three samples 0.5 s apart (exact arcs in between)
    for i in range(1, len(xs) - 1):
        a = math.dist((xs[i - 1], ys[i - 1]), (xs[i], ys[i]))
        b = math.dist((xs[i], ys[i]), (xs[i + 1], ys[i + 1]))
        c = math.dist((xs[i - 1], ys[i - 1]), (xs[i + 1], ys[i + 1]))
        area2 = abs((xs[i] - xs[i - 1]) * (ys[i + 1] - ys[i - 1])
                    - (xs[i + 1] - xs[i - 1]) * (ys[i] - ys[i - 1]))
        if area2 > 1e-6:
            assert a * b * c / (2 * area2) >= r_min * 0.98


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)), min_size=1,
                max_size=4),
       st.floats(15.0, 40.0), st.floats(10.0, 45.0))
def test_any_mission_is_flown_within_limits(pts, speed, bank) -> None:
    params = FlightParams(speed_mps=speed, max_bank_deg=bank, dt_s=0.1)
    r = params.turn_radius_m(speed)
    # keep successive waypoints farther apart than a turn circle so each is reachable
    keep = []
    prev = (0.0, 0.0)
    for p in pts:
        if math.dist(p, prev) > 4 * r:
            keep.append(p)
            prev = p
    if not keep:
        return
    f = fly(mission_from_local(keep, speed_mps=speed), params, limit_s=3000.0)
    assert f.done
    assert f.max_bank_deg_seen <= bank + 1e-9




def test_fake_vehicle_flies_on_mission_start_and_streams(tmp_path: Path) -> None:
    port = free_port()
    items = mission_from_local([(1200.0, 400.0), (1600.0, 1800.0), (300.0, 2200.0)])
    stem = tmp_path / "track"
    with FakeVehicle(f"udpin:127.0.0.1:{port}", fly=True, time_scale=40.0,
                     track_out=stem) as vehicle:
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5) as conn:
            link.upload(conn, items, item_timeout_s=0.1, count_timeout_s=0.5)
            link.start_mission(conn)
            reached: list[int] = []
            positions = 0
            currents: set[int] = set()
            t_end = time.monotonic() + 30.0
            while not vehicle.flight_done.is_set() and time.monotonic() < t_end:
                msg = conn.recv(0.2)
                if msg is None:
                    continue
                if msg.get_type() == "MISSION_ITEM_REACHED":
                    reached.append(int(msg.seq))
                elif msg.get_type() == "GLOBAL_POSITION_INT":
                    positions += 1
                elif msg.get_type() == "MISSION_CURRENT":
                    currents.add(int(msg.seq))
            # the last messages may still be in flight
            t_drain = time.monotonic() + 0.5
            while time.monotonic() < t_drain:
                msg = conn.recv(0.05)
                if msg is not None and msg.get_type() == "MISSION_ITEM_REACHED":
                    reached.append(int(msg.seq))
    assert vehicle.flight_done.is_set()
    assert sorted(set(reached)) == list(range(1, len(items)))
    assert positions > 10 and {3, 4, 5} <= currents
    gj = json.loads(stem.with_suffix(".geojson").read_text())
    coords = gj["features"][0]["geometry"]["coordinates"]
    assert gj["features"][0]["properties"]["max_bank_deg"] <= 30.0 + 1e-9
    rows = list(csv.DictReader(stem.with_suffix(".csv").open()))
    assert len(rows) == len(coords) > 50
    assert max(abs(float(r["bank_deg"])) for r in rows) <= 30.0 + 1e-9
    last = items[-1]
    frame = LocalFrame.centred(*HOME)
    ex, ey = frame.from_wgs84(last.lat_deg, last.lon_deg)
    fx, fy = frame.from_wgs84(float(rows[-1]["lat_deg"]), float(rows[-1]["lon_deg"]))
    r_min = FlightParams().turn_radius_m(25.0)
    assert math.hypot(float(fx - ex), float(fy - ey)) <= r_min + 5.0


def test_mission_start_refused_without_flight_mode() -> None:
    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", fly=False):
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5) as conn:
            try:
                link.start_mission(conn, timeout_s=0.5)
            except link.LinkError as exc:
                assert exc.result == "MAV_RESULT_DENIED" and exc.stage == "start"
            else:
                raise AssertionError("start_mission succeeded on a vehicle that cannot fly")
