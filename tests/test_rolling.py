"""Rolling upload (issue 25): the ring layout as properties, then end to end over loopback
against the fake vehicle's ArduPilot and PX4 storage (time scaled up), with loss, a SIGKILLed
and restarted ground station, a feed that stops, faults, signing, another mission on board.

Every flight is checked item by item: the NAV commands the vehicle completed, read from the
vehicle's own record of what each slot held when it was flown, are the route's, in order, with
no mode change, no hold and no mixed-mission load before the route's end."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harness.hostile_relay import Flood, HostileRelay, HostileScript, Noise
from harness.rolling_sim import NAV, Sim, flown_as_route
from harness.routes import long_route
from stealthplan.errors import LinkError
from stealthplan.formats import waypoints
from stealthplan.link import connect, upload
from stealthplan.link.ring import ring_capacity, window_items
from stealthplan.link.rolling import (
    MAV_CMD_DO_JUMP,
    Ring,
    RollingUpload,
    hold_item,
    recognise,
    ring_list,
    rolling_upload,
    waypoint_hold,
)
from stealthplan.link.route_change import RouteChanges, departure, too_close
from stealthplan.link.verify import item_difference
from stealthplan.mavlink import mavlink
from stealthplan.mission import MAV_CMD_NAV_LOITER_UNLIM, Mission, MissionItem

ROOT = Path(__file__).resolve().parents[1]
_ROUTE = long_route(260)  # sliced by the property tests (building one costs pyproj calls)


def _same(a: MissionItem, b: MissionItem) -> bool:
    return item_difference(replace(a, current=0), b) is None


# --------------------------------------------------------------------------- the ring


def _walk(stored: list[MissionItem], slot: int, steps: int) -> list[MissionItem]:
    """What the vehicle reads from ``slot`` on, following DO_JUMPs (forever ones)."""
    out: list[MissionItem] = []
    q = slot
    while len(out) < steps:
        it = stored[q]
        if it.command == MAV_CMD_DO_JUMP:
            q = int(it.param1)
            continue
        out.append(it)
        if it.command == MAV_CMD_NAV_LOITER_UNLIM:
            break
        q += 1
    return out


@settings(max_examples=80, deadline=None)
@given(cap=st.integers(5, 40), extra=st.integers(1, 200), data=st.data())
def test_ring_reads_the_route_then_the_hold(cap: int, extra: int, data: st.DataObject) -> None:
    route = _ROUTE[:cap + extra]
    ring = Ring(cap)
    hi = data.draw(st.integers(ring.slots - 1, len(route) - 1), label="hi")
    c = data.draw(st.integers(max(1, hi + 2 - ring.slots), hi), label="c")
    hold = hold_item(waypoint_hold(60.0)(route, hi), route[3].frame)
    stored = ring_list(route, ring, hi, hold, -1)
    assert len(stored) == cap
    assert ring.index_of(ring.slot(c), hi) == c
    seen = _walk(stored, ring.slot(c), hi - c + 2)
    # from the item being flown: exactly the route up to hi, then the hold, nothing else
    assert all(_same(a, b) for a, b in zip(route[c:hi + 1], seen, strict=False))
    assert seen[-1].command == MAV_CMD_NAV_LOITER_UNLIM and len(seen) == hi - c + 2
    assert recognise(stored, route) == hi


@settings(max_examples=80, deadline=None)
@given(cap=st.integers(5, 30), extra=st.integers(2, 100), data=st.data())
def test_each_ardupilot_write_keeps_the_route_ahead(cap: int, extra: int,
                                                    data: st.DataObject) -> None:
    """After each partial write of the two-step order (beyond the hold, then the hold's slot),
    what the aircraft can read from where it is stays the route, then a hold."""
    route = _ROUTE[:cap + extra]
    ring = Ring(cap)
    hi = data.draw(st.integers(ring.slots - 1, len(route) - 2), label="hi")
    c = data.draw(st.integers(max(1, hi + 2 - ring.slots), hi), label="c")
    assume(min(len(route) - 1, c + ring.slots - 2) > hi)
    new_hi = data.draw(st.integers(hi + 1, min(len(route) - 1, c + ring.slots - 2)),
                       label="new_hi")
    hold = hold_item(waypoint_hold(60.0)(route, hi), 6)
    new_hold = hold_item(waypoint_hold(60.0)(route, new_hi), 6)
    stored = ring_list(route, ring, hi, hold, -1)
    for j in range(hi + 2, new_hi + 1):  # step 1
        assert ring.slot(j) != ring.slot(c)
        stored[ring.slot(j)] = route[j]
        assert recognise(stored, route) == hi  # a restart here goes on from the old hold
    stored[ring.slot(new_hi + 1)] = new_hold
    assert recognise(stored, route) == hi
    seen = _walk(stored, ring.slot(c), hi - c + 2)
    assert _same(hold, seen[-1]) and len(seen) == hi - c + 2  # the old hold still ends it
    stored[ring.slot(hi + 1)] = route[hi + 1]  # step 2
    seen = _walk(stored, ring.slot(c), new_hi - c + 2)
    assert all(_same(a, b) for a, b in zip(route[c:new_hi + 1], seen, strict=False))
    assert _same(new_hold, seen[-1]) and len(seen) == new_hi - c + 2


@settings(max_examples=100, deadline=None)
@given(slots=st.integers(3, 4000),
       item_s=st.lists(st.floats(1e-4, 10.0), min_size=0, max_size=3))
def test_window_size_fits_the_link(slots: int, item_s: list[float]) -> None:
    """ArduPilot windows: R/4 on a fast link; on a slow one as many items as the slowest
    recent per-slot time verifies in WINDOW_TARGET_S (with the hold's slot), never under
    MIN_BATCH or over R/4."""
    from stealthplan.link.ring import MIN_BATCH, WINDOW_TARGET_S, window_items

    n = window_items(slots, item_s)
    full = max(1, slots // 4)
    assert 1 <= n <= full
    assert n >= min(full, MIN_BATCH)
    if item_s and n > min(full, MIN_BATCH):
        assert (n + 1) * max(item_s) <= WINDOW_TARGET_S + 1e-9  # it fits the target
    if not item_s or (full + 1) * max(item_s) <= WINDOW_TARGET_S:
        assert n == full  # nothing gained by a smaller window


@settings(max_examples=200, deadline=None)
@given(cap=st.integers(5, 2000), extra=st.integers(1, 20000))
def test_a_px4_ring_puts_the_route_end_early(cap: int, extra: int) -> None:
    """PX4 reads back in order only, so the last window's read-back is as long as the
    slot of the route's end: the ring is the largest from PX4_RING_FLOOR of the store up
    with that slot within PX4_SHORT_PREFIX, else the one with the earliest slot.
    ArduPilot (random access) keeps its whole store."""
    from stealthplan.link.ring import (
        MIN_CAPACITY,
        PX4_RING_FLOOR,
        PX4_SHORT_PREFIX,
        Ring,
        ring_capacity,
    )

    n = cap + extra  # more route items than the vehicle stores
    assert ring_capacity(cap, n, "ardupilot") == cap
    c = ring_capacity(cap, n, "px4")
    lo = max(MIN_CAPACITY, min(cap, -(-PX4_RING_FLOOR * cap // 1)))
    assert lo <= c <= cap
    end = Ring(c).slot(n - 1)
    others = [Ring(d).slot(n - 1) for d in range(int(lo), cap + 1)]
    if end <= PX4_SHORT_PREFIX:
        assert all(e > PX4_SHORT_PREFIX for d, e in zip(range(int(lo), cap + 1), others,
                                                        strict=True) if d > c)
    else:
        assert end == min(others)  # no size in range does better
    assert end <= Ring(cap).slot(n - 1)  # never later than the whole store's


@settings(max_examples=60, deadline=None)
@given(k=st.integers(3, 120), n=st.integers(121, 200), flying=st.integers(1, 200))
def test_a_new_route_departs_where_it_first_differs(k: int, n: int, flying: int) -> None:
    """``departure`` is the first index where the new route differs; ``too_close`` refuses
    it exactly when the aircraft is less than two items short of it."""
    old = _ROUTE[:n]
    new = [*old[:k], *(replace(it, lat_e7=it.lat_e7 + 20_000) for it in old[k:])]
    assert departure(old, new) == k
    assert departure(old, old[:k]) == k  # a new route that is the old one's start
    assert departure(old, old) == n
    why = too_close(k, len(old), flying)
    assert (why is None) == (flying + 2 <= k), why
    assert too_close(n, len(old), flying) is None  # nothing of the old route replaced


def test_route_changes_hand_over_between_threads() -> None:
    """An offer waits until the feed takes and accepts it; a feed that ends refuses what is
    pending and every later offer."""
    import threading

    changes = RouteChanges()
    got: dict[str, object] = {}

    def offer() -> None:
        got["k"] = changes.offer(_ROUTE[:50], timeout_s=10.0)

    t = threading.Thread(target=offer)
    t.start()
    deadline = time.monotonic() + 5.0
    while (change := changes.take()) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert change is not None and len(change.route) == 50
    change.accept(17)
    t.join(5.0)
    assert got["k"] == 17
    assert changes.take() is None

    def offer_then_end() -> None:
        try:
            changes.offer(_ROUTE[:50], timeout_s=10.0)
        except LinkError as exc:
            got["refused"] = str(exc)

    t = threading.Thread(target=offer_then_end)
    t.start()
    while not changes.pending:
        time.sleep(0.01)
    changes.end()
    t.join(5.0)
    assert "feed ended before the new route was taken" in str(got["refused"])
    with pytest.raises(LinkError, match="has ended"):
        changes.offer(_ROUTE[:50], timeout_s=1.0)


def test_recognise_refuses_another_route() -> None:
    route = long_route(120)
    other = long_route(120, lat0=36.6)
    ring = Ring(30)
    stored = ring_list(route, ring, 60, hold_item(waypoint_hold(60.0)(route, 60), 6), -1)
    assert recognise(stored, route) == 60
    assert recognise(stored, other) is None
    assert recognise(route[:30], route) is None


# --------------------------------------------------------------------------- end to end


@pytest.fixture
def sims():
    made: list[Sim] = []

    def make(*a: object, **kw: object) -> Sim:
        s = Sim(*a, **kw)  # type: ignore[arg-type]
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def _roll(sim: Sim, route: list[MissionItem], **kw: object):
    link = connect(sim.url, signing_key=kw.pop("signing_key", None),
                   target_system=kw.pop("target_system", None))  # type: ignore[arg-type]
    try:
        return rolling_upload(link, route, **kw)  # type: ignore[arg-type]
    finally:
        link.close()


@pytest.mark.slow
@pytest.mark.parametrize("autopilot, ftp", [("ardupilot", True), ("ardupilot", False),
                                            ("px4", False)])
def test_1500_items_on_a_200_item_vehicle(sims, autopilot: str, ftp: bool) -> None:
    """Both autopilots; ArduPilot with MAVLink FTP (its windows through the mission file)
    and without (by the mission protocol, as on a vehicle that does not serve FTP). The
    link bytes of the two ArduPilot runs: the protocol's, which pulls every item and reads
    it back one request at a time, over 2.6x the items' own (the plain verified upload's
    2.66x is the least it can do); the file's 2.05x here (windows of 49 items, each with
    its four FTP sessions' frames and the old hold's slot by the protocol; the goal's
    2500 items on 500, in windows of 124, measured 1.94x in bench_rolling.py)."""
    route = long_route(1500)
    # PX4 re-sends the whole ring per window: at x150 with both cores loaded the lead fell to
    # 95 s (the goal is 120 s); x100 gives each window 1.5 times the wall time
    sim = sims(autopilot, 200, time_scale=150.0 if autopilot == "ardupilot" else 100.0,
               ftp=ftp)
    rep = _roll(sim, route)
    assert rep.start == "fresh" and rep.capacity == 200 and rep.autopilot == autopilot
    assert rep.mission_file is (autopilot == "ardupilot" and ftp)
    if autopilot == "ardupilot":
        ratio = rep.mission_bytes / rep.item_bytes
        assert (ratio < 2.15) if ftp else (ratio > 2.6)
        applied = [e for e in sim.vehicle.events if e.startswith("mission file applied")]
        assert (len(applied) >= rep.windows) if ftp else not applied
    assert rep.windows > 1 and rep.min_lead_s is not None and rep.min_lead_s > 120.0
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])
    # the vehicle never held more than it stores: its whole store (ArduPilot) or a ring
    # that puts the route's end in an early slot (PX4: 189 items, the end in slot 3)
    assert len(sim.vehicle.mission()) == rep.ring_items == ring_capacity(200, 1500, autopilot)


def test_a_mission_file_the_vehicle_does_not_apply_sends_the_feed_back_to_the_protocol(
        sims) -> None:
    """An ArduPilot that serves FTP and the file's header but applies no file (as one whose
    ``finish_upload`` refuses this layout would: its TerminateSession is ACKed all the
    same): the first ring's read-back finds nothing written, twice, and the feed goes on by
    the mission protocol; every item is flown in order."""
    route = long_route(300)
    sim = sims("ardupilot", 100, time_scale=100.0)
    ftp = sim.vehicle.ftp
    assert ftp is not None
    setattr(ftp, "_finish_upload", lambda data: "refused (the test's vehicle)")  # noqa: B010
    said: list[str] = []
    rep = _roll(sim, route, log=said.append)
    assert not rep.mission_file and ftp.rejected == 2 and ftp.applied == 0
    assert any("did not apply the mission file twice" in s for s in said)
    assert any("windows are written and read back through it" in s for s in said)
    sim.fly_out(120.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
def test_the_first_window_in_flight_is_sized_by_the_first_rings_time(sims) -> None:
    """ArduPilot's windows are sized so that one is verified within WINDOW_TARGET_S at the
    per-slot time of the last writes; before the first partial write, that is the first
    ring's (its upload and read-back over its slots). On a slow link (every message held
    up to 0.1 s each way: 0.1 s a round trip on average) the first window in flight is then
    fewer than R/4 slots; it was R/4 whatever the link (29.6 s at 20 % loss on a loaded
    machine, where it should have been 12 slots). The aircraft flies while the first ring
    goes up (ArduPilot stores each item as it arrives), so the feed is behind when it
    starts: it catches up in windows of that size (all it could take was 58 items in one
    window of 8 s), and the route is all on board in them."""
    route = long_route(260)
    # by the mission protocol: through the mission file the ring takes 0.02 s a slot on
    # this link, and every window is R/4
    sim = sims("ardupilot", 200, time_scale=20.0, link={"delay": 1.0, "delay_s": 0.1},
               ftp=False)
    rep = _roll(sim, route)
    ring = Ring(200)
    per_slot_s = rep.verify_s[0] / 200
    assert per_slot_s > 0.08  # slow enough that R/4 takes over WINDOW_TARGET_S
    assert rep.added[0] == ring.slots - 1
    assert rep.added[1] == window_items(ring.slots, [per_slot_s]) < ring.slots // 4
    assert rep.windows > 3 and max(rep.added[1:]) < ring.slots // 4
    assert sum(rep.added) == len(route) - 1
    assert rep.min_lead_s is not None and rep.min_lead_s > 120.0


@pytest.mark.slow
def test_px4_windows_wait_for_the_lead_and_send_fewer_rings(sims) -> None:
    """PX4 re-sends the whole ring per window, so a window waits until the aircraft's lead
    to the hold falls to the spare (two minutes and room for the upload,
    ``RollingUpload._px4_spare_s``) and then adds all the ring holds. 500 items on 300 go
    in a ring of 251 (``ring_capacity``: the route's end in slot 1, not 201, so the last
    window reads back 3 items, not 202): the first ring and two more windows, where one
    every R/2 items took four. What the ground station sends is 1.53x the items' own bytes
    (the old schedule: 2x); both ways 2.03x. In the whole 300-item ring it was 2 windows,
    1.35x sent and 2.16x both ways, of which the last window's read-back was 0.54x. The lead
    stays over the two minutes, the flight the route's."""
    route = long_route(500)
    sim = sims("px4", 300, time_scale=30.0)
    rep = _roll(sim, route)
    assert rep.start == "fresh" and rep.capacity == 300
    assert rep.ring_items == ring_capacity(300, 500, "px4") == 251
    assert rep.windows <= 3
    assert rep.min_lead_s is not None and rep.min_lead_s > 120.0
    assert rep.mission_bytes_sent / rep.item_bytes < 1.6
    assert rep.mission_bytes / rep.item_bytes < 2.1
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
@pytest.mark.timeout(1500)  # loaded, a flight runs at a fifth of its speed-up (harness.cpu)
@pytest.mark.parametrize("autopilot, items, time_scale", [("ardupilot", 1500, 60.0),
                                                          ("px4", 1500, 60.0)])
