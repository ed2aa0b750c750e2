"""The fake vehicle's upload timers by autopilot (vehicle/protocol.py REREQUEST_S), seen on a
real pymavlink connection over a loopback socket."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest

from stealthplan.mavlink import mavlink


@contextmanager
def _ground_station(port: int) -> Iterator[tuple[Any, int, int]]:
    """A pymavlink connection to the fake vehicle on ``port``, its first heartbeat heard:
    (connection, the vehicle's system id, its component id)."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None
        yield m, hb.get_srcSystem(), hb.get_srcComponent()
    finally:
        m.close()


@pytest.mark.parametrize("autopilot, period_s", [("px4", 0.25), ("ardupilot", 1.0)])
def test_the_fake_vehicle_re_requests_at_its_autopilot_s_period(autopilot: str,
                                                                 period_s: float) -> None:
    """An upload left hanging after MISSION_COUNT: the fake re-requests item 0 at its
    autopilot's own period (PX4's MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT, 250 ms; ArduPilot's
    1 s), never sooner; the shortest gap near it (a busy machine lengthens some)."""
    from conftest import free_port
    from stealthplan.vehicle import FakeVehicle

    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot=autopilot, capacity_items=100), \
            _ground_station(port) as (m, sys_id, comp):
        m.mav.mission_count_send(sys_id, comp, 3, 0)
        times: list[float] = []
        deadline = time.monotonic() + 8.0
        while len(times) < 4 and time.monotonic() < deadline:
            r = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST"],
                             blocking=True, timeout=0.5)
            if r is not None and r.seq == 0:
                times.append(time.monotonic())
    gaps = np.diff(times)
    assert len(gaps) >= 2, times
    assert gaps.min() >= period_s * 0.9  # never sooner than its period
    # about its period: a busy machine lengthens some gaps, so the shortest one is compared
    assert gaps.min() < period_s + 0.6


def test_a_px4_gives_an_upload_up_as_px4_does() -> None:
    """PX4's give-up (``mavlink_mission.cpp`` ``send()``): 5 s after the last message of an
    upload it says "Operation timeout" in a STATUSTEXT and sends no MISSION_ACK; its
    _transfer_seq stays, so a late copy of the item before the one awaited is answered
    ACCEPTED with the CRC32 of the items received (not the list's), any other item
    MAV_MISSION_ERROR; and nothing was stored."""
    from conftest import free_port
    from stealthplan.link.verify import mission_crc32
    from stealthplan.mavlink.wire import item_args
    from stealthplan.mission import MissionItem
    from stealthplan.vehicle import FakeVehicle

    items = [MissionItem(seq=i, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                         frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         lat_e7=365_000_000 + 1000 * i, lon_e7=-844_000_000, alt_m=120.0)
             for i in range(5)]
    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", capacity_items=100) as v, \
            _ground_station(port) as (m, sys_id, comp):

        def send(seq: int) -> None:
            m.mav.mission_item_int_send(sys_id, comp, *item_args(items[seq], seq, 0))

        m.mav.mission_count_send(sys_id, comp, len(items), 0)
        sent: set[int] = set()
        deadline = time.monotonic() + 10.0
        while 3 not in sent and time.monotonic() < deadline:
            r = m.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=0.5)
            if r is not None and r.seq < 3:
                send(r.seq)
                sent.add(r.seq)
                last_item_t = time.monotonic()
            elif r is not None and r.seq == 3:
                sent.add(3)  # asked for item 3: answer nothing from now on
        assert 3 in sent
        said, acks = [], []
        deadline = time.monotonic() + 9.0
        while not said and time.monotonic() < deadline:
            msg = m.recv_match(type=["STATUSTEXT", "MISSION_ACK"], blocking=True,
                               timeout=0.5)
            if msg is not None and msg.get_type() == "STATUSTEXT":
                said.append((time.monotonic(), str(msg.text)))
            elif msg is not None:
                acks.append(int(msg.type))
        assert said and "Operation timeout" in said[0][1], said
        assert said[0][0] - last_item_t > 4.5  # its 5 s, from the last item it received
        assert acks == []  # PX4 sends no MISSION_ACK when it gives up
        send(2)  # the item before the one it awaited: ACCEPTED, with the partial CRC32
        ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED
        assert ack.opaque_id == mission_crc32(items[:3]) != mission_crc32(items)
        send(3)  # any other: it is in no transfer
        ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.type == mavlink.MAV_MISSION_ERROR
        assert v.mission() == []  # the upload never completed: nothing switched
