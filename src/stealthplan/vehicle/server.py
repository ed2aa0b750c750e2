"""The fake vehicle: an ArduPilot-like fixed wing speaking the vehicle side of the MAVLink
mission protocol over a real pymavlink connection, with scripted faults and optional flight.

Mission server behaviour follows ArduPilot's MissionItemProtocol: items are pulled one by
one, the awaited item is re-requested every ``rerequest_s`` and the upload cancelled
(MAV_MISSION_OPERATION_CANCELLED) after ``give_up_s`` without one; an out-of-order item gets
MAV_MISSION_INVALID_SEQUENCE; an item while no upload runs gets MAV_MISSION_ERROR.

What ArduPilot holds and flies when a mission is uploaded while it flies in AUTO (read in
ArduPilot's source, libraries/GCS_MAVLink/MissionItemProtocol.cpp,
MissionItemProtocol_Waypoints.cpp, libraries/AP_Mission/AP_Mission.cpp,
libraries/GCS_MAVLink/GCS_Common.cpp), and what ``storage = "in_place"`` and the flight mimic:

- MISSION_COUNT: ``handle_mission_count`` calls ``truncate(packet)``, i.e.
  ``AP_Mission::truncate(count)``: the stored list only shrinks, to ``count`` items, at once
  (``_cmd_total.set_and_save``). Nothing is copied aside: there is no staging buffer.
- Each MISSION_ITEM_INT is written to storage as it arrives: ``handle_mission_item`` calls
  ``replace_item`` (``AP_Mission::replace_cmd``, a ``write_cmd_to_storage``) for
  ``seq < item_count()`` and ``append_item`` (``add_cmd``, which grows ``_cmd_total``) for
  ``seq == item_count()``. A NACK (a rejected item) or the upload timeout
  (``MissionItemProtocol::update``: MAV_MISSION_OPERATION_CANCELLED) only ends the transfer;
  nothing is rolled back. So after a failure at item k the vehicle holds new items 0..k-1, then
  the old items k..min(old count, new count)-1: a mixed mission.
- The vehicle keeps flying: nothing in the protocol stops the mission, changes the mode or
  touches the current index. The active navigation command is a copy in RAM
  (``AP_Mission::_nav_cmd``); ``replace_cmd`` says "replacing the current active command will
  have no effect until the command is restarted". When it completes, ``advance_current_nav_cmd``
  reads the next index from storage, whatever that now holds (ArduPilot issue #2445). Copter,
  Rover and Blimp restart the current command when they see the mission change
  (``mis_change_detector``); ArduPlane has no such check, and the fake is a plane.
- MISSION_SET_CURRENT (``handle_mission_set_current`` -> ``AP_Mission::set_current_cmd``) and
  MAV_CMD_DO_SET_MISSION_CURRENT: refused for an index >= the item count or a mission of only
  home; while the mission runs, ``advance_current_nav_cmd(index)`` starts that item at once
  (DO items on the way are run), in AUTO, with no mode change; the answer is a MISSION_CURRENT
  carrying the requested seq.

The fake's clock is simulated time (``time_scale`` simulated seconds per real second, as
SITL's ``--speedup``; it may be changed in flight, as SITL's SIM_SPEEDUP may): ``time_boot_ms``
in SYSTEM_TIME and GLOBAL_POSITION_INT is that clock.
A reboot while flying (issue 14's fault) does not stop the aircraft: it flies on unheard while
booting and then resumes the stored mission at the current index, read again from storage
(ArduPilot's watchdog restore of ``persistent_data.waypoint_num``).
``mixed_loads`` counts every time the flight read an item from storage that came from neither
the last complete upload nor matched it: flying a mixed mission.

With a signing key (``signing_key``, or one set by SETUP_SIGNING) it enforces MAVLink 2
signing as ArduPilot's GCS_Signing.cpp does once a key is stored: everything it sends is
signed; of what arrives, only correctly signed, fresh packets are handled, plus unsigned
RADIO_STATUS and RADIO (ArduPilot's ``accept_list``); anything else (unsigned heartbeats,
mission messages and commands, a wrong signature, a replayed or stale timestamp) is dropped
before it is handled and counted in ``signing.stats``. SETUP_SIGNING is taken, as ArduPilot
takes it, from any link that passes that check (any at all while it has no key), never while
armed (flying); an all-zero key with timestamp 0 turns signing off.

Why one long module: it is one concept, the vehicle side of the mission protocol (upload,
download, commands, set-current in flight, storage modes, signing enforcement); the flight, the
faults and the relay live in their own modules.
"""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, BinaryIO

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
from ..mission import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MissionItem
from .faults import FaultScript, FaultyPipe
from .fdm import FlightModel
from .flight import (
    PLANE_MODES,
    Flight,
    FlightParams,
    write_reached_csv,
    write_track_csv,
    write_track_geojson,
)
from .geofence import FenceShape, breaches, fence_shapes
from .storage import MissionStorage, make_storage, new_current_index