def test_long_route_at_20_percent_loss(sims, autopilot: str, items: int,
                                       time_scale: float) -> None:
    """The issue's 1500 items on a 200-item vehicle at 20 % loss (with duplicates and
    reordering), both autopilots, every item flown in order, no hold. PX4's rings are
    verified by their CRC, not read back (only the last, up to the route's end), so its case
    flies at x60 too (it flew 300 items at x30 while every ring was read back). 173 s and
    187 s on an idle machine; loaded, a flight runs at a fifth of its speed-up."""
    route = long_route(items)
    sim = sims(autopilot, 200, time_scale=time_scale, loss=0.2)
    rep = _roll(sim, route, max_items=200)
    assert rep.windows > 1
    sim.fly_out(360.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


#: Loss, bad CRCs, truncated frames, random bytes, MAVLink 1 frames and unknown message ids
#: both ways, and another autopilot flooding the ground station with 2000 messages a second.
HOSTILE = HostileScript(
    seed=11, up=Noise(loss=0.1, bad_crc=0.03, truncated=0.03, junk=0.1, mavlink1=0.05,
                      unknown_id=0.05),
    down=Noise(loss=0.1, bad_crc=0.03, truncated=0.03, junk=0.1, mavlink1=0.05,
               unknown_id=0.05),
    flood=Flood(rate_hz=2000.0, system_id=77), max_duration_s=600.0)


@pytest.mark.slow
@pytest.mark.timeout(900)  # loaded, a flight runs at a fifth of its speed-up (harness.cpu)
@pytest.mark.parametrize("autopilot, items, capacity, time_scale",
                         [("ardupilot", 400, 100, 40.0), ("px4", 200, 60, 20.0)])
def test_rolling_through_a_hostile_link(sims, autopilot: str, items: int, capacity: int,
                                        time_scale: float) -> None:
    """Issue 25 item 7: a rolling flight through everything the hostile relay does ends
    exactly as on a clean link (every route item flown, in order, no hold). ArduPilot's
    windows are partial writes; PX4's re-send and read back the whole ring one item at a
    time (stop and wait, docs/rolling.md), so its ring is smaller and its flight slower:
    half a ring of flight must outlast a ring's upload and read-back through this link."""
    route = long_route(items)
    sim = sims(autopilot, capacity, time_scale=time_scale, hostile=HOSTILE)
    # the flood is another autopilot: on a shared link the user names the target (issue 30)
    rep = _roll(sim, route, max_items=capacity, target_system=1)
    assert rep.windows > 2
    sim.fly_out(360.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])
    stats = sim.relay.stats  # type: ignore[union-attr]
    assert stats.flood > 1000 and stats.bad_crc > 0 and stats.truncated > 0
    assert stats.junk > 0 and stats.mavlink1 > 0 and stats.unknown_id > 0 and stats.lost > 0


