"""One-message requests with one awaited reply (clear, set-current, mission start), all
through ``request``: send, wait for the reply (the link's RTO, at most ``timeout_s``), resend
up to ``retries`` times, stop at the first reply that accepts or refuses."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from ..errors import LinkError
from ..mavlink import mavlink
from ..mission import MAV_MISSION_TYPE_MISSION
from .connection import Link
from .transfer import (
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    Budget,
    Outcome,
    Step,
    Transfer,
    mission_type_name,
    mission_type_of,
    result_name,
    run,
)

#: A reply check: None (not the reply), Step.DONE (accepted) or the LinkError of a refusal.
ReplyCheck = Callable[[Any], "Step | LinkError | None"]


class Exchange(Transfer):
    """Send a request (``send(attempt)``) until a reply of type ``reply_type`` that ``check``
    recognises arrives, or ``retries`` resends have had no answer."""

    def __init__(self, link: Link, send: Callable[[int], None], reply_type: str,
                 check: ReplyCheck, *, timeout_s: float, retries: int,
                 no_answer: LinkError) -> None:
        super().__init__(link)
        self.send = send
        self.check = check
        self.timeout_s = timeout_s
        self.retries = retries
        self.no_answer = no_answer
        self.attempt = 0
        self.sent_at = 0.0
        self.handlers = {reply_type: self.on_reply}

    def _send(self) -> Outcome:
        self.sent_at = time.monotonic()
        self.send(self.attempt)
        self.arm(self.link.rtt.rto(self.timeout_s))
        return Step.CONTINUE

    def start(self) -> Outcome:
        return self._send()

    def on_reply(self, msg: Any) -> Outcome:
        verdict = self.check(msg)
        if verdict is None:
            return Step.CONTINUE
        if self.attempt == 0:  # Karn's rule: only a request sent once is a sample
            self.link.rtt.sample(time.monotonic() - self.sent_at)
        return verdict

    def on_timeout(self) -> Outcome:
        self.attempt += 1
        self.link.rtt.expired()
        if self.attempt > self.retries:
            return self.no_answer
        return self._send()

    def on_expired(self) -> LinkError:
        return self.no_answer


def request(link: Link, send: Callable[[int], None], reply_type: str, check: ReplyCheck, *,
            timeout_s: float, retries: int, no_answer: LinkError) -> None:
    """Run one request/reply exchange (see ``Exchange``); raise the refusal or
    ``no_answer``."""
    run(Exchange(link, send, reply_type, check, timeout_s=timeout_s, retries=retries,
                 no_answer=no_answer), Budget(None))


def clear(
    link: Link,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> None:
    """Clear the vehicle's ``mission_type`` list (MISSION_CLEAR_ALL, wait MISSION_ACK)."""
    kind = mission_type_name(mission_type)

    def check(msg: Any) -> Step | LinkError | None:
        if mission_type_of(msg) != mission_type or not link.is_for_us(msg):
            return None
        if int(msg.type) == mavlink.MAV_MISSION_ACCEPTED:
            return Step.DONE
        name = result_name(int(msg.type))
        return LinkError(f"vehicle refused to clear its {kind} ({name})",
                         result=name, stage="clear")

    request(link, lambda _: link.send("mission_clear_all", mission_type), "MISSION_ACK", check,
            timeout_s=timeout_s, retries=retries,
            no_answer=LinkError(f"no answer to clearing the {kind} after {retries} retries",
                                result="timeout", stage="clear"))


def set_current(
    link: Link, seq: int, *, timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES
) -> None:
    """Make mission item ``seq`` current (MISSION_SET_CURRENT; confirmed by MISSION_CURRENT)."""
    request(link, lambda _: link.send("mission_set_current", seq), "MISSION_CURRENT",
            lambda msg: Step.DONE if int(msg.seq) == seq else None,
            timeout_s=timeout_s, retries=retries,
            no_answer=LinkError(f"vehicle did not make item {seq} current after {retries} "
                                "retries", result="timeout", stage="set_current", seq=seq))


def start_mission(
    link: Link, *, timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES
) -> None:
    """Start the mission (COMMAND_LONG MAV_CMD_MISSION_START, wait COMMAND_ACK)."""
    cmd = mavlink.MAV_CMD_MISSION_START

    def check(msg: Any) -> Step | LinkError | None:
        if int(msg.command) != cmd:
            return None
        if int(msg.result) == mavlink.MAV_RESULT_ACCEPTED:
            return Step.DONE
        name = mavlink.enums["MAV_RESULT"][int(msg.result)].name
        return LinkError(f"vehicle refused to start the mission ({name})",
                         result=name, stage="start")

    # param "confirmation" counts the attempts, as MAV_CMD retransmissions should
    request(link, lambda attempt: link.send("command_long", cmd, attempt, 0, 0, 0, 0, 0, 0, 0),
            "COMMAND_ACK", check, timeout_s=timeout_s, retries=retries,
            no_answer=LinkError(f"no answer to MAV_CMD_MISSION_START after {retries} retries",
                                result="timeout", stage="start"))
