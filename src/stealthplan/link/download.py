"""Download as a state machine: MISSION_REQUEST_LIST until MISSION_COUNT, then one
MISSION_REQUEST_INT per item (resent on timeout), then MISSION_ACK ACCEPTED.

The ground station drives a download, so its timeouts are the RTO of the link's measured
round trips (RFC 6298, ``rtt``), with the devguide's timeouts as the ceiling."""

from __future__ import annotations

import enum
import time
from typing import Any

from ..errors import LinkError
from ..mavlink import mavlink
from ..mavlink.wire import item_from_msg
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .connection import Link
from .transfer import (
    DEFAULT_ITEM_TIMEOUT_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    Budget,
    ListTransfer,
    Outcome,
    Progress,
    Step,
    result_name,
    run,
)

#: Timeouts in a row of one request before an earlier item is asked for.
WALK_BACK_AFTER = 2
#: Timeouts allowed per retry between two new items (walking back costs a few).
MISSES_PER_RETRY = 3
#: Downloads begun again from MISSION_REQUEST_LIST (a PX4 that aborted its side) at most.
MAX_RESTARTS = 8
#: Timeouts in a row of one request after which a PX4 is taken to have aborted (its
#: MAV_MISSION_ERROR and its STATUSTEXT both lost: 4 % of aborts at 20 % loss). At 20 % loss
#: each way 0.36**9 = 0.01 % of requests time out so often while it still serves. It was 5
#: (0.6 %): a 500-item download then began again 7 times in 9 on a PX4 still serving, each
#: time walking back up from item 0, and failed 3 times in 3 (``test_px4_download``).
RESTART_AFTER = 9
#: What PX4 says after the MAV_MISSION_ERROR of a download it aborted
#: (``mavlink_mission.cpp``, ``handle_mission_request_both``: "WPM: REJ. CMD: Req. WP was
#: unexpected")
PX4_ABORT_SAID = "Req. WP was unexpected"


def walk_back(held: int, step: int) -> int:
    """How far before the next item (``held`` items in hand) the ``step``-th request of a
    stuck download asks: 1, 2, 4, ... items back within what is held, then 0 (the item
    itself), and round again.

    MAVSDK answers a request only up to one past the last item it sent (its pointer), and
    a late copy of an earlier request moves that back, by any number of items; then every
    request past it is ignored (its timer is not even refreshed: five of its 0.5 s timeouts
    end its side of the download, which then begins again from item 0). A request at or
    before the pointer puts it back in step, and walking forward from there asks it only
    new items. Round after round, the walk finds the pointer however far back it is; an
    old item that arrives unasked shows where it is at once (``Download.on_item``)."""
    depth = max(1, held.bit_length())  # back 1 .. 2**(depth - 1) <= held
    k = step % (depth + 1)
    return 0 if k == depth else min(2**k, held)


class DownloadPhase(enum.Enum):
    LIST = "waiting for MISSION_COUNT"
    ITEMS = "requesting items"


