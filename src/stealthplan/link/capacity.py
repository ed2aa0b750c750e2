"""How many mission items the vehicle stores, learnt from its answers to MISSION_COUNT
(issue 25 item 1), for the rolling feed (``link.rolling``).

ArduPilot refuses a count it cannot store with MISSION_ACK NO_SPACE and says its capacity in
a STATUSTEXT ("Only N items are supported", ``MissionItemProtocol::handle_mission_count``).
PX4 refuses with NO_SPACE alone (``mavlink_mission.cpp`` ``handle_mission_count``: ``count >
current_max_item_count()``, a PX4_DEBUG and no STATUSTEXT); a count it accepts only starts a
transfer to its inactive buffer, cancelled at once, so its capacity is found by bisection.
``--max-items`` overrides both. ``docs/rolling.md`` has the source lines.
"""

from __future__ import annotations

import re
import time

from ..errors import RollingError
from ..mavlink import mavlink
from ..mission import MAV_MISSION_TYPE_MISSION
from .connection import Link
from .transfer import DEFAULT_TIMEOUT_S
from .watch import Watch

#: ArduPilot's STATUSTEXT with a NO_SPACE answer (MissionItemProtocol::handle_mission_count)
_ONLY_N = re.compile(r"Only (\d+) items are supported")


def probe(link: Link, watch: Watch, count: int, autopilot: str) -> tuple[str, int | None]:
    """MISSION_COUNT ``count``: ("fits", None) if the vehicle asked for an item (the
    transfer is then cancelled), ("no_space", N or None) on NO_SPACE, with ArduPilot's
    "Only N items are supported". ``watch`` must be fed by ``link.recv`` (the feed's tap)."""
    for _ in range(10):
        seen = len(watch.statustexts)
        link.send("mission_count", count, MAV_MISSION_TYPE_MISSION)
        deadline = time.monotonic() + max(0.3, link.rtt.rto(DEFAULT_TIMEOUT_S))
        refused = False
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(left)
            if msg is None:
                continue
            t = msg.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and link.is_for_us(msg):
                link.send("mission_ack", mavlink.MAV_MISSION_OPERATION_CANCELLED,
                          MAV_MISSION_TYPE_MISSION)
                return "fits", None
            if t == "MISSION_ACK" and link.is_for_us(msg) \
                    and int(msg.type) == mavlink.MAV_MISSION_NO_SPACE:
                refused = True
                deadline = min(deadline, time.monotonic() + 0.3)  # its STATUSTEXT follows
            for text in watch.statustexts[seen:]:
                m = _ONLY_N.search(text)
                if m:
                    return "no_space", int(m.group(1))
        if refused and autopilot == "px4":
            return "no_space", None  # PX4 says no more (mavlink_mission.cpp)
    raise RollingError(f"no answer to MISSION_COUNT {count} while learning the vehicle's "
                       "capacity", result="timeout", stage="count")


def capacity(link: Link, watch: Watch, n: int, autopilot: str,
             max_items: int | None = None) -> int | None:
    """The vehicle's capacity for a route of ``n`` items (None: the whole route fits)."""
    if max_items is not None:
        return None if max_items >= n else max_items
    verdict, cap = probe(link, watch, n, autopilot)
    if verdict == "fits":
        return None
    if cap is not None:
        return cap
    if autopilot != "px4":
        raise RollingError("the vehicle refused the route (MAV_MISSION_NO_SPACE) without "
                           "saying its capacity; give --max-items N", result="NO_SPACE",
                           stage="count")
    lo, hi = 1, n  # PX4: a count it accepts only starts a transfer to the inactive buffer
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if probe(link, watch, mid, autopilot)[0] == "fits":
            lo = mid
        else:
            hi = mid
    return lo
