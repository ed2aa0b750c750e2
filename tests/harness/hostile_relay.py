"""A hostile telemetry link for tests: a UDP relay between a ground station and a vehicle
(the fake one, MAVSDK's, a SITL) that damages and adds to what it carries.

    ground station --udpout--> 127.0.0.1:listen_port [HostileRelay] ---> vehicle (udpin)

What it can do, each seeded, per direction where that makes sense (:class:`Noise`):

- lose datagrams; corrupt one (a flipped byte past the header: a bad CRC) or cut it short
  (a truncated frame);
- add junk: random bytes, MAVLink 1 frames (harmless ones: a GCS heartbeat, STATUSTEXT,
  SYSTEM_TIME from ``noise_system``), MAVLink 2 frames with message ids no dialect knows;
- :class:`Flood`: a second autopilot's HEARTBEAT and GLOBAL_POSITION_INT towards the ground
  station, up to 5000 messages per second;
- :class:`Spoofer`: answers the ground station's mission messages first, addressed to the
  ground station's own ids, from another system id (MISSION_ACK with a NACK, MISSION_REQUEST
  for items that do not exist, early ACCEPTED, MISSION_COUNT and MISSION_ITEM_INT for
  read-backs, a MISSION_CURRENT confirming any set-current, COMMAND_ACK DENIED, and
  MISSION_CURRENT at ``current_hz``);
- ``extra_vehicles``: forward the ground station's traffic to more vehicles too (a link that
  really is shared) and their answers back.

Bounded: nothing is added after ``max_injected`` datagrams or ``max_duration_s`` seconds
(it then relays, still losing and corrupting as scripted), and it binds and sends on
loopback addresses only (``ValueError`` otherwise). ``stats`` counts what it did.

Usage::

    script = HostileScript(seed=3, down=Noise(loss=0.1, junk=0.2), flood=Flood(rate_hz=5000))
    with FakeVehicle(f"udpin:127.0.0.1:{vport}") as v, \\
            HostileRelay(rport, ("127.0.0.1", vport), script) as relay:
        link.upload_mission(f"udpout:127.0.0.1:{rport}", mission, target_system=1)
    assert relay.stats.flood > 0

Reused by the rolling-upload tests (issue 25): keep the constructor and the three script
types stable.
"""

from __future__ import annotations

import ipaddress
import math
import random
import struct
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from stealthplan.mavlink import mavlink
from stealthplan.vehicle.relay import UdpForwarder

#: The highest flood rate the relay is asked for (messages per second).
MAX_FLOOD_HZ = 5000.0
#: Largest burst sent in one tick when the relay's thread fell behind its flood schedule.
MAX_BURST = 200


@dataclass(frozen=True)
class Noise:
    """What happens to datagrams in one direction (probabilities 0..1, per datagram).

    ``loss``, ``bad_crc`` and ``truncated`` act on the real datagram (at most one of them);
    ``junk``, ``mavlink1`` and ``unknown_id`` each add one datagram after it.
    """

    loss: float = 0.0
    bad_crc: float = 0.0
    truncated: float = 0.0
    junk: float = 0.0
    mavlink1: float = 0.0
    unknown_id: float = 0.0
    #: MAVLink 2 message ids never delivered (a vehicle that does not send them)
    drop_ids: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        for name in ("loss", "bad_crc", "truncated", "junk", "mavlink1", "unknown_id"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"invalid value for {name!r}; must be in [0, 1], got {p}")
        if self.loss + self.bad_crc + self.truncated > 1.0:
            raise ValueError("loss + bad_crc + truncated must be <= 1")


@dataclass(frozen=True)
class Flood:
    """A second autopilot flooding the ground station: HEARTBEAT and GLOBAL_POSITION_INT
    (one heartbeat in every ``heartbeat_every`` messages) at ``rate_hz``."""

    rate_hz: float = 200.0
    system_id: int = 77
    component_id: int = 1
    mav_type: int = mavlink.MAV_TYPE_FIXED_WING
    autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    heartbeat_every: int = 2

    def __post_init__(self) -> None:
        if not 0.0 < self.rate_hz <= MAX_FLOOD_HZ:
            raise ValueError(f"invalid value for 'rate_hz'; must be in (0, {MAX_FLOOD_HZ:g}], "
                             f"got {self.rate_hz}")
        if self.heartbeat_every < 1:
            raise ValueError("invalid value for 'heartbeat_every'; must be >= 1")


