"""Rolling upload (issue 25, SPEC section 4 ``upload --rolling``): a route longer than the
vehicle stores is fed to it window by window, the stored mission kept ahead of the aircraft
until the route's last item is on board and verified.

The stored mission is a ring (``link.ring``: the slot layout, the hold that ends each window,
the items and the order of the writes, all pure). This module is the feed, the part that
talks to the link: it learns the vehicle's capacity (``link.capacity``: MISSION_COUNT probes),
writes each window (ArduPilot: MISSION_WRITE_PARTIAL_LIST in place, in the order ``link.ring``
gives, through ``link.slots``; PX4: the whole ring uploaded), has every write verified
(``link.window_writes``: ArduPilot's read back; PX4's by the MISSION_ACK's ``opaque_id``
against the ring's CRC32, or its plan id where that ACK was lost, read back when it is
absent or differs), and follows the aircraft along the
ring (``link.watch``: MISSION_CURRENT, its position and speed) to write the next window
before it reaches the hold. ``docs/rolling.md`` has the proof that
the order is safe and the autopilot source lines it rests on.

A restarted ground station reads the stored mission, recognises the ring of this route and
its window (``recognise``) and continues; any other mission on board is refused unless
``replace``. The feed stops with exit 4, saying where the vehicle holds, when it can no longer
follow the aircraft (``RollingUpload._check_following``). A re-planned route ahead is taken in
flight by ``RollingUpload.replace_ahead`` (the hand-over between threads, and where a new
route departs, in ``link.route_change``).

Why one module past 500 lines: the feed is one object whose state (the ring, the route and
the index flown, the watch fed by the tapped receive path, the holds written) the window
writes, the following of the aircraft, the resume from a hold and the route change all read
and change; what is pure or stateless is in ``ring``, ``capacity``, ``slots``, ``watch`` and
``route_change``, and the verified writes, which only count what they did, in
``window_writes``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from ..errors import LinkError, RollingError
from ..mavlink import mavlink
from ..mavlink.wire import item_args
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .capacity import capacity
from .commands import set_current
from .connection import Link
from .download import download
from .mission_ftp import MissionFile
from .ring import (
    MAV_CMD_DO_JUMP,
    MIN_CAPACITY,
    Hold,
    HoldChooser,
    Ring,
    beyond_old_hold,
    clean_item,
    cumulative_m,
    dist_m,
    has_position,
    hold_item,
    jump_item,
    jump_repeat,
    over_old_hold,
    recognise,
    ring_capacity,
    ring_list,
    route_alt,
    route_frame,
    waypoint_hold,
    window_items,
)
from .route_change import RouteChanges, departure, held_waypoint, too_close
from .telemetry import MAV_CMD_REQUEST_MESSAGE, MSG_ID_MISSION_CURRENT
from .upload import upload
from .verify import item_difference
from .watch import Watch
from .window_writes import WindowWrites

#: the feed, and the ring's names as importers knew them here before ``link.ring``
__all__ = [
    "MAV_CMD_DO_JUMP",
    "MIN_CAPACITY",
    "Hold",
    "HoldChooser",
    "Ring",
    "RollingError",
    "RollingReport",
    "RollingUpload",
    "hold_item",
    "jump_item",
    "recognise",
    "ring_list",
    "rolling_upload",
    "route_alt",
    "waypoint_hold",
    "window_items",
]


@dataclass(frozen=True)
class RollingReport:
    """What a rolling upload did: the route's items, the vehicle's capacity (on a resumed
    feed the size of the ring it found, the vehicle is not asked again) and kind, how it
    started (fresh, resumed, or the route fitted), windows written, the verify time of each
    write (s) and the time each window after the first took, its writes and read-backs (s),
    the closest the aircraft came to the end of what it stored (s of its flight), bytes
    of mission messages both ways (and of those sent) and the route items' own
    MISSION_ITEM_INT bytes; of the whole-ring uploads (PX4), how many were verified by the
    MISSION_ACK's ``opaque_id`` and how many by a read-back, and how many ``opaque_id``s
    differed from the ring's CRC32 (each then read back)."""

    items: int
    capacity: int
    autopilot: str
    start: str
    windows: int
    verify_s: tuple[float, ...]
    window_s: tuple[float, ...]
    min_lead_s: float | None
    mission_bytes: int
    item_bytes: int
    holds: tuple[Hold, ...]
    duration_s: float
    mission_bytes_sent: int = 0
    crc_verified: int = 0
    read_back_verified: int = 0
    crc_mismatches: int = 0
    #: the route items each window put on board beyond the last (the first: up to R - 1;
    #: a new route's window, negative where it cut what was on board back to its departure)
    added: tuple[int, ...] = ()
    #: the ring's size (``ring.ring_capacity``: on PX4 it may be less than ``capacity``);
    #: 0 where the route fitted whole
    ring_items: int = 0
    #: ArduPilot: the windows went through its mission file over FTP (``link.mission_ftp``)
    #: to the end, rather than by the mission protocol
    mission_file: bool = False