class Download(ListTransfer):
    """The ground station's side of one list download."""

    def __init__(self, link: Link, *, mission_type: int, count_timeout_s: float,
                 item_timeout_s: float, retries: int, progress: Progress | None,
                 first: int | None = None) -> None:
        super().__init__(link, mission_type=mission_type, count_timeout_s=count_timeout_s,
                         item_timeout_s=item_timeout_s, retries=retries, progress=progress)
        self.phase = DownloadPhase.LIST
        self.count = 0
        self.first = first  # read only the first items (None: all)
        self.items: list[MissionItem] = []
        self.tries = 0  # timeouts in a row of the current request
        self.misses = 0  # timeouts since the last new item
        self.asking = 0  # the item requested: the next one, or one before it (walking back)
        self.anchor = 0  # where a stuck walk goes back from: the next item, or the vehicle's
        # pointer as an unasked earlier item showed it
        self.sends = 0  # transmissions of the current request (Karn's rule)
        self.sent_at = 0.0
        # A NACK may be a late answer to something earlier (a repeated upload item), so it
        # is remembered for the error message, not fatal: the request is resent.
        self.nack = ""
        # PX4 aborts its side on a request out of order (a late copy of an earlier one):
        # MAV_MISSION_ERROR, then it ignores every request until a new REQUEST_LIST
        self.restarts = 0
        self.walk_from_start = False
        self.handlers = {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item,
            "MISSION_ITEM": self.on_item,
            "MISSION_ACK": self.on_ack,
            "STATUSTEXT": self.on_statustext,
        }

    # ------------------------------------------------------------------ sending

    @property
    def seq(self) -> int | None:
        """The item being requested (None while waiting for the count)."""
        return len(self.items) if self.phase is DownloadPhase.ITEMS else None

    @property
    def what(self) -> str:
        return "MISSION_COUNT" if self.phase is DownloadPhase.LIST else f"item {self.seq}"

    def _request(self) -> None:
        """(Re)send the current request; wait the RTO of the measured round trips."""
        self.sends += 1
        self.sent_at = time.monotonic()
        if self.phase is DownloadPhase.LIST:
            self.link.send("mission_request_list", self.mission_type)
            self.arm(self.link.rtt.rto(self.count_timeout_s, floor_s=self.vehicle.request_floor_s))
        else:
            self.link.send("mission_request_int", self.asking, self.mission_type)
            self.arm(self.link.rtt.rto(self.item_timeout_s, floor_s=self.vehicle.request_floor_s))

    def _answered(self) -> None:
        """The current request was answered: a round-trip sample if it went out once."""
        if self.sends == 1:
            self.link.rtt.sample(time.monotonic() - self.sent_at)

    def _next(self) -> Outcome:
        """Request the next item, or end the transfer after the last one."""
        self.tries = self.misses = self.sends = 0
        self.nack = ""
        self.asking = self.anchor = len(self.items)
        if len(self.items) >= self.count:
            self.link.send("mission_ack", mavlink.MAV_MISSION_ACCEPTED, self.mission_type)
            return Step.DONE
        if self.first is not None and len(self.items) >= self.first:
            # the items wanted are read: any ACK ends PX4's SENDLIST (mavlink_mission.cpp
            # handle_mission_ack, "MISSION_ACK CANCELLED, switch to state IDLE")
            self.link.send("mission_ack", mavlink.MAV_MISSION_OPERATION_CANCELLED,
                           self.mission_type)
            return Step.DONE
        self._request()
        return Step.CONTINUE

    def start(self) -> Outcome:
        self._request()
        return Step.CONTINUE

    # ------------------------------------------------------------------ handlers

    def on_count(self, msg: Any) -> Outcome:
        if not self.mine(msg, self.mission_type):
            return Step.CONTINUE
        if self.phase is DownloadPhase.ITEMS:
            if not self.items:
                # The vehicle repeats its count (MAVSDK, every 0.5 s) until a request
                # arrives: ours was lost, ask again now.
                self._request()
            return Step.CONTINUE
        self._answered()
        count = int(msg.count)
        if self.walk_from_start and count != self.count:
            self.items = []  # another list since the restart: read it all
        self.count = count
        self.phase = DownloadPhase.ITEMS
        if self.walk_from_start and self.items:
            # the vehicle's pointer is at item 0 again: walk up to the items in hand
            self.walk_from_start = False
            self.tries = self.misses = self.sends = 0
            self.asking = self.anchor = 0
            self._request()
            return Step.CONTINUE
        self.walk_from_start = False
        return self._next()

    def _restart(self) -> Outcome:
        """Begin again from MISSION_REQUEST_LIST (PX4 aborted or went idle), keeping the
        items read; the walk from item 0 back to them costs a round trip each."""
        if self.restarts >= MAX_RESTARTS:
            return LinkError(
                f"{self.kind} download failed: the vehicle ended its side {self.restarts} "
                f"times at item {len(self.items)}{self._said()}",
                result=self.nack or "timeout", stage="download", seq=self.seq)
        self.restarts += 1
        self.walk_from_start = True
        self.phase = DownloadPhase.LIST
        self.tries = self.sends = 0
        self._request()
        return Step.CONTINUE

    def on_item(self, msg: Any) -> Outcome:
        if self.phase is not DownloadPhase.ITEMS or not self.mine(msg, self.mission_type):
            return Step.CONTINUE
        seq = int(msg.seq)
        if seq != self.asking:
            if (self.vehicle.walks_pointer and seq + 1 < len(self.items)
                    and seq + 1 != self.asking):
                # an earlier item, unasked: a late copy of an earlier request reached the
                # vehicle, whose pointer is now past this item, behind the one we want
                # (requests beyond it are ignored): walk forward from there at once
                self.asking = self.anchor = seq + 1
                self.tries = self.sends = 0
                self._request()
            return Step.CONTINUE
        self._answered()
        if self.asking < len(self.items):  # walking back: on to the item after it
            # an answer to the walk's request is progress too: without this the back-off
            # of one lost answer lasted the whole walk (a PX4's walk from item 0 after a
            # restart: its requests waited 2-256 times the RTO, 19-26 s for 500 items)
            self.link.rtt.progressed()
            self.asking += 1
            self.anchor = self.asking
            self.tries = self.sends = 0
            if self.vehicle.repeats_answered:
                self.misses = 0  # walking up from a restart: every step is progress
            self._request()
            return Step.CONTINUE
        self.items.append(item_from_msg(msg))
        self.link.rtt.progressed()  # a new item: the link carries (ends a back-off)
        if self.progress is not None:
            self.progress(len(self.items), self.count)
        return self._next()

    def on_ack(self, msg: Any) -> Outcome:
        if self.mine(msg, self.mission_type) and int(msg.type) != mavlink.MAV_MISSION_ACCEPTED:
            self.nack = result_name(int(msg.type))
            if int(msg.type) == mavlink.MAV_MISSION_ERROR:
                return self._px4_aborted()  # "Unexpected waypoint index, aborting transfer"
        return Step.CONTINUE

    def on_statustext(self, msg: Any) -> Outcome:
        """PX4 follows the MAV_MISSION_ERROR of an aborted download with a STATUSTEXT: when
        the ACK was lost, this says it is IDLE (both lost: ``RESTART_AFTER``)."""
        if PX4_ABORT_SAID in str(getattr(msg, "text", "")):
            return self._px4_aborted()
        return Step.CONTINUE

    def _px4_aborted(self) -> Outcome:
        """A PX4 said it ended its side (IDLE now): begin again, if items are being asked
        for (one abort's ACK and STATUSTEXT thus begin it again once)."""
        if self.vehicle.repeats_answered and self.phase is DownloadPhase.ITEMS:
            self.nack = self.nack or result_name(mavlink.MAV_MISSION_ERROR)
            return self._restart()
        return Step.CONTINUE

    def on_timeout(self) -> Outcome:
        self.tries += 1
        self.misses += 1
        self.link.rtt.expired()
        if self.tries > self.retries or self.misses > MISSES_PER_RETRY * self.retries:
            return LinkError(
                f"{self.kind} download failed: no {self.what} after {self.retries} "
                f"retries{self._said()}",
                result=self.nack or "timeout", stage="download", seq=self.seq,
            )
        if (self.phase is DownloadPhase.ITEMS and self.tries >= RESTART_AFTER
                and self.vehicle.repeats_answered):
            # a PX4 answers the item it is at or the one before; silence that long means
            # it aborted (its MAV_MISSION_ERROR lost) or timed out: it is IDLE
            return self._restart()
        if (self.phase is DownloadPhase.ITEMS and self.tries >= WALK_BACK_AFTER
                and self.vehicle.walks_pointer):
            self.asking = self.anchor - walk_back(self.anchor, self.tries - WALK_BACK_AFTER)
            self.sends = 0
        self._request()
        return Step.CONTINUE

    def on_expired(self) -> LinkError:
        return LinkError(f"{self.kind} download timed out waiting for {self.what}{self._said()}",
                         result=self.nack or "timeout", stage="download", seq=self.seq)

    def _said(self) -> str:
        return f" (the vehicle answered {self.nack})" if self.nack else ""


def download(
    link: Link,
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    timeout_s: float | None = None,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    progress: Progress | None = None,
) -> list[MissionItem]:
    """Read the vehicle's ``mission_type`` list: MISSION_REQUEST_LIST, one
    MISSION_REQUEST_INT per item (resent on timeout), then MISSION_ACK ACCEPTED."""
    transfer = Download(link, mission_type=mission_type, count_timeout_s=count_timeout_s,
                        item_timeout_s=item_timeout_s, retries=retries, progress=progress)
    run(transfer, Budget(timeout_s))
    return transfer.items


def download_first(
    link: Link,
    first: int,
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    timeout_s: float | None = None,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> tuple[int, list[MissionItem]]:
    """The vehicle's item count and its first ``first`` items (all, if it holds fewer): a
    download that ends with MISSION_ACK OPERATION_CANCELLED once they are read."""
    transfer = Download(link, mission_type=mission_type, count_timeout_s=count_timeout_s,
                        item_timeout_s=item_timeout_s, retries=retries, progress=None,
                        first=first)
    run(transfer, Budget(timeout_s))
    return transfer.count, transfer.items