@dataclass(frozen=True)
class Spoofer:
    """Answers the ground station's mission messages from ``system_id``, addressed to the
    ground station's ids, before the vehicle can.

    ``nack`` is the MAV_MISSION_RESULT it answers a MISSION_COUNT with; ``heartbeat`` makes
    it announce itself as an autopilot too (then the link has two); ``current_hz`` is the
    rate of its unprompted MISSION_CURRENT.
    """

    system_id: int = 66
    component_id: int = 1
    nack: int = mavlink.MAV_MISSION_DENIED
    heartbeat: bool = False
    current_hz: float = 10.0


@dataclass(frozen=True)
class HostileScript:
    """Everything a HostileRelay does. ``up`` acts on ground station -> vehicle, ``down``
    on vehicle -> ground station."""

    seed: int = 0
    up: Noise = field(default_factory=Noise)
    down: Noise = field(default_factory=Noise)
    flood: Flood | None = None
    spoofer: Spoofer | None = None
    #: A system id that the junk MAVLink 1 frames and unknown-id frames come from.
    noise_system: int = 99
    max_injected: int = 500_000
    max_duration_s: float = 120.0


@dataclass
class HostileStats:
    """What the relay did (mutable counters; read them after it stopped)."""

    forwarded_up: int = 0
    forwarded_down: int = 0
    lost: int = 0
    dropped_by_id: int = 0
    bad_crc: int = 0
    truncated: int = 0
    junk: int = 0
    mavlink1: int = 0
    unknown_id: int = 0
    flood: int = 0
    spoofed: Counter[str] = field(default_factory=Counter)

    @property
    def injected(self) -> int:
        return (self.junk + self.mavlink1 + self.unknown_id + self.flood
                + sum(self.spoofed.values()))


def _loopback(host: str) -> None:
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"HostileRelay runs on loopback addresses only, got {host!r}")


