"""Our uploader against a vehicle none of us wrote: MAVSDK's MissionRawServer (the MAVSDK
team's C++ vehicle side of the mission protocol, pip package ``mavsdk``), over real UDP
loopback sockets, directly and through the lossy relay; and the replay of a recorded
MAVSDK exchange (sitl_fixtures/mavsdk_upload.tlog).

What MAVSDK reports it received (its incoming-mission callback) is compared field by field
with the file: success must mean exactly the file is on the vehicle.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path

import pytest

from harness.mavsdk_vehicle import (
    MavsdkVehicle,
    free_udp_port,
    mavsdk_version,
    sample_mission,
)
from stealthplan import link
from stealthplan.errors import LinkError
from stealthplan.formats import read_mission
from stealthplan.mission import (
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    Mission,
    MissionItem,
    deg_to_e7,
)
from stealthplan.vehicle import LossyRelay, load_script
from stealthplan.vehicle.replay import ReplayVehicle, read_tlog, recorded_uploads

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "sitl_fixtures"
GOLDEN = Path(__file__).resolve().parent / "data" / "golden"


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def assert_exact(sent: Sequence[MissionItem], got: Sequence[MissionItem],
                 mission_type: int) -> None:
    """``got`` is ``sent`` resequenced 0..n-1, every field as the wire carries it."""
    assert len(got) == len(sent)
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        assert b.seq == i
        assert (b.command, b.frame, b.current, b.autocontinue, b.mission_type) == \
            (a.command, a.frame, a.current, a.autocontinue, mission_type), i
        assert (b.param1, b.param2, b.param3, b.param4) == \
            (f32(a.param1), f32(a.param2), f32(a.param3), f32(a.param4)), i
        assert (b.lat_e7, b.lon_e7, b.alt_m) == (a.lat_e7, a.lon_e7, f32(a.alt_m)), i


def holds(vehicle: MavsdkVehicle, mission_type: int) -> tuple[str, tuple[MissionItem, ...]]:
    """The last list of ``mission_type`` MAVSDK reported, with its result."""
    for inc in reversed(vehicle.incoming):
        if inc.items and inc.items[0].mission_type == mission_type:
            return inc.result, inc.items
    raise AssertionError(f"MAVSDK reported no list of mission_type {mission_type}")


@pytest.fixture(scope="module")
def vehicle() -> Iterator[MavsdkVehicle]:
    with MavsdkVehicle(free_udp_port()) as v:
        yield v


@pytest.fixture(scope="module")
def conn(vehicle: MavsdkVehicle) -> Iterator[link.Link]:
    with link.connect(vehicle.url, timeout_s=5.0) as c:
        yield c


def upload_and_check(vehicle: MavsdkVehicle, conn: link.Link, mission: Mission) -> None:
    before = len(vehicle.incoming)
    report = link.upload_mission(conn, mission, verify=True, retries=3)
    assert all(r.verified for r in report.results)
    lists = [(MAV_MISSION_TYPE_MISSION, mission.items)]
    if mission.fence:
        lists.append((MAV_MISSION_TYPE_FENCE, mission.fence))
    # MAVSDK answers a MISSION_COUNT repeated while its transfer runs with BUSY (a count
    # resent because its answer came late, on a busy machine): only after one of our resends
    def settled() -> list:
        return [inc for inc in vehicle.incoming[before:] if inc.result != "BUSY"]

    assert vehicle.wait_for(lambda: len(settled()) >= len(lists), 5.0)
    new = settled()
    assert [inc.result for inc in new] == ["SUCCESS"] * len(lists)
    busy = len(vehicle.incoming) - before - len(new)
    assert busy == 0 or sum(r.resends for r in report.results) > 0
    for (mtype, items), inc in zip(lists, new, strict=True):
        assert_exact(items, inc.items, mtype)


def test_mavsdk_is_an_independent_autopilot(vehicle: MavsdkVehicle, conn: link.Link) -> None:
    assert int(mavsdk_version().split(".")[0]) >= 4
    hb = conn.vehicle_heartbeat
    # MAVSDK's own heartbeat (generic autopilot), not our fake vehicle's ArduPilot one
    assert (conn.target_system, conn.target_component) == (1, 1)
    assert (hb.type, hb.autopilot) == (0, 0)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_lands_exactly(vehicle: MavsdkVehicle, conn: link.Link, autopilot: str) -> None:
    mission = sample_mission(autopilot)  # type: ignore[arg-type]
    assert (mission.items[0].command == 16) == (autopilot == "ardupilot")  # home item or not
    upload_and_check(vehicle, conn, mission)
    # An independent read path: MAVSDK answers downloads from what it stored.
    got = link.download_mission(conn, retries=3)
    assert_exact(mission.items, got.items, MAV_MISSION_TYPE_MISSION)
    assert_exact(mission.fence, got.fence, MAV_MISSION_TYPE_FENCE)
    assert got.rally == ()


@pytest.mark.parametrize("name", ["ardupilot.waypoints", "px4.waypoints", "ardupilot.plan",
                                  "px4.plan"])
def test_golden_files_land_exactly(vehicle: MavsdkVehicle, conn: link.Link, name: str) -> None:
    mission = read_mission(GOLDEN / name, autopilot=name.split(".")[0])
    assert mission.items
    upload_and_check(vehicle, conn, mission)


def test_700_items(vehicle: MavsdkVehicle, conn: link.Link) -> None:
    items = [MissionItem(seq=i, command=16, frame=3, param2=float(i % 50),
                         lat_e7=deg_to_e7(36.5 + 1e-4 * i), lon_e7=deg_to_e7(-84.4 + 7e-5 * i),
                         alt_m=120.0 + 0.01 * i) for i in range(700)]
    upload_and_check(vehicle, conn, Mission(items=tuple(items)))


def test_replace_set_current_and_clear(vehicle: MavsdkVehicle, conn: link.Link) -> None:
    long, short = sample_mission("px4", waypoints=30), sample_mission("px4", waypoints=5)
    upload_and_check(vehicle, conn, replace(long, fence=()))
    upload_and_check(vehicle, conn, replace(short, fence=()))
    # the shorter upload replaced the longer one whole (no stale tail)
    assert_exact(short.items, link.download(conn, retries=3), MAV_MISSION_TYPE_MISSION)
    link.set_current(conn, 3, retries=3)
    assert vehicle.wait_for(lambda: vehicle.current_seqs[-1:] == [3], 2.0)
    link.clear(conn, MAV_MISSION_TYPE_MISSION, retries=3)
    assert vehicle.wait_for(lambda: vehicle.clears[-1:] == [MAV_MISSION_TYPE_MISSION], 2.0)
    assert link.download(conn, retries=3) == []


def settle(conn: link.Link, quiet_s: float = 1.2, limit_s: float = 20.0) -> None:
    """Read ``conn`` until MAVSDK has sent no mission message for ``quiet_s`` (a live
    transfer re-requests every 0.5 s), dropping what it sent while another ground station
    was talking to it."""
    end = time.monotonic() + limit_s
    quiet_until = time.monotonic() + quiet_s
    while time.monotonic() < min(quiet_until, end):
        msg = conn.recv(0.05)
        if msg is not None and msg.get_type().startswith("MISSION_"):
            quiet_until = time.monotonic() + quiet_s


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_through_lossy_relay(seed: int) -> None:
    # 20 % loss, 5 % duplicates each way between our uploader and MAVSDK: the upload (44
    # mission items and a fence) must succeed, with exactly the file on MAVSDK.
    old = replace(sample_mission("px4", waypoints=4), fence=())
    new = sample_mission("ardupilot", waypoints=40)
    script = replace(load_script(FIXTURES / "lossy_20.toml"), seed=seed)
    vport, rport = free_udp_port(), free_udp_port()
    with MavsdkVehicle(vport) as v, link.connect(v.url, timeout_s=5.0) as direct:
        upload_and_check(v, direct, old)
        # adaptive timeouts, offered items, the silence rule after the last item and the
        # read-back's walk back (issue 16): every seed lands (a LinkError fails the test)
        with LossyRelay(rport, ("127.0.0.1", vport), script) as relay:
            report = link.upload_mission(f"udpout:127.0.0.1:{rport}", new, verify=True,
                                         connect_timeout_s=10.0)
        assert relay.up.dropped + relay.down.dropped > 0
        assert [r.mission_type for r in report.results] == [MAV_MISSION_TYPE_MISSION,
                                                            MAV_MISSION_TYPE_FENCE]
        assert all(r.verified for r in report.results)
        for mtype, items in ((MAV_MISSION_TYPE_MISSION, new.items),
                             (MAV_MISSION_TYPE_FENCE, new.fence)):
            result, got = holds(v, mtype)
            assert result == "SUCCESS"
            assert_exact(items, got, mtype)
        # read back over the lossless link too, once MAVSDK's side of the transfer has ended
        settle(direct)
        for mtype, after in ((MAV_MISSION_TYPE_MISSION, new.items),
                             (MAV_MISSION_TYPE_FENCE, new.fence)):
            assert_exact(after, link.download(direct, mission_type=mtype), mtype)


# --------------------------------------------------------------------- the MAVSDK recording

RECORDING = FIXTURES / "mavsdk_upload.tlog"


def test_recording_is_mavsdks_side_of_our_upload() -> None:
    events = read_tlog(RECORDING)
    vehicle_msgs = [e.msg for e in events if e.from_vehicle]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in vehicle_msgs} == {(1, 1)}
    types = {m.get_type() for m in vehicle_msgs}
    # MAVSDK's own traffic: it pings the ground station, asks with MISSION_REQUEST_INT only
    assert {"PING", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT",
            "MISSION_ITEM_INT"} <= types
    assert "MISSION_REQUEST" not in types
    mission = sample_mission("ardupilot")
    got = recorded_uploads(RECORDING)
    assert_exact(mission.items, got[MAV_MISSION_TYPE_MISSION], MAV_MISSION_TYPE_MISSION)
    assert_exact(mission.fence, got[MAV_MISSION_TYPE_FENCE], MAV_MISSION_TYPE_FENCE)


def replay(mission: Mission) -> tuple[ReplayVehicle, LinkError | None]:
    port = free_udp_port()
    err: LinkError | None = None
    with ReplayVehicle(f"udpin:127.0.0.1:{port}", RECORDING, step_timeout_s=2.0) as stub:
        try:
            link.upload_mission(f"udpout:127.0.0.1:{port}", mission, retries=2,
                                connect_timeout_s=5.0)
        except LinkError as exc:
            err = exc
        stub.wait(5.0)
    return stub, err


def test_uploader_matches_mavsdk_recording() -> None:
    stub, err = replay(sample_mission("ardupilot"))
    assert err is None
    res = stub.result
    assert res.mismatches == []
    assert res.done and res.compared == res.expected > 100


def test_mavsdk_replay_catches_a_changed_item() -> None:
    mission = sample_mission("ardupilot")
    items = list(mission.items)
    items[7] = replace(items[7], lat_e7=items[7].lat_e7 + 3)
    stub, err = replay(replace(mission, items=tuple(items)))
    assert ("MISSION_ITEM_INT", "x") in {(m[1], m[2]) for m in stub.result.mismatches}
    # MAVSDK's recorded read-back holds the original, so verification fails at item 7
    assert err is not None and err.stage == "verify" and err.seq == 7
