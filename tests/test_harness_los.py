"""The independent line-of-sight test of tests/harness/los.py (used on the flown tracks) can
say "seen" and "hidden": by hand on a ridge, on the radar horizon of the 4/3 earth, and
against the bilinear rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.los import EARTH_RADIUS_M, K_FACTOR, bilinear, ray_clearance_m, sightings
from stealthplan.radar import Radar


def test_bilinear_by_hand() -> None:
    z = np.array([[0.0, 10.0], [20.0, 30.0]])
    assert bilinear(z, np.array([0.5]), np.array([0.5]))[0] == pytest.approx(15.0)
    assert bilinear(z, np.array([0.0]), np.array([0.25]))[0] == pytest.approx(2.5)
    assert bilinear(z, np.array([-3.0, 9.0]), np.array([-1.0, 9.0])).tolist() == [0.0, 30.0]


def test_a_ridge_hides_and_a_higher_aircraft_is_seen() -> None:
    # flat 100 m plain, 100 m cells, a 300 m ridge along column 20 (x = 2050 m)
    z = np.full((40, 40), 100.0)
    z[:, 20] = 300.0
    radar = Radar(x_m=1050.0, y_m=2050.0, range_m=5000.0, height_agl_m=10.0)
    behind_low = (3050.0, 2050.0, 200.0)
    behind_high = (3050.0, 2050.0, 800.0)  # the ray passes x = 2050 at 110 + 690/2 = 455 m
    front = (1550.0, 2050.0, 150.0)
    assert ray_clearance_m(z, 100.0, (1050.0, 2050.0, 110.0), behind_low) < 0.0
    assert ray_clearance_m(z, 100.0, (1050.0, 2050.0, 110.0), behind_high) > 10.0
    got = sightings(z, 100.0, [radar], np.array([behind_low, behind_high, front]))
    assert [s.index for s in got] == [1, 2]
    # a radar without masking sees behind the ridge too; out of range is never seen
    unmasked = Radar(x_m=1050.0, y_m=2050.0, range_m=5000.0, height_agl_m=10.0, masking=False)
    assert len(sightings(z, 100.0, [unmasked], np.array([behind_low]))) == 1
    assert sightings(z, 100.0, [radar], np.array([[39_00.0, 2050.0, 5000.0]]),
                     high_risk_ratio=2.0) == []


def test_the_4_3_earth_radar_horizon() -> None:
    # flat sea-level terrain, antenna at 0 m: a target at height h is seen up to the
    # distance d = sqrt(2 k R h) and hidden beyond it
    z = np.zeros((3, 600))
    h = 50.0
    d = math.sqrt(2.0 * K_FACTOR * EARTH_RADIUS_M * h)  # 29.1 km
    for dist, seen in ((0.95 * d, True), (1.05 * d, False)):
        clear = ray_clearance_m(z, 100.0, (50.0, 150.0, 0.0), (50.0 + dist, 150.0, h))
        assert (clear > 0.0) is seen, (dist, clear)
