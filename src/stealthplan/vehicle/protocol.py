"""The vehicle side of the MAVLink mission protocol: upload, download, partial write, clear
and set current, as ``MissionServer``, the part of the fake vehicle (:mod:`.server`) that
holds an upload in progress and answers the MISSION_* messages.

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

``mixed_loads`` counts every time the flight read an item from storage that came from neither
the last complete upload nor matched it: flying a mixed mission.

With PX4 storage the mission server also keeps PX4's plan id (``mavlink_mission.cpp``,
``mavlink.mission_crc`` has the lines): the CRC32 of each upload's items as they arrive
(``crc32_for_mission_item`` over the message, before the item is stored), sent as
``opaque_id`` in the MISSION_ACK that completes it and in a download's MISSION_COUNT, and as
MISSION_CURRENT ``mission_id``; a repeated last item after the upload completed is answered
ACCEPTED with it again. ``vehicle.opaque_id`` in the fault script makes it 0 (a PX4 before
the ids, which also switched its buffer on every upload) or wrong (the CRC32 xor 1). An item
out of sequence during an upload PX4 ignores without an answer ("Item sequence not
expected, ignore item"), where ArduPilot NACKs it.

The upload's timers, unless the fault script sets them: ArduPilot's (re-request after 1 s,
cancel after 8 s) and PX4's (``mavlink_mission.h``: ``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
= 250000`` us, ``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT = 5000000`` us; ``send()`` in
``mavlink_mission.cpp`` re-requests ``_transfer_seq`` while GETLIST once 250 ms passed since
its last message, and gives the transfer up 5 s after the last one it received). Giving
up, an ArduPilot answers MAV_MISSION_OPERATION_CANCELLED; a PX4 only says "Operation
timeout" in a STATUSTEXT, and keeps its ``_transfer_seq``: a late copy of the item before the
one it awaited is then answered ACCEPTED with the CRC32 of the items it received (the
ground station's check of that id against the whole list's catches it), any other item
MAV_MISSION_ERROR. PX4 counts its 5 s from the last message of the transfer, an item it
ignored too; the fake counts from the last item it received, or ignored, on a PX4.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from ..mavlink import mavlink
from ..mavlink.mission_crc import crc32_for_message
from ..mavlink.wire import item_args, item_from_msg
from ..mission import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MissionItem
from .faults import FaultScript
from .flight import Flight
from .geofence import FenceShape, fence_shapes
from .storage import MissionStorage, new_current_index

#: The awaited item is re-requested after this long (s), by autopilot.
REREQUEST_S = {"ardupilot": 1.0, "px4": 0.25}
#: An upload without an item for this long (s) is cancelled, by autopilot.
GIVE_UP_S = {"ardupilot": 8.0, "px4": 5.0}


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
    crc32: int = 0  # PX4's _transfer_current_crc32 of the items received so far

    @property
    def next_seq(self) -> int:
        return self.start + len(self.items)


@dataclass
class _SendList:
    """PX4's download in progress (``MAVLINK_WPM_STATE_SENDLIST``)."""

    partner: tuple[int, int]
    mission_type: int
    transfer_seq: int = 0
    last_recv: float = 0.0


#: PX4's MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT (s; 5 s in mavlink_mission.h): a download
#: with nothing received for this long goes back to IDLE.
PX4_PROTOCOL_TIMEOUT_S = 5.0
#: What PX4 says after the MAV_MISSION_ERROR of an aborted download (``mavlink_mission.cpp``,
#: ``handle_mission_request_both``: ``send_statustext_critical("WPM: REJ. CMD: Req. WP was
#: unexpected\t")``); ``link.download.PX4_ABORT_SAID`` listens for it.
PX4_ABORT_TEXT = "WPM: REJ. CMD: Req. WP was unexpected\t"
#: What PX4 says when it gives a transfer up, MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT after
#: the last message it received (``mavlink_mission.cpp`` ``send()``:
#: ``send_statustext_critical("Operation timeout\t")``), and all it says.
PX4_TIMEOUT_TEXT = "Operation timeout\t"


