"""Downloads from a PX4, whose side keeps a pointer (``mavlink_mission.cpp``
``handle_mission_request_both``): in SENDLIST it answers the request for the next item
(``_transfer_seq``) or the one it last sent ("again"), and any other aborts the transfer
(MAV_MISSION_ERROR, IDLE), after which requests are ignored without an answer until a new
MISSION_REQUEST_LIST. The fake PX4 does the same; the ground station never walks back on a
PX4 (that request would abort it) and begins again from MISSION_REQUEST_LIST when it did."""

from __future__ import annotations

from typing import Any

from conftest import free_port
from harness.messages import next_message
from harness.routes import long_route
from stealthplan.link import connect, upload
from stealthplan.link.download import download
from stealthplan.link.verify import compare_items
from stealthplan.mavlink import mavlink
from stealthplan.vehicle import FakeVehicle, parse_script


def _px4(items: int) -> tuple[FakeVehicle, Any]:
    port = free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", capacity_items=100,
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
        got = download(link)
        assert injected and v.downloads_aborted == 1
        assert compare_items(long_route(30), got, check_home=False) is None
    finally:
        link.close()
        v.stop()
