"""What the fake vehicle leaves behind: the flown track for ``--track-out`` (GeoJSON, CSV with
the fence breaches, the items reached) and the ``--record`` tlog of every message."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

from .flight import Flight, write_reached_csv, write_track_csv, write_track_geojson
from .geofence import FenceShape, breaches


class TlogWriter:
    """pymavlink tlog: each message as an 8-byte big-endian usec timestamp + raw bytes."""

    def __init__(self, path: str | Path) -> None:
        self._fh: BinaryIO = open(path, "wb")
        self._lock = threading.Lock()

    def write(self, msg: Any) -> None:
        buf = msg.get_msgbuf()
        with self._lock:
            self._fh.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))
            self._fh.flush()  # readable while recording (a replay attack test reads it live)

    def close(self) -> None:
        with self._lock:
            self._fh.close()


def write_flight_track(flight: Flight, stem: str | Path, *, fence_shapes: Sequence[FenceShape],
                       max_bank_deg: float) -> tuple[Path, Path]:
    """Write ``flight``'s track as ``stem.geojson``, ``stem.csv`` (a fence-breach flag per
    point when a fence is stored) and ``stem.reached.csv``; the first two paths."""
    stem = Path(stem)
    gj, cs = stem.with_suffix(".geojson"), stem.with_suffix(".csv")
    write_track_geojson(flight.track, gj, max_bank_deg=max_bank_deg)
    track = flight.track
    flags = [bool(b) for b in breaches(fence_shapes, [p.lat_deg for p in track],
                                       [p.lon_deg for p in track])
             ] if fence_shapes else None
    write_track_csv(track, cs, fence_breach=flags)
    write_reached_csv(flight, stem.with_suffix(".reached.csv"))
    return gj, cs
