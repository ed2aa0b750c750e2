"""Waiting for one kind of MAVLink message on a ``stealthplan.link.Link`` in a test."""

from __future__ import annotations

import time
from typing import Any


def next_message(link: Any, kind: str, within_s: float) -> Any:
    """The next message of type ``kind`` (e.g. "MISSION_ACK") within ``within_s``, or None;
    messages of other types on the way are dropped."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        m = link.recv(0.05)
        if m is not None and m.get_type() == kind:
            return m
    return None