class MissionServer:
    """The mission server: its handlers and the upload in progress, mixed into ``FakeVehicle``.

    The vehicle provides what is annotated below (its stored lists and storage, the flight,
    the outgoing queue, the event log); ``_mission_handlers`` maps a message type to
    ``handler(vehicle, msg, mission_type, now)``.
    """

    # provided by the vehicle
    script: FaultScript
    storage: MissionStorage | None
    missions: dict[int, list[MissionItem]]
    flight: Flight | None
    current_seq: int
    set_currents: list[tuple[float, int]]
    fly: bool
    autostart: bool
    _lock: threading.Lock
    _flying: bool
    _fence_shapes: list[FenceShape]
    _send: Callable[..., None]
    _event: Callable[[str], None]
    _reboot: Callable[[float], None]
    _send_mission_current: Callable[[], None]
    start_flight: Callable[[], bool]

    def __init__(self) -> None:
        self.partial_writes = 0
        self.nacks = 0
        self.uploads_completed = 0
        self._last_complete: list[MissionItem] = []
        self.mixed_loads = 0
        self.mixed_seqs: list[int] = []
        self._upload: _Upload | None = None
        self._idle = threading.Condition()
        self._rebooted_once = False
        #: PX4: the last upload completed (sender, item count, CRC32), for a repeated last item
        self._completed: tuple[tuple[int, int], int, int] | None = None
        #: PX4 in SENDLIST: the download's partner, mission type and ``_transfer_seq``
        self._sendlist: _SendList | None = None
        #: PX4 downloads aborted on a request out of order
        self.downloads_aborted = 0
        #: MISSION_REQUEST_LISTs heard (downloads begun by the mission protocol)
        self.request_lists = 0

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

    def _store(self, mt: int, items: list[MissionItem]) -> None:
        """Replace the stored list of ``mt`` (the flight reads the mission list as it flies);
        an empty mission list empties the autopilot's storage too (and its plan id)."""
        with self._lock:
            if mt == MAV_MISSION_TYPE_MISSION and self.storage is not None and not items:
                self.storage.clear()
                items = self.storage.items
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

    def _timers(self) -> tuple[float, float]:
        """(re-request, give-up) seconds: the script's, else this autopilot's."""
        v = self.script.vehicle
        kind = "px4" if self._px4() else "ardupilot"
        return (REREQUEST_S[kind] if v.rerequest_s is None else v.rerequest_s,
                GIVE_UP_S[kind] if v.give_up_s is None else v.give_up_s)

    def _check_upload(self, now: float) -> None:
        """Re-request the awaited item every re-request period; cancel after the give-up
        one (:meth:`_timers`)."""
        rx = self._rx
        if rx is not None and not self.script.vehicle.silent:
            rerequest_s, give_up_s = self._timers()
            if now - rx.last_item_t > give_up_s:
                self._rx = None
                self._event(f"upload of {rx.count} items cancelled after {give_up_s} s")
                if self._px4():
                    # send(): "Operation timeout" and switch_to_idle_state(), no MISSION_ACK;
                    # _transfer_seq and the CRC32 so far stay, so a late copy of the item
                    # before the one awaited is answered ACCEPTED with that partial CRC32
                    # (handle_mission_item_both in IDLE), any other item MAV_MISSION_ERROR
                    self._completed = (((rx.sysid, rx.compid), rx.next_seq, rx.crc32)
                                       if rx.mission_type == MAV_MISSION_TYPE_MISSION
                                       and rx.next_seq > 0 else None)
                    self._send("statustext", mavlink.MAV_SEVERITY_CRITICAL,
                               PX4_TIMEOUT_TEXT.encode())
                else:
                    self._send("mission_ack", rx.sysid, rx.compid,
                               mavlink.MAV_MISSION_OPERATION_CANCELLED, rx.mission_type)
            elif now - rx.last_request_t > rerequest_s:
                self._request(rx, now)

    def _request(self, rx: _Upload, now: float) -> None:
        rx.last_request_t = now
        name = "mission_request" if self.script.vehicle.legacy_requests else "mission_request_int"
        self._send(name, rx.sysid, rx.compid, rx.next_seq, rx.mission_type)

    def _ack(self, m: Any, code: int, mission_type: int, opaque_id: int = 0) -> None:
        self._send("mission_ack", m.get_srcSystem(), m.get_srcComponent(), code, mission_type,
                   opaque_id)

    def plan_id(self, crc32: int | None = None) -> int:
        """The plan id this vehicle reports for a mission of CRC32 ``crc32`` (default: the
        stored mission's): PX4's CRC32 (``vehicle.opaque_id`` "crc"), 0 ("none", and for
        an ArduPilot or the legacy storage), or the CRC32 xor 1 ("wrong")."""
        st = self.storage
        if st is None or st.kind != "px4":
            return 0
        crc = st.crc32 if crc32 is None else crc32
        mode = self.script.vehicle.opaque_id
        if mode == "none" or crc == 0:
            return 0
        return crc ^ 1 if mode == "wrong" else crc

    def _px4(self) -> bool:
        return self.storage is not None and self.storage.kind == "px4"

    def _on_request_list(self, m: Any, mt: int, now: float) -> None:
        self.request_lists += 1
        if self._rx is not None:
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        if self._px4():
            # handle_mission_request_list: SENDLIST from item 0 (again, if one ran)
            self._sendlist = _SendList((m.get_srcSystem(), m.get_srcComponent()), mt,
                                       last_recv=now)
        # PX4's handle_mission_request_list: send_mission_count(..., get_current_mission_type_crc())
        self._send("mission_count", m.get_srcSystem(), m.get_srcComponent(),
                   len(self.missions[mt]), mt,
                   self.plan_id() if mt == MAV_MISSION_TYPE_MISSION else 0)

    def _on_request_item(self, m: Any, mt: int, now: float) -> None:
        if self._rx is not None:
            self._ack(m, mavlink.MAV_MISSION_DENIED, mt)
            return
        seq = int(m.seq)
        items = self.missions[mt]
        if self._px4() and not self._px4_serves(m, mt, seq, len(items), now):
            return
        if not 0 <= seq < len(items):
            self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        current = 1 if (mt == MAV_MISSION_TYPE_MISSION and seq == self.current_seq) else 0
        legacy = m.get_type() == "MISSION_REQUEST"  # answered with the float MISSION_ITEM
        self._send("mission_item" if legacy else "mission_item_int", m.get_srcSystem(),
                   m.get_srcComponent(),
                   *item_args(replace(items[seq], current=current), seq, mt, legacy=legacy))

    def _px4_serves(self, m: Any, mt: int, seq: int, count: int, now: float) -> bool:
        """PX4's handle_mission_request_both: in SENDLIST it answers the next item
        (``_transfer_seq``) or the one it last sent again ("again"); any other aborts the
        download (MAV_MISSION_ERROR, IDLE). In IDLE a request is ignored without an answer
        ("Silently ignore this as some OSDs have buggy mission protocol implementations").
        An abort is answered MAV_MISSION_ERROR and then STATUSTEXT ``PX4_ABORT_TEXT``.
        A download with nothing received for ``PX4_PROTOCOL_TIMEOUT_S`` is IDLE again."""
        sl = self._sendlist
        if sl is not None and now - sl.last_recv > PX4_PROTOCOL_TIMEOUT_S:
            sl = self._sendlist = None
        if sl is None or sl.partner != (m.get_srcSystem(), m.get_srcComponent()) \
                or sl.mission_type != mt:
            return False
        sl.last_recv = now
        if seq == sl.transfer_seq and sl.transfer_seq < count:
            sl.transfer_seq += 1
            return True
        if seq == sl.transfer_seq - 1:
            return True
        self._sendlist = None
        self.downloads_aborted += 1
        self._event(f"download aborted: item {seq} requested, {sl.transfer_seq} expected")
        self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
        # and, as PX4 does after that ACK, a STATUSTEXT: a second chance to hear of it
        self._send("statustext", mavlink.MAV_SEVERITY_CRITICAL, PX4_ABORT_TEXT.encode())
        return False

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
        if not self._px4():
            return
        sl = self._sendlist
        if sl is not None and (m.get_srcSystem(), m.get_srcComponent()) == sl.partner:
            self._sendlist = None  # handle_mission_ack in SENDLIST: IDLE, whatever the type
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
        self._completed = None  # PX4: _transfer_seq = 0, a new transfer
        self._rx = _Upload(mt, count, m.get_srcSystem(), m.get_srcComponent(),
                           last_item_t=now, last_request_t=now)
        self._request(self._rx, now)

    def _on_item(self, m: Any, mt: int, now: float) -> None:
        v = self.script.vehicle
        rx = self._rx
        done = self._completed
        if (rx is None and done is not None and mt == MAV_MISSION_TYPE_MISSION
                and int(m.seq) == done[1] - 1
                and (m.get_srcSystem(), m.get_srcComponent()) == done[0]):
            # PX4 in IDLE, _transfer_seq == wp.seq + 1: "the GCS did not receive the last
            # ack and sent the same item again": ACCEPTED with the upload's CRC32 again
            self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt, self.plan_id(done[2]))
            return
        if rx is None or rx.mission_type != mt:
            self._ack(m, mavlink.MAV_MISSION_ERROR, mt)
            return
        seq = int(m.seq)
        if seq != rx.next_seq:
            if self._px4():
                # PX4 in GETLIST: "Item sequence not expected, ignore item", no answer
                # (mavlink_mission.cpp handle_mission_item_both), after it set
                # _time_last_recv: the transfer's give-up timer starts again
                rx.last_item_t = now
                return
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
        item = replace(item_from_msg(m), current=0)  # stored items are never flagged current
        if v.corrupt_at is not None and seq == v.corrupt_at:
            item = replace(item, lat_e7=item.lat_e7 + 100)
        if int(getattr(m, "current", 0)):
            rx.flagged_current = seq
        rx.crc32 = crc32_for_message(m, rx.crc32)  # of the item received, not as stored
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
        # a PX4 before the ids (vehicle.opaque_id "none") switched on every complete upload
        crc = 0 if self.script.vehicle.opaque_id == "none" else rx.crc32
        with self._lock:
            switched = st.complete(rx.items, crc) if not rx.is_partial else False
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
        opaque_id = 0
        if st.kind == "px4" and not rx.is_partial:
            self._completed = ((rx.sysid, rx.compid), rx.count, rx.crc32)
            opaque_id = self.plan_id(rx.crc32)
        self._ack(m, mavlink.MAV_MISSION_ACCEPTED, mt, opaque_id)
        if self.autostart and self.fly and not self._flying:
            self.start_flight()
        elif self._flying:
            self._send_mission_current()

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


    _mission_handlers: dict[str, Callable[[MissionServer, Any, int, float], None]] = {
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

