"""The fake vehicle: an ArduPilot-like fixed wing speaking the vehicle side of the MAVLink
mission protocol over a real pymavlink connection, with scripted faults and optional flight.

The mission protocol (upload, download, partial write, clear, set current), what ArduPilot
holds and flies while a mission is uploaded in flight and the count of mixed missions flown:
:mod:`.protocol`; the flown track and the tlog: :mod:`.track`.

The fake's clock is simulated time (``time_scale`` simulated seconds per real second, as
SITL's ``--speedup``; it may be changed in flight, as SITL's SIM_SPEEDUP may): ``time_boot_ms``
in SYSTEM_TIME and GLOBAL_POSITION_INT is that clock, and the flight is stepped by it. Like
SITL's, it slows down when the machine is too busy to keep up (``MAX_TICK_REAL_S``).
A reboot while flying (issue 14's fault) does not stop the aircraft: it flies on unheard while
booting and then resumes the stored mission at the current index, read again from storage
(ArduPilot's watchdog restore of ``persistent_data.waypoint_num``).

With a signing key (``signing_key``, or one set by SETUP_SIGNING) it enforces MAVLink 2
signing as ArduPilot's GCS_Signing.cpp does once a key is stored: everything it sends is
signed; of what arrives, only correctly signed, fresh packets are handled, plus unsigned
RADIO_STATUS and RADIO (ArduPilot's ``accept_list``); anything else (unsigned heartbeats,
mission messages and commands, a wrong signature, a replayed or stale timestamp) is dropped
before it is handled and counted in ``signing.stats``. SETUP_SIGNING is taken, as ArduPilot
takes it, from any link that passes that check (any at all while it has no key), never while
armed (flying); an all-zero key with timestamp 0 turns signing off.

Why one module past 500 lines: ``FakeVehicle`` is one autopilot's loop (receive, handle from
the handler table, fly, send) over one state that every handler reads; the mission protocol
(``protocol``), storage rules (``storage``), the track (``track``) and faults (``faults``)
are already their own modules.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..mavlink import mavlink, mavutil
from ..mavlink.signing import (
    ARDUPILOT_UNSIGNED_OK,
    NEW_STREAM_WINDOW,
    Signing,
    SigningKey,
    TimestampStore,
    apply_to,
    vehicle_timestamp,
)
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .faults import FaultScript, FaultyPipe
from .fdm import FlightModel
from .flight import PLANE_MODES, Flight, FlightParams
from .ftp_server import FtpServer
from .geofence import FenceShape, breaches
from .protocol import MissionServer
from .storage import MissionStorage, make_storage
from .track import TlogWriter, write_flight_track

#: The most real time (s) one tick of the simulated clock covers: a vehicle thread starved of
#: the CPU for longer slows the simulation down instead of jumping ahead (SITL's clock is
#: simulated too: on a busy machine it runs slower than --speedup, it never skips).
MAX_TICK_REAL_S = 0.2
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (MAVLink common.xml)
FORCE_DISARM = 21196
#: PX4 custom modes (main mode << 16 | sub mode << 24) of the modes the fake flies
PX4_MODES = {"MANUAL": 1 << 16, "AUTO": (4 << 16) | (4 << 24), "LOITER": (4 << 16) | (3 << 24),
             "RTL": (4 << 16) | (5 << 24)}


@dataclass(frozen=True, kw_only=True)
class VehicleOptions:
    """Everything a fake vehicle is started with (one value, shared by ``FakeVehicle`` and
    ``run_vehicle``). ``autopilot`` ("ardupilot" or "px4") with ``capacity_items`` selects
    that autopilot's storage rules (:mod:`.storage`); without it the legacy rules of the fault
    script (``vehicle.storage``, ``vehicle.max_items``) apply."""

    script: FaultScript | None = None
    fly: bool = False
    autostart: bool = False
    time_scale: float = 1.0
    flight_params: FlightParams | None = None
    flight_model: FlightModel | None = None
    system_id: int = 1
    component_id: int = 1
    track_out: str | Path | None = None
    record: str | Path | None = None
    on_event: Callable[[str], None] | None = None
    signing_key: SigningKey | None = None
    signing_store: TimestampStore | None = None
    autopilot: str | None = None
    capacity_items: int | None = None
    #: with ``autopilot`` "ardupilot": serve MAVLink FTP and the mission as
    #: ``@MISSION/mission.dat`` (:mod:`.ftp_server`), advertised in AUTOPILOT_VERSION
    ftp: bool = True


class FakeVehicle(MissionServer):
    """The scripted fake vehicle. ``start()`` runs it in a thread; ``run()`` in the caller's.

    ``missions`` holds the stored lists by mission type; ``flight`` the current flight; the
    mission protocol's handlers and counters come from ``MissionServer`` (:mod:`.protocol`).
    """

    def __init__(self, url: str, options: VehicleOptions | None = None,
                 **keywords: Any) -> None:
        """``options``, or the same fields as keywords (``VehicleOptions``)."""
        if options is None:
            options = VehicleOptions(**keywords)
        elif keywords:
            options = replace(options, **keywords)
        super().__init__()  # the mission server's state (.protocol)
        self.options = options
        self.url = url
        self.script = options.script or FaultScript()
        self.fly = options.fly
        self.autostart = options.autostart
        self.time_scale = options.time_scale
        self.flight_params = options.flight_params or FlightParams()
        self.flight_model = options.flight_model or FlightModel()
        track_out, record = options.track_out, options.record
        self.track_out = Path(track_out) if track_out is not None else None
        self.on_event = options.on_event
        self.conn = mavutil.mavlink_connection(
            url, source_system=options.system_id, source_component=options.component_id
        )
        self._rng = random.Random(self.script.seed)
        self._in = FaultyPipe(self.script.to_vehicle, self._rng)
        self._out = FaultyPipe(self.script.from_vehicle, self._rng)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._recorder = TlogWriter(record) if record is not None else None
        self.missions: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.storage: MissionStorage | None = None
        if options.autopilot is not None:
            self.storage = make_storage(
                options.autopilot,
                options.capacity_items if options.capacity_items is not None
                else self.script.vehicle.max_items)
            self.missions[MAV_MISSION_TYPE_MISSION] = self.storage.items
        self.ftp: FtpServer | None = None
        if self.storage is not None and self.storage.kind == "ardupilot" and options.ftp:
            self.ftp = FtpServer(self.storage, lambda: self._flying, self._send_ftp,
                                 self._event, self._ftp_fault)
        #: fence breaches flown: (flight time s, lat, lon) where the track entered the stored
        #: fence's forbidden area (vehicle.geofence)
        self.fence_breaches: list[tuple[float, float, float]] = []
        self._fence_shapes: list[FenceShape] = []
        self._in_breach = False
        self.set_currents: list[tuple[float, int]] = []  # (flight time s, seq) accepted
        self.current_seq = 0
        self.flight: Flight | None = None
        self.flight_done = threading.Event()
        self.reboots = 0
        self.gcs_heartbeats = 0
        self.events: list[str] = []
        self._booting_until = 0.0
        self._boot_t0 = time.monotonic()
        # the simulated clock: advanced by real time x time_scale (which may change in
        # flight, as SITL's SIM_SPEEDUP may), and its value at the last boot
        self._sim_s = 0.0
        self._sim_real = time.monotonic()
        self._boot_sim_s = 0.0
        self._last_hb = -1e9
        self._last_pos = -1e9
        self._flown_sim_s = 0.0  # the simulated time the flight has been stepped to
        self._flying = False
        self.signing: Signing | None = None
        self._signing_store = options.signing_store
        self._last_signing_save = time.monotonic()
        if options.signing_key is not None:
            self._enable_signing(options.signing_key, vehicle_timestamp(options.signing_store))

    def _enable_signing(self, key: SigningKey, timestamp: int) -> None:
        store = self._signing_store
        if store is not None and self.signing is not None and self.signing.key != key:
            store = None  # the store given belongs to the key we were started with
        if self.signing is None:
            self.signing = apply_to(self.conn, key, allow_unsigned=ARDUPILOT_UNSIGNED_OK,
                                    store=store, initial_timestamp=timestamp)
        else:
            self.signing.rekey(key, timestamp=timestamp)
            self.signing.store = store

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> FakeVehicle:
        self._thread = threading.Thread(target=self.run, name="fake-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.track_out is not None and self.flight is not None and not self.flight_done.is_set():
            self.write_track(self.track_out)  # a flight still going (loitering): all so far
        if self.signing is not None:
            self.signing.close()
        try:
            self.conn.close()
        except OSError:
            pass
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None

    def __enter__(self) -> FakeVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def mission(self, mission_type: int = MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        """A copy of the stored list of ``mission_type``."""
        with self._lock:
            return list(self.missions[mission_type])


    def _event(self, text: str) -> None:
        self.events.append(text)
        if self.on_event is not None:
            self.on_event(text)

    def run(self, duration_s: float | None = None) -> None:
        """Serve until ``stop()`` (or ``duration_s`` seconds)."""
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            try:
                self._tick()
            except OSError:
                time.sleep(0.01)  # tcp peer gone; pymavlink reconnects on next recv

    # ------------------------------------------------------------------ I/O with faults

    def _send(self, name: str, *args: Any) -> None:
        msg = getattr(self.conn.mav, f"{name}_encode")(*args)
        self._out.push(msg, time.monotonic())

    def _flush_out(self, now: float) -> None:
        for msg in self._out.pop_ready(now):
            if now < self._booting_until:
                continue
            self.conn.mav.send(msg)
            if self._recorder is not None:
                self._recorder.write(msg)

    def _tick(self) -> None:
        now = time.monotonic()
        msg = self.conn.recv_match(blocking=True, timeout=0.005)
        got = 0
        while msg is not None and got < 64:
            if msg.get_type() != "BAD_DATA":
                self._in.push(msg, time.monotonic())
            got += 1
            msg = self.conn.recv_match(blocking=False)
        now = time.monotonic()
        if got == 0:
            self._in.flush_held(now)
            self._out.flush_held(now)
        for m in self._in.pop_ready(now):
            if now < self._booting_until:
                continue  # a rebooting vehicle hears nothing
            if self._recorder is not None:
                self._recorder.write(m)
            self._handle(m, now)
        self._periodic(now)
        # what the handlers queued was stamped after ``now``: flush at the current time, so a
        # reply leaves in this tick, not after the next tick's 5 ms wait for input
        self._flush_out(time.monotonic())

    # ------------------------------------------------------------------ periodic

    def _advance_clock(self, now: float) -> None:
        """Advance the simulated clock to ``now`` (real): ``time_scale`` simulated seconds
        per real second, but never more than ``MAX_TICK_REAL_S`` of real time at once."""
        if now > self._sim_real:
            self._sim_s += min(now - self._sim_real, MAX_TICK_REAL_S) * self.time_scale
            self._sim_real = now

    def _boot_ms(self, now: float) -> int:
        # simulated time since boot (SITL's --speedup scales it the same way)
        self._advance_clock(now)
        return int(max(0.0, self._sim_s - self._boot_sim_s) * 1000)

    @property
    def mode(self) -> str:
        """The flight mode the heartbeat reports (MANUAL on the ground)."""
        if not self._flying or self.flight is None:
            return "MANUAL"
        return self.flight.mode

    def _send_mission_current(self) -> None:
        # PX4's send_mission_current: wpc.mission_id = _crc32[MAV_MISSION_TYPE_MISSION]
        self._send("mission_current", self.current_seq,
                   max(len(self.missions[MAV_MISSION_TYPE_MISSION]) - 1, 0), 0, 0,
                   self.plan_id())

    def _periodic(self, now: float) -> None:
        if now < self._booting_until:
            self._fly(now)  # the aircraft flies on while its autopilot reboots
            return
        if now - self._last_hb >= 1.0:
            self._last_hb = now
            if self.signing is not None:
                self.signing.advance_to_clock()  # as ArduPilot does on GPS time
                if now - self._last_signing_save >= 30.0:  # ArduPilot saves every 30 s
                    self._last_signing_save = now
                    self.signing.save()
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self._flying:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            px4 = self._px4()
            self._send("heartbeat", mavlink.MAV_TYPE_FIXED_WING,
                       mavlink.MAV_AUTOPILOT_PX4 if px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                       base, (PX4_MODES if px4 else PLANE_MODES)[self.mode],
                       mavlink.MAV_STATE_ACTIVE if self._flying else mavlink.MAV_STATE_STANDBY)
            self._send("system_time", int(time.time() * 1e6), self._boot_ms(now))
            if self._flying or self.flight is not None:
                self._send_mission_current()
        self._check_upload(now)
        self._fly(now)

    def _fly(self, now: float) -> None:
        self._advance_clock(now)
        sim_dt = self._sim_s - self._flown_sim_s
        self._flown_sim_s = self._sim_s
        if not self._flying or self.flight is None:
            return
        f = self.flight
        modes = len(f.mode_changes)
        for seq in f.step(sim_dt):
            self._send("mission_item_reached", seq)
        for t_s, mode in f.mode_changes[modes:]:
            self._event(f"mode {mode} at {t_s:.1f} s (seq {f.seq})")
        if f.seq != self.current_seq and not f.done:
            self.current_seq = f.seq
            self._send_mission_current()
        if now - self._last_pos >= 0.1 or f.done:
            self._last_pos = now
            lat, lon = f.latlon()
            hdg = f.heading_deg
            vx = f.v_mps * math.cos(f.phi_rad)  # east
            vy = f.v_mps * math.sin(f.phi_rad)  # north
            self._check_fence(f.t_s, lat, lon)
            self._send("global_position_int", self._boot_ms(now),
                       int(round(lat * 1e7)), int(round(lon * 1e7)),
                       int(round(f.alt_m * 1000)), int(round((f.alt_m - f.home_alt_m) * 1000)),
                       int(round(vy * 100)), int(round(vx * 100)), 0, int(round(hdg * 100)))
        if f.done:
            self._flying = False
            self._event(f"flight done after {f.t_s:.1f} s simulated")
            if self.track_out is not None:
                self.write_track(self.track_out)
            self.flight_done.set()

    def write_track(self, stem: str | Path) -> tuple[Path, Path]:
        """Write the flown track as ``stem.geojson`` and ``stem.csv`` (:mod:`.track`)."""
        assert self.flight is not None
        return write_flight_track(self.flight, stem, fence_shapes=self._fence_shapes,
                                  max_bank_deg=self.flight_params.max_bank_deg)

    def _check_fence(self, t_s: float, lat: float, lon: float) -> None:
        """Record where the flight enters the stored fence's forbidden area."""
        if not self._fence_shapes:
            return
        now_in = bool(breaches(self._fence_shapes, [lat], [lon])[0])
        if now_in and not self._in_breach:
            self.fence_breaches.append((t_s, lat, lon))
            self._event(f"fence breach at {lat:.6f}, {lon:.6f} after {t_s:.1f} s")
        self._in_breach = now_in

    def start_flight(self) -> bool:
        items = self.missions[MAV_MISSION_TYPE_MISSION]
        if not self.fly or len(items) < 2:
            return False
        self.flight = self.flight_model.fly(items, self.flight_params, on_load=self._on_load)
        if self.storage is not None:
            self.flight.mission_end = self.storage.mission_end
            self.flight.hold_loiter = True
        self.current_seq = self.flight.seq
        self._flying = True
        self.flight_done.clear()
        self._event("flight started")
        return True

    def _reboot(self, now: float) -> None:
        v = self.script.vehicle
        self.reboots += 1
        self._rx = None
        self._completed = None
        if self.ftp is not None:
            self.ftp.reset()
        if self.flight is not None:
            self.flight.reload()
        self._in.clear()
        self._out.clear()
        self._booting_until = now + v.reboot_s
        if self.signing is not None:  # stream timestamps live in RAM
            self.signing.forget_streams()
        self._boot_t0 = now + v.reboot_s
        self._boot_ms(now)
        self._boot_sim_s = self._sim_s + v.reboot_s * self.time_scale
        self._last_hb = -1e9
        self._event("rebooting")

    def _handle(self, m: Any, now: float) -> None:
        """Dispatch one message through the handler tables (``_handlers``, then the mission
        server's ``_mission_handlers``, :mod:`.protocol`)."""
        t = m.get_type()
        if t == "HEARTBEAT":
            if int(m.type) == mavlink.MAV_TYPE_GCS:
                self.gcs_heartbeats += 1
            return
        if getattr(m, "target_system", None) not in (None, 0, self.conn.mav.srcSystem):
            return
        handler = self._handlers.get(t)
        if handler is not None:
            handler(self, m, now)
            return
        mission = self._mission_handlers.get(t)
        mt = int(getattr(m, "mission_type", 0))
        if mission is None or self.script.vehicle.silent or mt not in self.missions:
            return
        mission(self, m, mt, now)
        # MISSION_ACK from the GCS ends a download: nothing to do.

    def _setup_signing(self, m: Any) -> None:
        """GCS_MAVLINK::handle_setup_signing: refused while armed; the key is used at once
        with its timestamp plus a minute; all-zero key and timestamp 0 turn signing off."""
        if self._flying:
            self._send("statustext", mavlink.MAV_SEVERITY_WARNING,
                       b"ERROR: Won't setup signing when armed")
            return
        secret = bytes(int(b) & 0xFF for b in m.secret_key)
        timestamp = int(m.initial_timestamp)
        if not any(secret) and timestamp == 0:
            if self.signing is not None:
                self.signing.detach()
                self.signing = None
            self._event("signing disabled by SETUP_SIGNING")
            return
        if len(secret) != 32:
            return
        key = SigningKey(secret)
        self._enable_signing(key, timestamp + NEW_STREAM_WINDOW)
        self._event(f"signing key {key.fingerprint} set by SETUP_SIGNING")

    def _command(self, m: Any, now: float) -> None:
        cmd = int(m.command)
        src = (m.get_srcSystem(), m.get_srcComponent())
        if cmd == mavlink.MAV_CMD_MISSION_START:
            ok = self.start_flight() if not self._flying else True
            result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self._set_current(int(m.param1))
            result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            ok = self._set_mode(int(m.param2))
            result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(int(m.param1), now)
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 0:
            ok = self._disarm(forced=int(m.param2) == FORCE_DISARM)
            result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._send("command_ack", cmd, result, 0, 0, src[0], src[1])

    def _disarm(self, *, forced: bool) -> bool:
        """MAV_CMD_COMPONENT_ARM_DISARM 0: refused in flight unless forced (common.xml's
        param2 21196, "disarming in flight"); a forced disarm ends the flight where it is."""
        if not self._flying:
            return True
        if not forced:
            return False
        self._flying = False
        self.autostart = False  # a later upload must not start a new flight from item 1
        self._event("disarmed in flight (forced)")
        return True

    def _set_mode(self, custom_mode: int) -> bool:
        names = {v: k for k, v in PLANE_MODES.items()}
        name = names.get(custom_mode)
        if name is None or name == "MANUAL" or self.flight is None or not self._flying:
            return False
        self.flight.set_mode(name)
        self._event(f"mode {name}")
        return True

    def _send_ftp(self, payload: list[int], sysid: int, compid: int) -> None:
        self._send("file_transfer_protocol", 0, sysid, compid, payload)

    def _file_transfer(self, m: Any, now: float) -> None:
        if self.ftp is None or self.script.vehicle.silent:
            return  # no FTP server: the message is not known here
        with self._lock:  # the file's close writes the stored mission
            self.ftp.handle(list(m.payload), m.get_srcSystem(), m.get_srcComponent(), now)
            done, self.ftp.done = self.ftp.done, []
        for start, n, cleared in done:
            self._mission_file_applied(start, n, cleared)

    def _ftp_fault(self, slots: range) -> str | None:
        """The fault script on a mission file's write chunk carrying ``slots``: its
        ``reboot_at`` and ``nack_at`` slots act on the chunk that carries them, once (a
        reboot) or ``nack_times`` (a NAK), as on the item of a partial write."""
        v = self.script.vehicle
        if v.reboot_at is not None and v.reboot_at in slots and not self._rebooted_once:
            self._rebooted_once = True
            self._reboot(time.monotonic())
            return "reboot"
        if (v.nack_at is not None and v.nack_at in slots
                and v.nack_mission_type == MAV_MISSION_TYPE_MISSION
                and (v.nack_times is None or self.nacks < v.nack_times)):
            self.nacks += 1
            self._event(f"refused the mission file's write of slots {slots.start}.."
                        f"{slots.stop - 1}")
            return "nak"
        return None

    def _mission_file_applied(self, start: int, n: int, cleared: bool) -> None:
        """A mission file was applied: as a partial write's end, or (cleared first) an
        upload's; the flight reads the same list."""
        st = self.storage
        assert st is not None
        if self.flight is not None:
            self.flight.items = st.items
        self._last_complete = list(st.items)
        if cleared:
            self.uploads_completed += 1
            self._event(f"mission file applied: {n} items, the mission cleared first")
        else:
            self.partial_writes += 1
            self._event(f"mission file applied: items {start}..{start + n - 1} in place")
        if self.autostart and self.fly and not self._flying:
            self.start_flight()
        elif self._flying:
            self._send_mission_current()

    def _autopilot_version(self) -> None:
        """AUTOPILOT_VERSION: MISSION_INT and MAVLink 2, and FTP where it is served
        (ArduPilot's ``GCS_MAVLINK::capabilities``: FTP unless the board disables it)."""
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | (mavlink.MAV_PROTOCOL_CAPABILITY_FTP if self.ftp is not None else 0))
        self._send("autopilot_version", caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                   0)

    def _request_message(self, msg_id: int, now: float) -> int:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION and self.storage is not None:
            self._autopilot_version()
        elif msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            self._send("system_time", int(time.time() * 1e6), self._boot_ms(now))
        elif msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            self._send_mission_current()
        elif msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and self.flight is not None:
            self._last_pos = -1e9  # the next tick streams one
        else:
            return int(mavlink.MAV_RESULT_DENIED)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    _handlers: dict[str, Callable[[FakeVehicle, Any, float], None]] = {
        "COMMAND_LONG": lambda v, m, now: v._command(m, now),
        "MISSION_SET_CURRENT": lambda v, m, now: None if v._set_current(int(m.seq)) else None,
        "SET_MODE": lambda v, m, now: None if v._set_mode(int(m.custom_mode)) else None,
        "SETUP_SIGNING": lambda v, m, now: v._setup_signing(m),
        "FILE_TRANSFER_PROTOCOL": lambda v, m, now: v._file_transfer(m, now),
    }

def run_vehicle(
    url: str,
    options: VehicleOptions | None = None,
    *,
    duration_s: float | None = None,
    exit_after_flight: bool = False,
    on_ready: Callable[[FakeVehicle], None] | None = None,
    **keywords: Any,
) -> FakeVehicle:
    """Run the fake vehicle (``options``, or its fields as keywords) in this thread until
    interrupted (or ``duration_s``, or, with ``exit_after_flight``, the end of a flight).
    ``on_ready(vehicle)`` is called once its connection is open (a udpin/tcpin socket bound).
    Returns the vehicle for inspection."""
    v = FakeVehicle(url, options, **keywords)
    if on_ready is not None:
        on_ready(v)
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while end is None or time.monotonic() < end:
            v.run(duration_s=0.5)
            if exit_after_flight and v.flight_done.is_set():
                break
    except KeyboardInterrupt:
        pass
    finally:
        v.stop()
    return v
