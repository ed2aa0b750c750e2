"""The vehicle's state in flight, read over MAVLink (the link side of ``replan``).

GLOBAL_POSITION_INT gives position, altitude and velocity; MISSION_CURRENT the item being
flown; HEARTBEAT the mode. Two position samples also give the vehicle's clock rate (its
``time_boot_ms`` per second of ours: 1 on a real aircraft, the speed-up of a SITL or of the fake
vehicle), which turns a latency measured here into the vehicle's seconds. Nothing here guesses a
latency: ``probe_round_trip`` measures the link's round trip and loss with harmless requests.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass
from typing import Any

from ..errors import LinkError
from ..mavlink import mavutil
from . import Link

MAV_CMD_REQUEST_MESSAGE = 512
#: a tracker whose newest position is younger than this (s) is fed live
LIVE_TRACKER_S = 0.3
MAV_CMD_DO_SET_MODE = 176
MSG_ID_SYSTEM_TIME = 2
MSG_ID_MISSION_CURRENT = 42
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
#: ArduPlane's custom modes by name (HEARTBEAT custom_mode), those replan commands.
PLANE_MODES = {"AUTO": 10, "RTL": 11, "LOITER": 12}


@dataclass(frozen=True)
class VehicleState:
    """One reading of the vehicle: WGS84 position (deg), altitude AMSL and above home (m),
    velocity north/east/down (m/s), heading (deg from north), the current mission item and
    the item count, the flight mode, armed, the vehicle's clock (ms since boot) at the
    position, our monotonic clock (s) when it arrived, and the vehicle's clock rate."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    heading_deg: float
    mission_seq: int
    mission_total: int
    mode: str
    armed: bool
    time_boot_ms: int
    received_s: float
    clock_rate: float

    @property
    def ground_speed_mps(self) -> float:
        return math.hypot(self.vn_mps, self.ve_mps)

    @property
    def course_rad(self) -> float:
        """Course over ground as eq. 1's phi (rad from east, counter-clockwise)."""
        return math.atan2(self.vn_mps, self.ve_mps)

    def as_dict(self) -> dict[str, Any]:
        return {
            "lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "alt_m": self.alt_m,
            "relative_alt_m": self.relative_alt_m, "vn_mps": self.vn_mps,
            "ve_mps": self.ve_mps, "vd_mps": self.vd_mps, "heading_deg": self.heading_deg,
            "ground_speed_mps": self.ground_speed_mps, "mission_seq": self.mission_seq,
            "mission_total": self.mission_total, "mode": self.mode, "armed": self.armed,
            "time_boot_ms": self.time_boot_ms, "clock_rate": self.clock_rate,
        }


@dataclass(frozen=True)
class RoundTrip:
    """The link's measured round trip (s, median of the answered probes) and the share of
    probes that got no answer."""

    rtt_s: float
    lost_fraction: float
    probes: int


