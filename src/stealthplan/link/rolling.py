"""Rolling upload (issue 25, SPEC section 4 ``upload --rolling``): a route longer than the
vehicle stores is fed to it window by window, the stored mission kept ahead of the aircraft
until the route's last item is on board and verified.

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
  new hold (all beyond the old hold: unreachable), read back; then the old hold's slot is
  overwritten with the next route item, read back. Its active NAV command is a RAM copy, so a
  write never changes what is being flown.
- PX4: a complete upload of the whole ring (a double buffer switched when the upload
  completes), every unflown slot unchanged and no item flagged current, so the current index
  (kept by ``MissionBase::updateMavlinkMission``) still names the same route item; read back.

A restarted ground station reads the stored mission, recognises the ring of this route and
its window (``recognise``) and continues; any other mission on board is refused unless
``replace``.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from ..errors import LinkError
from ..mavlink import mavlink
from ..mavlink.wire import item_args, item_from_msg
from ..mission import (
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
)
from .commands import set_current
from .connection import Link
from .download import download
from .transfer import DEFAULT_ITEM_TIMEOUT_S, DEFAULT_TIMEOUT_S, Budget, Outcome, Step, run
from .upload import Upload, upload
from .verify import item_difference, read_back

MAV_CMD_DO_JUMP = 177
#: ArduPilot's STATUSTEXT with a NO_SPACE answer (MissionItemProtocol::handle_mission_count)
_ONLY_N = re.compile(r"Only (\d+) items are supported")
#: fewest items a ring needs: home, two route slots, the hold, the jump
MIN_CAPACITY = 5


class RollingError(LinkError):
    """A rolling upload that cannot go on (exit 4); the message says where the vehicle holds."""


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


def _has_position(item: MissionItem) -> bool:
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
        while k > 0 and not _has_position(route[k]):
            k -= 1
        it = route[k]
        return Hold(it.lat_deg, it.lon_deg, route_alt(route, k), radius_m, False,
                    f"at route item {k}")

    return choose


def route_alt(route: Sequence[MissionItem], k: int) -> float:
    """The altitude of the last positioned item at or before ``k`` (m, its frame)."""
    while k > 0 and not _has_position(route[k]):
        k -= 1
    return float(route[k].alt_m)


def _route_frame(route: Sequence[MissionItem]) -> int:
    for it in route[1:]:
        if _has_position(it):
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


def hold_item(hold: Hold, frame: int) -> MissionItem:
    """The LOITER_UNLIM of ``hold`` (param3 the radius, counter-clockwise: negative)."""
    return MissionItem(seq=0, command=MAV_CMD_NAV_LOITER_UNLIM, frame=frame,
                       param3=-abs(hold.radius_m), lat_e7=int(round(hold.lat_deg * 1e7)),
                       lon_e7=int(round(hold.lon_deg * 1e7)), alt_m=hold.alt_m)


def jump_item(repeat: int) -> MissionItem:
    """DO_JUMP to slot 1, ``repeat`` times (-1 forever)."""
    return MissionItem(seq=0, command=MAV_CMD_DO_JUMP, frame=MAV_FRAME_MISSION, param1=1.0,
                       param2=float(repeat))


def _clean(item: MissionItem) -> MissionItem:
    return replace(item, current=0, mission_type=MAV_MISSION_TYPE_MISSION)


def ring_list(route: Sequence[MissionItem], ring: Ring, hi: int, hold: MissionItem,
              repeat: int) -> list[MissionItem]:
    """The whole stored list while route items up to ``hi`` are on board (then ``hold``)."""
    out: list[MissionItem] = [_clean(route[0])] * ring.capacity
    for j in ring.on_board(hi):
        out[ring.slot(j)] = hold if j == hi + 1 else _clean(route[j])
    for q in range(1, ring.slots + 1):  # slots not yet reached by the first window
        if out[q] is out[0] and q != 0:
            out[q] = hold
    out[ring.jump_slot] = jump_item(repeat)
    return [replace(it, seq=i) for i, it in enumerate(out)]


def recognise(stored: Sequence[MissionItem], route: Sequence[MissionItem]) -> int | None:
    """``hi`` (the last route index on board) if ``stored`` is a ring of ``route``, else
    None: home first, DO_JUMP to 1 last, one LOITER_UNLIM hold, and before it (going back
    around the ring) the route's items in order."""
    c = len(stored)
    if c < MIN_CAPACITY or c >= len(route) + 2:
        return None
    ring = Ring(c)
    last = stored[-1]
    if last.command != MAV_CMD_DO_JUMP or int(last.param1) != 1:
        return None
    if item_difference(_clean(route[0]), replace(stored[0], lat_e7=route[0].lat_e7,
                                                 lon_e7=route[0].lon_e7,
                                                 alt_m=route[0].alt_m)) is not None:
        return None
    holds = [q for q in range(1, ring.slots + 1)
             if stored[q].command == MAV_CMD_NAV_LOITER_UNLIM]
    for h in holds:
        before = ring.slots if h == 1 else h - 1
        for hi in range(before, len(route), ring.slots):
            if all(item_difference(_clean(route[j]), stored[ring.slot(j)]) is None
                   for j in ring.on_board(hi) if j <= hi):
                return hi
    return None


