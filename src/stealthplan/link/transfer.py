"""The frame every exchange with the vehicle runs in: a transfer object with a named phase,
one handler per message kind and one for a timeout, driven by ``run``.

Each handler returns ``Step.CONTINUE`` (keep going), ``Step.DONE`` (finished) or a
``LinkError`` (the typed failure, raised by ``run``). The transfer arms its own resend timer
(``arm``); ``run`` calls ``on_timeout`` when it runs out and ``on_expired`` when the
operation's overall budget does. This follows MAVSDK's MissionTransferClient, whose work
items (upload, download, clear, set-current) each keep a step and handle messages and timeouts
the same way.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import LinkError
from ..mavlink import mavlink
from .connection import Link

#: Devguide "Timeouts and Retries": 1500 ms default, 250 ms for mission items, 5 retries.
#: We keep its timeouts as the ceiling but allow 10 retries in a row: with 20 % loss each way
#: a request and its answer both arrive with p = 0.64, so 5 retries fail an item with
#: p = 0.36**6 = 0.2 % (most 700-item transfers fail, tests/benchmarks/bench_upload.py), 10
#: with 1.3e-5. On a dead link that costs 2.75 s instead of 1.5 s per item.
DEFAULT_TIMEOUT_S = 1.5
DEFAULT_ITEM_TIMEOUT_S = 0.25
DEFAULT_RETRIES = 10

MISSION_TYPE_NAMES = {
    mavlink.MAV_MISSION_TYPE_MISSION: "mission",
    mavlink.MAV_MISSION_TYPE_FENCE: "fence",
    mavlink.MAV_MISSION_TYPE_RALLY: "rally",
}

Progress = Callable[[int, int], None]


class Step(enum.Enum):
    """What a handler tells ``run``: go on, or the transfer is finished."""

    CONTINUE = "continue"
    DONE = "done"


Outcome = Step | LinkError


class TransferError(LinkError):
    """A LinkError whose message is ``failure; holds``: what went wrong, then what the
    vehicle holds as far as known (kept apart so a read-back can replace the second)."""

    def __init__(self, failure: str, holds: str, *, result: str, stage: str,
                 seq: int | None = None) -> None:
        self.failure = failure
        self.holds = holds
        super().__init__(f"{failure}; {holds}" if holds else failure,
                         result=result, stage=stage, seq=seq)


def result_name(code: int) -> str:
    """MAV_MISSION_RESULT name of ``code`` (e.g. 'MAV_MISSION_NO_SPACE')."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


def mission_type_name(mission_type: int) -> str:
    return MISSION_TYPE_NAMES.get(mission_type, f"mission_type {mission_type}")


def mission_type_of(msg: Any) -> int:
    """The ``mission_type`` of a MISSION_* message (0 where MAVLink 1 leaves it out)."""
    return int(getattr(msg, "mission_type", 0))


class Budget:
    """The overall deadline of one operation (None: no limit)."""

    def __init__(self, timeout_s: float | None) -> None:
        self.timeout_s = timeout_s
        self.deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s

    def left(self) -> float:
        return self.deadline - time.monotonic()

    def expired(self) -> bool:
        return self.left() <= 0


class Transfer:
    """Base of the transfer state machines. Subclasses set ``handlers`` (message type ->
    bound method), send their first message in ``start`` and implement ``on_timeout`` and
    ``on_expired``."""

    handlers: Mapping[str, Callable[[Any], Outcome]] = {}

    def __init__(self, link: Link) -> None:
        self.link = link
        self.timer_at = math.inf

    def arm(self, wait_s: float) -> None:
        """(Re)start the resend timer: ``on_timeout`` runs ``wait_s`` from now."""
        self.timer_at = time.monotonic() + wait_s

    def start(self) -> Outcome:
        raise NotImplementedError

    def on_timeout(self) -> Outcome:
        raise NotImplementedError

    def on_expired(self) -> LinkError:
        """The error when the overall budget ran out."""
        raise NotImplementedError

    def mine(self, msg: Any, mission_type: int) -> bool:
        """Whether ``msg`` belongs to a transfer of ``mission_type`` with us."""
        return mission_type_of(msg) == mission_type and self.link.is_for_us(msg)


class ListTransfer(Transfer):
    """Base of the two list transfers, upload and download, of one ``mission_type``: its
    name, the count and item timeouts (the ceilings of the RTO), the retries, the progress
    callback and the vehicle's re-request timer."""

    def __init__(self, link: Link, *, mission_type: int, count_timeout_s: float,
                 item_timeout_s: float, retries: int, progress: Progress | None) -> None:
        super().__init__(link)
        self.mission_type = mission_type
        self.kind = mission_type_name(mission_type)
        self.count_timeout_s = count_timeout_s
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        self.progress = progress
        self.vehicle = link.vehicle_timer(count_timeout_s)


#: Timeouts in a row after which each resend is preceded by ``Link.resync``.
RESYNC_AFTER = 2


def run(transfer: Transfer, budget: Budget) -> None:
    """Drive ``transfer`` until a handler says DONE; raise the LinkError one returns (named
    a signing failure where signing explains it: ``Link.explain``)."""
    outcome = transfer.start()
    link = transfer.link
    missed = 0  # timeouts since a message the transfer handles
    while outcome is Step.CONTINUE:
        if budget.expired():
            raise link.explain(transfer.on_expired())
        msg = link.recv(min(transfer.timer_at - time.monotonic(), budget.left()))
        if msg is None:
            if time.monotonic() < transfer.timer_at:
                continue
            missed += 1
            if missed >= RESYNC_AFTER:
                link.resync()  # the vehicle's parser may be inside a phantom frame
            outcome = transfer.on_timeout()
            continue
        handler = transfer.handlers.get(msg.get_type())
        if handler is not None:
            missed = 0
            outcome = handler(msg)
    if isinstance(outcome, LinkError):
        raise link.explain(outcome)
