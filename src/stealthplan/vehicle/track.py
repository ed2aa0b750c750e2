"""What the fake vehicle leaves behind: the flown track for ``--track-out`` (GeoJSON, CSV with
the fence breaches, the items reached) and the ``--record`` tlog of every message."""

from __future__ import annotations

import csv
import json
import struct
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

from .flight import Flight, TrackPoint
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


def write_track_csv(track: Sequence[TrackPoint], path: str | Path, *,
                    fence_breach: Sequence[bool] | None = None) -> None:
    """Flown track as CSV, one row per sample (SI units, degrees): ``seq`` is the mission item
    flown, ``mode`` the flight mode (AUTO, LOITER, RTL); one file for the whole flight, across
    re-uploads and set-current. With ``fence_breach`` (per sample), a last column
    ``fence_breach`` (0/1): inside the stored fence's forbidden area."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["t_s", "lat_deg", "lon_deg", "alt_m", "x_m", "y_m", "heading_deg",
                    "bank_deg", "speed_mps", "seq", "mode"]
                   + (["fence_breach"] if fence_breach is not None else []))
        for k, p in enumerate(track):
            w.writerow([f"{p.t_s:.2f}", f"{p.lat_deg:.8f}", f"{p.lon_deg:.8f}",
                        f"{p.alt_m:.2f}", f"{p.x_m:.2f}", f"{p.y_m:.2f}",
                        f"{p.heading_deg:.2f}", f"{p.bank_deg:.3f}", f"{p.speed_mps:.2f}",
                        p.seq, p.mode]
                       + ([int(bool(fence_breach[k]))] if fence_breach is not None else []))


def write_reached_csv(flight: Flight, path: str | Path) -> None:
    """Each NAV command completed, in order (``t_s, seq, command, lat_deg, lon_deg, alt_m``:
    the item as it was flown from that slot), then each mode change (``mode`` rows)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["t_s", "event", "seq", "command", "lat_deg", "lon_deg", "alt_m"])
        for t_s, seq, it in flight.reached_items:
            w.writerow([f"{t_s:.2f}", "reached", seq, it.command, f"{it.lat_deg:.8f}",
                        f"{it.lon_deg:.8f}", f"{it.alt_m:.2f}"])
        for t_s, mode in flight.mode_changes:
            w.writerow([f"{t_s:.2f}", f"mode {mode}", "", "", "", "", ""])


def write_track_geojson(track: Sequence[TrackPoint], path: str | Path, *,
                        max_bank_deg: float | None = None) -> None:
    """Flown track as a GeoJSON Feature with a LineString [lon, lat, alt]."""
    coords = [[round(p.lon_deg, 8), round(p.lat_deg, 8), round(p.alt_m, 2)] for p in track]
    props: dict[str, object] = {
        "name": "flown track",
        "duration_s": track[-1].t_s if track else 0.0,
        "max_bank_deg": max((abs(p.bank_deg) for p in track), default=0.0),
    }
    if max_bank_deg is not None:
        props["bank_limit_deg"] = max_bank_deg
    feature = {"type": "Feature", "properties": props,
               "geometry": {"type": "LineString", "coordinates": coords}}
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
