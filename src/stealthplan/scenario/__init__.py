"""Scenarios (SPEC section 2): the spec types (`.spec`) and the TOML reader (`.reader`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .spec import ALTITUDE_FRAMES as ALTITUDE_FRAMES
from .spec import AUTOPILOTS as AUTOPILOTS
from .spec import END_ACTIONS as END_ACTIONS
from .spec import EQ7_KEYS as EQ7_KEYS
from .spec import MAX_CELL_M as MAX_CELL_M
from .spec import MAX_DISTANCE_M as MAX_DISTANCE_M
from .spec import MAX_HEIGHT_M as MAX_HEIGHT_M
from .spec import MAX_SAMPLES as MAX_SAMPLES
from .spec import MAX_SCAN_PERIOD_S as MAX_SCAN_PERIOD_S
from .spec import MAX_WEIGHT as MAX_WEIGHT
from .spec import MIN_TOLERANCE_M as MIN_TOLERANCE_M
from .spec import ROBUST_MODES as ROBUST_MODES
from .spec import SYNTHETIC_KINDS as SYNTHETIC_KINDS
from .spec import TRAJECTORY_METHODS as TRAJECTORY_METHODS
from .spec import AircraftSpec as AircraftSpec
from .spec import AltitudeFrame as AltitudeFrame
from .spec import Autopilot as Autopilot
from .spec import EndAction as EndAction
from .spec import FlightSpec as FlightSpec
from .spec import MissionSpec as MissionSpec
from .spec import Position as Position
from .spec import RadarSpec as RadarSpec
from .spec import Scenario as Scenario
from .spec import SearchSpec as SearchSpec
from .spec import TerrainSpec as TerrainSpec
from .spec import TrajectoryMethod as TrajectoryMethod
from .spec import TrajectorySpec as TrajectorySpec
from .spec import ZoneSpec as ZoneSpec
from .spec import unsupported_altitude_frame as unsupported_altitude_frame

if TYPE_CHECKING:
    from .reader import load_radar_file as load_radar_file
    from .reader import load_scenario as load_scenario
    from .reader import parse_scenario as parse_scenario

_READER = ('load_radar_file', 'load_scenario', 'parse_scenario')


def __getattr__(name: str) -> Any:
    """The TOML reader loads on first use: importing the spec types never loads it."""
    if name in _READER:
        from . import reader

        return getattr(reader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