class StateTracker:
    """Keeps the latest position (two samples), mission current and heartbeat as messages
    are received; ``state()`` once all are in."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.positions: list[tuple[float, Any]] = []
        self.current: Any = None
        self.heartbeat: Any = None

    def update(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            self.positions = [*self.positions[-31:], (time.monotonic(), msg)]
        elif t == "MISSION_CURRENT":
            self.current = msg
        elif t == "HEARTBEAT" and int(msg.type) != 6:
            self.heartbeat = msg

    def missing(self) -> list[str]:
        out = []
        if not self.positions:
            out.append("GLOBAL_POSITION_INT (position and velocity)")
        elif len(self.positions) < 2:
            out.append("a second GLOBAL_POSITION_INT (the vehicle's clock)")
        if self.current is None:
            out.append("MISSION_CURRENT (the item being flown)")
        if self.heartbeat is None:
            out.append("HEARTBEAT (the flight mode)")
        return out

    def clock_rate(self) -> float:
        """Vehicle ms per our ms over the samples kept (1.0 if they cannot tell)."""
        (t0, m0), (t1, m1) = self.positions[0], self.positions[-1]
        if t1 - t0 < 0.05 or int(m1.time_boot_ms) <= int(m0.time_boot_ms):
            return 1.0
        return (int(m1.time_boot_ms) - int(m0.time_boot_ms)) / 1000.0 / (t1 - t0)

    def state(self) -> VehicleState:
        t, pos = self.positions[-1]
        hb = self.heartbeat
        mode = mavutil.mode_string_v10(hb)
        hdg = float(pos.hdg) / 100.0 if int(pos.hdg) != 65535 else float("nan")
        return VehicleState(
            lat_deg=pos.lat / 1e7, lon_deg=pos.lon / 1e7, alt_m=pos.alt / 1000.0,
            relative_alt_m=pos.relative_alt / 1000.0, vn_mps=pos.vx / 100.0,
            ve_mps=pos.vy / 100.0, vd_mps=pos.vz / 100.0, heading_deg=hdg,
            mission_seq=int(self.current.seq), mission_total=int(getattr(self.current, "total", 0)),
            mode=mode, armed=bool(int(hb.base_mode) & MAV_MODE_FLAG_SAFETY_ARMED),
            time_boot_ms=int(pos.time_boot_ms), received_s=t, clock_rate=self.clock_rate())


def drain(link: Link, *, tracker: StateTracker | None = None, limit_s: float = 0.5) -> int:
    """Read what is already queued on the link (stale by now), feeding ``tracker``; returns
    the count. Stops at the first 1 ms without a message, or after ``limit_s``."""
    n = 0
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        msg = link.recv(0.001)
        if msg is None:
            break
        n += 1
        if tracker is not None:
            tracker.update(msg)
    return n


def _check_mode(hb: Any, mode: str | None) -> None:
    if mode is None or hb is None:
        return
    now = mavutil.mode_string_v10(hb)
    if now != mode:
        raise LinkError(f"the vehicle is in {now}, not {mode}: replan changes the route of a "
                        f"mission being flown (set {mode} first)", result="mode", stage="state")


def read_vehicle_state(link: Link, *, timeout_s: float = 3.0, span_s: float = 0.3,
                       tracker: StateTracker | None = None,
                       mode: str | None = None) -> VehicleState:
    """The vehicle's state from fresh messages: GLOBAL_POSITION_INT over at least ``span_s``
    of our clock (the last one is the state; the span gives the vehicle's clock rate),
    MISSION_CURRENT and HEARTBEAT, within ``timeout_s``; LinkError (exit 4) names what did not
    come. Messages queued before the call are read first and not used for the position.
    With ``mode``, a heartbeat in another mode raises LinkError at once, saying so.

    A ``tracker`` fed as messages arrive (``guard`` reads the link all the time) gives the
    clock's span: then one fresh GLOBAL_POSITION_INT is enough (a tenth of a second at
    ArduPilot's 10 Hz instead of ``span_s``)."""
    t_call = time.monotonic()
    live = (tracker is not None and len(tracker.positions) >= 2
            and t_call - tracker.positions[-1][0] < LIVE_TRACKER_S
            and tracker.positions[-1][0] - tracker.positions[0][0] >= span_s)
    drain(link, tracker=tracker)
    t_fresh = time.monotonic()  # what comes from now on was sent after the call
    tr = StateTracker(link)
    if live:
        assert tracker is not None
        tr.positions = list(tracker.positions)
    if tracker is not None and tracker.heartbeat is not None:
        tr.heartbeat = tracker.heartbeat  # the mode is known; position must be fresh
    elif link.vehicle_heartbeat is not None:
        tr.heartbeat = link.vehicle_heartbeat
    if tracker is not None and tracker.current is not None:
        tr.current = tracker.current
    _check_mode(tr.heartbeat, mode)
    # MISSION_CURRENT streams at ~1 Hz: ask for one now (ArduPilot answers REQUEST_MESSAGE)
    link.send("command_long", MAV_CMD_REQUEST_MESSAGE, 0, MSG_ID_MISSION_CURRENT,
              0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + timeout_s
    asked_again = False

    def short() -> list[str]:
        out = tr.missing()
        if live and tr.positions[-1][0] <= t_fresh:
            out.append("a GLOBAL_POSITION_INT sent after the request")
        if not out and tr.positions[-1][0] - tr.positions[0][0] < span_s:
            out.append(f"GLOBAL_POSITION_INT over {span_s:g} s (the vehicle's clock)")
        return out

    while short():
        left = deadline - time.monotonic()
        if left <= 0:
            raise LinkError(f"no {' and no '.join(short())} from the vehicle within "
                            f"{timeout_s:g} s", result="timeout", stage="state")
        if not asked_again and left < timeout_s / 2 and tr.current is None:
            asked_again = True
            link.send("command_long", MAV_CMD_REQUEST_MESSAGE, 1, MSG_ID_MISSION_CURRENT,
                      0, 0, 0, 0, 0, 0)
        msg = link.recv(min(left, 0.2))
        if msg is not None:
            tr.update(msg)
            if tracker is not None:
                tracker.update(msg)
            if msg.get_type() == "HEARTBEAT":
                _check_mode(tr.heartbeat, mode)
    return tr.state()


def probe_round_trip(link: Link, *, probes: int = 5, timeout_s: float = 0.3) -> RoundTrip:
    """Measure the link: COMMAND_LONG REQUEST_MESSAGE(SYSTEM_TIME) ``probes`` times, each
    answered by a COMMAND_ACK; the median answer time and the share unanswered."""
    times: list[float] = []
    for k in range(probes):
        t0 = time.monotonic()
        link.send("command_long", MAV_CMD_REQUEST_MESSAGE, k, MSG_ID_SYSTEM_TIME,
                  0, 0, 0, 0, 0, 0)
        while (left := t0 + timeout_s - time.monotonic()) > 0:
            msg = link.recv(left)
            if (msg is not None and msg.get_type() == "COMMAND_ACK"
                    and int(msg.command) == MAV_CMD_REQUEST_MESSAGE):
                times.append(time.monotonic() - t0)
                break
    lost = 1.0 - len(times) / probes
    rtt = statistics.median(times) if times else timeout_s
    return RoundTrip(rtt_s=rtt, lost_fraction=lost, probes=probes)


def set_mode(link: Link, mode: str, *, timeout_s: float = 0.5, retries: int = 10) -> None:
    """Command ArduPlane mode ``mode`` (MAV_CMD_DO_SET_MODE), confirmed by COMMAND_ACK
    ACCEPTED; LinkError if refused or unanswered."""
    custom = PLANE_MODES[mode]
    for attempt in range(retries + 1):
        link.send("command_long", MAV_CMD_DO_SET_MODE, attempt,
                  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(left)
            if (msg is None or msg.get_type() != "COMMAND_ACK"
                    or int(msg.command) != MAV_CMD_DO_SET_MODE):
                continue
            if int(msg.result) == 0:
                return
            raise LinkError(f"vehicle refused mode {mode} (MAV_RESULT {int(msg.result)})",
                            result="denied", stage="mode")
    raise LinkError(f"no answer to the {mode} mode command after {retries} retries",
                    result="timeout", stage="mode")
