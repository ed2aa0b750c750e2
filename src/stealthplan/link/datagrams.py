"""Another system's UDP datagrams set aside before pymavlink parses them (issue 30).

A second autopilot flooding the link at 5000 messages per second costs the ground station
~35 us of parsing each (pymavlink decodes and checks every frame) before ``Link.recv`` can
see it is not the target's. On a UDP link a datagram normally holds exactly one frame, and
its header says who sent it: such a datagram from another system is dropped on a look at
its header. Anything else (several frames, a partial frame, junk, a stream link) goes to
the parser as before, and ``Link.from_target`` still decides after parsing.

A heartbeat from a system not heard before still passes (the link remembers other
autopilots, :meth:`stealthplan.link.connection.Link.others`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..mavlink import mavutil

#: Datagrams looked at per ``recv`` call before one is handed on (or none): a flood never
#: keeps the caller in the loop.
MAX_DROPPED_PER_CALL = 512
#: Other systems whose first heartbeat is let through.
MAX_SYSTEMS_SEEN = 256
_V2, _V1 = 0xFD, 0xFE


def frame_source(data: bytes) -> tuple[int, int] | None:
    """(system id, message id) of a datagram that is exactly one MAVLink frame, else None."""
    n = len(data)
    if n >= 12 and data[0] == _V2:
        size = 12 + data[1] + (13 if data[2] & 0x01 else 0)
        if size != n:
            return None
        return data[5], data[7] | (data[8] << 8) | (data[9] << 16)
    if n >= 8 and data[0] == _V1:
        if 8 + data[1] != n:
            return None
        return data[3], data[5]
    return None


class ForeignFilter:
    """Wraps a pymavlink UDP connection's ``recv`` so that datagrams from systems other than
    ``target()`` are counted in ``dropped`` and never parsed. ``target()`` returns 0 while
    no target is chosen: then everything passes."""

    def __init__(self, conn: Any, target: Callable[[], int]) -> None:
        self.conn = conn
        self.target = target
        self.dropped = 0
        self._seen: set[int] = set()
        self._recv = conn.recv
        conn.recv = self.recv

    @staticmethod
    def applies(conn: Any) -> bool:
        return isinstance(conn, mavutil.mavudp)

    def recv(self, n: int | None = None) -> Any:
        for _ in range(MAX_DROPPED_PER_CALL):
            data = self._recv(n)
            target = self.target()
            if not data or target == 0:
                return data
            src = frame_source(data)
            if src is None or src[0] == target:
                return data
            if src[1] == 0 and src[0] not in self._seen and len(self._seen) < MAX_SYSTEMS_SEEN:
                self._seen.add(src[0])  # its first heartbeat: say who else is here
                return data
            self.dropped += 1
        return b""