#: the least flight time (s) the aircraft should keep to the end of what it stores
#: (issue 25's goal; ``RollingReport.min_lead_s`` measures it)
LEAD_GOAL_S = 120.0
#: a PX4 window waits past R/2 only while the lead exceeds LEAD_GOAL_S by this many times
#: the slowest recent ring upload ...
PX4_SPARE_FACTOR = 4.0
#: ... and by at least this (s, our clock): a loaded ground station stalls for seconds
PX4_MIN_SPARE_S = 10.0


#: the messages a window's transfer costs: the mission protocol's, MAVLink FTP's (the
#: mission file) and the AUTOPILOT_VERSION that says whether FTP is served
_MISSION_TYPES = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT",
                  "MISSION_REQUEST", "MISSION_ACK", "MISSION_WRITE_PARTIAL_LIST",
                  "MISSION_REQUEST_LIST", "FILE_TRANSFER_PROTOCOL", "AUTOPILOT_VERSION"}


class RollingUpload:
    """One rolling feed over ``link`` (see the module docstring); ``run()`` returns its
    report once the route's last item is on board and verified."""

    def __init__(self, link: Link, route: Sequence[MissionItem], *,
                 max_items: int | None = None, hold_for: HoldChooser | None = None,
                 replace_other: bool = False, batch: int | None = None,
                 silence_s: float = 15.0, attempts: int = 4, follow: bool = False,
                 log: Callable[[str], None] | None = None) -> None:
        if len(route) < 2:
            raise ValueError("a rolling upload needs a route of at least 2 items")
        self.link = link
        self.route = [clean_item(replace(it, seq=i)) for i, it in enumerate(route)]
        self.max_items = max_items
        self.hold_for = hold_for or waypoint_hold(60.0)
        self.replace_other = replace_other
        self.batch = batch
        self.silence_s = silence_s
        self.attempts = attempts
        #: keep following the aircraft after the last item is on board, until it flies the
        #: route's last item, so that a new route ahead can still be taken (``guard``)
        self.follow = follow
        self.log = log or (lambda _: None)
        self.frame = route_frame(self.route)
        hb = link.vehicle_heartbeat
        self.autopilot = ("px4" if hb is not None and int(hb.autopilot)
                          == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot")
        self.tracker = Watch()
        self.bytes_out: dict[str, int] = {}
        self.c = 1  # the route index being flown (never decreases)
        self.c_at = time.monotonic()
        self.hi = 0
        self.ring: Ring | None = None
        self.vehicle_items: int | None = None  # the vehicle's capacity, where learnt
        self.holds: list[Hold] = []
        self.window_s: list[float] = []
        self.windows = 0
        self.added: list[int] = []
        self.min_lead_s: float | None = None
        self._set_route(self.route)
        self._max_speed_mps = 1.0
        self._seen_reports = 0
        self.changes = RouteChanges()
        self.route_changes: list[int] = []  # the first route index each change replaced
        self._rejected: list[int] = []
        self._asked_current_at = 0.0
        self.writes = WindowWrites(link, self.tracker, self.autopilot, attempts, self.log,
                                   self._give_up_if_silent)

    @property
    def verify_s(self) -> list[float]:
        """Each verified write's time (s): the rings' uploads, ArduPilot's partial writes."""
        return self.writes.verify_s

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
            send_raw(msg)
            t = msg.get_type()  # its bytes exist once packed, i.e. sent (signature included)
            self.bytes_out[t] = self.bytes_out.get(t, 0) + len(msg.get_msgbuf())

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

    # ---------------------------------------------------------------- windows

    def _hold(self, hi: int) -> Hold:
        return self.hold_for(self.route, hi)

    def _repeat(self, ring: Ring) -> int:
        return jump_repeat(ring, len(self.route), self.autopilot)

    def _upload_ring(self, items: list[MissionItem], *, last: int | None = None) -> None:
        """The whole ring (PX4, and every autopilot's first), verified
        (``WindowWrites.upload_ring``); ``last``: the ring holds the route's last item at
        this slot, read back up to it and the hold after it."""
        self.writes.upload_ring(items, read_back_first=self._through_hold(last))

    def _last_slot(self, ring: Ring, hi: int) -> int | None:
        """The slot of the route's last item if ``hi`` is it, else None."""
        return ring.slot(hi) if hi == len(self.route) - 1 else None

    def _through_hold(self, slot: int | None) -> int | None:
        """Items to read back to see the route's last item (at ``slot``) and the hold after
        it (the next slot, or slot 1 after the ring's last route slot)."""
        if slot is None or self.ring is None:
            return None
        return slot + 2 if slot < self.ring.slots else self.ring.slots + 1

    def _give_up_if_silent(self, now: float | None = None) -> None:
        """Nothing heard from the vehicle for ``silence_s``: exit 4 saying where it holds.
        Checked between windows (``_check_following``) and between a failed write's
        attempts, so that a silent vehicle costs ``silence_s``, not every attempt's timeouts
        (at 4 attempts, over two minutes)."""
        if (time.monotonic() if now is None else now) - self.tracker.heard_at > self.silence_s:
            raise RollingError(f"nothing heard from the vehicle for {self.silence_s:g} s",
                               result="silence", stage="window")

    def _first_window(self, ring: Ring) -> None:
        hi = min(len(self.route) - 1, ring.slots - 1)
        hold = self._hold(hi)
        items = ring_list(self.route, ring, hi, hold_item(hold, self.frame), self._repeat(ring))
        # its per-slot time sizes ArduPilot's windows until the first partial write
        # measures one (``WindowWrites.item_s``)
        self._upload_ring(items, last=self._last_slot(ring, hi))
        self.hi = hi
        self.holds.append(hold)
        self.windows += 1
        self.added.append(hi)
        self.log(f"window 1: route items 1..{hi} on board, then {hold.describe()}")

    def _next_window(self, ring: Ring, new_hi: int) -> None:
        t0 = time.monotonic()
        hold = self._write_window(ring, new_hi)
        self.window_s.append(time.monotonic() - t0)
        self.log(f"window {self.windows}: route items up to {new_hi} on board "
                 f"(aircraft at {self.c}), then {hold.describe()}")

    def _write_window(self, ring: Ring, new_hi: int, *, in_hold: bool = False) -> Hold:
        """Put route items up to ``new_hi`` and then their hold on board, in the order
        docs/rolling.md proves safe. ArduPilot: beyond the old hold first (unreachable),
        then the old hold's slot becomes the next route item, unless the aircraft has
        reached it meanwhile (RollingError "hold"). PX4: the whole ring, if the aircraft
        has not reached the hold. ``in_hold``: it circles there already (a resume), and
        the write is what takes it on, so nothing is checked."""
        old = self.hi
        hold = self._hold(new_hi)
        hitem = hold_item(hold, self.frame)

        def short_of_the_hold() -> None:
            if not in_hold:
                self._refresh()
                if self.c > old:
                    raise self._hold_reached(ring)

        if self.autopilot == "px4":
            short_of_the_hold()
            self._upload_ring(ring_list(self.route, ring, new_hi, hitem, self._repeat(ring)),
                              last=self._last_slot(ring, new_hi))
        else:
            self.writes.write_verified(beyond_old_hold(self.route, ring, old, new_hi, hitem))
            short_of_the_hold()
            self.writes.write_verified(over_old_hold(self.route, ring, old))
        self.hi = new_hi
        self.holds.append(hold)
        self.windows += 1
        self.added.append(new_hi - old)
        return hold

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

    def _lead(self) -> float | None:
        """The aircraft's flight time (s, the vehicle's) to the end of what is stored (the
        hold), kept as ``min_lead_s`` while the route is not all on board; None while its
        speed or position is unknown."""
        tr = self.tracker
        if tr.speed_mps < 1.0 or tr.lat_deg is None or tr.lon_deg is None \
                or not 1 <= self.c <= self.hi:
            return None
        target = self.route[min(self.c, len(self.route) - 1)]
        to_target = dist_m(tr.lat_deg, tr.lon_deg, target.lat_deg, target.lon_deg) \
            if has_position(target) else 0.0
        ahead = self._cum_m[self.hi] - self._cum_m[min(self.c, self.hi)]
        lead = (to_target + ahead) / tr.speed_mps
        if self.hi < len(self.route) - 1:
            self.min_lead_s = lead if self.min_lead_s is None else min(self.min_lead_s, lead)
        return lead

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
            if exc.result in ("hold", "write", "silence", "landed"):
                raise RollingError(f"{exc}; {self._where()}", result=exc.result,
                                   stage=exc.stage) from exc
            raise
        except LinkError as exc:
            raise RollingError(f"{exc}; {self._where()}", result=exc.result,
                               stage=exc.stage) from exc
        finally:
            self.changes.end()
            undo()
        return self._report(start, time.monotonic() - t0)

    def _start(self) -> str:
        if self.autopilot != "px4":
            self.writes.files = MissionFile.probe(self.link, self.log)
        stored = self._stored()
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
                self._leave_hold(self.ring, stored[self.ring.slot(hi + 1)])
            return "resumed"
        if len(stored) > 1 and not self.replace_other:
            raise RollingError(f"the vehicle holds another mission ({len(stored)} items) that is "
                               "not this route; --replace to overwrite it", result="other",
                               stage="start")
        cap = capacity(self.link, self.tracker, len(self.route), self.autopilot,
                       self.max_items)
        if cap is None:
            upload(self.link, self.route, verify=True, check_home=False)
            self.log(f"the route's {len(self.route)} items fit: uploaded whole and verified")
            return "fits"
        if cap < MIN_CAPACITY:
            raise RollingError(f"the vehicle stores {cap} items: a rolling upload needs at "
                               f"least {MIN_CAPACITY}", result="NO_SPACE", stage="count")
        self.vehicle_items = cap
        self.ring = Ring(ring_capacity(cap, len(self.route), self.autopilot))
        smaller = (f" in a ring of {self.ring.capacity} (the route's last item in slot "
                   f"{self.ring.slot(len(self.route) - 1)}, read back in order)"
                   if self.ring.capacity < cap else "")
        self.log(f"the vehicle ({self.autopilot}) stores {cap} items; the route has "
                 f"{len(self.route)}: rolling windows of {self.ring.slots - 1} route "
                 f"items{smaller}")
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

    def _stored(self) -> list[MissionItem]:
        """What the vehicle stores: through its mission file where it serves one (a
        restart's ring of 500 items: 0.95x their bytes, not 1.33x), else downloaded; a
        file that fails is downloaded instead. ValueError: a header not the layout's."""
        files = self.writes.files
        if files is not None:
            try:
                return files.read_all()
            except (LinkError, ValueError) as exc:
                self.log(f"reading the mission file failed ({exc}): downloading instead")
        return download(self.link)

    def _leave_hold(self, ring: Ring, hold: MissionItem) -> None:
        """A restart finds the aircraft in the hold (its slot is current): continue the
        route from the waypoint after the hold's (the hold circles a route waypoint k, at
        or before the last item on board). If k is the last on board, the next window is
        written first, the hold's own slot included: ArduPilot flies a RAM copy of the
        active command (AP_Mission::replace_cmd: "replacing the current active command
        will have no effect until the command is restarted"), PX4 takes the whole ring.
        Then MISSION_SET_CURRENT to route item k + 1's slot restarts the mission there
        (AP_Mission::set_current_cmd reads it from storage; it is also how
        restart_current_nav_cmd restarts a command). The aircraft leaves the circle for
        the route's own next waypoint, so no leg but the route's is flown.

        Except on PX4 when the ring was re-sent: the hold's slot, the current one, now holds
        item k + 1, and the completed upload already restarts it (mission_base.cpp
        ``updateMavlinkMission`` keeps the index, ``onMissionUpdate`` re-reads the item).
        A MISSION_SET_CURRENT after it would send the aircraft back to k + 1 if it had
        reached it meanwhile (7.5 s of flight at the tests' 150 m and 20 m/s; found with a
        0.5 s delay before the command at x60: three waypoints flown twice)."""
        hi, last = self.hi, len(self.route) - 1
        k = held_waypoint(self.route, ring, hi, hold)
        if k is None or hi >= last:
            raise self._hold_reached(ring)
        if k == hi:
            self._write_window(ring, min(last, hi + ring.slots - 1), in_hold=True)
        if not (k == hi and self.autopilot == "px4"):  # a re-sent PX4 ring restarts itself
            set_current(self.link, ring.slot(k + 1))
        self.c, self.c_at = k + 1, time.monotonic()
        self.log(f"the aircraft was in the hold around route item {k}: the route continues "
                 f"from item {k + 1}, on board up to {self.hi}")

    def _feed(self, ring: Ring) -> None:
        while self.hi < (last := len(self.route) - 1) or (self.follow and self.c < last):
            self._pump(0.05)
            self._refresh()
            self._check_following(time.monotonic())
            if self.c > self.hi:
                raise self._hold_reached(ring)
            self._take_change(ring)
            last = len(self.route) - 1
            new_hi = min(last, self.c + ring.slots - 2)
            if self.autopilot != "px4":
                # at most one window's items at a time: an aircraft that flew on while the
                # feed was busy (the first ring, a slow write) gets several windows, each
                # verified within WINDOW_TARGET_S, not one that takes all it has flown
                new_hi = min(new_hi, self.hi + self._ap_window(ring))
            if new_hi > self.hi and self._window_due(ring, new_hi - self.hi, new_hi == last):
                self._next_window(ring, new_hi)

    def _window_due(self, ring: Ring, gain: int, final: bool) -> bool:
        """Whether a window adding ``gain`` route items (``final``: up to the route's last)
        is written now. ArduPilot writes only the new items: at most every R/4 (3R/4
        ahead), and fewer when the link is slow, so that a window is verified within
        WINDOW_TARGET_S at the per-item time the last windows took (never under MIN_BATCH:
        each window costs a partial-write handshake and a read-back); the final one at
        once. PX4 re-sends the whole ring whatever the window, so the fewer its windows,
        the fewer bytes: one when the aircraft's lead to the hold falls to ``px4_spare_s``
        (the goal's two minutes and room for the upload), adding all the ring then holds,
        however few items that is (the lead decides, not the gain: where an upload takes
        longer than R/2 items of flight, as at 20 % loss at x60 on 200 slots, a window held
        back to R/2 items let the lead fall to 7.5 s, and a loaded run reached the hold);
        every R/2 (R/2 ahead) while its speed or position is unknown."""
        if self.autopilot != "px4":
            return gain >= self._ap_window(ring) or final
        if self.batch:
            return gain >= self.batch or final
        lead = self._lead()
        if lead is None:
            return gain >= ring.slots // 2 or final
        return lead <= self._px4_spare_s()

    def _ap_window(self, ring: Ring) -> int:
        """The route items an ArduPilot window adds (``batch``, else ``window_items``)."""
        return self.batch or window_items(ring.slots, self.writes.item_s[-3:])

    def _px4_spare_s(self) -> float:
        """The least lead (s of the vehicle's flight) at which a PX4 window may still wait:
        LEAD_GOAL_S, plus PX4_SPARE_FACTOR times the slowest of the last three ring uploads
        (at least PX4_MIN_SPARE_S of our time), in the vehicle's seconds (a SITL or the fake
        vehicle may fly faster than our clock)."""
        rate = max(self.tracker.clock_rate(), 1e-3)
        slowest = max(self.verify_s[-3:], default=0.0)
        return LEAD_GOAL_S + rate * max(PX4_MIN_SPARE_S, PX4_SPARE_FACTOR * slowest)

    # ---------------------------------------------------------------- a new route ahead

    def replace_ahead(self, route: Sequence[MissionItem], timeout_s: float = 60.0) -> int:
        """Continue the feed with ``route`` (a re-plan: the same items as the current
        route up to some index k, new ones from k), called from another thread while
        ``run()`` feeds. Returns k once the vehicle's store holds the new route up to k - 1
        and then a hold (verified), from where the feed goes on with the new route; raises
        RollingError if the aircraft is too close to k (``route_change.too_close``) or the
        feed has ended."""
        return self.changes.offer(route, timeout_s)

    def _take_change(self, ring: Ring) -> None:
        change = self.changes.take()
        if change is None:
            return
        new = change.route
        k = departure(self.route, new)
        why = too_close(k, len(self.route), self.c)
        if why is not None:
            change.refuse(why)
            return
        if k <= self.hi:
            # PX4: the whole ring of the new route at once (its buffer switch is atomic);
            # ArduPilot: the slot of k becomes the hold, which makes what lies beyond it
            # unreachable, and the next windows write the new route there
            if self.autopilot == "px4":
                hi = min(len(new) - 1, self.c + ring.slots - 2)
                hold = self.hold_for(new, hi)
                self._upload_ring(ring_list(new, ring, hi, hold_item(hold, self.frame),
                                            jump_repeat(ring, len(new), "px4")),
                                  last=ring.slot(hi) if hi == len(new) - 1 else None)
            else:
                hi, q = k - 1, ring.slot(k)
                hold = self.hold_for(new, hi)
                self.writes.write_verified({q: replace(hold_item(hold, self.frame), seq=q)})
            self._refresh()
            if self.c >= k:
                change.refuse(f"the aircraft reached item {k} while the new route was written")
                raise RollingError(f"the aircraft reached route item {k} of the old route while "
                                   "the new one was written", result="hold", stage="replace")
            self.added.append(hi - self.hi)
            self.hi = hi
            self.holds.append(hold)
            self.windows += 1
        self._set_route(new)
        self.route_changes.append(k)
        self.log(f"new route from item {k} on (aircraft at {self.c}); on board up to "
                 f"{self.hi}, then {self.holds[-1].describe() if self.holds else 'nothing'}")
        change.accept(k)

    def _set_route(self, route: list[MissionItem]) -> None:
        self.route = route
        self._cum_m = cumulative_m(route)
        gaps = [b - a for a, b in zip(self._cum_m, self._cum_m[1:], strict=False) if b > a]
        self._min_leg_m = max(min(gaps, default=1.0), 1.0)

    def _check_following(self, now: float) -> None:
        """Stop (exit 4, saying where the vehicle is) rather than wait for ever when the
        feed can no longer follow the aircraft: nothing heard for ``silence_s``; disarmed
        after flying the route (it has landed: no window will be flown); or, once it has
        flown, no MISSION_CURRENT for ``silence_s`` although the vehicle talks (asked for
        again with REQUEST_MESSAGE after a third of that). A vehicle taken out of AUTO by
        its pilot is waited for: the feed keeps its store ahead and goes on when it does."""
        tr = self.tracker
        self._give_up_if_silent(now)
        if tr.landed():
            raise RollingError(f"the vehicle disarmed (in {tr.mode or 'an unknown mode'}) "
                               "before the route's end", result="landed", stage="window")
        if not tr.flew:
            return
        quiet_s = now - max(tr.current_at, tr.flew_at)
        if quiet_s > self.silence_s:
            raise RollingError(f"no MISSION_CURRENT from the vehicle for {self.silence_s:g} s: "
                               "the feed cannot follow the aircraft", result="silence",
                               stage="window")
        if quiet_s > self.silence_s / 3 and now - self._asked_current_at > 1.0:
            self._asked_current_at = now
            self.link.send("command_long", MAV_CMD_REQUEST_MESSAGE, 0, MSG_ID_MISSION_CURRENT,
                           0, 0, 0, 0, 0, 0)

    def _report(self, start: str, duration_s: float) -> RollingReport:
        sent = sum(n for t, n in self.bytes_out.items() if t in _MISSION_TYPES)
        mission_bytes = sent + sum(n for t, n in self.tracker.bytes_in.items()
                                   if t in _MISSION_TYPES)
        enc = self.link.conn.mav
        item_bytes = sum(len(enc.mission_item_int_encode(
            self.link.target_system, self.link.target_component,
            *item_args(it, i, MAV_MISSION_TYPE_MISSION)).pack(enc))
            for i, it in enumerate(self.route))
        return RollingReport(
            items=len(self.route),
            capacity=self.vehicle_items or (self.ring.capacity if self.ring else len(self.route)),
            ring_items=self.ring.capacity if self.ring else 0,
            autopilot=self.autopilot, start=start, windows=self.windows,
            verify_s=tuple(self.verify_s), window_s=tuple(self.window_s),
            min_lead_s=self.min_lead_s,
            mission_bytes=mission_bytes, item_bytes=item_bytes, holds=tuple(self.holds),
            duration_s=duration_s, mission_bytes_sent=sent,
            crc_verified=self.writes.crc_verified,
            read_back_verified=self.writes.read_back_verified,
            crc_mismatches=self.writes.crc_mismatches,
            added=tuple(self.added), mission_file=self.writes.files is not None)


def rolling_upload(link: Link, route: Sequence[MissionItem], **kw: Any) -> RollingReport:
    """Feed ``route`` to the vehicle on ``link`` window by window (``RollingUpload``)."""
    return RollingUpload(link, route, **kw).run()
