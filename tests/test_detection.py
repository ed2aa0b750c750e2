"""Detection probability (SPEC section 3): Swerling I per look, looks along the polyline."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan.detection import (
    Sensor,
    combine,
    cumulative_probability,
    look_pd,
    look_schedule,
    reference_snr,
    route_detection,
    swerling1_pd,
)
from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, risk_field
from stealthplan.rcs import read_rcs_csv
from stealthplan.terrain import Terrain

FRAME = LocalFrame.centred(36.5, -84.4)
CELL = 50.0
ALT = 300.0  # flight altitude, m AMSL, over terrain at 0 m


def flat(rows: int = 80, cols: int = 200) -> Terrain:
    return Terrain(elevation_m=np.zeros((rows, cols)), cell_size_m=CELL, frame=FRAME)


def by_hand(pfa: float, r_max: float, ranges: list[float]) -> float:
    """P_i of looks at these 3-D ranges, straight from SPEC section 3 in plain floats."""
    s0 = math.log(pfa) / math.log(0.5) - 1.0
    miss = 1.0
    for r in ranges:
        miss *= 1.0 - pfa ** (1.0 / (1.0 + s0 * (r_max / r) ** 4))
    return 1.0 - miss


# --- the Swerling I formula at its defining points ---------------------------------------

@pytest.mark.parametrize("pfa", [1e-12, 1e-6, 1e-3, 0.2, 0.49])
def test_swerling_defining_points(pfa: float) -> None:
    s0 = reference_snr(pfa)
    assert float(swerling1_pd(s0, pfa)) == pytest.approx(0.5, abs=1e-14)  # P_d(R_max) = 0.5
    assert float(swerling1_pd(0.0, pfa)) == pytest.approx(pfa, rel=1e-14)  # noise only: pfa
    assert float(swerling1_pd(np.inf, pfa)) == 1.0
    assert float(swerling1_pd(1e15, pfa)) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(1e-9, 0.4), st.floats(0.0, 1e4), st.floats(0.0, 1e4))
def test_swerling_monotone_in_snr(pfa: float, a: float, b: float) -> None:
    lo, hi = sorted((a, b))
    assert swerling1_pd(lo, pfa) <= swerling1_pd(hi, pfa)


@settings(max_examples=60, deadline=None)
@given(r_max=st.floats(500.0, 20000.0), r1=st.floats(1.0, 50000.0), r2=st.floats(1.0, 50000.0),
       pfa=st.floats(1e-9, 0.1))
def test_pd_decreases_with_range(r_max: float, r1: float, r2: float, pfa: float) -> None:
    near, far = sorted((r1, r2))
    looks = look_schedule([[near, 0.0], [far, 0.0]], speed_mps=1.0,
                          scan_period_s=max(far - near, 1e-3))
    pd = look_pd(looks, np.zeros(len(looks.t_s)), np.ones(len(looks.t_s), bool),
                 radar_xy_m=(0.0, 0.0), antenna_alt_m=0.0, range_m=r_max, pfa=pfa)
    assert np.all(np.diff(pd) <= 0.0)
    assert pd[0] == pytest.approx(by_hand(pfa, r_max, [max(near, 1.0)]), rel=1e-9)


def test_cumulative_is_one_minus_product() -> None:
    p = [0.1, 0.5, 1e-9, 0.0]
    assert cumulative_probability(p) == pytest.approx(1 - 0.9 * 0.5 * (1 - 1e-9), rel=1e-14)
    assert cumulative_probability([]) == 0.0
    assert cumulative_probability([0.3, 1.0]) == 1.0
    assert combine([0.2, 0.5]) == pytest.approx(0.6, rel=1e-14)


# --- looks along the polyline ---------------------------------------------------------------

def test_look_schedule_by_hand() -> None:
    # an L: 600 m east then 400 m north, 20 m/s, a look every 7 s: t = 0, 7, ..., 49 (<= 50 s)
    lk = look_schedule([[0, 0], [600, 0], [600, 400]], speed_mps=20.0, scan_period_s=7.0)
    assert lk.t_s.tolist() == [7.0 * k for k in range(8)]
    s = [140.0 * k for k in range(8)]
    assert lk.distance_m.tolist() == pytest.approx(s)
    want = [(d, 0.0) if d <= 600 else (600.0, d - 600.0) for d in s]
    np.testing.assert_allclose(lk.xy_m, np.array(want), rtol=0, atol=1e-9)
    assert lk.heading_rad[:5].tolist() == pytest.approx([0.0] * 5)
    assert lk.heading_rad[5:].tolist() == pytest.approx([math.pi / 2] * 3)
    # exactly a whole number of periods keeps the last look at the end
    lk = look_schedule([[0, 0], [1000, 0]], speed_mps=25.0, scan_period_s=10.0)
    assert len(lk.t_s) == 5 and lk.xy_m[-1].tolist() == pytest.approx([1000.0, 0.0])
    # one point: one look at t = 0
    assert len(look_schedule([[5, 5]], speed_mps=1.0, scan_period_s=1.0).t_s) == 1


def test_straight_pass_at_known_offset_matches_hand_computation() -> None:
    t = flat()
    radar = Radar(x_m=5000.0, y_m=2000.0, range_m=1500.0, height_agl_m=10.0, masking=True)
    rf = risk_field(t, [radar], np.full(t.shape, ALT))
    assert rf.visible(0).all()  # flat ground: every cell in sight of the antenna
    offset, x0, x1, v, period, pfa = 400.0, 1000.0, 9000.0, 25.0, 10.0, 1e-6
    route = [[x0, radar.y_m + offset], [x1, radar.y_m + offset]]
    got = route_detection(route, rf, speed_mps=v, sensors=[Sensor(pfa=pfa, scan_period_s=period)])
    n = int((x1 - x0) / v // period) + 1  # 8000 m at 25 m/s = 320 s: looks at 0, 10, ..., 320
    assert n == 33 and len(got.looks[0].pd) == n
    ranges = [math.sqrt((x0 + v * period * k - radar.x_m) ** 2 + offset**2 + (ALT - 10.0) ** 2)
              for k in range(n)]
    want = by_hand(pfa, radar.range_m, ranges)
    assert 0.5 < want < 1.0  # the pass goes inside R_max: a case that tells models apart
    assert got.per_radar[0] == pytest.approx(want, rel=1e-12)
    assert got.p_detect == pytest.approx(want, rel=1e-12)
    # the profile climbs from 0 to the total
    prof = got.profile(np.linspace(0.0, x1 - x0, 50))
    assert np.all(np.diff(prof) >= 0.0) and prof[-1] == pytest.approx(want, rel=1e-12)


def test_two_radars_their_own_periods_and_the_total() -> None:
    t = flat()
    r1 = Radar(x_m=3000.0, y_m=1000.0, range_m=1200.0, height_agl_m=5.0, masking=False)
    r2 = Radar(x_m=7000.0, y_m=3000.0, range_m=2000.0, height_agl_m=20.0, masking=True)
    rf = risk_field(t, [r1, r2], np.full(t.shape, ALT))
    route = [[500.0, 2000.0], [9500.0, 2000.0]]
    sens = [Sensor(pfa=1e-4, scan_period_s=4.0), Sensor(pfa=1e-8, scan_period_s=12.0)]
    got = route_detection(route, rf, speed_mps=30.0, sensors=sens)
    want = []
    for r, s in zip((r1, r2), sens, strict=True):
        n = int(9000.0 / 30.0 / s.scan_period_s + 1e-9) + 1
        ranges = [math.hypot(math.hypot(500.0 + 30.0 * s.scan_period_s * k - r.x_m,
                                        2000.0 - r.y_m), ALT - r.height_agl_m) for k in range(n)]
        want.append(by_hand(s.pfa, r.range_m, ranges))
    assert got.per_radar == pytest.approx(want, rel=1e-12)
    assert got.p_detect == pytest.approx(1 - (1 - want[0]) * (1 - want[1]), rel=1e-12)


def test_terrain_masking_hides_the_route_completely() -> None:
    z = np.zeros((80, 200))
    z[:, 90:93] = 2000.0  # a wall north-south at x = 4500..4650 m, higher than anything
    t = Terrain(elevation_m=z, cell_size_m=CELL, frame=FRAME)
    radar = Radar(x_m=3000.0, y_m=2000.0, range_m=3000.0, height_agl_m=10.0, masking=True)
    rf = risk_field(t, [radar], np.full(t.shape, 2500.0))
    behind = [[6000.0, 500.0], [9000.0, 3500.0]]
    got = route_detection(behind, rf, speed_mps=25.0)
    assert got.p_detect == 0.0  # not seen by any look: V = 0 gives P_d = 0, not pfa
    unmasked = risk_field(t, [Radar(**{**radar.__dict__, "masking": False})],
                          np.full(t.shape, 2500.0))
    assert route_detection(behind, unmasked, speed_mps=25.0).p_detect > 1e-6


def test_rcs_ratio_scales_the_snr(tmp_path: Path) -> None:
    csv = tmp_path / "rcs.csv"
    csv.write_text("aspect_deg,rcs_m2\n0,0.5\n90,4.0\n180,0.5\n")
    table = read_rcs_csv(csv, nominal_m2=1.0)
    t = flat()
    radar = Radar(x_m=5000.0, y_m=2000.0, range_m=1500.0, height_agl_m=10.0, masking=False)
    rf = risk_field(t, [radar], np.full(t.shape, ALT))
    # flying straight at the radar (nose-on, sigma 0.5) then, after a corner, across its beam
    route = [[2000.0, 2000.0], [4000.0, 2000.0], [4000.0, 3000.0]]
    got = route_detection(route, rf, speed_mps=20.0, rcs=table)
    lk = look_schedule(route, speed_mps=20.0, scan_period_s=10.0)
    s0 = reference_snr(1e-6)
    miss = 1.0
    for (x, y), d in zip(lk.xy_m, lk.distance_m, strict=True):
        r = math.sqrt((x - 5000.0) ** 2 + (y - 2000.0) ** 2 + (ALT - 10.0) ** 2)
        if d < 2000.0:
            sigma = 0.5  # nose-on: aspect 0
        else:  # heading north, radar to the south-east: aspect = theta - 90 + 180 deg
            aspect = math.degrees(math.atan2(y - 2000.0, x - 5000.0)) + 90.0
            aspect = abs((aspect + 180.0) % 360.0 - 180.0)
            sigma = float(np.interp(aspect, [0, 90, 180], [0.5, 4.0, 0.5]))
        miss *= 1.0 - 1e-6 ** (1.0 / (1.0 + s0 * sigma * (1500.0 / r) ** 4))
    assert got.p_detect == pytest.approx(1.0 - miss, rel=1e-9)
    plain = route_detection(route, rf, speed_mps=20.0)
    # nose-on looks are seen less, beam looks more than with sigma_ref throughout
    first, last = lk.distance_m < 2000.0, lk.distance_m > 2600.0
    assert np.all(got.looks[0].pd[first] < plain.looks[0].pd[first])
    assert np.all(got.looks[0].pd[last] > plain.looks[0].pd[last])


def test_rcs_elevation_is_the_line_of_sight(tmp_path: Path) -> None:
    # a table that depends on elevation only: the SNR's sigma must follow the line-of-sight
    # elevation from the antenna (10 m) to the aircraft (300 m), which is not 0 in level flight
    csv = tmp_path / "rcs.csv"
    csv.write_text("elevation_deg,rcs_m2\n0,1.0\n10,3.0\n30,9.0\n")
    table = read_rcs_csv(csv, nominal_m2=1.0)
    t = flat()
    radar = Radar(x_m=5000.0, y_m=2000.0, range_m=3000.0, height_agl_m=10.0, masking=False)
    rf = risk_field(t, [radar], np.full(t.shape, ALT))
    route = [[1500.0, 2600.0], [8500.0, 2600.0]]  # level, passing 600 m north of the radar
    got = route_detection(route, rf, speed_mps=20.0, rcs=table)
    lk = look_schedule(route, speed_mps=20.0, scan_period_s=10.0)
    s0 = reference_snr(1e-6)
    miss = 1.0
    phis, pds = [], []
    for x, y in lk.xy_m:
        d = math.hypot(x - 5000.0, y - 2000.0)
        # apparent height on the 4/3-earth: dz - d^2 / (2 k R)
        h = (ALT - 10.0) - d * d / (2.0 * (4.0 / 3.0) * 6_371_000.0)
        phi = math.degrees(math.atan(h / d))
        phis.append(phi)
        sigma = float(np.interp(phi, [0.0, 10.0, 30.0], [1.0, 3.0, 9.0]))
        r = math.sqrt(d * d + (ALT - 10.0) ** 2)
        pds.append(1e-6 ** (1.0 / (1.0 + s0 * sigma * (3000.0 / r) ** 4)) if r < 3000.0
                   else None)
        miss *= 1.0 - 1e-6 ** (1.0 / (1.0 + s0 * sigma * (3000.0 / r) ** 4))
    assert max(phis) > 20.0 and min(phis) < 5.0  # the geometry spans the table
    assert got.p_detect == pytest.approx(1.0 - miss, rel=1e-9)
    pd = got.looks[0].pd
    for k, want in enumerate(pds):
        if want is not None:
            assert pd[k] == pytest.approx(want, rel=1e-9)
    # with the elevation ignored (sigma(0) = sigma_ref) every look would be seen less
    plain = route_detection(route, rf, speed_mps=20.0).looks[0].pd
    assert np.all(pd >= plain) and np.any(pd > 1.5 * plain)


def test_sensor_validation() -> None:
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="pfa"):
            Sensor(pfa=bad)
    for bad in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match="scan_period_s"):
            Sensor(scan_period_s=bad)
