"""Replay the vehicle side of recorded exchanges (sitl_fixtures/*.tlog) and check our
uploader sends, field by field, what the recording holds.

The recordings are regression locks of our own exchanges (our uploader against our fake
vehicle, see sitl_fixtures/README.md): replaying them says the uploader still does what it
did. Beside them, an independent oracle reads each tlog with pymavlink's own log reader
(``mavutil.mavlink_connection`` on the file, not our ``read_tlog``) and checks the exchange
against the MAVLink mission protocol and the session's mission values."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavutil

from conftest import free_port
from harness.record_fixtures import SESSIONS
from stealthplan import link
from stealthplan.errors import LinkError
from stealthplan.mission import Mission
from stealthplan.vehicle.replay import ReplayVehicle, read_tlog, recorded_uploads

FIXTURES = Path(__file__).resolve().parent.parent / "sitl_fixtures"




def replay(name: str, mission: Mission) -> tuple[ReplayVehicle, LinkError | None]:
    port = free_port()
    err: LinkError | None = None
    with ReplayVehicle(f"udpin:127.0.0.1:{port}", FIXTURES / f"{name}.tlog",
                       step_timeout_s=2.0) as stub:
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5) as conn:
            try:
                link.upload_mission(conn, mission, retries=2)
            except LinkError as exc:
                err = exc
        stub.wait(5.0)
    return stub, err


@pytest.mark.parametrize("name", sorted(SESSIONS))
def test_uploader_matches_recording(name: str) -> None:
    _, make, fails = SESSIONS[name]
    mission = make()
    stub, err = replay(name, mission)
    res = stub.result
    assert res.mismatches == []
    assert res.done and res.compared == res.expected > 0
    assert (err is not None) == fails
    if fails:
        assert err is not None and err.result == "MAV_MISSION_INVALID_PARAM1" and err.seq == 7


def test_recordings_hold_the_session_missions() -> None:
    for name, (_, make, fails) in SESSIONS.items():
        mission = make()
        got = recorded_uploads(FIXTURES / f"{name}.tlog")
        # the whole list; the NACK session sent items 0-7 and the vehicle refused item 7
        want = list(mission.items[:8] if fails else mission.items)
        assert link.compare_items(want, got[0]) is None, name
        if mission.fence:
            assert link.compare_items(list(mission.fence), got[1]) is None
    events = read_tlog(FIXTURES / "duplicated_requests.tlog")
    requests = [e.msg.seq for e in events
                if e.from_vehicle and e.msg.get_type() == "MISSION_REQUEST_INT"]
    assert len(requests) > len(set(requests))  # the recording really repeats requests


def test_replay_catches_a_changed_item() -> None:
    _, make, _ = SESSIONS["upload_verify"]
    mission = make()
    items = list(mission.items)
    items[5] = replace(items[5], alt_m=items[5].alt_m + 1.0)
    stub, err = replay("upload_verify", Mission(items=tuple(items)))
    fields = {(m[1], m[2]) for m in stub.result.mismatches}
    assert ("MISSION_ITEM_INT", "z") in fields
    # and the read-back from the recording (the original mission) fails verification too
    assert err is not None and err.stage == "verify" and err.seq == 5


def _tlog_messages(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := log.recv_match(blocking=False)) is not None:
            out.append(m)
    finally:
        log.close()
    return out


@pytest.mark.parametrize("name", sorted(SESSIONS))
def test_recording_by_mavutil_follows_the_mission_protocol(name: str) -> None:
    """pymavlink's tlog reader parses every packet (no BAD_DATA, times in order); for each
    list the ground station sent MISSION_COUNT with the session's length and each item only
    after the vehicle asked for it, with the session mission's values on the wire, and the
    vehicle's last MISSION_ACK is ACCEPTED (or, for the NACK session, the recorded error)."""
    msgs = _tlog_messages(FIXTURES / f"{name}.tlog")
    assert msgs and not [m for m in msgs if m.get_type() == "BAD_DATA"]
    times = [m._timestamp for m in msgs]
    assert times == sorted(times)
    _, make, fails = SESSIONS[name]
    mission = make()
    lists = [(0, mission.items)] + ([(1, mission.fence)] if mission.fence else [])
    mav = mavutil.mavlink
    for mtype, want in lists:
        mine = [m for m in msgs if getattr(m, "mission_type", 0) == mtype]
        gcs = [m for m in mine if m.get_srcSystem() == 255]
        veh = [m for m in mine if m.get_srcSystem() == 1]
        counts = [m.count for m in gcs if m.get_type() == "MISSION_COUNT"]
        assert counts and set(counts) == {len(want)}, (mtype, counts)
        requested: set[int] = set()
        sent: dict[int, object] = {}
        for m in mine:
            t = m.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.get_srcSystem() == 1:
                requested.add(m.seq)
            elif t == "MISSION_ITEM_INT" and m.get_srcSystem() == 255 and m.seq not in sent:
                assert m.seq in requested, (mtype, m.seq)
                sent[m.seq] = m
        acks = [m.type for m in veh if m.get_type() == "MISSION_ACK"]
        if fails:
            assert acks[-1] == mav.MAV_MISSION_INVALID_PARAM1 and max(sent) == 7
        else:
            assert acks[-1] == mav.MAV_MISSION_ACCEPTED
            assert sorted(sent) == list(range(len(want)))
        for seq, m in sent.items():
            it = want[seq]
            assert (m.command, m.frame, m.x, m.y) == (it.command, it.frame, it.lat_e7,
                                                      it.lon_e7), (mtype, seq)
            assert m.z == pytest.approx(it.alt_m, abs=1e-4)
            assert [m.param1, m.param2, m.param3, m.param4] == pytest.approx(
                [it.param1, it.param2, it.param3, it.param4], abs=1e-6)
