"""Scenario text shared by test files (beside conftest's BASE_SCENARIO and RADARS)."""

from __future__ import annotations

from conftest import RADARS

#: conftest's two radars, the first of them uncertain (position and range sigmas), with its
#: own scan period and false-alarm probability.
UNCERTAIN = RADARS.replace(
    "detection_range_m = 500.0",
    "detection_range_m = 500.0\nposition_sigma_m = 150.0\ndetection_range_sigma_m = 60.0\n"
    "scan_period_s = 4.0\npfa = 1e-5")
