"""Replay the vehicle side of recorded exchanges (sitl_fixtures/*.tlog) and check our
uploader sends, field by field, what the recording holds."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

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
    for name, (_, make, _) in SESSIONS.items():
        mission = make()
        got = recorded_uploads(FIXTURES / f"{name}.tlog")
        assert link.compare_items(list(mission.items), got[0][: len(mission.items)]) is None \
            or SESSIONS[name][2]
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
