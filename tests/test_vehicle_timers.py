"""The fake vehicle's upload timers by autopilot (vehicle/protocol.py REREQUEST_S), seen on a
real pymavlink connection over a loopback socket."""

from __future__ import annotations

import time

import numpy as np
import pytest

from stealthplan.mavlink import mavlink


@pytest.mark.parametrize("autopilot, period_s", [("px4", 0.25), ("ardupilot", 1.0)])
def test_the_fake_vehicle_re_requests_at_its_autopilot_s_period(autopilot: str,
                                                                 period_s: float) -> None:
    """An upload left hanging after MISSION_COUNT: the fake re-requests item 0 at its
    autopilot's own period (PX4's MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT, 250 ms; ArduPilot's
    1 s), never sooner; the shortest gap near it (a busy machine lengthens some)."""
    from pymavlink import mavutil

    from conftest import free_port
    from stealthplan.vehicle import FakeVehicle

    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot=autopilot, capacity_items=100):
        m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        try:
            m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None
            m.mav.mission_count_send(hb.get_srcSystem(), hb.get_srcComponent(), 3, 0)
            times: list[float] = []
            deadline = time.monotonic() + 8.0
            while len(times) < 4 and time.monotonic() < deadline:
                r = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST"],
                                 blocking=True, timeout=0.5)
                if r is not None and r.seq == 0:
                    times.append(time.monotonic())
        finally:
            m.close()
    gaps = np.diff(times)
    assert len(gaps) >= 2, times
    assert gaps.min() >= period_s * 0.9  # never sooner than its period
    # about its period: a busy machine lengthens some gaps, so the shortest one is compared
    assert gaps.min() < period_s + 0.6
