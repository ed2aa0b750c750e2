"""Mission and map file formats: ``waypoints`` (QGC WPL 110), ``plan`` (QGroundControl JSON),
``geojson`` (RFC 7946). Each module is a ``read()``/``write()`` pair; writes are atomic.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..mission import Autopilot, Mission
from .text import atomic_write_bytes, format_float, format_float32, read_text

__all__ = ["atomic_write_bytes", "format_float", "format_float32", "read_mission", "read_text"]


def read_mission(path: str | os.PathLike[str], *,
                 autopilot: Autopilot = "ardupilot") -> Mission:
    """Read a .waypoints or .plan file by its suffix (``autopilot`` applies to .waypoints,
    whose files do not record it; .plan carries firmwareType)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".plan":
        from .plan import read as read_plan

        return read_plan(path)
    if suffix in (".waypoints", ".txt", ".mission"):
        from .waypoints import read as read_waypoints

        return read_waypoints(path, autopilot=autopilot)
    raise InputError(f"unknown mission file type {suffix!r} (expected .waypoints or .plan)",
                     file=str(path))
