"""The ground-station link against the fake vehicle over real loopback sockets (udp, tcp).

Every outcome is either success with exactly the uploaded content on the vehicle, or a
LinkError that names what failed; never success with different content.
"""

from __future__ import annotations

import re
import socket
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from conftest import free_port
from stealthplan import link
from stealthplan.errors import InputError, LinkError
from stealthplan.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    Mission,
    MissionItem,
    deg_to_e7,
)
from stealthplan.vehicle import FakeVehicle, FaultScript, load_script, parse_script

FIXTURES = Path(__file__).resolve().parent.parent / "sitl_fixtures"

# Short protocol timeouts keep the suite fast; the vehicle re-requests as ArduPilot does,
# only quicker.
FAST = {"item_timeout_s": 0.08, "count_timeout_s": 0.3, "retries": 10}


def fast_vehicle(script: FaultScript) -> FaultScript:
    return replace(script, vehicle=replace(script.vehicle, rerequest_s=0.3, give_up_s=3.0))




def make_items(n: int, *, lat0: float = 36.52, lon0: float = -84.38) -> list[MissionItem]:
    """An ArduPilot-layout mission: home, takeoff, change speed, waypoints, RTL."""
    out = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL,
                    lat_e7=deg_to_e7(lat0), lon_e7=deg_to_e7(lon0), alt_m=312.5),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    param1=12.0, alt_m=80.0),
        MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION,
                    param1=0.0, param2=25.0, param3=-1.0),
    ]
    for i in range(3, n - 1):
        out.append(MissionItem(
            seq=i, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            lat_e7=deg_to_e7(lat0 + 0.0013 * i), lon_e7=deg_to_e7(lon0 + 0.00091 * i * (-1) ** i),
            alt_m=80.0 + 0.37 * i, param2=0.1 * i,
        ))
    out.append(MissionItem(seq=n - 1, command=MAV_CMD_NAV_RETURN_TO_LAUNCH,
                           frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
    return out[:n]


def fence_items() -> list[MissionItem]:
    pts = [(36.50, -84.40), (36.50, -84.30), (36.60, -84.30), (36.60, -84.40)]
    return [MissionItem(seq=i, command=MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                        frame=MAV_FRAME_GLOBAL_INT, param1=4.0, lat_e7=deg_to_e7(a),
                        lon_e7=deg_to_e7(b), mission_type=MAV_MISSION_TYPE_FENCE)
            for i, (a, b) in enumerate(pts)]


def rally_items() -> list[MissionItem]:
    return [MissionItem(seq=0, command=MAV_CMD_NAV_RALLY_POINT,
                        frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat_e7=deg_to_e7(36.55),
                        lon_e7=deg_to_e7(-84.35), alt_m=120.0,
                        mission_type=MAV_MISSION_TYPE_RALLY)]


def assert_holds_exactly(vehicle: FakeVehicle, items: list[MissionItem], mtype: int) -> None:
    held = vehicle.mission(mtype)
    assert len(held) == len(items)
    for a, b in zip(items, held, strict=True):
        assert (a.command, a.frame, a.lat_e7, a.lon_e7, a.autocontinue) == (
            b.command, b.frame, b.lat_e7, b.lon_e7, b.autocontinue)
        assert abs(a.alt_m - b.alt_m) < 1e-4
        for p in ("param1", "param2", "param3", "param4"):
            assert abs(getattr(a, p) - getattr(b, p)) < 1e-5


HOLDS = re.compile(r"the vehicle holds (exactly this mission|\d+ mission items)")


def same(want: list[MissionItem], got: list[MissionItem]) -> bool:
    return link.compare_items(want, got) is None


def assert_failure_left(vehicle: FakeVehicle, err: LinkError, *, previous: list[MissionItem],
                        new: list[MissionItem]) -> list[MissionItem]:
    """After a failed upload, once the vehicle's side has ended: it holds its previous
    mission or exactly the new one (atomic storage: never a mix), or nothing if the error
    says it was cleared; and what the error says it holds (read back) is what it holds.
    Returns what it holds."""
    assert vehicle.wait_idle(15.0)
    held = vehicle.mission()
    msg = str(err)
    if "cleared the mission, then" in msg:
        assert held == [], msg
    else:
        assert same(previous, held) or same(new, held) or (
            "clearing failed" in msg and held == []), msg
    claims = HOLDS.findall(msg)
    if claims and claims[-1] == "exactly this mission":
        assert same(new, held), msg
    elif claims:
        assert len(held) == int(claims[-1].split()[0]) and not same(new, held), msg
    return held


@pytest.fixture
def udp_vehicle():
    started: list[FakeVehicle] = []

    def make(script: FaultScript | None = None, **kw: object) -> tuple[FakeVehicle, str]:
        port = free_port()
        v = FakeVehicle(f"udpin:127.0.0.1:{port}",
                        script=fast_vehicle(script or FaultScript()), **kw).start()
        started.append(v)
        return v, f"udpout:127.0.0.1:{port}"

    yield make
    for v in started:
        v.stop()


def wait_boot_time(conn: link.Link, boot_ms: int, timeout_s: float = 10.0) -> None:
    """Read ``conn`` until the vehicle's SYSTEM_TIME says it has been up ``boot_ms``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv(deadline - time.monotonic())
        if msg is not None and msg.get_type() == "SYSTEM_TIME" and msg.time_boot_ms >= boot_ms:
            return
    raise AssertionError(f"the vehicle did not report {boot_ms} ms since boot")


# ------------------------------------------------------------------ end to end


def test_upload_mission_fence_rally_verify_download_udp(udp_vehicle) -> None:
    vehicle, url = udp_vehicle()
    items = make_items(30)
    mission = Mission(items=tuple(items), fence=tuple(fence_items()), rally=tuple(rally_items()))
    seen: list[tuple[int, int]] = []
    report = link.upload_mission(url, mission, progress=lambda s, n: seen.append((s, n)), **FAST)
    assert [r.mission_type for r in report.results] == [0, 1, 2]
    assert all(r.verified for r in report.results)
    assert report.items == 35
    assert seen[-1] == (35, 35) and all(n == 35 for _, n in seen)
    assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
    assert_holds_exactly(vehicle, fence_items(), MAV_MISSION_TYPE_FENCE)
    assert_holds_exactly(vehicle, rally_items(), MAV_MISSION_TYPE_RALLY)
    with link.connect(url, timeout_s=5) as conn:
        assert (conn.target_system, conn.target_component) == (1, 1)
        assert conn.vehicle_heartbeat.type == 1  # MAV_TYPE_FIXED_WING
        got = link.download(conn, **FAST)
        assert link.compare_items(items, got) is None
        assert [it.seq for it in got] == list(range(30))
        link.clear(conn, MAV_MISSION_TYPE_FENCE)
        assert vehicle.mission(MAV_MISSION_TYPE_FENCE) == []
        assert link.download(conn, mission_type=MAV_MISSION_TYPE_FENCE, **FAST) == []
        link.set_current(conn, 4)
        assert vehicle.current_seq == 4


def test_upload_over_tcp() -> None:
    port = free_port(socket.SOCK_STREAM)
    with FakeVehicle(f"tcpin:127.0.0.1:{port}", script=fast_vehicle(FaultScript())) as vehicle:
        items = make_items(12)
        with link.connect(f"tcp:127.0.0.1:{port}", timeout_s=5) as conn:
            result = link.upload(conn, items, **FAST)
        assert result.verified and result.count == 12 and result.requests == 12
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)


def test_empty_upload_clears(udp_vehicle) -> None:
    vehicle, url = udp_vehicle()
    with link.connect(url, timeout_s=5) as conn:
        link.upload(conn, make_items(6), **FAST)
        assert len(vehicle.mission()) == 6
        link.upload(conn, [], **FAST)
    assert vehicle.mission() == []


def test_connect_times_out_without_vehicle() -> None:
    with pytest.raises(LinkError) as err:
        link.connect(f"udpout:127.0.0.1:{free_port()}", timeout_s=0.5)
    assert err.value.stage == "connect" and err.value.result == "timeout"
    assert "heartbeat" in str(err.value)


def test_explicit_target_ids_are_used(udp_vehicle) -> None:
    vehicle, url = udp_vehicle()
    with pytest.raises(LinkError):
        link.connect(url, timeout_s=0.5, target_system=7)  # nobody is system 7
    with link.connect(url, timeout_s=5, target_system=1, target_component=1) as conn:
        link.upload(conn, make_items(5), **FAST)
    assert len(vehicle.mission()) == 5


# ------------------------------------------------------------------ fault matrix


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_lossy_link_gives_exact_mission(udp_vehicle, seed: int) -> None:
    """20 % loss each way, with retries to spare: the upload succeeds, the vehicle holds
    exactly the file, and the link did have to recover (it resent items), which shows the
    faults were there. A failing upload on a lossy link is the next test's case."""
    script = replace(load_script(FIXTURES / "lossy_20.toml"), seed=seed)
    vehicle, url = udp_vehicle(script)
    items = make_items(25)
    with link.connect(url, timeout_s=10) as conn:
        result = link.upload(conn, items, **FAST)
    assert result.verified and result.count == 25
    assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
    assert result.resends > 0  # losses were there, and recovered from


@pytest.mark.parametrize("clear_on_failure", [False, True])
def test_lossy_failure_keeps_previous_or_clears(clear_on_failure: bool) -> None:
    """An upload that fails on a lossy link (its overall timeout is too short for 200 items
    at 20 % loss: they took 3.7-4.3 s; 60 items, as here before, sometimes went up within the
    0.6 s once a request's first two timeouts stopped doubling, ``rtt.FREE_EXPIRIES``): the
    vehicle keeps the mission it had, or with ``clear_on_failure`` holds none, and the
    error's read-back says which."""
    from stealthplan.vehicle import LossyRelay

    vport, rport = free_port(), free_port()
    script = replace(load_script(FIXTURES / "lossy_20.toml"), seed=7)
    previous, new = make_items(6, lat0=35.0), make_items(200)
    with FakeVehicle(f"udpin:127.0.0.1:{vport}", script=fast_vehicle(FaultScript())) as vehicle, \
            LossyRelay(rport, ("127.0.0.1", vport), script) as relay:
        link.upload_mission(f"udpout:127.0.0.1:{vport}", Mission(items=tuple(previous)), **FAST)
        assert same(previous, vehicle.mission())
        with pytest.raises(LinkError) as err:
            link.upload_mission(f"udpout:127.0.0.1:{rport}", Mission(items=tuple(new)),
                                timeout_s=0.6, clear_on_failure=clear_on_failure, **FAST)
        assert relay.up.dropped + relay.down.dropped > 0
    assert err.value.result == "timeout"
    held = assert_failure_left(vehicle, err.value, previous=previous, new=new)
    msg = str(err.value)
    if clear_on_failure:
        assert "cleared the mission, then read back, the vehicle holds 0 mission items" in msg
        assert held == []
    else:
        assert "read back, the vehicle holds 6 mission items" in msg
        assert same(previous, held)


NACK_CODES = [c for c in range(1, 16) if c not in (4, 13)]


@pytest.mark.parametrize("code", NACK_CODES)
def test_each_nack_code_is_fatal_and_named(udp_vehicle, code: int) -> None:
    script = parse_script({"vehicle": {"nack_at": 4, "nack_code": code}})
    vehicle, url = udp_vehicle(script)
    previous = make_items(6, lat0=35.0)
    with link.connect(url, timeout_s=5) as conn:
        vehicle.script = FaultScript()  # let the first upload through
        link.upload(conn, previous, **FAST)
        vehicle.script = fast_vehicle(script)
        with pytest.raises(LinkError) as err:
            link.upload(conn, make_items(10), **FAST)
    name = link.result_name(code)
    assert err.value.result == name
    assert err.value.seq == 4 and err.value.stage == "item"
    assert name in str(err.value) and "item 4" in str(err.value)
    assert "previous mission" in str(err.value)
    assert_holds_exactly(vehicle, previous, MAV_MISSION_TYPE_MISSION)


def test_scripted_invalid_sequence_nack_does_not_pass_as_success(udp_vehicle) -> None:
    # A vehicle that answers INVALID_SEQUENCE and then drops the transfer: the GCS goes on
    # (ArduPilot sends that code mid-transfer) but must not report success.
    vehicle, url = udp_vehicle(parse_script({"vehicle": {"nack_at": 3, "nack_code": 13}}))
    with link.connect(url, timeout_s=5) as conn, pytest.raises(LinkError) as err:
        link.upload(conn, make_items(8), **FAST)
    assert err.value.seq == 3
    assert vehicle.mission() == []


def test_nack_fixture_names_code_and_item(udp_vehicle) -> None:
    vehicle, url = udp_vehicle(load_script(FIXTURES / "nack_param1.toml"))
    with pytest.raises(LinkError) as err:
        link.upload_mission(url, Mission(items=tuple(make_items(12))), **FAST)
    msg = str(err.value)
    assert "vehicle rejected mission item 7 (MAV_MISSION_INVALID_PARAM1)" in msg
    assert "read back, the vehicle holds 0 mission items" in msg
    assert_failure_left(vehicle, err.value, previous=[], new=make_items(12))
    assert vehicle.mission() == []


def test_no_space(udp_vehicle) -> None:
    vehicle, url = udp_vehicle(load_script(FIXTURES / "no_space.toml"))
    with link.connect(url, timeout_s=5) as conn:
        link.upload(conn, make_items(50), **FAST)  # exactly at the limit
        with pytest.raises(LinkError) as err:
            link.upload(conn, make_items(51), **FAST)
    assert err.value.result == "MAV_MISSION_NO_SPACE" and err.value.stage == "count"
    assert "no space for 51" in str(err.value)
    assert len(vehicle.mission()) == 50


def test_reboot_mid_transfer_reports_what_vehicle_holds(udp_vehicle) -> None:
    script = load_script(FIXTURES / "reboot_40.toml")
    script = replace(script, vehicle=replace(script.vehicle, reboot_at=8, reboot_s=0.3))
    vehicle, url = udp_vehicle(script)
    with link.connect(url, timeout_s=5) as conn:
        wait_boot_time(conn, 1300)  # a vehicle that has been up a while (boot time > 1 s)
        with pytest.raises(LinkError) as err:
            link.upload_mission(conn, Mission(items=tuple(make_items(15))), **FAST)
    msg = str(err.value)
    assert vehicle.reboots == 1
    assert "rebooted" in msg and "item 8" in msg
    assert "the vehicle holds 0 mission items" in msg
    assert_failure_left(vehicle, err.value, previous=[], new=make_items(15))
    assert vehicle.mission() == []


def test_reboot_with_in_place_storage_and_clear_on_failure(udp_vehicle) -> None:
    script = parse_script({"vehicle": {"storage": "in_place", "nack_at": 5,
                                       "nack_code": "MAV_MISSION_INVALID_PARAM7"}})
    vehicle, url = udp_vehicle(script)
    with link.connect(url, timeout_s=5) as conn:
        with pytest.raises(LinkError) as err:
            link.upload_mission(conn, Mission(items=tuple(make_items(9))), **FAST)
        # In-place storage kept the 5 items before the rejected one: the read-back says so
        # instead of the protocol's promise that the previous mission is kept.
        assert "the vehicle holds 5 mission items" in str(err.value)
        assert len(vehicle.mission()) == 5
        with pytest.raises(LinkError) as err2:
            link.upload_mission(conn, Mission(items=tuple(make_items(9))),
                                clear_on_failure=True, **FAST)
    assert "cleared the mission, then read back, the vehicle holds 0 mission items" in str(
        err2.value)
    assert vehicle.mission() == []


def test_legacy_mission_request(udp_vehicle) -> None:
    vehicle, url = udp_vehicle(load_script(FIXTURES / "legacy_requests.toml"))
    items = make_items(20)
    with link.connect(url, timeout_s=5) as conn:
        result = link.upload(conn, items, **FAST)
    assert result.verified and result.requests >= 20
    assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)


def test_silent_vehicle_times_out_and_heartbeats_keep_going(udp_vehicle) -> None:
    vehicle, url = udp_vehicle(load_script(FIXTURES / "silent.toml"))
    with link.connect(url, timeout_s=5) as conn:
        before = vehicle.gcs_heartbeats
        t0 = time.monotonic()
        with pytest.raises(LinkError) as err:
            link.upload(conn, make_items(5), count_timeout_s=0.5, retries=4)
        elapsed = time.monotonic() - t0
    assert err.value.stage == "count" and err.value.result == "timeout"
    assert "no answer to MISSION_COUNT after 4 retries" in str(err.value)
    assert vehicle.mission() == []
    # about 2.5 s of transfer: GCS heartbeats went on at 1 Hz meanwhile
    assert vehicle.gcs_heartbeats - before >= int(elapsed) - 1 >= 1


def test_overall_timeout_bounds_upload(udp_vehicle) -> None:
    script = parse_script({"link": {"drop": 0.5}, "seed": 5})
    vehicle, url = udp_vehicle(script)
    with link.connect(url, timeout_s=10) as conn:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as err:
            link.upload(conn, make_items(200), timeout_s=1.0, **FAST)
        assert time.monotonic() - t0 < 5.0
    assert err.value.result == "timeout"
    assert "timed out after 1 s" in str(err.value) or "retries" in str(err.value)
    assert_failure_left(vehicle, err.value, previous=[], new=make_items(200))
    assert vehicle.mission() == []  # 200 items cannot have landed within 1 s


def test_verify_catches_what_the_ack_hides(udp_vehicle) -> None:
    vehicle, url = udp_vehicle(load_script(FIXTURES / "corrupt_storage.toml"))
    items = make_items(8)
    with link.connect(url, timeout_s=5) as conn:
        with pytest.raises(LinkError) as err:
            link.upload(conn, items, **FAST)
        assert err.value.stage == "verify" and err.value.result == "mismatch"
        assert err.value.seq == 3 and "lat_e7" in str(err.value)
        # the vehicle holds the corrupted list the read-back found, which the error says
        assert len(vehicle.mission()) == 8 and not same(items, vehicle.mission())
        assert "holds 8 mission items that are not this file" in str(err.value)
        # --no-verify trusts the ACK, which is all it promises
        assert not link.upload(conn, items, verify=False, **FAST).verified


# ------------------------------------------------------------------ comparison rules


def _wp(**kw: object) -> MissionItem:
    base = dict(seq=1, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                lat_e7=365200000, lon_e7=-843800000, alt_m=100.0, param2=2.5)
    base.update(kw)
    return MissionItem(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize("a,b", [(MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT),
                                 (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
                                 (MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)])
def test_equivalent_frames_match(a: int, b: int) -> None:
    assert link.item_difference(_wp(frame=a), _wp(frame=b)) is None


def test_tolerances() -> None:
    ref = _wp()
    assert link.item_difference(ref, _wp(frame=MAV_FRAME_GLOBAL_INT)) is not None
    assert link.item_difference(ref, _wp(lat_e7=365200001)) is None
    assert "lat_e7" in (link.item_difference(ref, _wp(lat_e7=365200002)) or "")
    assert "lon_e7" in (link.item_difference(ref, _wp(lon_e7=-843800002)) or "")
    assert link.item_difference(ref, _wp(alt_m=100.009)) is None
    assert "altitude" in (link.item_difference(ref, _wp(alt_m=100.02)) or "")
    assert link.item_difference(_wp(param2=0.1), _wp(param2=float.fromhex("0x1.99999ap-4")))\
        is None  # the same float32
    assert "param2" in (link.item_difference(ref, _wp(param2=2.5001)) or "")
    assert "command" in (link.item_difference(ref, _wp(command=17)) or "")
    assert link.compare_items([ref], [ref, ref]) == (1, "the vehicle holds 2 items, the file has 1")


# ------------------------------------------------------------------ fault scripts


def test_fixture_scripts_all_load() -> None:
    names = sorted(p.stem for p in FIXTURES.glob("*.toml"))
    assert {"lossy_20", "nack_param1", "no_space", "reboot_40", "legacy_requests",
            "silent"} <= set(names)
    for p in FIXTURES.glob("*.toml"):
        assert load_script(p).name == p.stem
    assert load_script(FIXTURES / "nack_param1.toml").vehicle.nack_code == 6


@pytest.mark.parametrize("text,key", [
    ("[link]\ndrop = 1.5\n", "link.drop"),
    ("[link]\nloss = 0.1\n", "link.loss"),
    ("[to_vehicle]\nduplicate = 'x'\n", "to_vehicle.duplicate"),
    ("[vehicle]\nnack_code = 'MAV_MISSION_BOGUS'\n", "vehicle.nack_code"),
    ("[vehicle]\nnack_at = -1\n", "vehicle.nack_at"),
    ("[vehicle]\nstorage = 'ram'\n", "vehicle.storage"),
    ("[vehicle]\nsilent = 1\n", "vehicle.silent"),
    ("colour = 'red'\n", "colour"),
])
def test_bad_scripts_name_file_and_key(tmp_path: Path, text: str, key: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InputError) as err:
        load_script(p)
    assert err.value.file == str(p) and err.value.key == key
    assert str(err.value).startswith(f"{p}: {key}: ")


def test_unreadable_script(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        load_script(tmp_path / "missing.toml")
    assert err.value.file == str(tmp_path / "missing.toml")
    (tmp_path / "x.toml").write_text("seed = = 3")
    with pytest.raises(InputError):
        load_script(tmp_path / "x.toml")


def test_download_mission_reads_all_lists(udp_vehicle) -> None:
    vehicle, url = udp_vehicle()
    mission = Mission(items=tuple(make_items(10)), fence=tuple(fence_items()),
                      rally=tuple(rally_items()))
    link.upload_mission(url, mission, **FAST)
    got = link.download_mission(url, **FAST)
    assert link.compare_items(list(mission.items), list(got.items)) is None
    assert link.compare_items(list(mission.fence), list(got.fence)) is None
    assert link.compare_items(list(mission.rally), list(got.rally)) is None
    assert got.home_lat_deg == mission.items[0].lat_deg


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_through_lossy_relay(seed: int) -> None:
    # The faults live in a relay between two real sockets, not in the vehicle.
    from stealthplan.vehicle import LossyRelay

    vport, rport = free_port(), free_port()
    script = replace(load_script(FIXTURES / "lossy_20.toml"), seed=seed)
    with FakeVehicle(f"udpin:127.0.0.1:{vport}", script=fast_vehicle(FaultScript())) as vehicle, \
            LossyRelay(rport, ("127.0.0.1", vport), script) as relay:
        items = make_items(40)
        report = link.upload_mission(f"udpout:127.0.0.1:{rport}", Mission(items=tuple(items)),
                                     **FAST)
        assert all(r.verified for r in report.results)
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
        assert relay.up.dropped + relay.down.dropped > 0


@pytest.mark.parametrize("resync", [True, False])
def test_a_stray_start_byte_does_not_swallow_the_download(resync: bool,
                                                          monkeypatch) -> None:
    """A lone 0xFD reaching the vehicle (a frame cut to one byte) makes its parser read the
    next 265 bytes as one frame: sixteen 16-byte requests. The zero bytes of
    ``Link.resync`` after two unanswered requests end that phantom frame; without them the
    download runs out of retries."""
    from stealthplan.link import transfer

    if not resync:
        monkeypatch.setattr(transfer, "RESYNC_AFTER", 10**6)
    port = free_port()
    items = make_items(30)
    with FakeVehicle(f"udpin:127.0.0.1:{port}", script=fast_vehicle(FaultScript())) as v:
        lk = link.connect(f"udpout:127.0.0.1:{port}")
        try:
            link.upload(lk, items, verify=False, **FAST)
            lk.conn.write(b"\xfd")  # the stray start marker, alone in its datagram
            if resync:
                got = link.download(lk, **{**FAST, "retries": 5})
                assert same(items, got) and lk.stats.resyncs >= 1
            else:
                with pytest.raises(LinkError, match="after 5 retries"):
                    link.download(lk, **{**FAST, "retries": 5})
        finally:
            lk.close()
        assert same(items, v.mission())


def test_slot_read_back_resyncs_after_silent_rounds() -> None:
    """The rolling feed's read-back (MISSION_REQUEST_INT per slot, not ``transfer.run``)
    resyncs the same way: after a stray 0xFD, two rounds of requests vanish into the
    phantom frame, the third is preceded by the zero bytes; on a clean link none is sent."""
    from stealthplan.link.slots import read_slots

    port = free_port()
    items = make_items(30)
    with FakeVehicle(f"udpin:127.0.0.1:{port}", script=fast_vehicle(FaultScript())):
        lk = link.connect(f"udpout:127.0.0.1:{port}")
        try:
            link.upload(lk, items, verify=False, **FAST)
            got = read_slots(lk, range(1, 30), timeout_s=10.0)
            assert lk.stats.resyncs == 0
            assert same(items[1:], [got[q] for q in range(1, 30)])
            lk.conn.write(b"\xfd")
            got = read_slots(lk, range(1, 30), timeout_s=10.0)
            assert lk.stats.resyncs >= 1
            assert same(items[1:], [got[q] for q in range(1, 30)])
        finally:
            lk.close()


def test_read_back_of_the_first_items_ends_with_a_cancel(udp_vehicle) -> None:
    """``read_back(first=n)`` (the rolling feed's check of a PX4 ring's last window, which
    PX4 answers in order only): the count and the first n items, compared; nothing past
    them asked for; the download ended with MISSION_ACK OPERATION_CANCELLED, which ends
    PX4's SENDLIST (``handle_mission_ack``), after which a whole download works."""
    from stealthplan.link.verify import read_back
    from stealthplan.mavlink import mavlink

    vehicle, url = udp_vehicle()
    items = make_items(30)
    lk = link.connect(url)
    try:
        link.upload(lk, items, verify=False, **FAST)
        sent: list[Any] = []
        send_raw = lk.send_raw

        def tap(msg: Any) -> None:
            sent.append(msg)
            send_raw(msg)

        setattr(lk, "send_raw", tap)  # noqa: B010
        rb = read_back(lk, items, first=6)
        assert rb.exact and rb.items is not None and len(rb.items) == 6
        asked = [int(m.seq) for m in sent if m.get_type() == "MISSION_REQUEST_INT"]
        assert asked == list(range(6))
        acks = [int(m.type) for m in sent if m.get_type() == "MISSION_ACK"]
        assert acks == [mavlink.MAV_MISSION_OPERATION_CANCELLED]
        # the count is compared whatever the prefix
        rb = read_back(lk, [*items, items[-1]], first=6)
        assert not rb.exact and rb.difference is not None
        assert "holds 30 items, the file has 31" in rb.difference[1]
        # an item inside the prefix is compared, one beyond it is not
        moved = [replace(it, lat_e7=it.lat_e7 + 1000) if i == 3 else it
                 for i, it in enumerate(items)]
        rb = read_back(lk, moved, first=6)
        assert rb.difference is not None and rb.difference[0] == 3
        moved = [replace(it, lat_e7=it.lat_e7 + 1000) if i == 10 else it
                 for i, it in enumerate(items)]
        assert read_back(lk, moved, first=6).exact
        setattr(lk, "send_raw", send_raw)  # noqa: B010
        assert same(items, link.download(lk))
    finally:
        lk.close()


class _Blackout:
    """Both directions cut for ``span_s`` from the first MISSION_ITEM_INT of seq ``at``
    the ground station sends (that one is lost too)."""

    def __init__(self, at: int, span_s: float) -> None:
        self.at, self.span_s = at, span_s
        from stealthplan.mavlink import mavlink

        self.since: float | None = None
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def cut(self, data: bytes, now: float, *, from_gcs: bool) -> bool:
        if self.since is None and from_gcs:
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "MISSION_ITEM_INT" and int(msg.seq) == self.at:
                    self.since = now
        return self.since is not None and now - self.since < self.span_s


def test_an_upload_across_a_px4_give_up_is_exact_or_says_what_the_vehicle_holds() -> None:
    """The link goes dark for 6 s as the last item goes out, longer than PX4's 5 s
    protocol timeout: the fake PX4 gives the upload up as PX4 does ("Operation timeout",
    no MISSION_ACK, its _transfer_seq kept: vehicle/protocol.py). The upload either ends
    with the vehicle holding exactly the new list, or fails saying what it holds (its
    previous list: PX4 switches no buffer for an upload it gave up); never a success on the
    partial CRC32 a late item can draw."""
    from stealthplan.vehicle.relay import UdpForwarder

    class Relay(UdpForwarder):
        def __init__(self, *a: Any, cut: _Blackout, **kw: Any) -> None:
            super().__init__(*a, **kw)
            self.blackout = cut

        def _from_gcs(self, data: bytes, now: float) -> None:
            if not self.blackout.cut(data, now, from_gcs=True):
                self.to_vehicle(data)

        def _from_vehicle(self, data: bytes, now: float) -> None:
            if not self.blackout.cut(data, now, from_gcs=False):
                self.to_gcs(data)

    vport, rport = free_port(), free_port()
    previous, new = make_items(6, lat0=35.0), make_items(30)
    cut = _Blackout(at=len(new) - 1, span_s=6.0)
    with FakeVehicle(f"udpin:127.0.0.1:{vport}", autopilot="px4",
                     capacity_items=100) as vehicle, \
            Relay(rport, ("127.0.0.1", vport), cut=cut):
        link.upload_mission(f"udpout:127.0.0.1:{vport}", Mission(items=tuple(previous)),
                            timeout_s=20)
        assert same(previous, vehicle.mission())
        try:
            link.upload_mission(f"udpout:127.0.0.1:{rport}", Mission(items=tuple(new)),
                                timeout_s=40)
        except LinkError as exc:
            held = assert_failure_left(vehicle, exc, previous=previous, new=new)
            if "keeps its previous" in str(exc):
                assert same(previous, held), str(exc)
        else:
            assert same(new, vehicle.mission())
        assert cut.since is not None  # the blackout happened
        assert any("cancelled after 5.0 s" in e for e in vehicle.events), vehicle.events
