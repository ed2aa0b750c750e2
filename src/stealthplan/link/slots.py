"""Writing and reading stored mission slots in place (ArduPilot's partial list), for the
rolling feed (``link.rolling``).

``write_slots`` sends MISSION_WRITE_PARTIAL_LIST (start, end) for each run of consecutive
slots and serves the items the vehicle pulls (``GCS_MAVLink/MissionItemProtocol.cpp``
``handle_mission_write_partial_list``: the items overwrite their slots as they arrive, the
count is unchanged). ``read_slots`` asks for the stored items at given slots with
MISSION_REQUEST_INT, a few at a time, resent until answered: unlike a download it needs no
MISSION_COUNT first, so a window's read-back costs its own items only.

Given the vehicle's mission file (``link.mission_ftp.MissionFile``), a run of at least
``FILE_MIN_ITEMS`` slots is written and read through it instead, 6.3 items a frame with no
request per item; shorter runs, and any run with a DO_JUMP (``finish_upload`` checks a
jump's target against the file's own item count, not the mission's), keep to the protocol.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from ..errors import LinkError
from ..mavlink.wire import item_from_msg
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .connection import Link
from .mission_ftp import MissionFile
from .ring import MAV_CMD_DO_JUMP, seq_runs, slot_runs
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_TIMEOUT_S,
    RESYNC_AFTER,
    Budget,
    Outcome,
    Step,
    run,
)
from .upload import Upload

#: requests in flight at once during a read-back
READ_BATCH = 8
#: a read-back with no item back for this long fails (the devguide's 1.5 s timeout, thrice
#: over, and more than QGroundControl's 3.5 s heartbeat loss)
NO_ANSWER_S = 5.0
#: the fewest slots in a run written or read through the mission file: below it the
#: file's sessions (open, close: four small frames each way) outweigh the requests saved
FILE_MIN_ITEMS = 8


def by_file(files: MissionFile | None, items: Sequence[MissionItem]) -> bool:
    """Whether a run of ``items`` goes through the mission file ``files``."""
    return (files is not None and len(items) >= FILE_MIN_ITEMS
            and all(it.command != MAV_CMD_DO_JUMP for it in items))


class PartialWrite(Upload):
    """MISSION_WRITE_PARTIAL_LIST (start, end) and the items the vehicle pulls for it; the
    rest of the state machine is the upload's."""

    def __init__(self, link: Link, start: int, items: Sequence[MissionItem], **kw: Any) -> None:
        self.start_index = start
        view: list[MissionItem] = [items[0]] * start + list(items)
        super().__init__(link, view, mission_type=MAV_MISSION_TYPE_MISSION, **kw)
        self.kind = f"partial write of slots {start}..{start + len(items) - 1}"

    def _send_count(self) -> None:
        self.count_sends += 1
        self.count_sent_at = time.monotonic()
        self.link.send("mission_write_partial_list", self.start_index, self.n - 1,
                       MAV_MISSION_TYPE_MISSION)
        self.arm(self.link.rtt.rto(self.count_timeout_s))

    def on_request(self, msg: Any) -> Outcome:
        if int(msg.seq) < self.start_index and self.mine(msg, MAV_MISSION_TYPE_MISSION):
            return Step.CONTINUE  # a stale request of an earlier transfer
        return super().on_request(msg)


def write_slots(link: Link, slots: dict[int, MissionItem],
                files: MissionFile | None = None) -> None:
    """Write ``slots`` (slot -> item) in place, one partial write per run of slots (or one
    mission file, ``by_file``)."""
    for start, items in slot_runs(slots):
        if by_file(files, items):
            assert files is not None
            files.write(start, items)
            continue
        budget = Budget(20.0 + 0.5 * len(items))
        run(PartialWrite(link, start, items, count_timeout_s=DEFAULT_TIMEOUT_S,
                         item_timeout_s=DEFAULT_ITEM_TIMEOUT_S, retries=10,
                         progress=None, budget=budget), budget)


def read_slots(link: Link, seqs: Sequence[int], timeout_s: float = 30.0,
               files: MissionFile | None = None) -> dict[int, MissionItem]:
    """The stored items at ``seqs``: runs of at least FILE_MIN_ITEMS read from the mission
    file ``files`` where given, the rest by ``request_slots``."""
    got: dict[int, MissionItem] = {}
    rest: list[int] = []
    for start, n in seq_runs(seqs):
        if files is not None and n >= FILE_MIN_ITEMS:
            got.update({it.seq: it for it in files.read(start, n)})
        else:
            rest.extend(range(start, start + n))
    if rest:
        got.update(request_slots(link, rest, timeout_s))
    return got


def request_slots(link: Link, seqs: Sequence[int], timeout_s: float = 30.0
                  ) -> dict[int, MissionItem]:
    """The stored items at ``seqs`` (MISSION_REQUEST_INT each, resent until answered).

    After ``RESYNC_AFTER`` rounds in a row with no item back, each round is preceded by
    ``Link.resync``, as in ``transfer.run``: a stray start byte on the way up would
    otherwise swallow the requests. LinkError "timeout" once ``timeout_s`` is spent, or
    sooner when no item has come back for ``NO_ANSWER_S`` (a vehicle that talks but does not
    answer the mission protocol: the caller's retry, not 30 s of requests, is what helps)."""
    missing = set(seqs)
    got: dict[int, MissionItem] = {}
    deadline = time.monotonic() + timeout_s
    answered_at = time.monotonic()
    silent_rounds = 0
    while missing:
        now = time.monotonic()
        if now > deadline or now - answered_at > NO_ANSWER_S:
            why = (f"after {timeout_s:g} s" if now > deadline
                   else f"no item back for {NO_ANSWER_S:g} s")
            raise LinkError(f"read-back of slots {sorted(missing)[:5]}... timed out ({why})",
                            result="timeout", stage="verify")
        if silent_rounds >= RESYNC_AFTER:
            link.resync()
        batch = sorted(missing)[:READ_BATCH]
        for seq in batch:
            link.send("mission_request_int", seq, MAV_MISSION_TYPE_MISSION)
        before = len(missing)
        wait_until = time.monotonic() + max(0.05, link.rtt.rto(DEFAULT_ITEM_TIMEOUT_S))
        while (left := wait_until - time.monotonic()) > 0 and missing & set(batch):
            msg = link.recv(left)
            if msg is None or msg.get_type() not in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                continue
            if not link.is_for_us(msg) or int(getattr(msg, "mission_type", 0)) != 0:
                continue
            seq = int(msg.seq)
            if seq in missing:
                got[seq] = item_from_msg(msg)
                missing.discard(seq)
                answered_at = time.monotonic()
        silent_rounds = silent_rounds + 1 if len(missing) == before else 0
    return got
