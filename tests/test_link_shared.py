"""A link shared with other systems (issue 30): the ground station never guesses the target
and, once it has one, only the target's messages count.

Real pymavlink over loopback UDP: the fake vehicle (system 1) behind the hostile relay
(tests/harness/hostile_relay.py), which adds a second autopilot's heartbeats (a flood of up
to 5000 messages per second), junk, and a spoofer that answers mission messages from
another system id, addressed to the ground station's own ids.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from conftest import RADARS, free_port
from harness.hostile_relay import Flood, HostileRelay, HostileScript, Noise, Spoofer
from stealthplan import link
from stealthplan.errors import LinkError
from stealthplan.link.datagrams import frame_source
from stealthplan.link.target import Autopilot, choose
from stealthplan.mavlink import mavlink
from stealthplan.mavlink.signing import load_key
from stealthplan.mission import MAV_MISSION_TYPE_MISSION, Mission
from stealthplan.vehicle import FakeVehicle, FaultScript
from stealthplan.vehicle.faults import VehicleFaults
from test_link import FAST, assert_failure_left, assert_holds_exactly, fast_vehicle, make_items

GOLDEN = Path(__file__).resolve().parent / "data" / "golden"

Relayed = tuple[FakeVehicle, HostileRelay, str]


@pytest.fixture(autouse=True)
def _default_survey(monkeypatch: pytest.MonkeyPatch) -> None:
    """Shared links: the ground station listens as long as it does for users (1.2 s), not
    the suite's shortened 0.3 s (tests/conftest.py); subprocesses inherit it."""
    monkeypatch.delenv("STEALTHPLAN_SURVEY_S", raising=False)


@contextmanager
def relayed(script: HostileScript, *, extra: int = 0, faults: FaultScript | None = None,
            **vehicle_kw: object) -> Iterator[tuple[list[FakeVehicle], HostileRelay, str]]:
    """The fake vehicle (system 1, plus ``extra`` more as systems 2, 3, ...; with the fault
    script ``faults``) behind a HostileRelay; yields the vehicles, the relay and the ground
    station's URL."""
    ports = [free_port() for _ in range(extra + 1)]
    vehicles = [FakeVehicle(f"udpin:127.0.0.1:{p}", script=fast_vehicle(faults or FaultScript()),
                            system_id=i + 1, **vehicle_kw).start()  # type: ignore[arg-type]
                for i, p in enumerate(ports)]
    rport = free_port()
    relay = HostileRelay(rport, ("127.0.0.1", ports[0]), script,
                         extra_vehicles=[("127.0.0.1", p) for p in ports[1:]]).start()
    try:
        yield vehicles, relay, f"udpout:127.0.0.1:{rport}"
    finally:
        relay.stop()
        for v in vehicles:
            v.stop()


SECOND_AUTOPILOT = HostileScript(seed=5, flood=Flood(rate_hz=200.0, system_id=77))


# ------------------------------------------------------------------ choosing the target


def test_two_autopilots_without_system_is_exit_4_naming_each() -> None:
    with relayed(SECOND_AUTOPILOT) as ([vehicle], relay, url):
        with pytest.raises(link.AmbiguousTargetError) as err:
            link.connect(url, timeout_s=10)
        assert vehicle.uploads_completed == 0 and vehicle.mission() == []
    e = err.value
    assert e.exit_code == 4 and e.result == "ambiguous" and e.stage == "connect"
    assert [a.ids for a in e.candidates] == [(1, 1), (77, 1)]
    text = str(e)
    assert "system 1 component 1 (FIXED_WING, ARDUPILOTMEGA)" in text
    assert "system 77 component 1 (FIXED_WING, ARDUPILOTMEGA)" in text
    assert "--system N" in text and "each vehicle keeps what it holds" in text
    assert relay.stats.flood > 0


