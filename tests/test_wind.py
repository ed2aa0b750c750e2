"""Wind: the ground-track turn radius, ground speed, and the fake vehicle's drift in a moving
air mass (issue 17)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.flights import mission_from_local
from stealthplan.vehicle import Flight, FlightParams
from stealthplan.wind import G_MPS2, Wind, ground_turn_radius_m


def test_ground_turn_radius_by_hand() -> None:
    # the demo figures: 25 m/s, 30 deg bank; 110 m in still air, 216 m in a 10 m/s
    # tailwind: (25 + 10)^2 / (9.80665 * tan 30deg) = 1225 / 5.66187 = 216.36 m
    assert ground_turn_radius_m(25.0, 30.0, Wind()) == pytest.approx(625.0 / 5.661872, rel=1e-6)
    assert ground_turn_radius_m(25.0, 30.0, Wind(10.0, 0.0)) == pytest.approx(216.36, abs=0.01)
    # a gust allowance adds to the steady wind
    assert ground_turn_radius_m(25.0, 30.0, Wind(6.0, 0.0, gust_mps=4.0)) == pytest.approx(
        ground_turn_radius_m(25.0, 30.0, Wind(10.0, 123.0)))


def test_wind_vector_and_ground_speed() -> None:
    w = Wind(10.0, 270.0)  # from the west: the air mass moves east
    we, wn = w.east_north_mps
    assert we == pytest.approx(10.0) and wn == pytest.approx(0.0, abs=1e-12)
    assert w.ground_speed_mps(25.0, 90.0) == pytest.approx(35.0)   # tailwind
    assert w.ground_speed_mps(25.0, 270.0) == pytest.approx(15.0)  # headwind
    assert w.ground_speed_mps(25.0, 0.0) == pytest.approx(math.sqrt(25.0**2 - 10.0**2))
    with pytest.raises(ValueError):
        Wind(30.0, 270.0).ground_speed_mps(25.0, 0.0)


@given(speed=st.floats(0.0, 20.0), frm=st.floats(0.0, 360.0), v=st.floats(21.0, 60.0),
       course=st.floats(0.0, 360.0))
def test_ground_speed_composes_to_the_course(speed: float, frm: float, v: float,
                                             course: float) -> None:
    # air velocity (|a| = v) + wind = ground velocity along the course with the returned speed
    w = Wind(speed, frm)
    gs = w.ground_speed_mps(v, course)
    we, wn = w.east_north_mps
    c = math.radians(course)
    ae, an = gs * math.sin(c) - we, gs * math.cos(c) - wn
    assert math.hypot(ae, an) == pytest.approx(v, rel=1e-9, abs=1e-9)
    assert gs >= v - speed - 1e-9


@pytest.mark.parametrize("wind", [Wind(10.0, 0.0), Wind(7.5, 135.0), Wind(3.0, 300.0)])
def test_holding_a_heading_drifts_exactly_with_the_wind(wind: Wind) -> None:
    items = mission_from_local([(50_000.0, 0.0)])
    params = FlightParams(speed_mps=25.0, max_bank_deg=30.0)
    calm = Flight(items, params)
    windy = Flight(items, params, wind=wind)
    for f in (calm, windy):
        f.phi_rad = 0.7  # some heading; no lateral command: wings level
        for _ in range(200):
            f.integrate(0.0, f.alt_m, 0.1)  # 20 s
    we, wn = wind.east_north_mps
    assert windy.x_m - calm.x_m == pytest.approx(we * 20.0, abs=1e-6)
    assert windy.y_m - calm.y_m == pytest.approx(wn * 20.0, abs=1e-6)
    assert windy.phi_rad == calm.phi_rad  # the heading is the air mass's, unchanged


def test_turn_in_a_tailwind_is_wider_over_the_ground() -> None:
    # a steady full-bank turn: in still air a circle of v^2/(g tan bank); in wind the ground
    # track is a trochoid whose extent along the wind grows by the drift over one circle
    items = mission_from_local([(50_000.0, 0.0)])
    params = FlightParams(speed_mps=25.0, max_bank_deg=30.0)
    u = params.max_lateral_accel_mps2
    period = 2 * math.pi * 25.0 / u
    out = {}
    for w in (Wind(), Wind(10.0, 270.0)):
        f = Flight(items, params, wind=w)
        xs = []
        n = 1000
        for _ in range(n):
            f.integrate(u, f.alt_m, period / n)
            xs.append(f.x_m)
        out[w.speed_mps] = (max(xs) - min(xs), f.x_m)
    r = 25.0**2 / (G_MPS2 * math.tan(math.radians(30.0)))
    assert out[0.0][0] == pytest.approx(2 * r, rel=1e-3)
    assert out[0.0][1] == pytest.approx(0.0, abs=1e-6)       # closed circle
    assert out[10.0][1] == pytest.approx(10.0 * period, rel=1e-9)  # drifted by w * T
    assert out[10.0][0] > 2 * r


@pytest.mark.parametrize(("wind", "ground_mps"), [
    (Wind(10.0, 270.0), 35.0),                          # from the west: a tailwind east
    (Wind(10.0, 90.0), 15.0),                           # a headwind
    (Wind(10.0, 0.0), math.sqrt(25.0**2 - 10.0**2)),    # across: crabbing
])
def test_detection_looks_follow_the_ground_speed(wind: Wind, ground_mps: float) -> None:
    from stealthplan.detection import look_schedule

    east = [(0.0, 0.0), (10_000.0, 0.0)]
    calm = look_schedule(east, speed_mps=25.0, scan_period_s=10.0)
    lk = look_schedule(east, speed_mps=25.0, scan_period_s=10.0, wind=wind)
    assert calm.distance_m[1] == pytest.approx(250.0)
    # looks every 10 s, each ground_mps * 10 m further along, until the polyline ends
    n = int(10_000.0 / ground_mps // 10.0) + 1
    assert len(lk.t_s) == n
    assert lk.distance_m == pytest.approx(np.minimum(lk.t_s * ground_mps, 10_000.0), rel=1e-12)
    # a dog-leg: the second leg's looks at its own ground speed
    dog = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0)]
    lk2 = look_schedule(dog, speed_mps=25.0, scan_period_s=1.0, wind=Wind(10.0, 270.0))
    t_turn = 1000.0 / 35.0
    after = lk2.t_s > t_turn + 1e-9
    vg_north = math.sqrt(25.0**2 - 10.0**2)
    assert lk2.distance_m[after] == pytest.approx(
        np.minimum(1000.0 + (lk2.t_s[after] - t_turn) * vg_north, 2000.0), rel=1e-12)
