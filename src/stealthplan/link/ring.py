"""The ring a rolling upload keeps on the vehicle (issue 25, ``docs/rolling.md``): its slot
layout, the items in it, the hold that ends each window, the order ArduPilot's in-place
writes go in, and the recognition of a ring already on board. Pure: nothing here talks to
the link (the feed that does is ``link.rolling``).

The stored mission is a ring (``Ring``): slot 0 home, slots 1..R (R = capacity - 2) hold route
items in turn (route item j >= 1 in slot ``1 + (j - 1) % R``), and the last slot is a
DO_JUMP to slot 1, repeated forever (ArduPilot: -1) or more often than the route needs (PX4).
Right after the last route item on board comes the window's hold, a LOITER_UNLIM: if the next
window never comes, the aircraft circles there instead of running out of mission (ArduPlane
flies RTL at a mission end, straight across whatever coverage lies on the way home).

A new window writes only slots already flown and the hold's slot, in an order that never lets
the aircraft read an item that is not the route's (``docs/rolling.md`` has the proof and the
autopilot source lines it rests on):

- ArduPilot: MISSION_WRITE_PARTIAL_LIST, in place. First the items after the old hold and the
  new hold (all beyond the old hold: unreachable, ``beyond_old_hold``), read back; then the
  old hold's slot is overwritten with the next route item (``over_old_hold``), read back. Its
  active NAV command is a RAM copy, so a write never changes what is being flown.
- PX4: a complete upload of the whole ring (``ring_list``: a double buffer switched when the
  upload completes), every unflown slot unchanged and no item flagged current, so the current
  index (kept by ``MissionBase::updateMavlinkMission``) still names the same route item.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace

from ..mission import (
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
)
from .verify import item_difference

MAV_CMD_DO_JUMP = 177
#: fewest items a ring needs: home, two route slots, the hold, the jump
MIN_CAPACITY = 5


@dataclass(frozen=True)
class Hold:
    """Where a window ends: a LOITER_UNLIM circle (deg, m in the route's frame, radius m);
    ``checked`` whether its circle was checked against terrain and radars."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    radius_m: float
    checked: bool
    note: str = ""

    def describe(self) -> str:
        how = "checked clear of terrain and radar coverage" if self.checked else "unchecked"
        return (f"a {self.radius_m:.0f} m loiter at {self.lat_deg:.6f}, {self.lon_deg:.6f}, "
                f"{self.alt_m:.0f} m ({how}{'; ' + self.note if self.note else ''})")


#: (route, index of the last route item on board) -> the hold after it
HoldChooser = Callable[[Sequence[MissionItem], int], Hold]


def has_position(item: MissionItem) -> bool:
    """Whether ``item`` has a position (lat = lon = 0: none, as on a DO_ command)."""
    return not (item.lat_e7 == 0 and item.lon_e7 == 0)


def waypoint_hold(radius_m: float) -> HoldChooser:
    """Hold at the last route item with a position (home for a route ending in RTL): the
    circle is unchecked (the mission file alone says nothing of terrain or radars)."""

    def choose(route: Sequence[MissionItem], last: int) -> Hold:
        if route[last].command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            home = route[0]
            return Hold(home.lat_deg, home.lon_deg, route_alt(route, last), radius_m, False,
                        "home, after the route's RTL")
        k = last
        while k > 0 and not has_position(route[k]):
            k -= 1
        it = route[k]
        return Hold(it.lat_deg, it.lon_deg, route_alt(route, k), radius_m, False,
                    f"at route item {k}")

    return choose


def route_alt(route: Sequence[MissionItem], k: int) -> float:
    """The altitude of the last positioned item at or before ``k`` (m, its frame)."""
    while k > 0 and not has_position(route[k]):
        k -= 1
    return float(route[k].alt_m)


def route_frame(route: Sequence[MissionItem]) -> int:
    """The frame of the route's first positioned item after home (the holds' frame)."""
    for it in route[1:]:
        if has_position(it):
            return it.frame
    return route[0].frame


@dataclass(frozen=True)
class Ring:
    """The slot layout of a ``capacity``-item vehicle (``capacity`` >= MIN_CAPACITY)."""

    capacity: int

    @property
    def slots(self) -> int:
        """R: the route slots (the hold takes one of them)."""
        return self.capacity - 2

    @property
    def jump_slot(self) -> int:
        return self.capacity - 1

    def slot(self, j: int) -> int:
        """Slot of route index ``j`` >= 1."""
        return 1 + (j - 1) % self.slots

    def on_board(self, hi: int) -> range:
        """Route indices held while ``hi`` is the last on board (the hold follows it)."""
        return range(max(1, hi + 2 - self.slots), hi + 2)

    def index_of(self, slot: int, hi: int) -> int | None:
        """The route index (``hi`` + 1: the hold) the vehicle flies at ``slot``."""
        if not 1 <= slot <= self.slots:
            return None
        j = hi + 1 - (hi + 1 - slot) % self.slots
        return j if j in self.on_board(hi) else None


#: a PX4 ring may be this much of the vehicle's store, at least (``ring_capacity``)
PX4_RING_FLOOR = 0.8
#: a route end in this slot or earlier is read back soon enough: the ring stays as large
PX4_SHORT_PREFIX = 16


def ring_capacity(capacity: int, route_items: int, autopilot: str) -> int:
    """The ring's size on a ``capacity``-item vehicle, for a route of ``route_items``.

    ArduPilot: all of it. PX4: the largest size from ``PX4_RING_FLOOR`` of it up that puts
    the route's last item within the first ``PX4_SHORT_PREFIX`` slots, or if none does,
    the one that puts it in the earliest slot (ties: the largest). The window that
    carries the route's last item is read back up to it and the hold after it, and PX4
    answers requests only in order (``mavlink_mission.cpp`` ``handle_mission_request_both``:
    the next item or the last again, any other aborts): a read-back of the ring's prefix,
    as long as the slot is far. On 500 items a 1200-item route's end fell in slot 203 of
    498 (that window: 11 s at 20 % loss); a ring of 401 puts it in slot 2."""
    if autopilot != "px4":
        return capacity
    lo = max(MIN_CAPACITY, min(capacity, math.ceil(PX4_RING_FLOOR * capacity)))
    last = route_items - 1
    sizes = range(capacity, lo - 1, -1)
    short = [c for c in sizes if Ring(c).slot(last) <= PX4_SHORT_PREFIX]
    return short[0] if short else min(sizes, key=lambda c: (Ring(c).slot(last), -c))


def hold_item(hold: Hold, frame: int) -> MissionItem:
    """The LOITER_UNLIM of ``hold`` (param3 the radius, counter-clockwise: negative)."""
    return MissionItem(seq=0, command=MAV_CMD_NAV_LOITER_UNLIM, frame=frame,
                       param3=-abs(hold.radius_m), lat_e7=int(round(hold.lat_deg * 1e7)),
                       lon_e7=int(round(hold.lon_deg * 1e7)), alt_m=hold.alt_m)


def jump_item(repeat: int) -> MissionItem:
    """DO_JUMP to slot 1, ``repeat`` times (-1 forever)."""
    return MissionItem(seq=0, command=MAV_CMD_DO_JUMP, frame=MAV_FRAME_MISSION, param1=1.0,
                       param2=float(repeat))


def clean_item(item: MissionItem) -> MissionItem:
    """``item`` as the ring stores it: not current, in the mission list."""
    return replace(item, current=0, mission_type=MAV_MISSION_TYPE_MISSION)


def jump_repeat(ring: Ring, items: int, autopilot: str) -> int:
    """The DO_JUMP's repeat count for a route of ``items``: -1 (forever) on ArduPilot, on PX4
    more often than the route needs."""
    if autopilot == "px4":
        return math.ceil(items / ring.slots) + 1
    return -1


def ring_list(route: Sequence[MissionItem], ring: Ring, hi: int, hold: MissionItem,
              repeat: int) -> list[MissionItem]:
    """The whole stored list while route items up to ``hi`` are on board (then ``hold``)."""
    out: list[MissionItem] = [clean_item(route[0])] * ring.capacity
    for j in ring.on_board(hi):
        out[ring.slot(j)] = hold if j == hi + 1 else clean_item(route[j])
    for q in range(1, ring.slots + 1):  # slots not yet reached by the first window
        if out[q] is out[0] and q != 0:
            out[q] = hold
    out[ring.jump_slot] = jump_item(repeat)
    return [replace(it, seq=i) for i, it in enumerate(out)]


def recognise(stored: Sequence[MissionItem], route: Sequence[MissionItem]) -> int | None:
    """``hi`` (the last route index on board) if ``stored`` is a ring of ``route``, else
    None: home first, DO_JUMP to 1 last, a LOITER_UNLIM hold, and before it (going back
    around the ring) the route's items in order. The oldest of those may already hold the
    next window's items and its hold: a ground station killed between the two writes of an
    ArduPilot window leaves that, and the aircraft can reach only the old hold."""
    c = len(stored)
    if c < MIN_CAPACITY or c >= len(route) + 2:
        return None
    ring = Ring(c)
    last = stored[-1]
    if last.command != MAV_CMD_DO_JUMP or int(last.param1) != 1:
        return None
    home = replace(stored[0], lat_e7=route[0].lat_e7, lon_e7=route[0].lon_e7,
                   alt_m=route[0].alt_m)  # home's position is the vehicle's to set
    if item_difference(clean_item(route[0]), home) is not None:
        return None
    holds = [q for q in range(1, ring.slots + 1)
             if stored[q].command == MAV_CMD_NAV_LOITER_UNLIM]

    def same(j: int, q: int) -> bool:
        return 0 <= j < len(route) and item_difference(clean_item(route[j]), stored[q]) is None

    for h in holds:
        before = ring.slots if h == 1 else h - 1
        for hi in range(before, len(route), ring.slots):
            held = [j for j in ring.on_board(hi) if j <= hi]
            # an ArduPilot window cut short after (part of) its first write: its items
            # (route[j + R]) and its new hold over the oldest slots, which were flown and
            # lie behind the old hold, unreachable (``beyond_old_hold``)
            m = 0
            while m < len(held) and (same(held[m] + ring.slots, ring.slot(held[m])) or stored[
                    ring.slot(held[m])].command == MAV_CMD_NAV_LOITER_UNLIM):
                m += 1
            if m < len(held) and all(same(j, ring.slot(j)) for j in held[m:]):
                return hi
    return None


def beyond_old_hold(route: Sequence[MissionItem], ring: Ring, old: int, new_hi: int,
                    hold: MissionItem) -> dict[int, MissionItem]:
    """ArduPilot's first write of a window, by slot: the route items after the old hold (at
    ``old`` + 1) up to ``new_hi``, and the new hold; all unreachable while written."""
    slots = {ring.slot(j): replace(route[j], seq=ring.slot(j))
             for j in range(old + 2, new_hi + 1)}
    slots[ring.slot(new_hi + 1)] = replace(hold, seq=ring.slot(new_hi + 1))
    return slots


def over_old_hold(route: Sequence[MissionItem], ring: Ring, old: int) -> dict[int, MissionItem]:
    """ArduPilot's second write of a window: the old hold's slot becomes the next route item
    (written only once the aircraft is known not to fly it)."""
    q = ring.slot(old + 1)
    return {q: replace(route[old + 1], seq=q)}


def seq_runs(seqs: Iterable[int]) -> list[tuple[int, int]]:
    """Contiguous runs (start, length) of the distinct ``seqs``, in order."""
    out: list[tuple[int, int]] = []
    for q in sorted(set(seqs)):
        if out and q == out[-1][0] + out[-1][1]:
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((q, 1))
    return out


def slot_runs(slots: dict[int, MissionItem]) -> Iterator[tuple[int, list[MissionItem]]]:
    """Contiguous runs (start, items) of ``slots``, in slot order."""
    for start, n in seq_runs(slots):
        yield start, [slots[q] for q in range(start, start + n)]


def dist_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Equirectangular distance (m): legs of a route are short."""
    k = math.pi / 180.0 * 6371000.0
    dx = (lon2 - lon1) * k * math.cos(math.radians(0.5 * (lat1 + lat2)))
    return math.hypot(dx, (lat2 - lat1) * k)


def cumulative_m(route: Sequence[MissionItem]) -> list[float]:
    """Distance (m) along the route's positioned items up to each item."""
    out = [0.0]
    prev = route[0]
    for it in route[1:]:
        if has_position(it):
            out.append(out[-1] + dist_m(prev.lat_deg, prev.lon_deg, it.lat_deg, it.lon_deg))
            prev = it
        else:
            out.append(out[-1])
    return out


#: an ArduPilot window is sized to be verified within this time (s) on the link at hand
WINDOW_TARGET_S = 4.0
#: and adds at least this many route items
MIN_BATCH = 8


def window_items(slots: int, item_s: Sequence[float]) -> int:
    """Route items per ArduPilot window: R/4 of ``slots``, or as many as the slowest of the
    recent per-slot verify times ``item_s`` (s) verifies in WINDOW_TARGET_S (a window writes
    its items and the hold's slot), but at least MIN_BATCH (at most R/4)."""
    full = max(1, slots // 4)
    if not item_s:
        return full
    fit = int(WINDOW_TARGET_S / max(max(item_s), 1e-6)) - 1
    return max(min(full, MIN_BATCH), min(full, fit))
