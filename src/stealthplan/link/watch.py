"""What the vehicle says while a rolling feed runs (``link.rolling``): fed by every message
the feed receives, in any transfer.

MISSION_CURRENT gives the slot flown (and how often it is said) and PX4's plan id,
HEARTBEAT the mode and whether the vehicle is armed, GLOBAL_POSITION_INT its position,
ground speed and clock (its ``time_boot_ms`` against ours: the speed-up of a SITL or of the
fake vehicle), STATUSTEXT what it says in words (ArduPilot's capacity). It also counts the
bytes received by message type (the link use in ``RollingReport``).
``link.telemetry.StateTracker`` is the re-planner's reader of the same messages; this one
keeps what the feed needs over a whole flight.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from ..mavlink import mavlink, mavutil


@dataclass
class Watch:
    """The vehicle's latest words, and when each came (our monotonic clock, s)."""

    current_slot: int | None = None
    current_at: float = 0.0
    previous_current_at: float = 0.0
    reports: int = 0
    #: the last MISSION_CURRENT's ``mission_id`` (PX4: the active mission's CRC32; 0 where
    #: none is sent)
    mission_id: int = 0
    heard_at: float = field(default_factory=time.monotonic)
    mode: str = ""
    armed: bool = False
    #: armed and in a mission mode at some heartbeat (it has flown the route)
    flew: bool = False
    flew_at: float = 0.0
    heartbeat_at: float = 0.0
    statustexts: list[str] = field(default_factory=list)
    lat_deg: float | None = None
    lon_deg: float | None = None
    speed_mps: float = 0.0
    clock: list[tuple[float, int]] = field(default_factory=list)
    bytes_in: dict[str, int] = field(default_factory=dict)

    def update(self, msg: Any) -> None:
        now = time.monotonic()
        t = msg.get_type()
        self.heard_at = now
        try:
            n = len(msg.get_msgbuf())
        except (AttributeError, TypeError):
            n = 0
        self.bytes_in[t] = self.bytes_in.get(t, 0) + n
        if t == "MISSION_CURRENT":
            self.current_slot = int(msg.seq)
            self.previous_current_at, self.current_at = self.current_at, now
            self.reports += 1
            self.mission_id = int(getattr(msg, "mission_id", 0) or 0)
        elif t == "STATUSTEXT":
            self.statustexts.append(str(msg.text))
        elif t == "HEARTBEAT" and int(msg.type) != mavlink.MAV_TYPE_GCS:
            self.mode = str(mavutil.mode_string_v10(msg))
            self.armed = bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.flew and self.armed and self.in_mission_mode():
                self.flew, self.flew_at = True, now
            self.heartbeat_at = now
        elif t == "GLOBAL_POSITION_INT":
            self.lat_deg, self.lon_deg = msg.lat / 1e7, msg.lon / 1e7
            self.speed_mps = math.hypot(msg.vx, msg.vy) / 100.0
            boot_ms = int(msg.time_boot_ms)
            if self.clock and boot_ms < self.clock[-1][1]:
                self.clock = []  # a reboot
            self.clock = [*self.clock[-19:], (now, boot_ms)]

    def in_mission_mode(self) -> bool:
        """Whether the last heartbeat's mode flies the stored mission (ArduPilot's AUTO,
        PX4's AUTO_MISSION, as pymavlink names them)."""
        return self.mode in ("AUTO", "MISSION")

    def landed(self) -> bool:
        """Armed in a mission mode once, disarmed now: it will fly no further items."""
        return self.flew and self.heartbeat_at > 0 and not self.armed

    def clock_rate(self) -> float:
        """Vehicle seconds per our second (1 until two positions tell)."""
        if len(self.clock) < 2:
            return 1.0
        (t0, b0), (t1, b1) = self.clock[0], self.clock[-1]
        if t1 - t0 < 0.05 or b1 <= b0:
            return 1.0
        return (b1 - b0) / 1000.0 / (t1 - t0)