def test_two_autopilots_with_system_uploads_exactly_to_it() -> None:
    items = make_items(30)
    with relayed(SECOND_AUTOPILOT) as ([vehicle], relay, url):
        with link.connect(url, timeout_s=10, target_system=1) as conn:
            assert (conn.target_system, conn.target_component) == (1, 1)
            assert [a.ids for a in conn.others()] == [(77, 1)]
            result = link.upload(conn, items, **FAST)
            assert conn.foreign > 0  # system 77 was heard and set aside
        assert result.verified
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)


def test_a_second_real_vehicle_chosen_by_system_id() -> None:
    # Two mission servers on one link: the one named gets the mission, the other nothing.
    items = make_items(12)
    with relayed(HostileScript(), extra=1) as ([v1, v2], relay, url):
        with pytest.raises(link.AmbiguousTargetError) as err:
            link.connect(url, timeout_s=10)
        assert [a.ids for a in err.value.candidates] == [(1, 1), (2, 1)]
        report = link.upload_mission(url, Mission(items=tuple(items)), target_system=2, **FAST)
        assert report.target_system == 2
        assert_holds_exactly(v2, items, MAV_MISSION_TYPE_MISSION)
        assert v1.mission() == [] and v1.uploads_completed == 0
        got = link.download_mission(url, target_system=2, **FAST)
        assert link.compare_items(items, list(got.items)) is None


def test_several_components_of_one_system_need_component() -> None:
    # A second autopilot component on system 1 (e.g. a second flight controller).
    script = HostileScript(flood=Flood(rate_hz=50.0, system_id=1, component_id=2,
                                       mav_type=mavlink.MAV_TYPE_QUADROTOR))
    with relayed(script) as ([vehicle], relay, url):
        with pytest.raises(link.AmbiguousTargetError) as err:
            link.connect(url, timeout_s=10, target_system=1)
        assert "--component N" in str(err.value) and "QUADROTOR" in str(err.value)
        with link.connect(url, timeout_s=10, target_system=1, target_component=1) as conn:
            link.upload(conn, make_items(8), **FAST)
        assert len(vehicle.mission()) == 8


@pytest.mark.parametrize("flood", [
    Flood(rate_hz=100.0, system_id=200, mav_type=mavlink.MAV_TYPE_GCS,
          autopilot=mavlink.MAV_AUTOPILOT_INVALID),  # another ground station
    Flood(rate_hz=100.0, system_id=1, component_id=191,
          mav_type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
          autopilot=mavlink.MAV_AUTOPILOT_INVALID),  # a companion computer
    Flood(rate_hz=100.0, system_id=9, mav_type=mavlink.MAV_TYPE_GIMBAL,
          autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA),  # a peripheral, whatever it says
    Flood(rate_hz=100.0, system_id=255, component_id=190),  # our own ids, as an autopilot
    Flood(rate_hz=100.0, system_id=255, component_id=7),  # our own system id
], ids=["gcs", "companion", "gimbal", "own-ids", "own-system"])
def test_heartbeats_that_are_not_a_vehicle_never_count(flood: Flood) -> None:
    with relayed(HostileScript(flood=flood)) as ([vehicle], relay, url):
        with link.connect(url, timeout_s=10) as conn:
            assert (conn.target_system, conn.target_component) == (1, 1)
            assert conn.others() == []
        assert relay.stats.flood > 0


def test_system_not_on_the_link_names_those_that_are() -> None:
    with relayed(SECOND_AUTOPILOT) as (_, relay, url):
        with pytest.raises(LinkError) as err:
            link.connect(url, timeout_s=2.5, target_system=5)
    text = str(err.value)
    assert err.value.result == "timeout" and "system 5" in text
    assert "system 1 component 1" in text and "system 77 component 1" in text
    assert text.count("system 77") == 1


def test_a_silent_target_names_the_other_autopilots() -> None:
    silent = FaultScript(vehicle=VehicleFaults(silent=True))
    with relayed(SECOND_AUTOPILOT, faults=silent) as ([vehicle], relay, url):
        with pytest.raises(LinkError) as err:
            link.upload_mission(url, Mission(items=tuple(make_items(5))), target_system=1,
                                **{**FAST, "retries": 2})
    text = str(err.value)
    assert err.value.result == "timeout" and err.value.exit_code == 4
    assert "also on this link: system 77 component 1 (FIXED_WING, ARDUPILOTMEGA)" in text
    assert text.count("also on this link") == 1
    assert vehicle.mission() == []