# --------------------------------------------------------------------------- the link side


class _PartialWrite(Upload):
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


def _runs(slots: dict[int, MissionItem]) -> Iterator[tuple[int, list[MissionItem]]]:
    """Contiguous runs (start, items) of ``slots``, in slot order."""
    run_start: int | None = None
    items: list[MissionItem] = []
    for q in sorted(slots):
        if run_start is not None and q == run_start + len(items):
            items.append(slots[q])
            continue
        if run_start is not None:
            yield run_start, items
        run_start, items = q, [slots[q]]
    if run_start is not None:
        yield run_start, items


@dataclass
class _Tracker:
    """What the vehicle says while the feed runs (fed by every message received)."""

    current_slot: int | None = None
    current_at: float = 0.0
    previous_current_at: float = 0.0
    reports: int = 0
    heard_at: float = field(default_factory=time.monotonic)
    mode: str = ""
    armed: bool = False
    heartbeat_at: float = 0.0
    statustexts: list[str] = field(default_factory=list)
    lat_deg: float | None = None
    lon_deg: float | None = None
    speed_mps: float = 0.0
    clock: list[tuple[float, int]] = field(default_factory=list)
    bytes_in: dict[str, int] = field(default_factory=dict)

    def update(self, msg: Any) -> None:
        now = time.monotonic()
        t = msg.get_type()
        self.heard_at = now
        try:
            n = len(msg.get_msgbuf())
        except (AttributeError, TypeError):
            n = 0
        self.bytes_in[t] = self.bytes_in.get(t, 0) + n
        if t == "MISSION_CURRENT":
            self.current_slot = int(msg.seq)
            self.previous_current_at, self.current_at = self.current_at, now
            self.reports += 1
        elif t == "STATUSTEXT":
            self.statustexts.append(str(msg.text))
        elif t == "HEARTBEAT" and int(msg.type) != mavlink.MAV_TYPE_GCS:
            from ..mavlink import mavutil

            self.mode = str(mavutil.mode_string_v10(msg))
            self.armed = bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_at = now
        elif t == "GLOBAL_POSITION_INT":
            self.lat_deg, self.lon_deg = msg.lat / 1e7, msg.lon / 1e7
            self.speed_mps = math.hypot(msg.vx, msg.vy) / 100.0
            boot_ms = int(msg.time_boot_ms)
            if self.clock and boot_ms < self.clock[-1][1]:
                self.clock = []  # a reboot
            self.clock = [*self.clock[-19:], (now, boot_ms)]

    def clock_rate(self) -> float:
        """Vehicle seconds per our second (1 until two positions tell)."""
        if len(self.clock) < 2:
            return 1.0
        (t0, b0), (t1, b1) = self.clock[0], self.clock[-1]
        if t1 - t0 < 0.05 or b1 <= b0:
            return 1.0
        return (b1 - b0) / 1000.0 / (t1 - t0)


@dataclass(frozen=True)
class RollingReport:
    """What a rolling upload did: the route's items, the vehicle's capacity and kind, how it
    started (fresh, resumed, or the route fitted), windows written and their verify times
    (s), the closest the aircraft came to the end of what it stored (s of its flight), bytes
    of mission messages both ways and the route items' own MISSION_ITEM_INT bytes."""

    items: int
    capacity: int
    autopilot: str
    start: str
    windows: int
    verify_s: tuple[float, ...]
    min_lead_s: float | None
    mission_bytes: int
    item_bytes: int
    holds: tuple[Hold, ...]
    duration_s: float


_MISSION_TYPES = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT",
                  "MISSION_REQUEST", "MISSION_ACK", "MISSION_WRITE_PARTIAL_LIST",
                  "MISSION_REQUEST_LIST"}


