"""Recorded-message stub: play the vehicle side of a tlog back over a loopback socket and
check, field by field, that the ground station sends what the recording holds.

A recording is a pymavlink tlog (8-byte big-endian usec timestamp + raw MAVLink packet per
message) holding both directions, as the fake vehicle's ``record=`` option writes it.
HEARTBEAT and SYSTEM_TIME are left out of the comparison (they follow the clock, not the
protocol); the replay vehicle sends its own 1 Hz heartbeats.

A signed recording is played with its key (``signing_key``): the stub signs what it sends
(fresh timestamps: the recorded ones would be refused as a replay) and takes only correctly
signed, fresh messages from the ground station, as the fake vehicle does with a key; a
message signed in the recording that comes unsigned counts as a mismatch.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..mavlink import mavlink, mavutil
from ..mavlink.signing import ARDUPILOT_UNSIGNED_OK, SigningKey, apply_to
from ..mission import MissionItem

_CLOCK_MESSAGES = {"HEARTBEAT", "SYSTEM_TIME", "BAD_DATA"}


@dataclass(frozen=True)
class Recorded:
    """One recorded message: time (s), direction, the parsed message."""

    t_s: float
    from_vehicle: bool
    msg: Any


def read_tlog(path: str | Path, *, vehicle_system: int = 1) -> list[Recorded]:
    """All messages of a tlog but the clock-driven ones, in recorded order."""
    log = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := log.recv_msg()) is not None:
            if m.get_type() in _CLOCK_MESSAGES:
                continue
            out.append(Recorded(float(getattr(m, "_timestamp", 0.0)),
                                m.get_srcSystem() == vehicle_system, m))
    finally:
        log.close()
    return out


def recorded_uploads(path: str | Path, *, vehicle_system: int = 1) -> dict[int, list[MissionItem]]:
    """The item lists the ground station sent in a recording, by mission type."""
    from ..link import item_from_msg

    counts: dict[int, int] = {}
    items: dict[int, dict[int, MissionItem]] = {}
    for r in read_tlog(path, vehicle_system=vehicle_system):
        t = r.msg.get_type()
        mt = int(getattr(r.msg, "mission_type", 0))
        if r.from_vehicle:
            continue
        if t == "MISSION_COUNT":
            counts.setdefault(mt, int(r.msg.count))
            items.setdefault(mt, {})
        elif t == "MISSION_ITEM_INT":
            items.setdefault(mt, {}).setdefault(int(r.msg.seq), item_from_msg(r.msg))
    return {mt: [items[mt][i] for i in sorted(items[mt])] for mt in counts}


def _fields(msg: Any) -> dict[str, Any]:
    d = msg.to_dict()
    d.pop("mavpackettype", None)
    d["_src"] = (msg.get_srcSystem(), msg.get_srcComponent())
    return d


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


@dataclass
class ReplayResult:
    """What a replay found: messages compared, mismatches (index, type, field, want, got)."""

    compared: int = 0
    expected: int = 0
    mismatches: list[tuple[int, str, str, Any, Any]] = field(default_factory=list)
    missing: int = 0
    done: bool = False


class ReplayVehicle:
    """Plays the vehicle side of a recording over ``url``; ``result`` says how the ground
    station's messages compared with the recorded ones."""

    def __init__(self, url: str, recording: Sequence[Recorded] | str | Path, *,
                 step_timeout_s: float = 3.0, vehicle_system: int = 1,
                 vehicle_component: int = 1, signing_key: SigningKey | None = None,
                 first_timeout_s: float = 10.0) -> None:
        self.events = (read_tlog(recording, vehicle_system=vehicle_system)
                       if isinstance(recording, str | Path) else list(recording))
        self.conn = mavutil.mavlink_connection(url, source_system=vehicle_system,
                                               source_component=vehicle_component)
        self.signing = (apply_to(self.conn, signing_key, allow_unsigned=ARDUPILOT_UNSIGNED_OK,
                                 store=None) if signing_key is not None else None)
        self.step_timeout_s = step_timeout_s
        # the ground station's first message comes after its connect: our heartbeat, then
        # its listening for other autopilots (stealthplan.link.target, 1.2 s)
        self.first_timeout_s = max(first_timeout_s, step_timeout_s)
        self.result = ReplayResult(expected=sum(not e.from_vehicle for e in self.events))
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._hb: threading.Thread | None = None

    def start(self) -> ReplayVehicle:
        self._hb = threading.Thread(target=self._heartbeats, daemon=True)
        self._hb.start()
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout_s: float) -> bool:
        assert self._thread is not None
        self._thread.join(timeout_s)
        return self.result.done

    def stop(self) -> None:
        self._stop.set()
        for t in (self._thread, self._hb):
            if t is not None:
                t.join(timeout=5.0)
        self.conn.close()

    def __enter__(self) -> ReplayVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _send(self, msg: Any) -> None:
        with self._lock:
            self.conn.mav.send(msg)

    def _heartbeats(self) -> None:
        mav = self.conn.mav
        while not self._stop.is_set():
            with self._lock:
                mav.heartbeat_send(1, 3, mav_custom_mode_flag(), 0, 3)  # fixed wing, ArduPilot
            self._stop.wait(1.0)

    def _next_from_gcs(self, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while not self._stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if m is not None and m.get_type() not in _CLOCK_MESSAGES:
                return m
        return None

    def _play(self) -> None:
        res = self.result
        for i, ev in enumerate(self.events):
            if self._stop.is_set():
                return
            if ev.from_vehicle:
                self._send(ev.msg)
                continue
            got = self._next_from_gcs(self.first_timeout_s if res.compared == 0
                                      else self.step_timeout_s)
            if got is None:
                res.missing = res.expected - res.compared
                return
            res.compared += 1
            want = _fields(ev.msg)
            have = _fields(got)
            if _signed(ev.msg) and not getattr(got, "_signed", False):
                res.mismatches.append((i, ev.msg.get_type(), "signed", True, False))
            if got.get_type() != ev.msg.get_type():
                res.mismatches.append((i, ev.msg.get_type(), "type", ev.msg.get_type(),
                                       got.get_type()))
                continue
            for key, value in want.items():
                if not _same(value, have.get(key)):
                    res.mismatches.append((i, ev.msg.get_type(), key, value, have.get(key)))
        res.done = True


def _signed(msg: Any) -> bool:
    """Whether a packet carries a signature (MAVLINK_IFLAG_SIGNED), checked or not."""
    return bool(msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)


def mav_custom_mode_flag() -> int:
    return int(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
