"""A new route handed to a running rolling feed (``RollingUpload.replace_ahead``, issue 25
item 5), and the pure rules the feed applies to it and to a resume from a hold.

:class:`RouteChanges` is the hand-over between threads: a re-planner offers a route and waits;
the feed takes it between windows and accepts it (from which route index on it is flown) or
refuses it; a feed that ends refuses what is pending and every later offer. What taking it
means for the ring (which slots are written) is the feed's, in ``link.rolling``.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import replace

from ..errors import RollingError
from ..mission import MAV_CMD_NAV_WAYPOINT, MissionItem
from .ring import Ring, clean_item
from .verify import item_difference

#: the aircraft must be at least this many items short of where a new route departs
MIN_ITEMS_AHEAD = 2


class RouteChange:
    """One new route offered to the feed, and what became of it (``first``: the route
    index it is flown from, or ``error``)."""

    def __init__(self, route: list[MissionItem]) -> None:
        self.route = route
        self.done = threading.Event()
        self.first: int | None = None
        self.error: RollingError | None = None

    def accept(self, first: int) -> None:
        self.first = first
        self.done.set()

    def refuse(self, why: str) -> None:
        self.error = RollingError(f"the new route was not taken: {why}", result="refused",
                                  stage="replace")
        self.done.set()


class RouteChanges:
    """The hand-over of new routes to one feed: at most one pending, none after the end."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: RouteChange | None = None
        self._ended = False

    def offer(self, route: Sequence[MissionItem], timeout_s: float) -> int:
        """Hand ``route`` to the feed and wait until it is taken: the route index it is
        flown from; RollingError if refused, not taken within ``timeout_s`` or the feed has
        ended. A newer offer replaces one not yet taken."""
        if len(route) < 2:
            raise ValueError("a route needs at least 2 items")
        change = RouteChange([clean_item(replace(it, seq=i)) for i, it in enumerate(route)])
        with self._lock:
            if self._ended:
                raise RollingError("the rolling feed has ended: no route to replace",
                                   result="ended", stage="replace")
            self._pending = change
        if not change.done.wait(timeout_s):
            raise RollingError(f"the feed did not take the new route within {timeout_s:g} s",
                               result="timeout", stage="replace")
        if change.error is not None:
            raise change.error
        assert change.first is not None
        return change.first

    @property
    def pending(self) -> bool:
        """Whether an offer waits to be taken."""
        with self._lock:
            return self._pending is not None

    def take(self) -> RouteChange | None:
        """The pending offer, if any (the feed's side)."""
        with self._lock:
            change, self._pending = self._pending, None
        return change

    def end(self) -> None:
        """The feed has ended: refuse what is pending, and every later offer."""
        with self._lock:
            change, self._pending, self._ended = self._pending, None, True
        if change is not None:
            change.refuse("the feed ended before the new route was taken")


def departure(old: Sequence[MissionItem], new: Sequence[MissionItem]) -> int:
    """The first route index where ``new`` differs from ``old`` (the shorter's length if
    one is the other's start)."""
    return next((j for j, (a, b) in enumerate(zip(old, new, strict=False))
                 if item_difference(a, b) is not None), min(len(old), len(new)))


def too_close(k: int, old_len: int, flying: int) -> str | None:
    """Why a route departing at ``k`` cannot be taken while the aircraft flies route index
    ``flying`` (None if it can): it must be ``MIN_ITEMS_AHEAD`` items short of k, so that it
    cannot read slot k while that is written."""
    if k < old_len and k < flying + MIN_ITEMS_AHEAD:
        return (f"the new route departs at item {k}, but the aircraft flies item {flying}: a "
                f"route can be replaced from {_words(MIN_ITEMS_AHEAD)} items ahead on")
    return None


def held_waypoint(route: Sequence[MissionItem], ring: Ring, hi: int,
                  hold: MissionItem) -> int | None:
    """The route waypoint k a window's hold circles (the latest at or before ``hi`` at the
    hold's position, among the items on board), None if none: a resume continues at k + 1."""
    return next((j for j in range(hi, max(0, hi + 1 - ring.slots), -1)
                 if route[j].command == MAV_CMD_NAV_WAYPOINT
                 and (route[j].lat_e7, route[j].lon_e7) == (hold.lat_e7, hold.lon_e7)), None)


def _words(n: int) -> str:
    return {2: "two", 3: "three"}.get(n, str(n))