def test_capacity_from_ardupilot_statustext_and_route_that_fits(sims) -> None:
    route = long_route(300)
    sim = sims("ardupilot", 320, time_scale=1.0)
    rep = _roll(sim, route)
    assert rep.start == "fits" and rep.windows == 0
    assert [item_difference(replace(a, current=0), b) is None
            for a, b in zip(route, sim.vehicle.mission(), strict=True)] == [True] * 300


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "stealthplan.cli", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src")}


@pytest.mark.slow
def test_ground_station_sigkilled_and_restarted(sims, tmp_path: Path) -> None:
    route = long_route(500)
    path = tmp_path / "route.waypoints"
    waypoints.write(path, Mission(items=tuple(route)))
    sim = sims("ardupilot", 120, time_scale=60.0)
    gcs = subprocess.Popen(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                           env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    # kill it once the aircraft is past 150 waypoints and a few windows were written
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        f = sim.vehicle.flight
        if f is not None and len(f.reached_items) > 150:
            break
        time.sleep(0.1)
    os.kill(gcs.pid, signal.SIGKILL)
    gcs.wait(10)
    writes_before = sim.vehicle.partial_writes
    assert writes_before > 0
    lists_before = sim.vehicle.request_lists
    again = subprocess.run(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                           env=_env(), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "resumed" in again.stdout + again.stderr
    assert sim.vehicle.uploads_completed == 1  # no whole upload on the restart
    # the restart read the ring through the mission file, not by a download
    assert sim.vehicle.request_lists == lists_before
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_vehicle_holds_when_the_feed_stops_and_a_restart_resumes(
        sims, tmp_path: Path, autopilot: str) -> None:
    """The ground station killed mid-route: the aircraft reaches the window's hold and
    circles the last route waypoint flown, in AUTO. The same command run again finds it
    there, writes the next window and continues the route from the waypoint after the
    hold's: every NAV item of the route flown once, in order, with no mode change."""
    route = long_route(400)
    path = tmp_path / "route.waypoints"
    waypoints.write(path, Mission(items=tuple(route)))
    sim = sims(autopilot, 100, time_scale=60.0)
    gcs = subprocess.Popen(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                           env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (sim.vehicle.partial_writes
                                           + sim.vehicle.uploads_completed) < 4:
        time.sleep(0.05)
    os.kill(gcs.pid, signal.SIGKILL)
    gcs.wait(10)
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.holding is not None and not f.done
    stored = sim.vehicle.mission()
    hold = stored[f.holding]
    assert hold.command == MAV_CMD_NAV_LOITER_UNLIM
    n = flown_as_route(sim, route)
    last = [it for it in route[1:] if it.command in NAV][n - 1]
    # the hold circles the last route waypoint flown, in AUTO (no mode change, no RTL)
    assert (hold.lat_e7, hold.lon_e7) == (last.lat_e7, last.lon_e7)
    time.sleep(1.0)
    assert f.mode == "AUTO" and f.holding is not None
    again = subprocess.run(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                           env=_env(), capture_output=True, text=True, timeout=300)
    out = again.stdout + again.stderr
    assert again.returncode == 0, out
    assert "was in the hold" in out
    sim.fly_out(240.0)
    assert f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
def test_a_px4_resume_from_the_hold_flies_no_waypoint_twice(sims, tmp_path: Path,
                                                             monkeypatch) -> None:
    """PX4, the ground station restarted with the aircraft in the hold: the ring re-sent
    puts route item k + 1 in the hold's (current) slot, and the completed upload flies it.
    A MISSION_SET_CURRENT after it, slow on a slow link (here 0.5 s late), would send the
    aircraft back to k + 1 once it had passed it: three waypoints were flown twice."""
    import stealthplan.link.rolling as rolling_mod

    route = long_route(300)
    path = tmp_path / "route.waypoints"
    waypoints.write(path, Mission(items=tuple(route)))
    sim = sims("px4", 100, time_scale=60.0)
    gcs = subprocess.Popen(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                           env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and sim.vehicle.uploads_completed < 3:
        time.sleep(0.05)
    os.kill(gcs.pid, signal.SIGKILL)
    gcs.wait(10)
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.holding is not None
    on_time = rolling_mod.set_current

    def late_set_current(link, seq):  # type: ignore[no-untyped-def]
        time.sleep(0.5)
        return on_time(link, seq)

    monkeypatch.setattr(rolling_mod, "set_current", late_set_current)
    link = connect(sim.url)
    try:
        rep = rolling_upload(link, route)
    finally:
        link.close()
    assert rep.start == "resumed"
    sim.fly_out(240.0)
    assert f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
def test_another_mission_on_board_is_exit_4_unless_replace(sims, tmp_path: Path) -> None:
    sim = sims("ardupilot", 60, time_scale=100.0)
    other = long_route(40, lat0=36.7)
    link = connect(sim.url)
    try:
        upload(link, other)
    finally:
        link.close()
    assert sim.vehicle.flight_done.wait(60.0)  # the other mission flown: on the ground again
    path = tmp_path / "route.waypoints"
    waypoints.write(path, Mission(items=tuple(long_route(200))))
    res = subprocess.run(_cli("upload", str(path), "--connect", sim.url, "--rolling"),
                         env=_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 4
    assert "another mission" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run(_cli("upload", str(path), "--connect", sim.url, "--rolling",
                              "--replace", "--max-items", "60"),
                         env=_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert recognise(sim.vehicle.mission(), long_route(200)) is not None


def _set_vehicle_faults(sim: Sim, **kw: object) -> None:
    v = sim.vehicle
    v.script = replace(v.script, vehicle=replace(v.script.vehicle, **kw))


@pytest.mark.slow
@pytest.mark.parametrize("ftp", [True, False])
def test_nack_and_reboot_mid_window_are_retried(sims, ftp: bool) -> None:
    """A NACK of the first slot a window writes (after the hold), then a reboot in a later
    window's write: each write is retried and read back; the aircraft never leaves the
    route. Through the mission file (``ftp``), the NACK is the NAK of the write chunk that
    carries the slot and the reboot loses the open file; the feed keeps to the file."""
    import threading

    route = long_route(200)
    sim = sims("ardupilot", 60, time_scale=40.0, ftp=ftp)
    v = sim.vehicle

    def hold_slot() -> int:
        stored = v.mission()
        return next(q for q in range(1, 59) if stored[q].command == MAV_CMD_NAV_LOITER_UNLIM)

    def inject() -> None:
        while v.partial_writes < 2:
            time.sleep(0.01)
        h = hold_slot()
        _set_vehicle_faults(sim, nack_at=1 if h == 58 else h + 1, nack_code=1, nack_times=1)
        while v.nacks < 1:
            time.sleep(0.01)
        seen = v.partial_writes
        while v.partial_writes < seen + 2:
            time.sleep(0.01)
        h = hold_slot()
        _set_vehicle_faults(sim, reboot_at=h + 2 if h + 2 < 59 else 2, reboot_s=0.5)

    threading.Thread(target=inject, daemon=True).start()
    rep = _roll(sim, route, max_items=60)
    assert rep.windows > 3
    assert v.nacks == 1 and v.reboots == 1
    assert rep.mission_file is ftp
    if ftp:
        assert any(e.startswith("refused the mission file's write") for e in v.events)
    sim.fly_out(200.0)
    f = v.flight
    assert f is not None and f.done
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.slow
def test_silent_vehicle_is_exit_4_saying_where_it_holds(sims, tmp_path: Path) -> None:
    route = long_route(300)
    sim = sims("ardupilot", 60, time_scale=20.0)
    link = connect(sim.url)
    try:
        import threading

        def go_silent() -> None:
            while sim.vehicle.partial_writes < 1:
                time.sleep(0.02)
            _set_vehicle_faults(sim, silent=True)

        threading.Thread(target=go_silent, daemon=True).start()
        with pytest.raises(LinkError) as err:
            rolling_upload(link, route, max_items=60, attempts=2)
    finally:
        link.close()
    text = str(err.value)
    assert "holds route items up to" in text and "loiter at" in text


def _detour(route: list[MissionItem], k: int, north_e7: int = 20_000) -> list[MissionItem]:
    """``route`` with its waypoints from ``k`` on moved north (about 220 m): a re-plan."""
    return [*route[:k], *(replace(it, lat_e7=it.lat_e7 + north_e7)
                          if it.command == 16 else it for it in route[k:])]


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_replan_during_a_rolling_flight(sims, autopilot: str) -> None:
    """A re-plan mid-flight (``replace_ahead``): refused when it departs where the aircraft
    already is; taken when it departs 25 items ahead, inside the stored window (ArduPilot:
    that slot becomes the hold first; PX4: one upload of the new ring); the aircraft flies
    the old route up to the departure and the new one after it, item by item, to its end.
    Until the next window, the store ends where the new route departs: the lead stays over
    the 2 minutes of the goal because the departure is 3 minutes ahead."""
    import threading

    route = long_route(260)
    sim = sims(autopilot, 80, time_scale=40.0)
    link = connect(sim.url)
    feed = RollingUpload(link, route)
    got: dict[str, object] = {}

    def replan() -> None:
        while feed.windows < 2:
            time.sleep(0.02)
        try:
            feed.replace_ahead(_detour(route, feed.c))
        except LinkError as exc:
            got["refused"] = str(exc)
        k = feed.c + 25  # 3 minutes of flight ahead: inside the stored window
        got["new"] = new = _detour(route, k)
        got["k"] = feed.replace_ahead(new)
        got["hi"] = feed.hi

    t = threading.Thread(target=replan, daemon=True)
    t.start()
    try:
        rep = feed.run()
    finally:
        link.close()
    t.join(5.0)
    assert "two items ahead" in str(got.get("refused")), got
    new = got["new"]
    assert isinstance(new, list) and feed.route_changes == [got["k"]]
    assert got["k"] <= got["hi"] + 1 or autopilot == "px4"  # it replaced stored items
    assert rep.min_lead_s is not None and rep.min_lead_s > 120.0
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, new) == len([it for it in new[1:] if it.command in NAV])


def _after_first_window(sim: Sim, act) -> None:
    """Run ``act`` in a thread once the vehicle has taken its first partial write."""
    import threading

    def wait_then_act() -> None:
        while sim.vehicle.partial_writes < 1:
            time.sleep(0.02)
        act()

    threading.Thread(target=wait_then_act, daemon=True).start()


def test_feed_stops_when_the_vehicle_is_disarmed_in_flight(sims) -> None:
    """A vehicle force-disarmed mid-route will fly no further window: the feed says so
    (exit 4, where it holds) instead of following an aircraft that no longer flies."""
    from stealthplan.vehicle.server import FORCE_DISARM

    route = long_route(300)
    sim = sims("ardupilot", 60, time_scale=20.0)
    link = connect(sim.url)
    try:
        _after_first_window(sim, lambda: link.send(
            "command_long", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM,
            0, 0, 0, 0, 0))
        t0 = time.monotonic()
        with pytest.raises(LinkError) as err:
            rolling_upload(link, route, max_items=60)
        waited_s = time.monotonic() - t0
    finally:
        link.close()
    text = str(err.value)
    assert "disarmed" in text and "holds route items up to" in text, text
    assert waited_s < 60.0  # not the whole route's flight
    assert sim.vehicle.flight is not None and not sim.vehicle.flight.done


def test_feed_stops_when_the_vehicle_stops_saying_its_item(sims) -> None:
    """Once the aircraft flies, a vehicle that keeps talking but sends no MISSION_CURRENT
    (not even when asked) cannot be followed: exit 4 after ``silence_s``."""
    route = long_route(300)
    sim = sims("ardupilot", 60, time_scale=10.0, hostile=HostileScript())
    relay = sim.relay
    assert isinstance(relay, HostileRelay)

    def stop_current() -> None:
        relay.script = replace(relay.script, down=Noise(drop_ids=frozenset({
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT})))

    _after_first_window(sim, stop_current)
    with pytest.raises(LinkError, match="no MISSION_CURRENT .* for 4 s") as err:
        _roll(sim, route, max_items=60, silence_s=4.0)
    assert "holds route items up to" in str(err.value)
    assert relay.stats.dropped_by_id >= 2  # streamed ones and the answers to our requests


@pytest.mark.slow
def test_signed_rolling_upload(sims) -> None:
    from stealthplan.mavlink.signing import SigningKey

    key = SigningKey(bytes(range(32)))
    route = long_route(260)
    sim = sims("ardupilot", 60, time_scale=60.0, signing_key=key)
    rep = _roll(sim, route, max_items=60, signing_key=key)
    assert rep.windows > 2
    sim.fly_out(200.0)
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])


@pytest.mark.parametrize("args, key", [
    (["upload", "F", "--connect", "udpout:127.0.0.1:9", "--max-items", "50"], "--max-items"),
    (["upload", "F", "--connect", "udpout:127.0.0.1:9", "--rolling", "--max-items", "3"],
     "--max-items"),
    (["upload", "F", "--connect", "udpout:127.0.0.1:9", "--replace"], "--replace"),
    (["guard", "S", "--connect", "udpout:127.0.0.1:9", "--threats", "T", "--out", "O",
      "--mission", "F"], "--mission"),
    (["guard", "S", "--connect", "udpout:127.0.0.1:9", "--threats", "T", "--out", "O",
      "--rolling", "--max-items", "4"], "--max-items"),
])
def test_rolling_flags_are_checked_before_connecting(tmp_path: Path, args: list[str],
                                                     key: str) -> None:
    path = tmp_path / "route.waypoints"
    waypoints.write(path, Mission(items=tuple(long_route(20))))
    (tmp_path / "threats").mkdir()
    names = {"F": str(path), "S": str(ROOT / "missions" / "table1.toml"),
             "T": str(tmp_path / "threats"), "O": str(tmp_path / "out")}
    args = [names.get(a, a) for a in args]
    res = subprocess.run(_cli(*args), env=_env(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert key in res.stderr and "Traceback" not in res.stderr


def test_scenario_hold_is_checked_against_radars_and_terrain(write_scenario) -> None:
    """A window ending at a radar: its circle is in view (named); the hold moves back to the
    last waypoint whose circle is clear, which lies beyond every radar's range (an
    independent, sufficient condition)."""
    import math

    from conftest import BASE_SCENARIO, RADARS
    from stealthplan.mission import MAV_CMD_NAV_WAYPOINT, deg_to_e7
    from stealthplan.pipeline import prepare
    from stealthplan.replan.holds import circle_clear, scenario_hold
    from stealthplan.scenario import load_scenario

    world = prepare(load_scenario(write_scenario(BASE_SCENARIO + RADARS)))
    frame = world.terrain.frame

    def wp(seq: int, x: float, y: float) -> MissionItem:
        lat, lon = frame.to_wgs84(x, y)
        return MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, frame=6,
                           lat_e7=deg_to_e7(float(lat)), lon_e7=deg_to_e7(float(lon)),
                           alt_m=100.0)

    route = [wp(0, 300.0, 300.0), wp(1, 300.0, 300.0), wp(2, 900.0, 2100.0)]
    assert "in view of radar west" in (circle_clear(world, 900.0, 2100.0, 60.0) or "")
    hold = scenario_hold(world, 60.0)(route, 2)
    assert hold.checked and "route item 1" in hold.note
    x, y = frame.from_wgs84(hold.lat_deg, hold.lon_deg)
    for r in world.risk.radars:
        assert math.hypot(float(x) - r.x_m, float(y) - r.y_m) > r.range_m + 60.0
    alone = waypoint_hold(60.0)(route, 2)
    assert not alone.checked and "unchecked" in alone.describe()
