"""PX4 rolling windows verified by the vehicle's CRC32 (issue 25, ``WindowWrites.upload_ring``),
end to end over loopback against the fake vehicle's PX4 storage: a PX4 that returns the
ring's CRC32 as the MISSION_ACK's ``opaque_id`` has no window read back; one that returns a
wrong id, or none (a PX4 before the ids), has every window read back. Each flight is checked
item by item (``flown_as_route``).

Read-backs are counted where the ground station sends them: MISSION_REQUEST_LIST starts every
download (the start's, of what is on board, is the one a CRC-verified feed sends) and
MISSION_REQUEST_INT asks for each item of one."""

from __future__ import annotations

from typing import Any

import pytest

from harness.rolling_sim import NAV, Sim, flown_as_route
from harness.routes import long_route
from stealthplan.link import connect
from stealthplan.link.ring import Ring
from stealthplan.link.rolling import RollingReport, RollingUpload
from stealthplan.mavlink import mavlink

ROUTE_ITEMS, CAPACITY, TIME_SCALE = 160, 50, 40.0


@pytest.fixture
def sims():
    made: list[Sim] = []

    def make(*a: Any, **kw: Any) -> Sim:
        s = Sim(*a, **kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def _fly(sim: Sim, *, lose_acks: bool = False
         ) -> tuple[RollingReport, dict[str, int], list[str]]:
    """Feed the route; return the report, the messages the ground station sent by type,
    and the feed's log lines. ``lose_acks``: every MISSION_ACK ACCEPTED after the first
    ring's is lost on its way to the ground station."""
    route = long_route(ROUTE_ITEMS)
    link = connect(sim.url)
    sent: dict[str, int] = {}
    send_raw, recv = link.send_raw, link.recv
    accepted: list[int] = []

    def counted(msg: Any) -> None:
        sent[msg.get_type()] = sent.get(msg.get_type(), 0) + 1
        send_raw(msg)

    def losing(timeout_s: float) -> Any:
        m = recv(timeout_s)
        if (m is not None and m.get_type() == "MISSION_ACK"
                and int(m.type) == mavlink.MAV_MISSION_ACCEPTED):
            accepted.append(int(m.opaque_id))
            if len(accepted) > 1:
                return None
        return m

    setattr(link, "send_raw", counted)  # noqa: B010 (under the feed's own tap)
    if lose_acks:
        setattr(link, "recv", losing)  # noqa: B010
    log: list[str] = []
    try:
        rep = RollingUpload(link, route, log=log.append).run()
    finally:
        link.close()
    sim.fly_out(240.0)
    f = sim.vehicle.flight
    assert f is not None and f.done and f.holding is None
    assert flown_as_route(sim, route) == len([it for it in route[1:] if it.command in NAV])
    assert rep.windows > 3 and rep.crc_verified + rep.read_back_verified == rep.windows
    return rep, sent, log


@pytest.mark.slow
def test_px4_windows_verified_by_crc_are_not_read_back(sims) -> None:
    sim = sims("px4", CAPACITY, time_scale=TIME_SCALE)
    rep, sent, log = _fly(sim)
    # every window but the last, which holds the route's end and is read back as well
    # (issue 25: the last item on board, verified by read-back)
    assert rep.crc_verified == rep.windows - 1 and rep.crc_mismatches == 0
    assert rep.read_back_verified == 1
    # read back up to the route's last item and its hold (PX4 answers requests in order):
    # 17 of the 50 slots here, twice at most if a loaded machine made it time out; the
    # start's download of an empty vehicle asks for none
    prefix = Ring(CAPACITY).slot(ROUTE_ITEMS - 1) + 2
    assert prefix == 17
    assert prefix <= sent.get("MISSION_REQUEST_INT", 0) <= 2 * prefix
    assert 2 <= sent.get("MISSION_REQUEST_LIST", 0) <= 4
    assert not any("opaque_id" in line for line in log)


@pytest.mark.slow
def test_a_wrong_opaque_id_is_never_taken(sims) -> None:
    """A PX4 acknowledging each ring with an id that is not its CRC32 (the CRC xor 1): every
    window is read back, item by item, and says so; none is verified by the id. Skipping the
    comparison (any non-zero id taken) fails here: no window would be read back."""
    sim = sims("px4", CAPACITY, time_scale=TIME_SCALE, script={"vehicle": {"opaque_id": "wrong"}})
    rep, sent, log = _fly(sim)
    assert rep.crc_verified == 0 and rep.read_back_verified == rep.windows
    assert rep.crc_mismatches == rep.windows
    assert sent.get("MISSION_REQUEST_LIST", 0) >= 1 + rep.windows
    assert sent.get("MISSION_REQUEST_INT", 0) >= rep.windows * CAPACITY
    assert sum("not its CRC32" in line for line in log) == rep.windows


@pytest.mark.slow
def test_a_px4_without_opaque_id_is_read_back(sims) -> None:
    """A PX4 before the plan ids (its ACK's opaque_id 0, as over MAVLink 1 or from a dialect
    without the field): every window read back, as before the CRC check, the flight the same."""
    sim = sims("px4", CAPACITY, time_scale=TIME_SCALE, script={"vehicle": {"opaque_id": "none"}})
    rep, sent, log = _fly(sim)
    assert rep.crc_verified == 0 and rep.crc_mismatches == 0
    assert rep.read_back_verified == rep.windows
    assert sent.get("MISSION_REQUEST_LIST", 0) >= 1 + rep.windows
    assert sent.get("MISSION_REQUEST_INT", 0) >= rep.windows * CAPACITY
    assert not any("opaque_id" in line for line in log)


@pytest.mark.slow
def test_a_lost_ack_is_stood_in_for_by_the_plan_id(sims) -> None:
    """Every MISSION_ACK ACCEPTED after the first ring's lost: each later ring's upload ends
    unconfirmed, and the vehicle's plan id in MISSION_CURRENT (PX4's active mission CRC32)
    verifies it instead of a whole read-back (16-26 s at 20 % loss). Only the last window
    is read back, up to the route's end, as with its ACKs; dropping the plan-id check reads
    every window back and fails the request counts here."""
    sim = sims("px4", CAPACITY, time_scale=TIME_SCALE)
    rep, sent, log = _fly(sim, lose_acks=True)
    assert rep.crc_verified == rep.windows - 1 and rep.crc_mismatches == 0
    assert rep.read_back_verified == 1
    assert sum("is the vehicle's plan id" in line for line in log) == rep.windows - 1
    prefix = Ring(CAPACITY).slot(ROUTE_ITEMS - 1) + 2
    assert prefix <= sent.get("MISSION_REQUEST_INT", 0) <= 2 * prefix
    assert 2 <= sent.get("MISSION_REQUEST_LIST", 0) <= 4
