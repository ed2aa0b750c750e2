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
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .connection import Link
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    Budget,
    Outcome,
    Progress,
    Step,
    Transfer,
    TransferError,
    mission_type_name,
    result_name,
    run,
)
from .verify import read_back
from .wire import item_args


@dataclass(frozen=True)
class UploadResult:
    """What one upload did: items, requests answered, resends, time (s), read-back check."""

    mission_type: int
    count: int
    requests: int
    resends: int
    invalid_sequence_acks: int
    duration_s: float
    verified: bool
    final_ack_lost: bool = False


class UploadPhase(enum.Enum):
    COUNT = "MISSION_COUNT sent"
    ITEMS = "answering item requests"
    ACCEPTED = "accepted"
    UNCONFIRMED = "last item sent, not acknowledged"


def default_timeout(count: int) -> float:
    """Overall upload budget (s): generous enough for a 20 %-loss link (a stall costs a
    few item timeouts per item)."""
    return 20.0 + 0.5 * count


class Upload(Transfer):
    """The ground station's side of one list upload."""

    def __init__(self, link: Link, items: Sequence[MissionItem], *, mission_type: int,
                 count_timeout_s: float, item_timeout_s: float, retries: int,
                 progress: Progress | None, budget: Budget) -> None:
        super().__init__(link)
        self.items = items
        self.n = len(items)
        self.mission_type = mission_type
        self.kind = mission_type_name(mission_type)
        self.count_timeout_s = count_timeout_s
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        self.progress = progress
        self.budget = budget
        self.phase = UploadPhase.COUNT
        self.requested: set[int] = set()
        self.sent: set[int] = set()
        self.last_sent: int | None = None  # None only in phase COUNT
        self.timed_out_resend: int | None = None  # the item last resent because nothing came
        self.probed: set[int] = set()
        self.requests = self.resends = self.invalid_seq = self.silent = 0
        self.wait_s = count_timeout_s
        self.unconfirmed_how = ""
        self.unconfirmed_result = ""
        self.reboots_before = link.stats.reboots_seen
        self.handlers = {
            "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request,
            "MISSION_ACK": self.on_ack,
        }

    # ------------------------------------------------------------------ helpers

    def _send_item(self, seq: int) -> None:
        self.sent.add(seq)
        self.link.send("mission_item_int", *item_args(self.items[seq], seq, self.mission_type))
        self.last_sent = seq

    def _where(self) -> str:
        if self.link.stats.reboots_seen > self.reboots_before:
            at = "" if self.last_sent is None else f" at item {self.last_sent}"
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

    def _last_item_out(self) -> bool:
        return self.n > 0 and self.last_sent == self.n - 1

    # ------------------------------------------------------------------ state machine

    def start(self) -> Outcome:
        self.link.send("mission_count", self.n, self.mission_type)
        self.arm(self.wait_s)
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
        self.phase = UploadPhase.ITEMS
        self.silent = 0
        self.requests += 1
        if seq in self.requested:
            self.resends += 1
        self.requested.add(seq)
        self._send_item(seq)
        self.timed_out_resend = None
        self.wait_s = self.item_timeout_s
        self.arm(self.wait_s)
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
            if self.n == 0 or (self.n - 1) in self.sent:
                self.phase = UploadPhase.ACCEPTED
                return Step.DONE
            return Step.CONTINUE
        if code == mavlink.MAV_MISSION_INVALID_SEQUENCE:
            return self._on_invalid_sequence()
        if code == mavlink.MAV_MISSION_ERROR and (self.n - 1) in self.sent \
                and self._last_item_out():
            # ArduPilot answers a repeated final item with MAV_MISSION_ERROR once the upload
            # is complete, so a lost ACCEPTED looks like this.
            return self._unconfirmed("answered with MAV_MISSION_ERROR", "MAV_MISSION_ERROR")
        return self._rejected(code)

    def _on_invalid_sequence(self) -> Outcome:
        # ArduPilot's answer to a repeated item: the transfer goes on.
        self.invalid_seq += 1
        self.silent = 0
        k = self.timed_out_resend
        if k is not None and k + 1 < self.n and k + 1 not in self.probed:
            # The vehicle has item k, so its request for k+1 was lost and it re-requests
            # only after ~1 s (ArduPilot): offer k+1 now. A vehicle that wants another item
            # answers INVALID_SEQUENCE again, harmlessly.
            self.probed.add(k + 1)
            self._send_item(k + 1)
            self.timed_out_resend = None
            self.arm(self.wait_s)
        return Step.CONTINUE

    def _rejected(self, code: int) -> Outcome:
        name = result_name(code)
        if self.last_sent is None:
            if code == mavlink.MAV_MISSION_NO_SPACE:
                text = f"vehicle has no space for {self.n} {self.kind} items ({name})"
            else:
                text = f"vehicle rejected the {self.kind} upload of {self.n} items ({name})"
            stage = "count"
        elif code == mavlink.MAV_MISSION_OPERATION_CANCELLED:
            text = f"vehicle cancelled the {self.kind} upload at item {self.last_sent} ({name})"
            stage = "item"
        else:
            text = f"vehicle rejected {self.kind} item {self.last_sent} ({name})"
            stage = "item"
        if self.link.stats.reboots_seen > self.reboots_before:
            text += f" ({self._where()})"
        return TransferError(text, f"the vehicle keeps its previous {self.kind}",
                             result=name, stage=stage, seq=self.last_sent)

    def on_timeout(self) -> Outcome:
        self.silent += 1
        if self.silent > self.retries and self._last_item_out():
            # Silence after the last item: its ACCEPTED may have been lost, and a vehicle
            # that ignores a repeated final item (MAVSDK) never says more.
            return self._unconfirmed("did not acknowledge", "timeout")
        if self.silent > self.retries:
            what = ("no answer to MISSION_COUNT" if self.last_sent is None
                    else f"no answer after item {self.last_sent}")
            return TransferError(
                f"{self.kind} upload failed: {what} after {self.retries} retries "
                f"({self._where()})",
                "what the vehicle holds is unknown",
                result="timeout", stage=self._stage(), seq=self.last_sent,
            )
        self.resends += 1
        if self.last_sent is None:
            self.link.send("mission_count", self.n, self.mission_type)
        else:
            k = self.last_sent
            self._send_item(k)
            self.timed_out_resend = k
            # back off: a vehicle that restarts its re-request timer on every repeated item
            # (MAVSDK, 0.5 s) would otherwise never ask again
            self.wait_s = min(2.0 * self.wait_s, self.count_timeout_s)
        self.arm(self.wait_s)
        return Step.CONTINUE

    def on_expired(self) -> TransferError:
        return TransferError(
            f"{self.kind} upload timed out after {self.budget.timeout_s:g} s ({self._where()})",
            "what the vehicle holds is unknown",
            result="timeout", stage=self._stage(), seq=self.last_sent,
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
) -> UploadResult:
    """Upload ``items`` (resequenced 0..n-1) as ``mission_type`` and, with ``verify``, read
    them back and compare. Raises LinkError unless the vehicle holds exactly these items.

    ``retries`` bounds consecutive timeouts with nothing heard from the vehicle about this
    transfer; ``timeout_s`` bounds the whole upload (default 20 s + 0.5 s per item).
    """
    t0 = time.monotonic()
    budget = Budget(default_timeout(len(items)) if timeout_s is None else timeout_s)
    up = Upload(link, items, mission_type=mission_type, count_timeout_s=count_timeout_s,
                item_timeout_s=item_timeout_s, retries=retries, progress=progress,
                budget=budget)
    run(up, budget)
    unconfirmed = up.phase is UploadPhase.UNCONFIRMED
    if verify or unconfirmed:
        check = read_back(link, items, mission_type=mission_type, check_home=check_home,
                          attempts=3, timeout_s=max(budget.left(), 5.0),
                          count_timeout_s=count_timeout_s, item_timeout_s=item_timeout_s,
                          retries=retries)
        if check.error is not None:
            raise check.error
        assert check.items is not None
        if check.difference is not None:
            seq, why = check.difference
            holds = f"the vehicle holds {len(check.items)} {up.kind} items that are not this file"
            if unconfirmed:
                raise TransferError(
                    f"vehicle {up.unconfirmed_how} the last {up.kind} item and the "
                    f"read-back differs at item {seq}: {why}", holds,
                    result=up.unconfirmed_result, stage="ack", seq=up.n - 1,
                )
            raise TransferError(f"{up.kind} read-back differs at item {seq}: {why}", holds,
                                result="mismatch", stage="verify", seq=seq)
    return UploadResult(
        mission_type=mission_type, count=up.n, requests=up.requests, resends=up.resends,
        invalid_sequence_acks=up.invalid_seq, duration_s=time.monotonic() - t0,
        verified=verify or unconfirmed, final_ack_lost=unconfirmed,
    )
