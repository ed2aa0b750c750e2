"""Re-plan on a rolling route (issue 25 item 5, ``guard --rolling``): a pop-up radar while a
rolling feed (``link.rolling``) keeps the vehicle's store ahead of the aircraft.

The route is longer than the vehicle stores, so the re-plan cannot be one upload of a spliced
mission as in ``replan.inflight``. It is a new route handed to the feed
(``RollingUpload.replace_ahead``): the same items as the route flown up to a departure index
k, new ones from k. The feed writes it in its proven order (ArduPilot: slot k becomes the hold
first; PX4: the new ring uploaded whole), so the aircraft never flies a mixed list.

Where it departs: route item k - 1, a waypoint of the route flown, with the course of the leg
into it. k is the first index far enough ahead that the aircraft will still be short of it
when the plan is made and the feed has written it: the distance the aircraft flies in
``PLAN_SAFETY`` times the plan time expected, plus the feed's longest window write so far, plus
``SLACK_S`` (all in our seconds, converted with the vehicle's measured clock rate). k is never
closer than ``MIN_AHEAD`` items. The plan is local where it can be (``Planner.replan`` with
the route ahead): it rejoins the route at the first waypoint clear of the new coverage, and
the rest of the route, beyond what the vehicle stores, is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..errors import NoPathError
from ..link.rolling import RollingUpload
from ..mission import MAV_CMD_NAV_WAYPOINT, MissionItem
from ..radar import Radar
from .prediction import positions
from .session import Departure, Planner, Replanned

#: the plan time expected, in the session's longest so far
PLAN_SAFETY = 2.0
#: our seconds added to the time the aircraft must still be short of the departure
SLACK_S = 2.0
#: route waypoints tried as the departure, one after the other, when no route leaves one
DEPARTURES = 6
#: the departure is at least this many route items ahead of the item flown (the feed takes a
#: new route from two items ahead on)
MIN_AHEAD = 3


@dataclass(frozen=True)
class RollingReplan:
    """A new route taken by the feed: it equals the old one up to ``first_new`` - 1; the
    re-plan (its ``plan`` holds the detour's own mission), where it rejoins the old route
    (an old route index, or None: it goes to the goal), the plan time (s), the aircraft's
    distance to the departure when it was chosen (m) and the route index it flew then."""

    first_new: int
    route: tuple[MissionItem, ...]
    replanned: Replanned
    rejoins_item: int | None
    plan_s: float
    ahead_m: float
    flying: int
    #: the time (our s) the aircraft was to stay short of the departure, and its speed (m/s)
    predicted_s: float = 0.0
    speed_mps: float = 0.0


def _along(planner: Planner, route: Sequence[MissionItem]
           ) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """Each positioned route item's local xy, and the distance (m) along the route to every
    item (an item without a position: the distance to the last one before it)."""
    xy = dict(positions(planner, route))
    cum = np.zeros(len(route))
    prev: np.ndarray | None = None
    walked = 0.0
    for j in range(len(route)):
        p = xy.get(j)
        if p is not None:
            if prev is not None:
                walked += float(np.hypot(*(p - prev)))
            prev = p
        cum[j] = walked
    return xy, cum


def departure_index(route: Sequence[MissionItem], xy: dict[int, np.ndarray], cum: np.ndarray,
                    *, flying: int, along_m: float, need_m: float) -> int | None:
    """The first k >= ``flying`` + MIN_AHEAD whose item k - 1 is a positioned waypoint at
    least ``need_m`` along the route beyond the aircraft (``along_m``), with a positioned item
    before it (the course in); None if the route ends first."""
    for k in range(max(flying + MIN_AHEAD, 2), len(route)):
        j = k - 1
        if route[j].command != MAV_CMD_NAV_WAYPOINT or j not in xy:
            continue
        if cum[j] - along_m < need_m or not any(i in xy for i in range(1, j)):
            continue
        return k
    return None


def replan_rolling(feed: RollingUpload, planner: Planner, radars: Sequence[Radar], *,
                   plan_s: float, say: Callable[[str], None] = lambda _: None,
                   timeout_s: float = 60.0) -> RollingReplan:
    """Plan around ``radars`` from a departure ahead of the aircraft on the route ``feed``
    flies and hand the new route to the feed. ``plan_s`` is the plan time expected (s).
    Raises NoPathError (no route from the departure, or the route ends before one) and
    RollingError (the feed did not take it: the aircraft came too close, or the feed ended);
    either way the feed goes on with the route it had."""
    route = list(feed.route)
    flying = feed.c
    tr = feed.tracker
    xy, cum = _along(planner, route)
    frame = planner.world.terrain.frame
    speed = max(tr.speed_mps, float(planner.scenario.flight.speed_mps))
    along = float(cum[min(flying, len(route) - 1)])
    if tr.lat_deg is not None and tr.lon_deg is not None and flying in xy:
        here = np.array(frame.point_from_wgs84(tr.lat_deg, tr.lon_deg), dtype=np.float64)
        along -= float(np.hypot(*(xy[flying] - here)))
    write_s = max(feed.verify_s, default=1.0)
    rate = tr.clock_rate()
    predicted_s = PLAN_SAFETY * plan_s + write_s + SLACK_S
    need = speed * rate * predicted_s
    t0 = time.perf_counter()
    errors: list[str] = []
    k_from = flying
    rp: Replanned | None = None
    for _ in range(DEPARTURES):
        k = departure_index(route, xy, cum, flying=k_from, along_m=along, need_m=need)
        if k is None:
            break
        k_from = k - MIN_AHEAD + 1  # the next candidate: the waypoint after this one
        p = xy[k - 1]
        before = xy[max(i for i in xy if i < k - 1)]
        course = math.atan2(float(p[1] - before[1]), float(p[0] - before[0]))
        dep = Departure(x_m=float(p[0]), y_m=float(p[1]), course_rad=course, speed_mps=speed)
        say(f"planning from route item {k - 1}, {cum[k - 1] - along:.0f} m ahead of the "
            f"aircraft (item {flying})")
        try:
            rp = planner.replan(dep, radars=radars,
                                route_ahead=[(s, q) for s, q in sorted(xy.items()) if s >= k])
            break
        except NoPathError as exc:
            errors.append(f"from route item {k - 1}: {exc}")
    if rp is None or k is None:
        why = "; ".join(errors[-2:]) or f"the route ends within {need:.0f} m"
        raise NoPathError(f"no stealthy route from the route waypoints ahead of the aircraft "
                          f"(route item {flying}): {why}")
    took = time.perf_counter() - t0
    tail = route[rp.rejoin_seq:] if rp.rejoin_seq is not None else []
    new = [*route[:k], *rp.route_items, *tail]
    new = [replace(it, seq=i, current=0) for i, it in enumerate(new)]
    first = feed.replace_ahead(new, timeout_s=timeout_s)
    return RollingReplan(first_new=first, route=tuple(new), replanned=rp,
                         rejoins_item=rp.rejoin_seq, plan_s=took,
                         ahead_m=float(cum[k - 1] - along), flying=flying,
                         predicted_s=predicted_s, speed_mps=speed)


__all__ = ["MIN_AHEAD", "PLAN_SAFETY", "SLACK_S", "RollingReplan", "departure_index",
           "replan_rolling"]