def test_choose_rules() -> None:
    a = Autopilot(1, 1, mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    b = Autopilot(77, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    c = Autopilot(77, 2, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert choose([], system=None, component=None, url="u") is None
    assert choose([a], system=None, component=None, url="u") == a
    assert choose([a, b], system=77, component=None, url="u") == b
    assert choose([a, b], system=2, component=None, url="u") is None
    with pytest.raises(link.AmbiguousTargetError) as err:
        choose([c, b, a], system=None, component=None, url="u")
    assert [x.ids for x in err.value.candidates] == [(1, 1), (77, 1), (77, 2)]
    assert "(QUADROTOR, PX4)" in str(err.value)
    assert "--system N" in str(err.value) and "--component N for system 77" in str(err.value)
    with pytest.raises(link.AmbiguousTargetError) as err:
        choose([a, b, c], system=77, component=None, url="u")
    assert "component of system 77" in str(err.value)


# ------------------------------------------------------------------ every command


def _key_file(tmp_path: Path) -> Path:
    p = tmp_path / "key.hex"
    p.write_text("ab" * 32)
    os.chmod(p, 0o600)
    return p


COMMANDS: dict[str, Callable[[Path, Path, str], list[str | Path]]] = {
    "upload": lambda tmp, sc, url: ["upload", GOLDEN / "ardupilot.plan", "--connect", url],
    "download": lambda tmp, sc, url: ["download", "--connect", url, "--out", tmp / "x.plan"],
    "setup-signing": lambda tmp, sc, url: ["setup-signing", "--connect", url,
                                           "--signing-key", _key_file(tmp)],
    "plan --upload": lambda tmp, sc, url: ["plan", sc, "--out", tmp / "out", "--no-plot",
                                           "--upload", url],
    "replan": lambda tmp, sc, url: ["replan", sc, "--connect", url, "--out", tmp / "re",
                                    "--no-plot"],
    "guard": lambda tmp, sc, url: ["guard", sc, "--connect", url, "--threats", tmp,
                                   "--out", tmp / "g", "--duration", "20", "--no-plot"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_that_connects_refuses_to_guess(command: str, run_cli, write_scenario,
                                                      base_scenario: str, tmp_path: Path
                                                      ) -> None:
    scenario = write_scenario(base_scenario + RADARS)
    with relayed(SECOND_AUTOPILOT) as ([vehicle], relay, url):
        code, _, err = run_cli(*COMMANDS[command](tmp_path, scenario, url))
        assert vehicle.mission() == [] and vehicle.uploads_completed == 0
        assert vehicle.signing is None  # setup-signing sent nothing either
    assert code == 4, err
    assert "Traceback" not in err
    assert "system 77 component 1 (FIXED_WING, ARDUPILOTMEGA)" in err
    assert "system 1 component 1" in err and "--system N" in err
    assert not (tmp_path / "x.plan").exists()


def test_cli_upload_with_system_is_exact_through_flood_and_junk(run_cli, tmp_path: Path
                                                                ) -> None:
    from stealthplan.formats import read_mission

    script = HostileScript(seed=2, flood=Flood(rate_hz=1000.0),
                           down=Noise(junk=0.2, mavlink1=0.1, unknown_id=0.1))
    with relayed(script) as ([vehicle], relay, url):
        code, _, err = run_cli("upload", GOLDEN / "ardupilot.plan", "--connect", url,
                               "--system", "1")
        assert code == 0, err
        sent = read_mission(GOLDEN / "ardupilot.plan")
        assert_holds_exactly(vehicle, list(sent.items), MAV_MISSION_TYPE_MISSION)
        code, _, err = run_cli("download", "--connect", url, "--system", "1",
                               "--out", tmp_path / "back.waypoints")
        assert code == 0, err
    assert link.compare_items(list(sent.items),
                              list(read_mission(tmp_path / "back.waypoints").items)) is None


# ------------------------------------------------------------------ floods and junk


def test_flood_at_5000_per_second_does_not_starve_the_transfer() -> None:
    items = make_items(73)
    script = HostileScript(seed=7, flood=Flood(rate_hz=5000.0, heartbeat_every=2))
    with relayed(script) as ([vehicle], relay, url):
        with link.connect(url, timeout_s=10, target_system=1) as conn:
            result = link.upload(conn, items, **FAST)
            got = link.download(conn, **FAST)
            assert conn.foreign > 1000  # the flood reached our receive path ...
        assert relay.stats.flood > 1000  # ... at the rate asked for, while we worked
        assert result.verified
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
        assert link.compare_items(items, got) is None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_junk_loss_and_flood_give_exact_mission_or_exit_4_with_holdings(seed: int) -> None:
    noise = Noise(loss=0.1, bad_crc=0.03, truncated=0.03, junk=0.2, mavlink1=0.1,
                  unknown_id=0.1)
    script = HostileScript(seed=seed, up=noise, down=noise, flood=Flood(rate_hz=2000.0))
    items = make_items(40)
    with relayed(script) as ([vehicle], relay, url):
        try:
            report = link.upload_mission(url, Mission(items=tuple(items)), target_system=1,
                                         **FAST)
        except LinkError as exc:
            assert_failure_left(vehicle, exc, previous=[], new=items)
            return
        assert all(r.verified for r in report.results)
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
    s = relay.stats
    assert s.lost and s.bad_crc and s.truncated and s.junk and s.mavlink1 and s.unknown_id


# ------------------------------------------------------------------ a second system answers


def test_spoofer_answering_mission_messages_changes_nothing() -> None:
    # The spoofer answers first: a NACK and a request beyond the list to our MISSION_COUNT,
    # an early ACCEPTED to each item, a 3-item list and bogus items to the read-back.
    items = make_items(25)
    with relayed(HostileScript(spoofer=Spoofer(system_id=66))) as ([vehicle], relay, url):
        with link.connect(url, timeout_s=10) as conn:
            assert conn.target_system == 1  # the spoofer sends no heartbeat: one autopilot
            result = link.upload(conn, items, **FAST)
            got = link.download(conn, **FAST)
        assert result.verified
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
        assert link.compare_items(items, got) is None
    spoofed = relay.stats.spoofed
    for kind in ("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_COUNT", "MISSION_ITEM_INT",
                 "MISSION_CURRENT"):
        assert spoofed[kind] > 0, kind


def test_spoofed_set_current_confirmation_is_not_believed() -> None:
    with relayed(HostileScript(spoofer=Spoofer(system_id=66)), fly=True) as ([vehicle], relay,
                                                                            url):
        with link.connect(url, timeout_s=10) as conn:
            link.upload(conn, make_items(6), **FAST)
            link.set_current(conn, 3, timeout_s=0.3)
            assert vehicle.current_seq == 3
            # the vehicle refuses item 10 of 6; the spoofer still "confirms" it at once
            with pytest.raises(LinkError) as err:
                link.set_current(conn, 10, timeout_s=0.2, retries=2)
            assert err.value.stage == "set_current"
            assert vehicle.current_seq == 3
            # the spoofer's DENIED comes first; the vehicle's ACCEPTED is the answer
            link.start_mission(conn, timeout_s=0.3)
            assert vehicle.flight is not None
    assert relay.stats.spoofed["COMMAND_ACK"] > 0
    assert relay.stats.spoofed["MISSION_CURRENT"] > 0


def test_spoofer_on_the_vehicle_system_but_another_component() -> None:
    items = make_items(15)
    script = HostileScript(spoofer=Spoofer(system_id=1, component_id=191))
    with relayed(script) as ([vehicle], relay, url):
        link.upload_mission(url, Mission(items=tuple(items)), **FAST)
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
    assert relay.stats.spoofed["MISSION_ACK"] > 0


def test_spoofer_that_announces_itself_makes_the_link_ambiguous() -> None:
    script = HostileScript(spoofer=Spoofer(system_id=66, heartbeat=True))
    with relayed(script) as ([vehicle], relay, url):
        with pytest.raises(link.AmbiguousTargetError) as err:
            link.connect(url, timeout_s=10)
        assert "system 66" in str(err.value)
        items = make_items(10)
        link.upload_mission(url, Mission(items=tuple(items)), target_system=1, **FAST)
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)


def test_spoofer_with_the_target_ids_needs_signing(tmp_path: Path) -> None:
    # Without signing anyone may send as system 1 component 1: its NACK ends the upload
    # (exit 4, no traceback). With signing its unsigned answers are dropped: exact.
    items = make_items(10)
    script = HostileScript(spoofer=Spoofer(system_id=1, component_id=1))
    with relayed(script) as (_, relay, url):
        with pytest.raises(LinkError) as err:
            link.upload_mission(url, Mission(items=tuple(items)), **FAST)
        assert err.value.exit_code == 4
    key = load_key(_key_file(tmp_path))
    with relayed(script, signing_key=key) as ([vehicle], relay, url):
        link.upload_mission(url, Mission(items=tuple(items)), signing_key=key, **FAST)
        assert_holds_exactly(vehicle, items, MAV_MISSION_TYPE_MISSION)
    assert relay.stats.spoofed["MISSION_ACK"] > 0


def test_relay_refuses_addresses_off_loopback() -> None:
    with pytest.raises(ValueError, match="loopback"):
        HostileRelay(free_port(), ("10.0.0.1", 14550))
    with pytest.raises(ValueError, match="rate_hz"):
        Flood(rate_hz=6000.0)


def test_two_vehicles_sending_to_one_udpin_ground_station(run_cli, tmp_path: Path) -> None:
    # No relay: two vehicles (udpout) on one ground-station port (udpin), as two SITLs
    # pointed at the same 14550. pymavlink's udpin sends to every peer it heard; each
    # vehicle takes only what names its own system id.
    from stealthplan.formats import read_mission

    port = free_port()
    with FakeVehicle(f"udpout:127.0.0.1:{port}", script=fast_vehicle(FaultScript())) as v1, \
            FakeVehicle(f"udpout:127.0.0.1:{port}", script=fast_vehicle(FaultScript()),
                        system_id=77) as v77:
        url = f"udpin:127.0.0.1:{port}"
        code, _, err = run_cli("upload", GOLDEN / "ardupilot.plan", "--connect", url)
        assert code == 4 and "system 77 component 1" in err and "--system N" in err, err
        code, _, err = run_cli("upload", GOLDEN / "ardupilot.plan", "--connect", url,
                               "--system", "77")
        assert code == 0, err
        sent = read_mission(GOLDEN / "ardupilot.plan")
        assert_holds_exactly(v77, list(sent.items), MAV_MISSION_TYPE_MISSION)
        assert v1.mission() == [] and v1.uploads_completed == 0


def test_fake_vehicle_system_id_is_checked(run_cli) -> None:
    code, _, err = run_cli("fake-vehicle", "--connect", "udpin:127.0.0.1:0", "--system-id", "0")
    assert code == 2 and "--system-id" in err


@given(sysid=st.integers(1, 255), compid=st.integers(0, 255), which=st.integers(0, 2),
       v1=st.booleans(), cut=st.integers(1, 5), extra=st.binary(min_size=1, max_size=8))
def test_frame_source_reads_exactly_one_frame(sysid: int, compid: int, which: int, v1: bool,
                                              cut: int, extra: bytes) -> None:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = [mav.heartbeat_encode(1, 3, 0, 0, 4),
           mav.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 9),
           mav.mission_ack_encode(255, 190, 0, 0)][which]
    frame = bytes(msg.pack(mav, force_mavlink1=v1))
    assert frame_source(frame) == (sysid, msg.get_msgId())
    assume(cut < len(frame))
    assert frame_source(frame[:-cut]) is None  # truncated: the parser decides
    assert frame_source(frame + extra) is None  # more than one frame, or junk after it