#: PX4 custom modes (main mode << 16 | sub mode << 24) of the modes the fake flies
PX4_MODES = {"MANUAL": 1 << 16, "AUTO": (4 << 16) | (4 << 24), "LOITER": (4 << 16) | (3 << 24),
             "RTL": (4 << 16) | (5 << 24)}


@dataclass
class _Upload:
    mission_type: int
    count: int
    sysid: int
    compid: int
    items: list[MissionItem] = field(default_factory=list)
    last_item_t: float = 0.0
    last_request_t: float = 0.0
    start: int = 0  # MISSION_WRITE_PARTIAL_LIST's start index (0 for a whole upload)
    flagged_current: int | None = None  # the item sent with current = 1 (PX4 takes it)
    is_partial: bool = False

    @property
    def next_seq(self) -> int:
        return self.start + len(self.items)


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


class FakeVehicle:
    """The scripted fake vehicle. ``start()`` runs it in a thread; ``run()`` in the caller's.

    ``missions`` holds the stored lists by mission type; ``flight`` the current flight.
    """

    def __init__(self, url: str, options: VehicleOptions | None = None,
                 **keywords: Any) -> None:
        """``options``, or the same fields as keywords (``VehicleOptions``)."""
        if options is None:
            options = VehicleOptions(**keywords)
        elif keywords:
            options = replace(options, **keywords)
        self.options = options
        script = options.script
        fly, autostart, time_scale = options.fly, options.autostart, options.time_scale
        flight_params, flight_model = options.flight_params, options.flight_model
        system_id, component_id = options.system_id, options.component_id
        track_out, record, on_event = options.track_out, options.record, options.on_event
        signing_key, signing_store = options.signing_key, options.signing_store
        self.url = url
        self.script = script or FaultScript()
        self.fly = fly
        self.autostart = autostart
        self.time_scale = time_scale
        self.flight_params = flight_params or FlightParams()
        self.flight_model = flight_model or FlightModel()
        self.track_out = Path(track_out) if track_out is not None else None
        self.on_event = on_event
        self.conn = mavutil.mavlink_connection(
            url, source_system=system_id, source_component=component_id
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
        self.partial_writes = 0
        self.nacks = 0
        self._last_complete: list[MissionItem] = []
        self.mixed_loads = 0
        self.mixed_seqs: list[int] = []
        #: fence breaches flown: (flight time s, lat, lon) where the track entered the stored
        #: fence's forbidden area (vehicle.geofence)
        self.fence_breaches: list[tuple[float, float, float]] = []
        self._fence_shapes: list[FenceShape] = []
        self._in_breach = False
        self.set_currents: list[tuple[float, int]] = []  # (flight time s, seq) accepted
        self.current_seq = 0
        self.flight: Flight | None = None
        self.flight_done = threading.Event()
        self.uploads_completed = 0
        self.reboots = 0
        self.gcs_heartbeats = 0
        self.events: list[str] = []
        self._upload: _Upload | None = None
        self._idle = threading.Condition()
        self._rebooted_once = False
        self._booting_until = 0.0
        self._boot_t0 = time.monotonic()
        # the simulated clock: advanced by real time x time_scale (which may change in
        # flight, as SITL's SIM_SPEEDUP may), and its value at the last boot
        self._sim_s = 0.0
        self._sim_real = time.monotonic()
        self._boot_sim_s = 0.0
        self._last_hb = -1e9
        self._last_pos = -1e9
        self._last_real = time.monotonic()
        self._flying = False
        self.signing: Signing | None = None
        self._signing_store = signing_store
        self._last_signing_save = time.monotonic()
        if signing_key is not None:
            self._enable_signing(signing_key, vehicle_timestamp(signing_store))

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

    @property
    def _rx(self) -> _Upload | None:
        """The upload in progress (None: the mission server is idle)."""
        return self._upload

    @_rx.setter
    def _rx(self, rx: _Upload | None) -> None:
        with self._idle:
            self._upload = rx
            self._idle.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no upload is in progress (its end: stored, refused, cancelled or given
        up); False if ``timeout_s`` passed first."""
        with self._idle:
            return self._idle.wait_for(lambda: self._upload is None, timeout_s)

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

    def _boot_ms(self, now: float) -> int:
        # simulated time since boot (SITL's --speedup scales it the same way)
        if now > self._sim_real:
            self._sim_s += (now - self._sim_real) * self.time_scale
            self._sim_real = now
        return int(max(0.0, self._sim_s - self._boot_sim_s) * 1000)

    @property
    def mode(self) -> str:
        """The flight mode the heartbeat reports (MANUAL on the ground)."""
        if not self._flying or self.flight is None:
            return "MANUAL"
        return self.flight.mode

    def _send_mission_current(self) -> None:
        self._send("mission_current", self.current_seq,
                   max(len(self.missions[MAV_MISSION_TYPE_MISSION]) - 1, 0))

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
            px4 = self.storage is not None and self.storage.kind == "px4"
            self._send("heartbeat", mavlink.MAV_TYPE_FIXED_WING,
                       mavlink.MAV_AUTOPILOT_PX4 if px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                       base, (PX4_MODES if px4 else PLANE_MODES)[self.mode],
                       mavlink.MAV_STATE_ACTIVE if self._flying else mavlink.MAV_STATE_STANDBY)
            self._send("system_time", int(time.time() * 1e6), self._boot_ms(now))
            if self._flying or self.flight is not None:
                self._send_mission_current()
        rx = self._rx
        if rx is not None and not self.script.vehicle.silent:
            v = self.script.vehicle
            if now - rx.last_item_t > v.give_up_s:
                self._rx = None
                self._event(f"upload of {rx.count} items cancelled after {v.give_up_s} s")
                self._send("mission_ack", rx.sysid, rx.compid,
                           mavlink.MAV_MISSION_OPERATION_CANCELLED, rx.mission_type)
            elif now - rx.last_request_t > v.rerequest_s:
                self._request(rx, now)
        self._fly(now)

    def _fly(self, now: float) -> None:
        real_dt = now - self._last_real
        self._last_real = now
        if not self._flying or self.flight is None:
            return
        f = self.flight
        modes = len(f.mode_changes)
        for seq in f.step(real_dt * self.time_scale):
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
        """Write the flown track as ``stem.geojson`` and ``stem.csv``."""
        assert self.flight is not None
        stem = Path(stem)
        gj, cs = stem.with_suffix(".geojson"), stem.with_suffix(".csv")
        write_track_geojson(self.flight.track, gj, max_bank_deg=self.flight_params.max_bank_deg)
        track = self.flight.track
        flags = [bool(b) for b in breaches(self._fence_shapes, [p.lat_deg for p in track],
                                           [p.lon_deg for p in track])
                 ] if self._fence_shapes else None
        write_track_csv(track, cs, fence_breach=flags)
        write_reached_csv(self.flight, stem.with_suffix(".reached.csv"))
        return gj, cs

    def _check_fence(self, t_s: float, lat: float, lon: float) -> None:
        """Record where the flight enters the stored fence's forbidden area."""
        if not self._fence_shapes:
            return
        now_in = bool(breaches(self._fence_shapes, [lat], [lon])[0])
        if now_in and not self._in_breach:
            self.fence_breaches.append((t_s, lat, lon))
            self._event(f"fence breach at {lat:.6f}, {lon:.6f} after {t_s:.1f} s")
        self._in_breach = now_in

    def _store(self, mt: int, items: list[MissionItem]) -> None:
        """Replace the stored list of ``mt`` (the flight reads the mission list as it flies)."""
        with self._lock:
            self.missions[mt] = items
        if mt == MAV_MISSION_TYPE_FENCE:
            self._fence_shapes = fence_shapes(items)
        if mt == MAV_MISSION_TYPE_MISSION and self.flight is not None:
            self.flight.items = items

    def _on_load(self, seq: int) -> None:
        """The flight read item ``seq`` from storage: count it if it is neither the last
        complete upload's item nor equal to it (a mixed mission flown)."""
        stored = self.missions[MAV_MISSION_TYPE_MISSION]
        last = self._last_complete
        if stored == last:
            return
        if seq >= len(last) or seq >= len(stored) or stored[seq] != last[seq]:
            self.mixed_loads += 1
            self.mixed_seqs.append(seq)
            self._event(f"flying item {seq} of a mixed mission")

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

    # ------------------------------------------------------------------ mission server

    def _request(self, rx: _Upload, now: float) -> None:
        rx.last_request_t = now
        name = "mission_request" if self.script.vehicle.legacy_requests else "mission_request_int"
        self._send(name, rx.sysid, rx.compid, rx.next_seq, rx.mission_type)

    def _ack(self, m: Any, code: int, mission_type: int) -> None:
        self._send("mission_ack", m.get_srcSystem(), m.get_srcComponent(), code, mission_type)

    def _reboot(self, now: float) -> None:
        v = self.script.vehicle
        self.reboots += 1
        self._rx = None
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
        """Dispatch one message through the handler table (``_handlers``)."""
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

    def _on_request_list(self, m: Any, mt: int, now: float) -> None:
        if self._rx is not None:
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        self._send("mission_count", m.get_srcSystem(), m.get_srcComponent(),
                   len(self.missions[mt]), mt)

    def _on_request_item(self, m: Any, mt: int, now: float) -> None:
        if self._rx is not None:
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        seq = int(m.seq)
        items = self.missions[mt]
        if not 0 <= seq < len(items):
            self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        it = items[seq]
        current = 1 if (mt == MAV_MISSION_TYPE_MISSION and seq == self.current_seq) else 0
        if m.get_type() == "MISSION_REQUEST":
            self._send("mission_item", m.get_srcSystem(), m.get_srcComponent(), seq,
                       it.frame, it.command, current, it.autocontinue, it.param1,
                       it.param2, it.param3, it.param4, it.lat_e7 / 1e7, it.lon_e7 / 1e7,
                       it.alt_m, mt)
        else:
            self._send("mission_item_int", m.get_srcSystem(), m.get_srcComponent(), seq,
                       it.frame, it.command, current, it.autocontinue, it.param1,
                       it.param2, it.param3, it.param4, it.lat_e7, it.lon_e7, it.alt_m,
                       mt)

    def _on_clear_all(self, m: Any, mt: int, now: float) -> None:
        if self._rx is not None:
            self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
            return
        if mt == MAV_MISSION_TYPE_MISSION and self._flying:
            # AP_Mission::clear refuses while the mission runs
            self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
            return
        self._store(mt, [])
        if mt == MAV_MISSION_TYPE_MISSION:
            self._last_complete = []
        self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt)

    def _on_gcs_ack(self, m: Any, mt: int, now: float) -> None:
        """A ground station's MISSION_ACK: OPERATION_CANCELLED during its upload ends it (PX4's
        handle_mission_ack in GETLIST); anything else ends a download (nothing to do)."""
        rx = self._rx
        if self.storage is None or self.storage.kind != "px4":
            return
        if (rx is not None and int(m.type) == mavlink.MAV_MISSION_OPERATION_CANCELLED
                and (m.get_srcSystem(), m.get_srcComponent()) == (rx.sysid, rx.compid)):
            self._rx = None
            self._event(f"upload of {rx.count} items cancelled by the ground station")

    def _on_write_partial(self, m: Any, mt: int, now: float) -> None:
        """MISSION_WRITE_PARTIAL_LIST: ArduPilot's handle_mission_write_partial_list (range
        within the item count, else MAV_MISSION_ERROR); PX4 does not handle it."""
        st = self.storage
        if st is None or not st.partial_writes or mt != MAV_MISSION_TYPE_MISSION:
            return
        if self._rx is not None and (m.get_srcSystem(), m.get_srcComponent()) != (
                self._rx.sysid, self._rx.compid):
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        start, end = int(m.start_index), int(m.end_index)
        if not st.partial_ok(start, end):
            self._send("statustext", mavlink.MAV_SEVERITY_WARNING, b"Flight plan update rejected")
            self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
            return
        self._rx = _Upload(mt, end - start + 1, m.get_srcSystem(), m.get_srcComponent(),
                           last_item_t=now, last_request_t=now, start=start, is_partial=True)
        self._request(self._rx, now)

    def _on_count(self, m: Any, mt: int, now: float) -> None:
        v = self.script.vehicle
        rx = self._rx
        if rx is not None and (m.get_srcSystem(), m.get_srcComponent()) != (rx.sysid, rx.compid):
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        count = int(m.count)
        st = self.storage if mt == MAV_MISSION_TYPE_MISSION else None
        if st is not None:
            refusal = st.refuse_count(count)
            if refusal is not None:
                self._rx = None
                self._ack(m, refusal.result, mt)
                if refusal.statustext is not None:
                    self._send("statustext", mavlink.MAV_SEVERITY_WARNING,
                               refusal.statustext.encode())
                return
            if count > 0:
                st.begin(count)
        elif count > v.max_items:
            self._rx = None
            self._ack(m, mavlink.MAV_MISSION_NO_SPACE, mt)
            return
        elif v.storage == "in_place":
            del self.missions[mt][count:]  # AP_Mission::truncate, in the list flown
        if count == 0:
            self._rx = None
            self._store(mt, [])
            if mt == MAV_MISSION_TYPE_MISSION:
                self._last_complete = []
            self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt)
            return
        self._rx = _Upload(mt, count, m.get_srcSystem(), m.get_srcComponent(),
                           last_item_t=now, last_request_t=now)
        self._request(self._rx, now)

    def _on_item(self, m: Any, mt: int, now: float) -> None:
        v = self.script.vehicle
        rx = self._rx
        if rx is None or rx.mission_type != mt:
            self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
            return
        seq = int(m.seq)
        if seq != rx.next_seq:
            self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        if (m.get_srcSystem(), m.get_srcComponent()) != (rx.sysid, rx.compid):
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        if v.reboot_at is not None and seq == v.reboot_at and not self._rebooted_once:
            self._rebooted_once = True
            self._reboot(now)
            return
        if v.nack_at is not None and seq == v.nack_at and mt == v.nack_mission_type \
                and (v.nack_times is None or self.nacks < v.nack_times):
            self.nacks += 1
            self._rx = None
            self._ack(m, v.nack_code, mt)
            return
        if m.get_type() == "MISSION_ITEM":
            lat_e7, lon_e7 = int(round(m.x * 1e7)), int(round(m.y * 1e7))
        else:
            lat_e7, lon_e7 = int(m.x), int(m.y)
        item = MissionItem(
            seq=seq, command=int(m.command), frame=int(m.frame), param1=float(m.param1),
            param2=float(m.param2), param3=float(m.param3), param4=float(m.param4),
            lat_e7=lat_e7, lon_e7=lon_e7, alt_m=float(m.z), current=0,
            autocontinue=int(m.autocontinue), mission_type=mt,
        )
        if v.corrupt_at is not None and seq == v.corrupt_at:
            item = replace(item, lat_e7=item.lat_e7 + 100)
        if int(getattr(m, "current", 0)):
            rx.flagged_current = seq
        rx.items.append(item)
        rx.last_item_t = now
        st = self.storage if mt == MAV_MISSION_TYPE_MISSION else None
        if st is not None:
            with self._lock:
                st.write(seq, item)
            if rx.next_seq >= rx.start + rx.count:
                self._storage_complete(m, rx, st)
            else:
                self._request(rx, now)
            return
        if v.storage == "in_place":
            with self._lock:
                stored = self.missions[mt]
                if seq < len(stored):
                    stored[seq] = item
                else:
                    stored.append(item)
        if rx.next_seq >= rx.count:
            self._store(mt, [replace(it) for it in rx.items])
            if mt == MAV_MISSION_TYPE_MISSION:
                self._last_complete = list(self.missions[mt])
            self._rx = None
            self.uploads_completed += 1
            self._event(f"accepted {rx.count} items of mission_type {mt}")
            self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt)
            if mt == MAV_MISSION_TYPE_MISSION and self.autostart and self.fly and not self._flying:
                self.start_flight()
        else:
            self._request(rx, now)

    def _storage_complete(self, m: Any, rx: _Upload, st: MissionStorage) -> None:
        """The last item of an upload (or partial write) arrived: PX4 switches its buffer and
        sets the current index; ArduPilot holds what was written as it arrived."""
        mt = MAV_MISSION_TYPE_MISSION
        with self._lock:
            switched = st.complete(rx.items) if not rx.is_partial else False
            self.missions[mt] = st.items
        if switched:
            new = new_current_index(st.kind, flagged=rx.flagged_current,
                                    current=self.current_seq, count=len(st.items))
            if self.flight is not None:
                self.flight.items = st.items
                if self._flying:
                    # reset_triplets + set_mission_items: the current item restarts from here
                    self.flight.set_current(new)
            self.current_seq = new
        elif self.flight is not None:
            self.flight.items = st.items
        self._last_complete = list(st.items)
        self._rx = None
        if rx.is_partial:
            self.partial_writes += 1
            self._event(f"wrote items {rx.start}..{rx.start + rx.count - 1} in place")
        else:
            self.uploads_completed += 1
            self._event(f"accepted {rx.count} items of mission_type {mt}")
        self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt)
        if self.autostart and self.fly and not self._flying:
            self.start_flight()
        elif self._flying:
            self._send_mission_current()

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

    def _set_current(self, seq: int) -> bool:
        """AP_Mission::set_current_cmd: refused past the end or on a mission of only home."""
        items = self.missions[MAV_MISSION_TYPE_MISSION]
        if not 0 <= seq < len(items) or len(items) == 1:
            self._send("statustext", mavlink.MAV_SEVERITY_WARNING,
                       f"mission item {seq} does not exist".encode())
            return False
        seq = max(seq, 1)  # index 0 restarts the mission at its first command
        self.current_seq = seq
        if self.flight is not None and self._flying:
            self.flight.set_current(seq)
            self.set_currents.append((self.flight.t_s, seq))
            self._event(f"set current {seq} in {self.flight.mode}")
        self._send_mission_current()
        return True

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
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._send("command_ack", cmd, result, 0, 0, src[0], src[1])

    def _set_mode(self, custom_mode: int) -> bool:
        names = {v: k for k, v in PLANE_MODES.items()}
        name = names.get(custom_mode)
        if name is None or name == "MANUAL" or self.flight is None or not self._flying:
            return False
        self.flight.set_mode(name)
        self._event(f"mode {name}")
        return True

    def _request_message(self, msg_id: int, now: float) -> int:
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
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
    }
    _mission_handlers: dict[str, Callable[[FakeVehicle, Any, int, float], None]] = {
        "MISSION_COUNT": lambda v, m, mt, now: v._on_count(m, mt, now),
        "MISSION_ITEM_INT": lambda v, m, mt, now: v._on_item(m, mt, now),
        "MISSION_ITEM": lambda v, m, mt, now: v._on_item(m, mt, now),
        "MISSION_REQUEST_LIST": lambda v, m, mt, now: v._on_request_list(m, mt, now),
        "MISSION_REQUEST_INT": lambda v, m, mt, now: v._on_request_item(m, mt, now),
        "MISSION_REQUEST": lambda v, m, mt, now: v._on_request_item(m, mt, now),
        "MISSION_CLEAR_ALL": lambda v, m, mt, now: v._on_clear_all(m, mt, now),
        "MISSION_WRITE_PARTIAL_LIST": lambda v, m, mt, now: v._on_write_partial(m, mt, now),
        "MISSION_ACK": lambda v, m, mt, now: v._on_gcs_ack(m, mt, now),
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