class RollingUpload:
    """One rolling feed over ``link`` (see the module docstring); ``run()`` returns its
    report once the route's last item is on board and verified."""

    def __init__(self, link: Link, route: Sequence[MissionItem], *,
                 max_items: int | None = None, hold_for: HoldChooser | None = None,
                 replace_other: bool = False, batch: int | None = None,
                 silence_s: float = 15.0, attempts: int = 4,
                 log: Callable[[str], None] | None = None) -> None:
        if len(route) < 2:
            raise ValueError("a rolling upload needs a route of at least 2 items")
        self.link = link
        self.route = [_clean(replace(it, seq=i)) for i, it in enumerate(route)]
        self.max_items = max_items
        self.hold_for = hold_for or waypoint_hold(60.0)
        self.replace_other = replace_other
        self.batch = batch
        self.silence_s = silence_s
        self.attempts = attempts
        self.log = log or (lambda _: None)
        self.frame = _route_frame(self.route)
        hb = link.vehicle_heartbeat
        self.autopilot = ("px4" if hb is not None and int(hb.autopilot)
                          == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot")
        self.tracker = _Tracker()
        self.bytes_out: dict[str, int] = {}
        self.c = 1  # the route index being flown (never decreases)
        self.c_at = time.monotonic()
        self.hi = 0
        self.ring: Ring | None = None
        self.holds: list[Hold] = []
        self.verify_s: list[float] = []
        self.windows = 0
        self.min_lead_s: float | None = None
        self._cum_m = _cumulative_m(self.route)
        gaps = [b - a for a, b in zip(self._cum_m, self._cum_m[1:], strict=False) if b > a]
        self._min_leg_m = max(min(gaps, default=1.0), 1.0)
        self._max_speed_mps = 1.0
        self._seen_reports = 0
        self._rejected: list[int] = []

    # ---------------------------------------------------------------- message tap

    def _tap(self) -> Callable[[], None]:
        link = self.link
        recv, send_raw = link.recv, link.send_raw

        def tapped_recv(timeout_s: float) -> Any:
            msg = recv(timeout_s)
            if msg is not None:
                self.tracker.update(msg)
                if msg.get_type() == "MISSION_CURRENT":
                    self._refresh()  # each report in turn, during transfers too
            return msg

        def tapped_send(msg: Any) -> None:
            t = msg.get_type()
            self.bytes_out[t] = self.bytes_out.get(t, 0) + len(msg.get_msgbuf())
            send_raw(msg)

        setattr(link, "recv", tapped_recv)  # noqa: B010 (an instance hook, undone below)
        setattr(link, "send_raw", tapped_send)  # noqa: B010

        def undo() -> None:
            setattr(link, "recv", recv)  # noqa: B010
            setattr(link, "send_raw", send_raw)  # noqa: B010

        return undo

    def _pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.link.recv(left)

    # ---------------------------------------------------------------- capacity

    def _probe(self, count: int) -> tuple[str, int | None]:
        """MISSION_COUNT ``count``: ("fits", None) if the vehicle asked for an item (the
        transfer is then cancelled), ("no_space", N or None) on NO_SPACE, with ArduPilot's
        "Only N items are supported"."""
        link = self.link
        for _ in range(10):
            seen = len(self.tracker.statustexts)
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
                for text in self.tracker.statustexts[seen:]:
                    m = _ONLY_N.search(text)
                    if m:
                        return "no_space", int(m.group(1))
            if refused and self.autopilot == "px4":
                return "no_space", None  # PX4 says no more (mavlink_mission.cpp)
        raise RollingError(f"no answer to MISSION_COUNT {count} while learning the vehicle's "
                           "capacity", result="timeout", stage="count")

    def _capacity(self) -> int | None:
        """The vehicle's capacity (None: the whole route fits)."""
        n = len(self.route)
        if self.max_items is not None:
            return None if self.max_items >= n else self.max_items
        verdict, cap = self._probe(n)
        if verdict == "fits":
            return None
        if cap is not None:
            return cap
        if self.autopilot != "px4":
            raise RollingError("the vehicle refused the route (MAV_MISSION_NO_SPACE) without "
                               "saying its capacity; give --max-items N", result="NO_SPACE",
                               stage="count")
        lo, hi = 1, n  # PX4: a count it accepts only starts a transfer to the inactive buffer
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._probe(mid)[0] == "fits":
                lo = mid
            else:
                hi = mid
        return lo

    # ---------------------------------------------------------------- windows

    def _hold(self, hi: int) -> Hold:
        return self.hold_for(self.route, hi)

    def _repeat(self, ring: Ring) -> int:
        if self.autopilot == "px4":
            return math.ceil(len(self.route) / ring.slots) + 1
        return -1

    def _write_slots(self, slots: dict[int, MissionItem]) -> None:
        for start, items in _runs(slots):
            budget = Budget(20.0 + 0.5 * len(items))
            run(_PartialWrite(self.link, start, items, count_timeout_s=DEFAULT_TIMEOUT_S,
                              item_timeout_s=DEFAULT_ITEM_TIMEOUT_S, retries=10,
                              progress=None, budget=budget), budget)

    def _read_slots(self, seqs: Sequence[int], timeout_s: float = 30.0
                    ) -> dict[int, MissionItem]:
        """The stored items at ``seqs`` (MISSION_REQUEST_INT each, resent until answered)."""
        link = self.link
        missing = set(seqs)
        got: dict[int, MissionItem] = {}
        deadline = time.monotonic() + timeout_s
        while missing:
            if time.monotonic() > deadline:
                raise RollingError(f"read-back of slots {sorted(missing)[:5]}... timed out",
                                   result="timeout", stage="verify")
            batch = sorted(missing)[:8]
            for seq in batch:
                link.send("mission_request_int", seq, MAV_MISSION_TYPE_MISSION)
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
        return got

    def _write_verified(self, slots: dict[int, MissionItem]) -> None:
        """Write ``slots`` in place and read them back until they hold exactly that."""
        t0 = time.monotonic()
        todo = dict(slots)
        error: LinkError | None = None
        for _ in range(self.attempts):
            try:
                self._write_slots(todo)
            except LinkError as exc:
                error = exc  # the read-back says what was written
            try:
                got = self._read_slots(sorted(todo))
            except LinkError as exc:
                error = exc
                continue
            todo = {q: it for q, it in todo.items() if item_difference(it, got[q]) is not None}
            if not todo:
                self.verify_s.append(time.monotonic() - t0)
                return
        raise RollingError(f"writing slots {sorted(todo)[:5]} failed after {self.attempts} "
                           f"attempts ({error or 'read-back differs'})", result="write",
                           stage="window")

    def _upload_ring(self, items: list[MissionItem]) -> None:
        t0 = time.monotonic()
        error: LinkError | None = None
        for _ in range(self.attempts):
            try:
                upload(self.link, items, verify=True, check_home=False)
                self.verify_s.append(time.monotonic() - t0)
                return
            except LinkError as exc:
                error = exc
                check = read_back(self.link, items, check_home=False, attempts=2)
                if check.exact:
                    self.verify_s.append(time.monotonic() - t0)
                    return
        raise RollingError(f"uploading the window failed after {self.attempts} attempts "
                           f"({error})", result="write", stage="window")

    def _first_window(self, ring: Ring) -> None:
        hi = min(len(self.route) - 1, ring.slots - 1)
        hold = self._hold(hi)
        items = ring_list(self.route, ring, hi, hold_item(hold, self.frame), self._repeat(ring))
        self._upload_ring(items)
        self.hi = hi
        self.holds.append(hold)
        self.windows += 1
        self.log(f"window 1: route items 1..{hi} on board, then {hold.describe()}")

    def _next_window(self, ring: Ring, new_hi: int) -> None:
        old = self.hi
        hold = self._hold(new_hi)
        hitem = hold_item(hold, self.frame)
        if self.autopilot == "px4":
            self._refresh()
            if self.c > old:
                raise self._hold_reached(ring)
            self._upload_ring(ring_list(self.route, ring, new_hi, hitem, self._repeat(ring)))
        else:
            # 1. beyond the old hold (unreachable): the next items and the new hold
            beyond = {ring.slot(j): replace(self.route[j], seq=ring.slot(j))
                      for j in range(old + 2, new_hi + 1)}
            beyond[ring.slot(new_hi + 1)] = replace(hitem, seq=ring.slot(new_hi + 1))
            self._write_verified(beyond)
            # 2. the old hold's slot becomes the next route item, unless it is being flown
            self._refresh()
            if self.c > old:
                raise self._hold_reached(ring)
            q = ring.slot(old + 1)
            self._write_verified({q: replace(self.route[old + 1], seq=q)})
        self.hi = new_hi
        self.holds.append(hold)
        self.windows += 1
        self.log(f"window {self.windows}: route items up to {new_hi} on board "
                 f"(aircraft at {self.c}), then {hold.describe()}")

    # ---------------------------------------------------------------- where the aircraft is

    def _refresh(self) -> None:
        """Take the newest MISSION_CURRENT as the route index flown, if it is plausible: a
        slot maps to the one route index on board at it, and the aircraft cannot have
        gone further than its speed allows since the last accepted report (a duplicate or
        late report of a slot since rewritten would otherwise look like a jump ahead)."""
        ring, tr = self.ring, self.tracker
        if ring is None or tr.current_slot is None:
            return
        if tr.reports == self._seen_reports:
            self._lead()
            return
        self._seen_reports = tr.reports
        j = ring.index_of(tr.current_slot, self.hi)
        now = time.monotonic()
        if j is None or j <= self.c:
            self._lead()
            return
        self._max_speed_mps = max(self._max_speed_mps, tr.speed_mps)
        since = tr.current_at - max(tr.previous_current_at, self.c_at)
        elapsed_s = max(since, 0.0) * tr.clock_rate()
        reach = 5 + int(elapsed_s * 3.0 * self._max_speed_mps / self._min_leg_m)
        if j - self.c > reach:
            # a late or duplicated report of a slot rewritten since; taken only if the next
            # reports say the same (a real jump keeps being reported)
            self._rejected = [*self._rejected[-2:], j]
            if len(self._rejected) < 3 or self._rejected != sorted(self._rejected):
                return
        self._rejected = []
        self.c, self.c_at = j, now
        self._lead()

    def _lead(self) -> None:
        """The aircraft's flight time (s) to the end of what is stored (the hold)."""
        tr = self.tracker
        if tr.speed_mps < 1.0 or tr.lat_deg is None or tr.lon_deg is None \
                or not 1 <= self.c <= self.hi:
            return
        target = self.route[min(self.c, len(self.route) - 1)]
        to_target = _dist_m(tr.lat_deg, tr.lon_deg, target.lat_deg, target.lon_deg) \
            if _has_position(target) else 0.0
        ahead = self._cum_m[self.hi] - self._cum_m[min(self.c, self.hi)]
        lead = (to_target + ahead) / tr.speed_mps
        if self.hi < len(self.route) - 1:
            self.min_lead_s = lead if self.min_lead_s is None else min(self.min_lead_s, lead)

    def _hold_reached(self, ring: Ring) -> RollingError:
        hold = self.holds[-1] if self.holds else None
        where = hold.describe() if hold is not None else "its hold"
        return RollingError(
            f"the aircraft reached the end of what it stores (route item {self.hi}) before "
            f"the next window was on board: it holds in {where}", result="hold", stage="window")

    def _where(self) -> str:
        hold = self.holds[-1] if self.holds else None
        if hold is None:
            return "nothing of the route is on board"
        return (f"the vehicle holds route items up to {self.hi} (of {len(self.route) - 1}) "
                f"and then {hold.describe()}; it flies route item {self.c}")

    # ---------------------------------------------------------------- the feed

    def run(self) -> RollingReport:
        t0 = time.monotonic()
        undo = self._tap()
        try:
            start = self._start()
            ring = self.ring
            if ring is not None:
                self._feed(ring)
        except RollingError as exc:
            if exc.result in ("hold", "write", "silence"):
                raise RollingError(f"{exc}; {self._where()}", result=exc.result,
                                   stage=exc.stage) from exc
            raise
        except LinkError as exc:
            raise RollingError(f"{exc}; {self._where()}", result=exc.result,
                               stage=exc.stage) from exc
        finally:
            undo()
        return self._report(start, time.monotonic() - t0)

    def _start(self) -> str:
        stored = download(self.link)
        if len(stored) == len(self.route) and all(
                item_difference(a, b) is None
                for a, b in zip(self.route[1:], stored[1:], strict=True)):
            self.ring = None
            self.log("the whole route is already on board")
            return "on board"
        hi = recognise(stored, self.route)
        if hi is not None:
            self.ring = Ring(len(stored))
            self.hi = hi
            self.holds.append(self._hold(hi))
            self._pump(1.5)  # MISSION_CURRENT and positions
            if self.tracker.current_slot is not None:
                j = self.ring.index_of(self.tracker.current_slot, hi)
                if j is not None:
                    self.c, self.c_at = j, time.monotonic()
            self.log(f"resumed: the vehicle holds this route's ring of {len(stored)} items, "
                     f"route items up to {hi}, flying item {self.c}")
            if self.c > hi:
                raise self._hold_reached(self.ring)
            return "resumed"
        if len(stored) > 1 and not self.replace_other:
            raise RollingError(f"the vehicle holds another mission ({len(stored)} items) that is "
                               "not this route; --replace to overwrite it", result="other",
                               stage="start")
        cap = self._capacity()
        if cap is None:
            upload(self.link, self.route, verify=True, check_home=False)
            self.log(f"the route's {len(self.route)} items fit: uploaded whole and verified")
            return "fits"
        if cap < MIN_CAPACITY:
            raise RollingError(f"the vehicle stores {cap} items: a rolling upload needs at "
                               f"least {MIN_CAPACITY}", result="NO_SPACE", stage="count")
        self.ring = Ring(cap)
        self.log(f"the vehicle ({self.autopilot}) stores {cap} items; the route has "
                 f"{len(self.route)}: rolling windows of {self.ring.slots - 1} route items")
        self._first_window(self.ring)
        uploaded = time.monotonic()
        deadline = uploaded + 2.5
        while self.tracker.heartbeat_at < uploaded and time.monotonic() < deadline:
            self._pump(0.05)  # a heartbeat from after the upload says whether it flies
        fresh = self.tracker.heartbeat_at >= uploaded
        if fresh and not self.tracker.armed and self.tracker.current_slot not in (None, 0, 1):
            # a vehicle on the ground may keep a current index from an earlier mission
            # (ArduPilot resumes there with MIS_RESTART = 0): start the ring at its first item
            set_current(self.link, 1)
            self.c, self.c_at = 1, time.monotonic()
        return "fresh"

    def _feed(self, ring: Ring) -> None:
        last = len(self.route) - 1
        batch = self.batch or max(1, ring.slots // 4)
        while self.hi < last:
            self._pump(0.05)
            self._refresh()
            now = time.monotonic()
            if now - self.tracker.heard_at > self.silence_s:
                raise RollingError(f"nothing heard from the vehicle for {self.silence_s:g} s",
                                   result="silence", stage="window")
            if self.c > self.hi:
                raise self._hold_reached(ring)
            new_hi = min(last, self.c + ring.slots - 2)
            if new_hi - self.hi >= batch or (new_hi == last and new_hi > self.hi):
                self._next_window(ring, new_hi)

    def _report(self, start: str, duration_s: float) -> RollingReport:
        mission_bytes = sum(n for t, n in self.bytes_out.items() if t in _MISSION_TYPES)
        mission_bytes += sum(n for t, n in self.tracker.bytes_in.items() if t in _MISSION_TYPES)
        enc = self.link.conn.mav
        item_bytes = sum(len(enc.mission_item_int_encode(
            self.link.target_system, self.link.target_component,
            *item_args(it, i, MAV_MISSION_TYPE_MISSION)).pack(enc))
            for i, it in enumerate(self.route))
        return RollingReport(
            items=len(self.route), capacity=self.ring.capacity if self.ring else len(self.route),
            autopilot=self.autopilot, start=start, windows=self.windows,
            verify_s=tuple(self.verify_s), min_lead_s=self.min_lead_s,
            mission_bytes=mission_bytes, item_bytes=item_bytes, holds=tuple(self.holds),
            duration_s=duration_s)


def _dist_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Equirectangular distance (m): legs of a route are short."""
    k = math.pi / 180.0 * 6371000.0
    dx = (lon2 - lon1) * k * math.cos(math.radians(0.5 * (lat1 + lat2)))
    return math.hypot(dx, (lat2 - lat1) * k)


def _cumulative_m(route: Sequence[MissionItem]) -> list[float]:
    """Distance (m) along the route's positioned items up to each item."""
    out = [0.0]
    prev = route[0]
    for it in route[1:]:
        if _has_position(it):
            out.append(out[-1] + _dist_m(prev.lat_deg, prev.lon_deg, it.lat_deg, it.lon_deg))
            prev = it
        else:
            out.append(out[-1])
    return out


def rolling_upload(link: Link, route: Sequence[MissionItem], **kw: Any) -> RollingReport:
    """Feed ``route`` to the vehicle on ``link`` window by window (``RollingUpload``)."""
    return RollingUpload(link, route, **kw).run()
