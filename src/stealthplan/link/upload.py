"""Upload as a state machine: MISSION_COUNT, then the vehicle pulls each item with
MISSION_REQUEST_INT (or legacy MISSION_REQUEST) until its MISSION_ACK; with ``verify`` a
read-back must match.

Phases: COUNT (count sent, no request yet), ITEMS (answering requests), then ACCEPTED (the
vehicle's MISSION_ACK ACCEPTED after the last item) or UNCONFIRMED (the last item went out
but its answer never came or was MAV_MISSION_ERROR: only a read-back can tell).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..mavlink import mavlink
from ..mavlink.wire import item_args
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .connection import Link
from .pacing import EAGER_REQUEST_FLOOR_S
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    Budget,
    ListTransfer,
    Outcome,
    Progress,
    Step,
    TransferError,
    result_name,
    run,
)
from .verify import read_back


@dataclass(frozen=True)
class UploadResult:
    """What one upload did: items, requests answered, resends, time (s), read-back check,
    and the ``opaque_id`` of the vehicle's MISSION_ACK that completed it (PX4: the CRC32
    of the list it received, ``verify.mission_crc32``; 0 if it sent none, or none was
    heard)."""

    mission_type: int
    count: int
    requests: int
    resends: int
    invalid_sequence_acks: int
    duration_s: float
    verified: bool
    final_ack_lost: bool = False
    opaque_id: int = 0


class UploadPhase(enum.Enum):
    COUNT = "MISSION_COUNT sent"
    ITEMS = "answering item requests"
    ACCEPTED = "accepted"
    UNCONFIRMED = "last item sent, not acknowledged"


#: Timeouts in a row answered by resending at once; after these, the vehicle's timer is
#: given room to re-request.
QUICK_RESENDS = 3
#: Longest run of items offered at once after a timeout.
MAX_OFFER = 4
#: Items a PX4 is sent ahead of its request (``ahead``): it takes the item it waits for
#: and ignores any other, silently (``mavlink_mission.cpp`` ``handle_mission_item_both``:
#: "Item sequence not expected, ignore item"), so a lost request costs nothing and the
#: link is not bound to one round trip per item.
PX4_AHEAD = 4


def default_timeout(count: int) -> float:
    """Overall upload budget (s): generous enough for a 20 %-loss link (a stall costs a
    few item timeouts per item)."""
    return 20.0 + 0.5 * count


class Upload(ListTransfer):
    """The ground station's side of one list upload.

    Timeouts adapt to the link: after an item (or the count) the vehicle's next request is
    awaited for the RTO of the measured round trips (``link.rtt``; the devguide timeouts are
    the ceiling). When it does not come, either the item or the request was lost, so the
    item last asked for is resent and the one after it offered too: the vehicle takes
    whichever it wants (ArduPilot answers the other with MAV_MISSION_INVALID_SEQUENCE,
    MAVSDK ignores it) instead of waiting for its own re-request timer. After the last item
    only silence can tell a lost MISSION_ACK; 1.5 x the vehicle's timer of it, with our
    resends in it, ends the transfer unconfirmed, and a read-back decides.

    With ``ahead`` = k > 0 (for a PX4 only, ``PX4_AHEAD``) each request is answered with
    the item and the k after it that have not gone out yet, and an item asked for while it
    is still on its way (sent less than an RTO ago) is not sent again. A lost request then
    costs nothing (the vehicle already has the next item), only a lost or reordered item
    waits for a timeout, after which everything from the item the vehicle last asked for
    to one past the last sent goes out again. On a clean link each item goes out once, as
    without it. An ArduPilot would answer every item it did not ask for with
    MAV_MISSION_INVALID_SEQUENCE, so it is never sent ahead.
    """

    def __init__(self, link: Link, items: Sequence[MissionItem], *, mission_type: int,
                 count_timeout_s: float, item_timeout_s: float, retries: int,
                 progress: Progress | None, budget: Budget, ahead: int = 0) -> None:
        super().__init__(link, mission_type=mission_type, count_timeout_s=count_timeout_s,
                         item_timeout_s=item_timeout_s, retries=retries, progress=progress)
        self.items = items
        self.n = len(items)
        self.budget = budget
        self.ahead = max(0, ahead)
        self.last_sent_at: dict[int, float] = {}
        self.vehicle.new_transfer()
        self.phase = UploadPhase.COUNT
        self.requested: set[int] = set()
        self.sends: dict[int, int] = {}  # times each item went out (Karn's rule)
        self.first_sent_at: dict[int, float] = {}
        self.count_sends = 0
        self.count_sent_at = 0.0
        self.wanted: int | None = None  # the item the vehicle last asked for
        self.highest = -1  # the highest item it asked for
        self.last_heard = 0.0
        self.requests = self.resends = self.invalid_seq = self.silent = 0
        self.unconfirmed_how = ""
        self.unconfirmed_result = ""
        self.opaque_id = 0  # of the MISSION_ACK ACCEPTED that ended the upload
        self.reboots_before = link.stats.reboots_seen
        self.handlers = {
            "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request,
            "MISSION_ACK": self.on_ack,
        }

    # ------------------------------------------------------------------ helpers

    def _send_count(self) -> None:
        self.count_sends += 1
        self.count_sent_at = time.monotonic()
        self.link.send("mission_count", self.n, self.mission_type)
        self.arm(self.link.rtt.rto(self.count_timeout_s))

    def _send_item(self, seq: int) -> None:
        now = time.monotonic()
        if seq not in self.sends:
            self.first_sent_at[seq] = now
        self.last_sent_at[seq] = now
        self.sends[seq] = self.sends.get(seq, 0) + 1
        self.link.send("mission_item_int", *item_args(self.items[seq], seq, self.mission_type))

    def _sample_rtt(self, seq: int, now: float) -> None:
        """A first request for ``seq`` answers the one transmission of what came before it
        (Karn's rule: nothing sent twice is sampled)."""
        if seq in self.requested:
            return
        if seq == 0 and self.phase is UploadPhase.COUNT and self.count_sends == 1:
            self.link.rtt.sample(now - self.count_sent_at)
        elif seq > 0 and self.sends.get(seq - 1) == 1:
            self.link.rtt.sample(now - self.first_sent_at[seq - 1])

    def _item_rto(self) -> float:
        """The wait for the next request; sent ahead, to a vehicle that ignores a needless
        resend without an answer, it may be shorter (``pacing.EAGER_REQUEST_FLOOR_S``)."""
        if self.ahead:
            return self.link.rtt.rto(self.item_timeout_s, floor_s=EAGER_REQUEST_FLOOR_S)
        return self.link.rtt.rto(self.item_timeout_s)

    def _on_its_way(self, seq: int, now: float) -> bool:
        """Sent ahead less than an RTO ago: the request crossed it (``ahead`` only)."""
        sent = self.last_sent_at.get(seq)
        return (self.ahead > 0 and sent is not None
                and now - sent < self._item_rto())

    def _final_out(self) -> bool:
        return self.n > 0 and (self.n - 1) in self.sends

    def _silence_deadline(self) -> float:
        """When silence after the last item means its MISSION_ACK was lost."""
        since = max(self.last_heard, self.first_sent_at.get(self.n - 1, 0.0))
        return since + self.vehicle.silence_s()

    def _arm_item_timer(self, *, at_least_s: float = 0.0) -> None:
        wait = max(at_least_s, self._item_rto())
        if self._final_out():
            wait = min(wait, max(0.0, self._silence_deadline() - time.monotonic()))
        self.arm(wait)

    def _where(self) -> str:
        if self.link.stats.reboots_seen > self.reboots_before:
            at = "" if self.wanted is None else f" at item {self.wanted}"
            return f"the vehicle rebooted during the transfer{at}"
        return f"after {len(self.requested)} of {self.n} items"

    def _stage(self) -> str:
        return "count" if self.phase is UploadPhase.COUNT else "item"

    def _unconfirmed(self, how: str, result: str) -> Outcome:
        # Only a read-back can tell whether the vehicle holds the list; it is made
        # whatever ``verify`` says.
        self.phase = UploadPhase.UNCONFIRMED
        self.unconfirmed_how, self.unconfirmed_result = how, result
        return Step.DONE

    # ------------------------------------------------------------------ state machine

    def start(self) -> Outcome:
        self._send_count()
        return Step.CONTINUE

    def on_request(self, msg: Any) -> Outcome:
        if not self.mine(msg, self.mission_type):
            return Step.CONTINUE
        seq = int(msg.seq)
        if not 0 <= seq < self.n:
            return TransferError(
                f"vehicle requested {self.kind} item {seq} of a {self.n}-item upload",
                "what the vehicle holds is unknown", result="protocol", stage="item", seq=seq,
            )
        now = time.monotonic()
        self._sample_rtt(seq, now)
        if seq > 0:  # item 0 is re-requested on every repeated count: not the timer
            self.vehicle.request(self.mission_type, seq, now)
        self.phase = UploadPhase.ITEMS
        self.silent = 0
        self.last_heard = now
        self.requests += 1
        if seq in self.requested:
            self.resends += 1
        self.requested.add(seq)
        self.wanted = seq
        if seq > self.highest:
            self.link.rtt.progressed()
        self.highest = max(self.highest, seq)
        if not self._on_its_way(seq, now):
            self._send_item(seq)
        if self.ahead:
            top = max(self.sends)
            for q in range(top + 1, min(self.n, seq + 1 + self.ahead)):
                self._send_item(q)
        self._arm_item_timer()
        if self.progress is not None:
            self.progress(len(self.requested), self.n)
        return Step.CONTINUE

    def on_ack(self, msg: Any) -> Outcome:
        if not self.mine(msg, self.mission_type):
            return Step.CONTINUE
        code = int(msg.type)
        if code == mavlink.MAV_MISSION_ACCEPTED:
            # Only an ACK after the last item (or to an empty upload) ends it; an earlier
            # one is a stale or duplicated answer to something else.
            if self.n == 0 or self._final_out():
                self.phase = UploadPhase.ACCEPTED
                # an extension field: absent (0) from an ArduPilot, an older PX4, MAVLink 1
                self.opaque_id = int(getattr(msg, "opaque_id", 0) or 0)
                return Step.DONE
            return Step.CONTINUE
        if code == mavlink.MAV_MISSION_INVALID_SEQUENCE:
            # ArduPilot's answer to a repeated (or offered) item: the transfer goes on, and
            # the vehicle is still in it.
            self.invalid_seq += 1
            self.silent = 0
            self.last_heard = time.monotonic()
            return Step.CONTINUE
        if code == mavlink.MAV_MISSION_ERROR and self._final_out():
            # ArduPilot answers any item once the upload is complete with MAV_MISSION_ERROR
            # (it is no longer receiving), so a lost ACCEPTED looks like this: after the last
            # item, also to a late duplicate request for an earlier one answered again (a
            # loaded machine under 20 % loss with reordering: item 37 of 40)
            return self._unconfirmed("answered with MAV_MISSION_ERROR", "MAV_MISSION_ERROR")
        return self._rejected(code)

    def _rejected(self, code: int) -> Outcome:
        name = result_name(code)
        if self.wanted is None:
            if code == mavlink.MAV_MISSION_NO_SPACE:
                text = f"vehicle has no space for {self.n} {self.kind} items ({name})"
            else:
                text = f"vehicle rejected the {self.kind} upload of {self.n} items ({name})"
            stage = "count"
        elif code == mavlink.MAV_MISSION_OPERATION_CANCELLED:
            text = f"vehicle cancelled the {self.kind} upload at item {self.wanted} ({name})"
            stage = "item"
        else:
            text = f"vehicle rejected {self.kind} item {self.wanted} ({name})"
            stage = "item"
        if self.link.stats.reboots_seen > self.reboots_before:
            text += f" ({self._where()})"
        return TransferError(text, f"the vehicle keeps its previous {self.kind}",
                             result=name, stage=stage, seq=self.wanted)

    def on_timeout(self) -> Outcome:
        self.silent += 1
        self.link.rtt.expired()
        if self.link.stats.reboots_seen > self.reboots_before and not self._final_out():
            # A vehicle that rebooted has dropped the transfer (ArduPilot keeps no upload
            # state across a boot): no re-request will come, so waiting out the retries only
            # lets an aircraft in flight fly on (a re-plan retries at once instead)
            return TransferError(
                f"{self.kind} upload failed: {self._where()}",
                "what the vehicle holds is unknown",
                result="timeout", stage=self._stage(), seq=self.wanted,
            )
        if self._final_out() and (self.silent > self.retries
                                  or time.monotonic() >= self._silence_deadline()):
            # Silence after the last item: its ACCEPTED may have been lost, and a vehicle
            # that ignores a repeated final item (MAVSDK) never says more.
            return self._unconfirmed("did not acknowledge", "timeout")
        if self.silent > self.retries:
            what = ("no answer to MISSION_COUNT" if self.wanted is None
                    else f"no answer after item {self.wanted}")
            return TransferError(
                f"{self.kind} upload failed: {what} after {self.retries} retries "
                f"({self._where()})",
                "what the vehicle holds is unknown",
                result="timeout", stage=self._stage(), seq=self.wanted,
            )
        self.resends += 1
        if self.wanted is None:
            self._send_count()
            return Step.CONTINUE
        if self.silent > QUICK_RESENDS:
            # Still nothing: let the vehicle's own re-request say what it wants (MAVSDK
            # restarts its timer on every item it ignores, so resending would starve it).
            self._arm_item_timer(at_least_s=self.vehicle.silence_s())
            return Step.CONTINUE
        # The item or the request after it was lost: the vehicle wants one from the item
        # it last asked for to one past the highest we sent (it may have taken an offered
        # item). Also the highest asked for, in case the last request was a late duplicate.
        top = max(self.sends)
        offer = {self.wanted, self.wanted + 1, self.highest, self.highest + 1, top, top + 1}
        if top + 1 - self.wanted <= MAX_OFFER:
            offer.update(range(self.wanted, top + 2))
        if self.ahead:
            # a PX4 waits for the item it last asked for (it asks in order only); it may
            # have taken all we sent, if the requests were what got lost
            offer = set(range(self.highest, top + 2))
        for seq in sorted(offer):
            if seq < self.n:
                self._send_item(seq)
        self._arm_item_timer()
        return Step.CONTINUE

    def on_expired(self) -> TransferError:
        return TransferError(
            f"{self.kind} upload timed out after {self.budget.timeout_s:g} s ({self._where()})",
            "what the vehicle holds is unknown",
            result="timeout", stage=self._stage(), seq=self.wanted,
        )


def upload(
    link: Link,
    items: Sequence[MissionItem],
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    timeout_s: float | None = None,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    verify: bool = True,
    check_home: bool = True,
    progress: Progress | None = None,
    read_back_unconfirmed: bool = True,
    ahead: int | None = None,
) -> UploadResult:
    """Upload ``items`` (resequenced 0..n-1) as ``mission_type`` and, with ``verify``, read
    them back and compare. Raises LinkError unless the vehicle holds exactly these items.

    A last item that was never acknowledged is read back whatever ``verify`` says, unless
    ``read_back_unconfirmed`` is False: then the result says ``final_ack_lost`` (and not
    ``verified``), and the caller finds out what the vehicle holds (the rolling feed reads
    PX4's plan id from MISSION_CURRENT, a whole read-back's work in no transfer at all).

    ``retries`` bounds consecutive timeouts with nothing heard from the vehicle about this
    transfer; ``timeout_s`` bounds the whole upload (default 20 s + 0.5 s per item).
    ``ahead``: items sent ahead of each request (``Upload``); by default ``PX4_AHEAD`` to a
    vehicle that ignores items it did not ask for (``pacing.IGNORES_UNASKED_ITEMS``: PX4),
    none to any other.
    """
    t0 = time.monotonic()
    if ahead is None:
        ahead = (PX4_AHEAD if link.vehicle_timer(count_timeout_s).ignores_unasked_items
                 else 0)
    budget = Budget(default_timeout(len(items)) if timeout_s is None else timeout_s)
    requests = resends = invalid_seq = 0
    for attempt in (1, 2):
        up = Upload(link, items, mission_type=mission_type, count_timeout_s=count_timeout_s,
                    item_timeout_s=item_timeout_s, retries=retries, progress=progress,
                    budget=budget, ahead=ahead)
        run(up, budget)
        requests, resends = requests + up.requests, resends + up.resends
        invalid_seq += up.invalid_seq
        unconfirmed = up.phase is UploadPhase.UNCONFIRMED
        if not (verify or (unconfirmed and read_back_unconfirmed)):
            break
        check = read_back(link, items, mission_type=mission_type, check_home=check_home,
                          attempts=3, timeout_s=max(budget.left(), 5.0),
                          count_timeout_s=count_timeout_s, item_timeout_s=item_timeout_s,
                          retries=retries)
        if check.error is not None:
            raise check.error
        assert check.items is not None
        if check.difference is None:
            break
        seq, why = check.difference
        holds = f"the vehicle holds {len(check.items)} {up.kind} items that are not this file"
        if unconfirmed and attempt == 1 and not budget.expired():
            # The last item's fate was unknown and the vehicle does not hold the file (it
            # was still waiting for that item, and MAVSDK stores what it has when it gives
            # up): upload it once more.
            continue
        if unconfirmed:
            raise TransferError(
                f"vehicle {up.unconfirmed_how} the last {up.kind} item and the "
                f"read-back differs at item {seq}: {why}", holds,
                result=up.unconfirmed_result, stage="ack", seq=up.n - 1,
            )
        raise TransferError(f"{up.kind} read-back differs at item {seq}: {why}", holds,
                            result="mismatch", stage="verify", seq=seq)
    return UploadResult(
        mission_type=mission_type, count=up.n, requests=requests, resends=resends,
        invalid_sequence_acks=invalid_seq, duration_s=time.monotonic() - t0,
        verified=verify or (unconfirmed and read_back_unconfirmed), final_ack_lost=unconfirmed,
        opaque_id=0 if unconfirmed else up.opaque_id,
    )
