"""Downloads from a PX4, whose side keeps a pointer (``mavlink_mission.cpp``
``handle_mission_request_both``): in SENDLIST it answers the request for the next item
(``_transfer_seq``) or the one it last sent ("again"), and any other aborts the transfer
(MAV_MISSION_ERROR, IDLE), after which requests are ignored without an answer until a new
MISSION_REQUEST_LIST. The fake PX4 does the same; the ground station never walks back on a
PX4 (that request would abort it) and begins again from MISSION_REQUEST_LIST when it did."""

from __future__ import annotations

from typing import Any

import pytest

from conftest import free_port
from harness.messages import next_message
from harness.routes import long_route
from stealthplan.link import connect, upload
from stealthplan.link.download import PX4_ABORT_SAID, RESTART_AFTER, Download
from stealthplan.link.transfer import Budget, run
from stealthplan.link.verify import compare_items, read_back
from stealthplan.mavlink import mavlink
from stealthplan.mission import MAV_MISSION_TYPE_MISSION
from stealthplan.vehicle import FakeVehicle, LossyRelay, parse_script


def _px4(items: int, *, capacity: int = 100, port: int | None = None
         ) -> tuple[FakeVehicle, Any]:
    port = port or free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", capacity_items=capacity,
                    script=parse_script({}), fly=False).start()
    link = connect(f"udpout:127.0.0.1:{port}")
    upload(link, long_route(items), verify=False, check_home=False)
    return v, link


def test_fake_px4_answers_the_next_item_or_the_last_again_and_aborts_on_any_other() -> None:
    v, link = _px4(6)
    try:
        link.send("mission_request_list", 0)
        assert int(next_message(link, "MISSION_COUNT", 3.0).count) == 6
        for seq in (0, 1, 1, 2):  # the next, the next, again, the next
            link.send("mission_request_int", seq, 0)
            assert int(next_message(link, "MISSION_ITEM_INT", 3.0).seq) == seq
        link.send("mission_request_int", 0, 0)  # two behind its pointer: aborted
        ack = next_message(link, "MISSION_ACK", 3.0)
        assert ack is not None and int(ack.type) == mavlink.MAV_MISSION_ERROR
        said = next_message(link, "STATUSTEXT", 3.0)  # and says so, as PX4 does
        assert said is not None and PX4_ABORT_SAID in said.text
        assert int(said.severity) == mavlink.MAV_SEVERITY_CRITICAL
        assert v.downloads_aborted == 1
        link.send("mission_request_int", 3, 0)  # IDLE now: no answer
        assert next_message(link, "MISSION_ITEM_INT", 0.5) is None
        link.send("mission_request_list", 0)  # a new download starts from item 0
        assert int(next_message(link, "MISSION_COUNT", 3.0).count) == 6
        link.send("mission_request_int", 0, 0)
        assert int(next_message(link, "MISSION_ITEM_INT", 3.0).seq) == 0
    finally:
        link.close()
        v.stop()


def test_a_download_that_px4_aborted_begins_again_and_reads_the_whole_list() -> None:
    """A stale copy of an earlier request reaches the PX4 after item 12 was asked for (a
    reordered duplicate on the way up): it aborts; the download begins again from
    MISSION_REQUEST_LIST, walks up to the items it had and reads the rest, exactly."""
    v, link = _px4(30)
    send_raw = link.send_raw
    injected: list[int] = []

    def stale_copy(m: Any) -> None:
        send_raw(m)
        if (m.get_type() == "MISSION_REQUEST_INT" and int(m.seq) == 12 and not injected):
            injected.append(12)
            link.send("mission_request_int", 9, 0)  # behind the pointer: PX4 aborts

    setattr(link, "send_raw", stale_copy)  # noqa: B010
    try:
        t = Download(link, mission_type=MAV_MISSION_TYPE_MISSION, count_timeout_s=1.5,
                     item_timeout_s=0.25, retries=10, progress=None)
        run(t, Budget(30.0))
        # its MAV_MISSION_ERROR and its STATUSTEXT both arrive: one restart, not two
        assert injected and v.downloads_aborted == 1 and t.restarts == 1
        assert compare_items(long_route(30), t.items, check_home=False) is None
    finally:
        link.close()
        v.stop()


def test_an_abort_whose_ack_was_lost_is_heard_in_its_statustext() -> None:
    """The MAV_MISSION_ERROR of the abort is lost: PX4's STATUSTEXT after it starts the
    download again at once, not ``RESTART_AFTER`` timeouts later."""
    v, link = _px4(30)
    send_raw, recv = link.send_raw, link.recv
    injected: list[int] = []

    def stale_copy(m: Any) -> None:
        send_raw(m)
        if (m.get_type() == "MISSION_REQUEST_INT" and int(m.seq) == 12 and not injected):
            injected.append(12)
            link.send("mission_request_int", 9, 0)

    def no_error_ack(timeout_s: float) -> Any:
        m = recv(timeout_s)
        if m is not None and m.get_type() == "MISSION_ACK":
            return None if timeout_s <= 0 else recv(0.0)
        return m

    setattr(link, "send_raw", stale_copy)  # noqa: B010
    setattr(link, "recv", no_error_ack)  # noqa: B010
    timeouts: list[int] = []
    try:
        t = Download(link, mission_type=MAV_MISSION_TYPE_MISSION, count_timeout_s=1.5,
                     item_timeout_s=0.25, retries=10, progress=None)
        on_timeout = t.on_timeout

        def counted() -> Any:
            timeouts.append(t.tries)
            return on_timeout()

        setattr(t, "on_timeout", counted)  # noqa: B010
        run(t, Budget(30.0))
        assert injected and v.downloads_aborted == 1 and t.restarts == 1
        assert max(timeouts, default=0) < RESTART_AFTER - 1
        assert compare_items(long_route(30), t.items, check_home=False) is None
    finally:
        link.close()
        v.stop()


@pytest.mark.slow
def test_a_500_item_px4_read_back_at_20_percent_loss_is_exact() -> None:
    """PX4's default store, read back whole through a relay losing 20 % each way with
    duplicates and reordering (stale request copies abort it now and then). It failed 3
    times in 3: every 5 timeouts in a row (0.6 % of requests) began it again from item 0,
    and the walk back up kept the back-off of each lost answer."""
    items = long_route(500)
    port, rport = free_port(), free_port()
    v, link = _px4(500, capacity=500, port=port)
    link.close()
    script = parse_script({"seed": 3, "link": {"drop": 0.2, "duplicate": 0.05,
                                               "reorder": 0.05}})
    try:
        with LossyRelay(rport, ("127.0.0.1", port), script):
            link = connect(f"udpout:127.0.0.1:{rport}")
            try:
                r = read_back(link, items, check_home=False, attempts=1, timeout_s=120.0)
                assert r.exact, r.error
            finally:
                link.close()
    finally:
        v.stop()