class _Encoder:
    """A pymavlink encoder of one source's messages (its own sequence numbers)."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def pack(self, msg: Any, *, v1: bool = False) -> bytes:
        return bytes(msg.pack(self.mav, force_mavlink1=v1))


class HostileRelay(UdpForwarder):
    """UDP relay applying a :class:`HostileScript` to real traffic (see the module doc).

    ``listen_port`` is where the ground station sends (``udpout:127.0.0.1:PORT``);
    ``vehicle_addr`` the vehicle's ``udpin`` address; ``extra_vehicles`` more vehicles that
    get the same traffic. Start and stop it as a context manager.
    """

    poll_s = 0.002

    def __init__(self, listen_port: int, vehicle_addr: tuple[str, int],
                 script: HostileScript | None = None, *, host: str = "127.0.0.1",
                 extra_vehicles: Sequence[tuple[str, int]] = ()) -> None:
        for h in (host, vehicle_addr[0], *(a[0] for a in extra_vehicles)):
            _loopback(h)
        super().__init__(listen_port, vehicle_addr, host=host)
        self.script = script or HostileScript()
        self.extra_vehicles = tuple(extra_vehicles)
        self.stats = HostileStats()
        self._rng = random.Random(self.script.seed)
        self._t0: float | None = None
        self._parser = mavlink.MAVLink(None)  # reads the ground station's messages
        self._parser.robust_parsing = True
        self._gcs_ids: tuple[int, int] | None = None
        self._noise = _Encoder(self.script.noise_system, 1)
        f = self.script.flood
        self._flood = _Encoder(f.system_id, f.component_id) if f is not None else None
        self._flood_frames: list[bytes] = []
        s = self.script.spoofer
        self._spoof = _Encoder(s.system_id, s.component_id) if s is not None else None
        self._last_spoof_hb = -math.inf
        self._last_spoof_current = -math.inf
        self._last_flood_t: float | None = None
        self._flood_due = 0.0

    # ------------------------------------------------------------------ bounds

    def _may_inject(self, now: float) -> bool:
        if self._t0 is None:
            self._t0 = now
        return (self.stats.injected < self.script.max_injected
                and now - self._t0 < self.script.max_duration_s)

    # ------------------------------------------------------------------ per datagram

    def to_vehicle(self, data: bytes) -> None:
        super().to_vehicle(data)
        for addr in self.extra_vehicles:
            self.veh_sock.sendto(data, addr)

    def _damaged(self, data: bytes, noise: Noise) -> bytes | None:
        """``data`` as the link delivers it: None when lost."""
        if noise.drop_ids and len(data) > 9 and data[0] == 0xFD \
                and data[7] | data[8] << 8 | data[9] << 16 in noise.drop_ids:
            self.stats.dropped_by_id += 1
            return None
        r = self._rng.random()
        if r < noise.loss:
            self.stats.lost += 1
            return None
        r -= noise.loss
        if r < noise.bad_crc and len(data) > 12:
            i = self._rng.randrange(10, len(data))
            b = bytearray(data)
            b[i] ^= 1 << self._rng.randrange(8)
            self.stats.bad_crc += 1
            return bytes(b)
        r -= noise.bad_crc
        if r < noise.truncated and len(data) > 2:
            self.stats.truncated += 1
            return data[: self._rng.randrange(1, len(data))]
        return data

    def _extras(self, noise: Noise, now: float) -> list[bytes]:
        """The junk added after one datagram."""
        out: list[bytes] = []
        if not self._may_inject(now):
            return out
        rng = self._rng
        if noise.junk and rng.random() < noise.junk:
            out.append(rng.randbytes(rng.randrange(1, 64)))
            self.stats.junk += 1
        if noise.mavlink1 and rng.random() < noise.mavlink1:
            out.append(self._mavlink1_frame(now))
            self.stats.mavlink1 += 1
        if noise.unknown_id and rng.random() < noise.unknown_id:
            out.append(self._unknown_id_frame())
            self.stats.unknown_id += 1
        return out

    def _mavlink1_frame(self, now: float) -> bytes:
        mav = self._noise.mav
        pick = self._rng.randrange(3)
        if pick == 0:
            msg = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                       0, 0, mavlink.MAV_STATE_ACTIVE)
        elif pick == 1:
            msg = mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"hostile relay noise")
        else:
            msg = mav.system_time_encode(int(now * 1e6), int(now * 1000) & 0xFFFFFFFF)
        return self._noise.pack(msg, v1=True)

    def _unknown_id_frame(self) -> bytes:
        """A MAVLink 2 frame whose message id is in no dialect (its CRC cannot be checked)."""
        rng = self._rng
        payload = rng.randbytes(rng.randrange(1, 40))
        msgid = rng.randrange(50_000, 1 << 24)
        header = struct.pack("<BBBBBBB", len(payload), 0, 0, rng.randrange(256),
                             self.script.noise_system, 1, msgid & 0xFF) \
            + struct.pack("<H", msgid >> 8)
        return b"\xfd" + header + payload + rng.randbytes(2)

    def _from_gcs(self, data: bytes, now: float) -> None:
        self.stats.forwarded_up += 1
        if self._spoof is not None:
            self._spoof_answers(data, now)
        out = self._damaged(data, self.script.up)
        if out is not None:
            self.to_vehicle(out)
        for extra in self._extras(self.script.up, now):
            self.to_vehicle(extra)

    def _from_vehicle(self, data: bytes, now: float) -> None:
        self.stats.forwarded_down += 1
        out = self._damaged(data, self.script.down)
        if out is not None:
            self.to_gcs(out)
        for extra in self._extras(self.script.down, now):
            self.to_gcs(extra)

    # ------------------------------------------------------------------ flood

    def _flood_ring(self) -> list[bytes]:
        """256 flood frames, one per sequence number, encoded once (the flood then costs a
        send per message, not an encode)."""
        f = self.script.flood
        assert f is not None and self._flood is not None
        mav = self._flood.mav
        out = []
        for k in range(256):
            if k % f.heartbeat_every == 0:
                msg = mav.heartbeat_encode(f.mav_type, f.autopilot,
                                           mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10,
                                           mavlink.MAV_STATE_ACTIVE)
            else:
                msg = mav.global_position_int_encode(
                    k * 100, 365_000_000 + 10 * k, -844_000_000, 500_000, 100_000, 2000, 0, 0,
                    9000)
            out.append(self._flood.pack(msg))
        return out

    def _tick_flood(self, now: float) -> None:
        f = self.script.flood
        if f is None or self.gcs_addr is None:
            return
        if self._last_flood_t is None:
            self._last_flood_t = now
            return
        self._flood_due += (now - self._last_flood_t) * f.rate_hz
        self._last_flood_t = now
        n = min(int(self._flood_due), MAX_BURST)
        self._flood_due = min(self._flood_due - n, float(MAX_BURST))  # no catch-up storm
        if n and not self._flood_frames:
            self._flood_frames = self._flood_ring()
        while n > 0 and self._may_inject(now):
            self.to_gcs(self._flood_frames[self.stats.flood % 256])
            self.stats.flood += 1
            n -= 1

    # ------------------------------------------------------------------ spoofer

    def _spoof_send(self, msg: Any) -> None:
        assert self._spoof is not None
        self.to_gcs(self._spoof.pack(msg))
        self.stats.spoofed[msg.get_type()] += 1

    def _spoof_answers(self, data: bytes, now: float) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # the relay reads what it can; a bad frame is not its problem
            return
        assert self._spoof is not None
        for m in msgs:
            if m.get_type() == "BAD_DATA" or not self._may_inject(now):
                continue
            self._gcs_ids = (m.get_srcSystem(), m.get_srcComponent())
            self._spoof_one(m)

    def _spoof_one(self, m: Any) -> None:
        assert self._spoof is not None and self._gcs_ids is not None and \
            self.script.spoofer is not None
        mav = self._spoof.mav
        gs, gc = self._gcs_ids
        mt = int(getattr(m, "mission_type", 0))
        kind = m.get_type()
        if kind == "MISSION_COUNT":
            self._spoof_send(mav.mission_request_int_encode(gs, gc, int(m.count) + 7, mt))
            self._spoof_send(mav.mission_ack_encode(gs, gc, self.script.spoofer.nack, mt))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._spoof_send(mav.mission_ack_encode(gs, gc, mavlink.MAV_MISSION_ACCEPTED, mt))
            self._spoof_send(mav.mission_request_int_encode(gs, gc, int(m.seq) + 2, mt))
        elif kind == "MISSION_REQUEST_LIST":
            self._spoof_send(mav.mission_count_encode(gs, gc, 3, mt))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._spoof_send(mav.mission_item_int_encode(
                gs, gc, int(m.seq), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 123_456_789, 23_456_789,
                999.0, mt))
        elif kind == "MISSION_ACK":
            self._spoof_send(mav.mission_request_int_encode(gs, gc, 0, mt))
        elif kind == "MISSION_CLEAR_ALL":
            self._spoof_send(mav.mission_ack_encode(gs, gc, mavlink.MAV_MISSION_ERROR, mt))
        elif kind == "MISSION_SET_CURRENT":
            # a false confirmation: what the ground station waits for, whatever the vehicle does
            self._spoof_send(mav.mission_current_encode(int(m.seq), 0))
        elif kind == "COMMAND_LONG":
            self._spoof_send(mav.command_ack_encode(int(m.command), mavlink.MAV_RESULT_DENIED,
                                                    0, 0, gs, gc))
            if int(m.command) == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
                self._spoof_send(mav.mission_current_encode(int(m.param1), 0))

    def _tick_spoofer(self, now: float) -> None:
        s = self.script.spoofer
        if s is None or self.gcs_addr is None or not self._may_inject(now):
            return
        assert self._spoof is not None
        mav = self._spoof.mav
        if s.heartbeat and now - self._last_spoof_hb >= 1.0:
            self._last_spoof_hb = now
            self._spoof_send(mav.heartbeat_encode(
                mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10, mavlink.MAV_STATE_ACTIVE))
        if s.current_hz > 0 and now - self._last_spoof_current >= 1.0 / s.current_hz:
            self._last_spoof_current = now
            self._spoof_send(mav.mission_current_encode(9, 0))

    def _tick(self, now: float, idle: bool) -> None:
        self._tick_flood(now)
        self._tick_spoofer(now)
