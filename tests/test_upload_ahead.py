"""Items sent ahead of a PX4's requests (``link.upload``'s ``ahead``), the fake PX4 ignoring
an item it did not ask for as PX4 does, and the retransmission back-off ended by progress
(``link.rtt.RttEstimator.progressed``).

PX4 takes the item it waits for and ignores any other without an answer
(``mavlink_mission.cpp`` ``handle_mission_item_both``: "Item sequence not expected, ignore
item"); ArduPilot answers it MAV_MISSION_INVALID_SEQUENCE
(``MissionItemProtocol::handle_mission_item``)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from conftest import free_port
from harness.messages import next_message
from harness.relays import lossy_relay
from harness.routes import long_route
from stealthplan.link import connect, upload
from stealthplan.link.rtt import FREE_EXPIRIES, RESETS_UNSAMPLED, RttEstimator
from stealthplan.link.upload import PX4_AHEAD
from stealthplan.link.verify import compare_items, mission_crc32
from stealthplan.mavlink import mavlink
from stealthplan.mavlink.wire import item_args
from stealthplan.vehicle import FakeVehicle, parse_script


@contextmanager
def _tapped(autopilot: str, *, loss: float = 0.0) -> Iterator[tuple[Any, FakeVehicle,
                                                                      list[tuple[str, int]]]]:
    """A fake vehicle (100 items, not flying), a link to it (through a relay losing ``loss``
    each way, with duplicates and reordering, if given) and the mission items it sent and the
    item requests it heard, in order: ("out", seq) and ("in", seq)."""
    port = free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot=autopilot, capacity_items=100,
                    script=parse_script({}), fly=False).start()
    relay = None
    if loss:
        relay, port = lossy_relay(port, loss, seed=11)
    link = connect(f"udpout:127.0.0.1:{port}")
    recv, send_raw = link.recv, link.send_raw
    log: list[tuple[str, int]] = []

    def tap_recv(timeout_s: float) -> Any:
        m = recv(timeout_s)
        if m is not None and m.get_type() == "MISSION_REQUEST_INT":
            log.append(("in", int(m.seq)))
        return m

    def tap_send(m: Any) -> None:
        if m.get_type() == "MISSION_ITEM_INT":
            log.append(("out", int(m.seq)))
        send_raw(m)

    setattr(link, "recv", tap_recv)  # noqa: B010
    setattr(link, "send_raw", tap_send)  # noqa: B010
    try:
        yield link, v, log
    finally:
        link.close()
        if relay is not None:
            relay.stop()
        v.stop()


@pytest.mark.parametrize("ahead", [0, PX4_AHEAD])
def test_on_a_clean_link_each_item_goes_once_and_ahead_it_goes_before_its_request(
        ahead: int) -> None:
    """A clean link to a fake PX4: every item is sent exactly once either way. Without
    ``ahead`` each item follows its request; with it, every item after the first few went
    out before the vehicle asked for it."""
    with _tapped("px4") as (link, v, log):
        items = long_route(80)
        res = upload(link, items, verify=False, check_home=False, ahead=ahead)
        assert res.opaque_id == mission_crc32(items)
        assert compare_items(items, v.mission(), check_home=False) is None
        out = [s for d, s in log if d == "out"]
        assert sorted(out) == list(range(len(items)))
        early = sum(log.index(("out", k)) < log.index(("in", k)) for k in range(1, len(items)))
        assert early == (0 if ahead == 0 else len(items) - 1)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_an_item_not_asked_for_is_ignored_by_px4_and_nacked_by_ardupilot(
        autopilot: str) -> None:
    """During an upload, item 2 while item 0 is awaited: PX4 says nothing, ArduPilot answers
    MAV_MISSION_INVALID_SEQUENCE; both still take item 0 and ask for item 1."""
    with _tapped(autopilot) as (link, v, _log):
        items = long_route(5)
        link.send("mission_count", len(items), 0)

        assert int(next_message(link, "MISSION_REQUEST_INT", 3.0).seq) == 0
        link.send("mission_item_int", *item_args(items[2], 2, 0))
        ack = next_message(link, "MISSION_ACK", 0.5)
        if autopilot == "px4":
            assert ack is None
        else:
            assert ack is not None and int(ack.type) == mavlink.MAV_MISSION_INVALID_SEQUENCE
        link.send("mission_item_int", *item_args(items[0], 0, 0))
        req = next_message(link, "MISSION_REQUEST_INT", 3.0)
        while req is not None and int(req.seq) == 0:  # a re-request crossing item 0
            req = next_message(link, "MISSION_REQUEST_INT", 3.0)
        assert req is not None and int(req.seq) == 1


def test_sent_ahead_on_a_lossy_link_the_vehicle_holds_exactly_the_list() -> None:
    """20 % loss each way with duplicates and reordering: sent ahead, the upload ends with
    the vehicle holding exactly the list (its CRC32 acknowledged, or read back where the
    last ACK was lost), and some items were resent (the loss was there)."""
    with _tapped("px4", loss=0.2) as (link, v, log):
        items = long_route(100)
        res = upload(link, items, verify=False, check_home=False, ahead=PX4_AHEAD)
        assert res.opaque_id == mission_crc32(items) or res.verified
        assert compare_items(items, v.mission(), check_home=False) is None
        assert sum(d == "out" for d, _ in log) > len(items)


def test_progress_ends_the_back_off_a_bounded_number_of_times_without_a_sample() -> None:
    """``progressed`` ends a back-off (RTO back to the base), at most ``RESETS_UNSAMPLED``
    times in a row; after that the back-off grows until a clean sample, which allows it
    again."""
    est = RttEstimator()
    est.sample(0.005)
    base = est.rto(0.25)
    def expire(times: int) -> None:
        for _ in range(times):
            est.expired()

    for _ in range(RESETS_UNSAMPLED):
        expire(FREE_EXPIRIES + 1)
        assert est.rto(0.25) == pytest.approx(2 * base)
        est.progressed()
        assert est.rto(0.25) == pytest.approx(base)
    expire(FREE_EXPIRIES + 1)
    est.progressed()
    assert est.rto(0.25) == pytest.approx(2 * base)  # no longer ended
    est.expired()
    assert est.rto(0.25) == pytest.approx(4 * base)
    est.sample(0.005)  # a clean sample: the back-off ends, and progress may end it again
    assert est.backoff == 0
    est.expired()
    est.progressed()
    assert est.backoff == 0 and est.unsampled_resets == 1
