"""The scripted fake vehicle (mission server, faults, bank-to-turn flight) and the tlog
replay stub. Tests and ``stealthplan fake-vehicle`` use the same code."""

from .faults import FaultScript, LinkFaults, VehicleFaults, load_script, parse_script
from .flight import Flight, FlightParams, TrackPoint
from .relay import LossyRelay
from .server import FakeVehicle, TlogWriter, VehicleOptions, run_vehicle
from .track import write_track_csv, write_track_geojson

__all__ = [
    "FakeVehicle",
    "FaultScript",
    "Flight",
    "FlightParams",
    "LinkFaults",
    "LossyRelay",
    "TlogWriter",
    "TrackPoint",
    "VehicleOptions",
    "VehicleFaults",
    "load_script",
    "parse_script",
    "run_vehicle",
    "write_track_csv",
    "write_track_geojson",
]
