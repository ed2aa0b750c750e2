"""The writes of a rolling feed's windows (issue 25, ``link.rolling``), each until the vehicle
is known to hold it: ArduPilot's partial writes read back slot by slot (runs of slots
through its mission file over MAVLink FTP where it serves one, ``link.mission_ftp``, and its
first ring as one file on the ground; the protocol where it does not, or once the file
failed); a whole ring's upload
(PX4's every window, every autopilot's first) verified by PX4's CRC32 of what it received,
the MISSION_ACK's ``opaque_id`` or, where that ACK was lost, its plan id in MISSION_CURRENT,
else read back. It keeps what the feed's schedule and report need: each write's verify time,
ArduPilot's per-slot times, and how the rings were verified. The feed (``RollingUpload``)
decides what to write and when; ``docs/rolling.md`` says why the order is safe.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import LinkError, RollingError
from ..mission import MissionItem
from .connection import Link
from .ftp import BUSY, OP_CREATE_FILE, OP_OPEN_FILE_RO, FtpNak
from .mission_ftp import MissionFile
from .ring import slot_runs
from .slots import by_file, read_slots, write_slots
from .upload import upload
from .verify import compare_items, item_difference, mission_crc32, read_back
from .watch import Watch

#: how long (s) a ring whose last MISSION_ACK was lost waits for the vehicle to report the
#: ring's CRC32 as its plan id, or how many gaps between its MISSION_CURRENT reports (the
#: longer; ``WindowWrites.plan_id_becomes``)
PLAN_ID_WAIT_S = 2.0
PLAN_ID_GAPS = 3.0


@dataclass
class WindowWrites:
    """A feed's verified writes over ``link``: ``attempts`` each, ``give_up_if_silent``
    between them (exit 4 once the vehicle has been silent too long), ``tracker`` the feed's
    watch of the vehicle (its plan id), ``log`` the feed's."""

    link: Link
    tracker: Watch
    autopilot: str
    attempts: int
    log: Callable[[str], None]
    give_up_if_silent: Callable[[], None]
    #: each verified write's time (s)
    verify_s: list[float] = field(default_factory=list)
    #: each verified write's time per slot (s): ArduPilot's partial writes, and before the
    #: first of them its first ring's (without it the first window in flight was R/4 slots
    #: whatever the link: 29.6 s at 20 % loss on a loaded machine, where the ring's upload
    #: and read-back took 0.29 s a slot and the window should have been 12 slots)
    item_s: list[float] = field(default_factory=list)
    crc_verified: int = 0
    read_back_verified: int = 0
    crc_mismatches: int = 0
    #: ArduPilot's mission file over FTP (``link.mission_ftp``), where the vehicle serves
    #: it: bulk writes and read-backs go through it until it fails (``_file_failed``)
    files: MissionFile | None = None
    #: writes through the file that the read-back found not applied
    file_unapplied: int = 0

    def write_verified(self, slots: dict[int, MissionItem]) -> None:
        """Write ``slots`` in place and read them back until they hold exactly that."""
        t0 = time.monotonic()
        todo = dict(slots)
        error: LinkError | None = None
        for _ in range(self.attempts):
            files = self.files
            by_files = files is not None and any(by_file(files, run)
                                                 for _, run in slot_runs(todo))
            try:
                write_slots(self.link, todo, files)
            except LinkError as exc:
                error = exc  # the read-back says what was written
                by_files = False  # a write seen to fail is not one silently not applied
                self._file_failed(exc)
                self.give_up_if_silent()
            try:
                got = read_slots(self.link, sorted(todo), files=self.files)
            except LinkError as exc:
                error = exc
                self._file_failed(exc)
                self.give_up_if_silent()
                continue
            before = todo
            todo = {q: it for q, it in todo.items() if item_difference(it, got[q]) is not None}
            if by_files and todo and len(todo) == len(before):
                self._file_unapplied()
            if not todo:
                took = time.monotonic() - t0
                self.verify_s.append(took)
                self.item_s.append(took / len(slots))
                return
        raise RollingError(f"writing slots {sorted(todo)[:5]} failed after {self.attempts} "
                           f"attempts ({error or 'read-back differs'})", result="write",
                           stage="window")

    def _file_failed(self, exc: LinkError) -> None:
        """The mission file refused to open, other than as busy (no @MISSION backend, a
        board that refuses uploads): the protocol from now on. A refusal inside a session
        (a write refused, a session lost to a reboot) is retried like a lost frame."""
        if (self.files is not None and isinstance(exc, FtpNak)
                and exc.opcode in (OP_OPEN_FILE_RO, OP_CREATE_FILE) and exc.code not in BUSY):
            self.log(f"the mission file failed ({exc}): the mission protocol from now on")
            self.files = None

    def _file_unapplied(self) -> None:
        """A write through the file that changed none of its slots: ArduPilot answers a
        session's end with ACK whatever ``finish_upload`` made of the file; twice, and the
        file is not used again."""
        self.file_unapplied += 1
        if self.file_unapplied >= 2 and self.files is not None:
            self.log("the vehicle did not apply the mission file twice: the mission protocol "
                     "from now on")
            self.files = None

    def ring_by_file(self, items: list[MissionItem]) -> bool:
        """Upload the whole ring through the mission file and read it back through it, on
        a vehicle that is not armed (``clear`` is refused while the mission runs, and the
        file would then leave whatever lies beyond it). True once it holds exactly the
        ring; False if the file failed (the caller uploads by the protocol)."""
        if self.files is None or self.tracker.armed:
            return False
        t0 = time.monotonic()
        for _ in range(self.attempts):
            files = self.files
            if files is None:
                return False
            try:
                files.write(0, items, in_place=False)
                got = files.read(0, len(items))
                head = files.header()
            except LinkError as exc:
                if exc.result == "mismatch":  # fewer items stored than the ring's
                    self._file_unapplied()
                else:
                    self._file_failed(exc)
                    self.give_up_if_silent()
                continue
            if head.num_items == len(items) and compare_items(items, got,
                                                              check_home=False) is None:
                self._ring_verified(t0, len(items), by_crc=False)
                return True
            self._file_unapplied()
        return False

    def upload_ring(self, items: list[MissionItem], *, read_back_first: int | None = None
                    ) -> None:
        """Upload the whole ring (PX4; the first ring of every autopilot) until the vehicle is
        known to hold exactly it. ``read_back_first``: the ring holds the route's last item,
        which issue 25 asks to be verified on board by read-back: where its CRC matches,
        the ring's first ``read_back_first`` items are then read back, through that item
        and the hold after it (the CRC says what the vehicle received, a read-back what it
        stores; PX4 answers requests in order only, so a read-back is a prefix).

        A PX4 answers the last item of an upload with MISSION_ACK ACCEPTED carrying
        ``opaque_id``, the CRC32 of the items it received, and only after writing every one
        to the inactive buffer and making it the active mission (``mavlink_mission.cpp``
        ``handle_mission_item_both``; ``mavlink.mission_crc`` has the lines). An id equal to
        the ring's own CRC32 (``mission_crc32``) verifies the window without reading its
        items back. Where the ACK was lost, the vehicle's plan id in MISSION_CURRENT stands
        in for it (``plan_id_becomes``). No id (0: an older PX4, a MAVLink 1 link) or a
        different one (a stale ACK, another CRC, another list) is never taken: the ring is
        read back, as it always was before, and written again if that differs."""
        if self.autopilot != "px4" and self.ring_by_file(items):
            return
        t0 = time.monotonic()
        want = mission_crc32(items)
        error: LinkError | None = None
        for _ in range(self.attempts):
            try:
                res = upload(self.link, items, verify=False, check_home=False,
                             read_back_unconfirmed=False)
            except LinkError as exc:
                error = exc
                self.give_up_if_silent()
                check = read_back(self.link, items, check_home=False, attempts=2)
            else:
                crc_ok = res.opaque_id != 0 and res.opaque_id == want
                if res.final_ack_lost and self.reports_plan_ids():
                    crc_ok = self.plan_id_becomes(want)
                if crc_ok and read_back_first is None:
                    self._ring_verified(t0, len(items), by_crc=True)
                    return
                if res.opaque_id not in (0, want):
                    self.crc_mismatches += 1
                    self.log(f"the vehicle acknowledged the ring with opaque_id "
                             f"{res.opaque_id:#010x}, not its CRC32 {want:#010x}: reading "
                             "it back")
                check = read_back(self.link, items, check_home=False, attempts=3,
                                  first=read_back_first if crc_ok else None)
                if check.error is not None:
                    error = check.error
                elif check.difference is not None:
                    seq, why = check.difference
                    error = LinkError(f"the ring read back differs at item {seq}: {why}",
                                      result="mismatch", stage="verify")
            if check.exact:
                self._ring_verified(t0, len(items), by_crc=False)
                return
        raise RollingError(f"uploading the window failed after {self.attempts} attempts "
                           f"({error})", result="write", stage="window")

    def reports_plan_ids(self) -> bool:
        """A PX4 that has shown plan ids (an ACK's ``opaque_id`` matched, or MISSION_CURRENT
        carries one): an ArduPilot or an older PX4 would only make us wait."""
        return self.autopilot == "px4" and (self.crc_verified > 0
                                            or self.tracker.mission_id != 0)

    def plan_id_becomes(self, want: int) -> bool:
        """Whether the vehicle reports ``want`` as its plan id (MISSION_CURRENT
        ``mission_id``) within PLAN_ID_WAIT_S, or PLAN_ID_GAPS of its reports' gaps if they
        are further apart. An upload whose last MISSION_ACK was lost ends unconfirmed; a
        PX4 then sends its active mission's CRC32 in every MISSION_CURRENT
        (``mavlink_mission.cpp`` ``send_mission_current``: ``wpc.mission_id =
        _crc32[MAV_MISSION_TYPE_MISSION]``), so the ring's own CRC32 there says that the
        vehicle holds the ring, as the ACK's ``opaque_id`` would have (a whole read-back of
        the ring took 16-26 s at 20 % loss, and let the aircraft within 12 s of its hold).
        An id that differs proves nothing (a late report from before the switch): the
        caller reads back."""
        if want == 0:  # a cleared mission's id: it would prove nothing
            return False
        tr = self.tracker
        gap_s = max(0.0, tr.current_at - tr.previous_current_at)
        end = time.monotonic() + max(PLAN_ID_WAIT_S, PLAN_ID_GAPS * min(gap_s, 10.0))
        while tr.mission_id != want:
            if (left := end - time.monotonic()) <= 0:
                return False
            self.link.recv(min(left, 0.05))
        self.log(f"the last MISSION_ACK of the ring was lost; its CRC32 {want:#010x} is the "
                 "vehicle's plan id (MISSION_CURRENT)")
        return True

    def _ring_verified(self, t0: float, items: int, *, by_crc: bool) -> None:
        took = time.monotonic() - t0
        self.verify_s.append(took)
        self.item_s.append(took / items)
        if by_crc:
            self.crc_verified += 1
        else:
            self.read_back_verified += 1
