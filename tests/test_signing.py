"""MAVLink 2 signing (issue 18): key files, the persistent timestamp, and the attacks a signed
link must stop, over real loopback sockets between our link and the fake vehicle.

Each attack is also run against an unsigned link (a control) where it works, so the tests
show that signing is what stops it.
"""

from __future__ import annotations

import os
import socket
import stat
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from conftest import free_port
from harness.record_fixtures import FIXTURE_SIGNING_KEY, fixture_fence, fixture_mission
from stealthplan import link
from stealthplan.errors import InputError, LinkError
from stealthplan.link.setup_signing import put_key_on_vehicle
from stealthplan.mavlink import signing
from stealthplan.mavlink.signing import (
    BAD_SIGNATURE,
    REPLAYED,
    SIGNING_FAILURE,
    STALE,
    UNSIGNED,
    SigningKey,
    TimestampStore,
)
from stealthplan.mission import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, Mission
from stealthplan.vehicle import FakeVehicle, FaultScript, LossyRelay, load_script
from stealthplan.vehicle.replay import ReplayVehicle, recorded_uploads

FIXTURES = Path(__file__).resolve().parent.parent / "sitl_fixtures"
FAST: dict[str, Any] = {"item_timeout_s": 0.08, "count_timeout_s": 0.3, "retries": 10}
mavlink: Any = mavutil.mavlink


# ------------------------------------------------------------------ helpers


def fast(script: FaultScript | None = None) -> FaultScript:
    s = script or FaultScript()
    return replace(s, vehicle=replace(s.vehicle, rerequest_s=0.3, give_up_s=3.0))


def write_key(path: Path, data: bytes, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    path.chmod(mode)
    return path


def new_key(tmp_path: Path, name: str = "key") -> tuple[Path, SigningKey]:
    p = write_key(tmp_path / name, os.urandom(32).hex().encode() + b"\n")
    return p, signing.load_key(p)


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def packets(tlog: Path, *, src_system: int | None = None) -> list[bytes]:
    """The raw packets of a tlog (every message, heartbeats too), optionally of one sender."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    try:
        while (m := log.recv_msg()) is not None:
            if m.get_type() == "BAD_DATA":
                continue
            if src_system is None or m.get_srcSystem() == src_system:
                out.append(bytes(m.get_msgbuf()))
    finally:
        log.close()
    return out


def is_signed(buf: bytes) -> bool:
    return buf[0] == 253 and bool(buf[2] & 0x01)


def timestamp_of(buf: bytes) -> int:
    return int.from_bytes(buf[-12:-6], "little")


def send_raw(port: int, bufs: list[bytes]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for b in bufs:
            s.sendto(b, ("127.0.0.1", port))
            time.sleep(0.002)


def dropped(vehicle: FakeVehicle, why: str, system: int = 255) -> int:
    assert vehicle.signing is not None
    return vehicle.signing.stats.of(system).dropped.get(why, 0)


@pytest.fixture
def vehicles() -> Iterator[Callable[..., tuple[FakeVehicle, int]]]:
    started: list[FakeVehicle] = []

    def make(**kw: Any) -> tuple[FakeVehicle, int]:
        port = free_port()
        kw.setdefault("script", fast())
        v = FakeVehicle(f"udpin:127.0.0.1:{port}", **kw).start()
        started.append(v)
        return v, port

    yield make
    for v in started:
        v.stop()


def mission(n: int = 12, shift: float = 0.0) -> Mission:
    items = fixture_mission(n)
    if shift:
        items = [replace(it, lat_e7=it.lat_e7 + int(shift * 1e7)) if it.lat_e7 else it
                 for it in items]
    return Mission(items=tuple(items))


def upload(port: int, m: Mission, key: SigningKey | None, **kw: Any) -> link.UploadReport:
    return link.upload_mission(f"udpout:127.0.0.1:{port}", m, signing_key=key,
                               connect_timeout_s=kw.pop("connect_timeout_s", 5.0),
                               **{**FAST, **kw})


def download(port: int, key: SigningKey | None) -> Mission:
    return link.download_mission(f"udpout:127.0.0.1:{port}", signing_key=key,
                                 connect_timeout_s=5.0, **FAST)


def same_items(a: Mission, b: Mission) -> bool:
    return link.compare_items(list(a.items), list(b.items)) is None


# ------------------------------------------------------------------ key files


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(secret=st.binary(min_size=32, max_size=32).filter(any),
       form=st.sampled_from(["raw", "hex", "HEX\n", " hex \r\n"]))
def test_key_file_raw_or_hex_round_trips(secret: bytes, form: str) -> None:
    if form == "raw":
        data = secret
    else:
        text = secret.hex().upper() if "HEX" in form else secret.hex()
        data = form.replace("HEX", "hex").replace("hex", text).encode()
    with tempfile.TemporaryDirectory() as d:
        p = write_key(Path(d) / "k", data)
        key = signing.load_key(p)
    assert key.secret == secret
    assert secret.hex() not in repr(key) and secret.hex() not in str(key)


@pytest.mark.parametrize(("data", "mode", "why"), [
    (b"ab" * 32, 0o644, "permissions 0644 are too open"),
    (b"ab" * 32, 0o640, "permissions 0640 are too open"),
    (b"ab" * 32, 0o604, "permissions 0604 are too open"),
    (b"ab" * 32, 0o620, "permissions 0620 are too open"),
    (b"ab" * 31 + b"a", 0o600, "63 hex digits"),
    (b"ab" * 33, 0o600, "66 hex digits"),
    (b"0123456789abcdef" * 2, 0o600, "32 hex digits"),  # a hex key cut in half, not raw
    (b"\x01" * 31, 0o600, "neither"),
    (b"\x01" * 33, 0o600, "neither"),
    (b"ab" * 31 + b"zz", 0o600, "neither (not hex"),
    (b"", 0o600, "0 hex digits"),
    (b"00" * 32, 0o600, "all zero"),
])
def test_bad_key_files_are_refused_naming_the_file(tmp_path: Path, data: bytes, mode: int,
                                                   why: str) -> None:
    p = write_key(tmp_path / "gcs.key", data, mode)
    with pytest.raises(InputError) as ei:
        signing.load_key(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: ") and why in msg
    assert data.decode("latin-1").strip() not in msg or not data.strip()


def test_missing_key_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such signing key file"):
        signing.load_key(tmp_path / "nope")
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(InputError, match="not a regular file"):
        signing.load_key(d)


@pytest.mark.parametrize(("data", "mode", "why"), [
    (b"ab" * 32, 0o644, "too open"),
    (b"ab" * 30, 0o600, "60 hex digits"),
    (b"xy" * 32, 0o600, "not hex"),
])
def test_cli_bad_key_files_exit_2_naming_the_file(tmp_path: Path, run_cli: Any, data: bytes,
                                                  mode: int, why: str, write_scenario: Any,
                                                  base_scenario: str) -> None:
    key = write_key(tmp_path / "k.hex", data, mode)
    wp = tmp_path / "m.waypoints"
    from stealthplan.formats import waypoints

    waypoints.write(wp, mission())
    port = free_port()  # nothing listens: the key is refused before any connection
    runs = [("upload", wp, "--connect", f"udpout:127.0.0.1:{port}", "--signing-key", key),
            ("download", "--out", tmp_path / "d.plan", "--connect",
             f"udpout:127.0.0.1:{port}", "--signing-key", key),
            ("fake-vehicle", "--connect", f"udpin:127.0.0.1:{port}", "--signing-key", key),
            ("setup-signing", "--connect", f"udpout:127.0.0.1:{port}", "--signing-key", key),
            ("plan", write_scenario(base_scenario), "--out", tmp_path / "out", "--upload",
             f"udpout:127.0.0.1:{port}", "--signing-key", key)]
    for args in runs:
        code, out, err = run_cli(*args)
        assert code == 2, (args[0], err)
        assert err.strip() == err.strip().splitlines()[0]  # one line, no traceback
        assert err.startswith(f"stealthplan: error: {key}: ") and why in err
        assert data.decode() not in err + out
    assert not (tmp_path / "out").exists() and not (tmp_path / "d.plan").exists()


def test_key_file_from_environment(tmp_path: Path, run_cli: Any,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    bad = write_key(tmp_path / "ci.key", b"ab" * 32, 0o666)
    monkeypatch.setenv(signing.KEY_FILE_ENV, str(bad))
    code, _, err = run_cli("download", "--out", tmp_path / "d.plan", "--connect",
                           f"udpout:127.0.0.1:{free_port()}")
    assert code == 2 and f"{bad}: permissions 0666" in err
    good = write_key(tmp_path / "ci2.key", os.urandom(32))
    monkeypatch.setenv(signing.KEY_FILE_ENV, str(good))
    assert signing.resolve_key(None) == signing.load_key(good)
    other = write_key(tmp_path / "opt.key", os.urandom(32))
    assert signing.resolve_key(other) == signing.load_key(other)  # the option wins
    monkeypatch.setenv(signing.KEY_FILE_ENV, "")
    assert signing.resolve_key(None) is None


# ------------------------------------------------------------------ timestamps


def test_mavlink_timestamp_units() -> None:
    assert signing.mavlink_timestamp(signing.EPOCH_2015_UNIX_S) == 0
    assert signing.mavlink_timestamp(signing.EPOCH_2015_UNIX_S + 1.5) == 150_000
    assert signing.mavlink_timestamp(0.0) == 0


def test_timestamp_store(tmp_path: Path) -> None:
    _, key = new_key(tmp_path)
    store = TimestampStore.for_key(key, state_dir=tmp_path / "state")
    assert store.path.name == f"{key.fingerprint}.gcs.ts"
    now = signing.mavlink_timestamp()
    assert abs(store.next_timestamp() - now) < 10 * signing.TICKS_PER_S
    future = now + 3600 * signing.TICKS_PER_S  # the clock went back an hour since
    store.save(future)
    assert store.next_timestamp() == future + 1
    store.save(future - 5)  # never goes backwards
    assert store.load() == future
    assert stat.S_IMODE(store.path.parent.stat().st_mode) == 0o700
    assert [p.name for p in store.path.parent.iterdir()] == [store.path.name]  # no temp left
    store.path.write_text("12ab\n")
    with pytest.raises(InputError, match=str(store.path)):
        store.next_timestamp()


def test_restarted_uploader_never_reuses_a_timestamp(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    future = signing.mavlink_timestamp() + 600 * signing.TICKS_PER_S
    TimestampStore.for_key(key).save(future)  # as if the clock had gone back 10 minutes
    tlog = tmp_path / "x.tlog"
    vehicle, port = vehicles(signing_key=key, record=tlog)
    upload(port, mission(6), key)
    upload(port, mission(6, shift=0.01), key)
    vehicle.stop()
    ours = [b for b in packets(tlog, src_system=255)]
    stamps = [timestamp_of(b) for b in ours]
    assert len(ours) > 20 and all(is_signed(b) for b in ours)
    assert min(stamps) > future
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert TimestampStore.for_key(key).load() == max(stamps)  # the next run starts after it
    assert dropped(vehicle, REPLAYED) == dropped(vehicle, STALE) == 0


# ------------------------------------------------------------------ signed transfers


def test_signed_upload_and_download(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    tlog = tmp_path / "signed.tlog"
    vehicle, port = vehicles(signing_key=key, record=tlog)
    m = Mission(items=tuple(fixture_mission(20)), fence=tuple(fixture_fence()))
    report = upload(port, m, key)
    assert report.items == 24
    assert vehicle.mission(MAV_MISSION_TYPE_FENCE)[3].lat_e7 == m.fence[3].lat_e7
    with link.connect(f"udpout:127.0.0.1:{port}", signing_key=key) as conn:
        got = link.download_mission(conn, **FAST)
        assert conn.signing is not None
        gcs_counts = conn.signing.stats.of(1)
        assert gcs_counts.accepted_signed > 20 and gcs_counts.dropped == {}
    assert same_items(m, got) and len(got.fence) == 4
    assert vehicle.signing is not None
    counts = vehicle.signing.stats.of(255)
    assert counts.accepted_signed > 50 and counts.dropped == {}
    vehicle.stop()
    every = packets(tlog)
    assert len(every) > 100 and all(is_signed(b) for b in every)  # both ways, heartbeats too


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 12])
def test_signed_upload_through_lossy_relay(tmp_path: Path, vehicles: Any, seed: int) -> None:
    _, key = new_key(tmp_path)
    vehicle, vport = vehicles(signing_key=key)
    rport = free_port()
    script = replace(load_script(FIXTURES / "lossy_20.toml"), seed=seed)
    with LossyRelay(rport, ("127.0.0.1", vport), script) as relay:
        m = mission(20)
        upload(rport, m, key, timeout_s=60.0)
        got = download(rport, key)
    assert same_items(m, got)
    assert relay.up.dropped + relay.down.dropped > 0
    # a datagram the relay duplicated carries a timestamp already seen: dropped as a replay
    if relay.up.duplicated:
        assert dropped(vehicle, REPLAYED) > 0


def test_mission_start_and_set_current_signed(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    vehicle, port = vehicles(signing_key=key)
    upload(port, mission(10), key)
    with link.connect(f"udpout:127.0.0.1:{port}", signing_key=key) as conn:
        link.set_current(conn, 5, timeout_s=0.5)
    assert vehicle.current_seq == 5


# ------------------------------------------------------------------ injected messages


def _inject(port: int, attack: str, key: SigningKey | None) -> Any:
    """An attacker's own pymavlink connection, claiming our ground station's ids."""
    inj = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                     source_component=190)
    if key is not None:
        inj.setup_signing(key.secret, sign_outgoing=True, link_id=1)
    mav = inj.mav
    for _ in range(3):
        if attack == "clear_all":
            mav.mission_clear_all_send(1, 1, MAV_MISSION_TYPE_MISSION)
        elif attack == "rogue_count":
            mav.mission_count_send(1, 1, 3, MAV_MISSION_TYPE_MISSION)
            for seq in range(3):
                mav.mission_item_int_send(1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0,
                                          int(10e7), int(20e7), 50.0, MAV_MISSION_TYPE_MISSION)
        elif attack == "set_current":
            mav.mission_set_current_send(1, 1, 7)
            mav.command_long_send(1, 1, 224, 0, 8, 0, 0, 0, 0, 0, 0)  # DO_SET_MISSION_CURRENT
            mav.command_long_send(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0)  # MISSION_START
        time.sleep(0.05)
    return inj


def _answers(inj: Any, wait_s: float) -> set[str]:
    """What the vehicle sent that only an accepted injected message would cause."""
    seen = set()
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        m = inj.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_type() in ("MISSION_ACK", "MISSION_REQUEST_INT",
                                              "MISSION_REQUEST", "COMMAND_ACK",
                                              "MISSION_CURRENT"):
            seen.add(m.get_type())
    return seen


@pytest.mark.parametrize("attack", ["clear_all", "rogue_count", "set_current"])
@pytest.mark.parametrize("attacker", ["unsigned", "other key"])
def test_injected_messages_leave_the_mission_unchanged(tmp_path: Path, vehicles: Any,
                                                       attack: str, attacker: str) -> None:
    _, key = new_key(tmp_path)
    _, other = new_key(tmp_path, "other")
    vehicle, port = vehicles(signing_key=key)
    m = mission(12)
    upload(port, m, key)
    before = vehicle.current_seq
    inj = _inject(port, attack, other if attacker == "other key" else None)
    try:
        answers = _answers(inj, 0.6)
    finally:
        inj.close()
    why = UNSIGNED if attacker == "unsigned" else BAD_SIGNATURE
    assert wait_until(lambda: dropped(vehicle, why) >= 3)
    assert answers == set()
    assert vehicle.current_seq == before and vehicle.uploads_completed == 1
    assert same_items(m, download(port, key))  # a signed read-back


@pytest.mark.parametrize("attack", ["clear_all", "rogue_count", "set_current"])
def test_control_the_same_injection_changes_an_unsigned_vehicle(vehicles: Any,
                                                                 attack: str) -> None:
    vehicle, port = vehicles()
    m = mission(12)
    upload(port, m, None)
    inj = _inject(port, attack, None)
    try:
        answers = _answers(inj, 0.6)
    finally:
        inj.close()
    assert answers
    if attack == "set_current":
        assert vehicle.current_seq in (7, 8)
    else:
        assert not same_items(m, Mission(items=tuple(vehicle.mission())))


def _forged(key: SigningKey, *, timestamp: int) -> tuple[bytes, bytes]:
    """A genuine signed heartbeat from our GCS's stream, and the same packet with a
    far-future timestamp and a signature that cannot be right."""
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key = key.secret
    sender.signing.sign_outgoing = True
    sender.signing.link_id = 1
    sender.signing.timestamp = timestamp
    genuine = bytes(sender.heartbeat_encode(6, 8, 0, 0, 4).pack(sender))
    forged = bytearray(genuine)
    forged[-12:-6] = (signing.MAX_TIMESTAMP).to_bytes(6, "little")
    forged[-6:] = b"\x00\x11\x22\x33\x44\x55"
    return genuine, bytes(forged)


def test_forged_far_future_timestamp_does_not_lock_out_the_gcs(tmp_path: Path) -> None:
    _, key = new_key(tmp_path)
    genuine, forged = _forged(key, timestamp=signing.mavlink_timestamp())
    ours = mavutil.mavlink_connection(f"udpin:127.0.0.1:{free_port()}", source_system=1)
    stock = mavutil.mavlink_connection(f"udpin:127.0.0.1:{free_port()}", source_system=1)
    try:
        signing.apply_to(ours, key, store=None)
        stock.setup_signing(key.secret, sign_outgoing=True, link_id=1)  # pymavlink's check
        for conn in (ours, stock):
            assert conn.mav.parse_char(forged).get_type() == "BAD_DATA"
        assert ours.mav.parse_char(genuine).get_type() == "HEARTBEAT"
        # the control: pymavlink's own check took the forged packet's timestamp for the
        # stream before finding its signature wrong, so the genuine packet is refused
        assert stock.mav.parse_char(genuine).get_type() == "BAD_DATA"
    finally:
        ours.close()
        stock.close()


def test_forged_far_future_packet_then_signed_upload_over_sockets(tmp_path: Path,
                                                                  vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    vehicle, port = vehicles(signing_key=key)
    _, forged = _forged(key, timestamp=signing.mavlink_timestamp())
    send_raw(port, [forged] * 3)
    assert wait_until(lambda: dropped(vehicle, BAD_SIGNATURE) == 3)
    m = mission(10)
    upload(port, m, key)
    assert same_items(m, Mission(items=tuple(vehicle.mission())))


# ------------------------------------------------------------------ replay


def test_replayed_signed_upload_is_rejected(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    tlog = tmp_path / "a.tlog"
    vehicle, port = vehicles(signing_key=key, record=tlog)
    a, b = mission(12), mission(8, shift=0.02)
    upload(port, a, key)
    time.sleep(0.3)
    recorded = packets(tlog, src_system=255)  # everything our uploader sent for mission A
    upload(port, b, key)
    before = dropped(vehicle, REPLAYED)
    send_raw(port, recorded)
    assert wait_until(lambda: dropped(vehicle, REPLAYED) - before == len(recorded))
    assert len(recorded) > 25 and vehicle.uploads_completed == 2
    assert same_items(b, download(port, key))


def test_control_replay_changes_an_unsigned_vehicle(tmp_path: Path, vehicles: Any) -> None:
    tlog = tmp_path / "a.tlog"
    vehicle, port = vehicles(record=tlog)
    a, b = mission(12), mission(8, shift=0.02)
    upload(port, a, None)
    time.sleep(0.3)
    recorded = packets(tlog, src_system=255)
    upload(port, b, None)
    send_raw(port, recorded)
    assert wait_until(lambda: same_items(a, Mission(items=tuple(vehicle.mission()))))


def test_replay_to_a_restarted_vehicle(tmp_path: Path, vehicles: Any) -> None:
    """A vehicle that keeps its timestamp (ArduPilot: stored + 1 min) refuses a recording
    made before its restart; one that forgets it accepts a recording under a minute old:
    MAVLink's new-stream window, which is why the fake vehicle keeps its timestamp."""
    _, key = new_key(tmp_path)
    store = TimestampStore.for_key(key, role="vehicle")
    tlog = tmp_path / "a.tlog"
    first, port = vehicles(signing_key=key, signing_store=store, record=tlog)
    upload(port, mission(12), key)
    first.stop()
    recorded = packets(tlog, src_system=255)
    restarted, port2 = vehicles(signing_key=key, signing_store=store)
    send_raw(port2, recorded)
    assert wait_until(lambda: dropped(restarted, STALE) == len(recorded))
    assert restarted.mission() == [] and restarted.uploads_completed == 0
    forgetful, port3 = vehicles(signing_key=key)
    send_raw(port3, recorded)
    assert wait_until(lambda: forgetful.uploads_completed == 1)


def test_shipped_signed_recording_replayed_is_stale() -> None:
    tlog = FIXTURES / "signed_upload.tlog"
    ours = packets(tlog, src_system=255)
    assert len(ours) > 30 and all(is_signed(b) for b in ours)
    port = free_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", signing_key=FIXTURE_SIGNING_KEY) as v:
        send_raw(port, ours)
        assert wait_until(lambda: dropped(v, STALE) == len(ours))
        assert v.mission() == []


def test_signed_replay_stub_regression_lock() -> None:
    """sitl_fixtures/signed_upload.tlog: our signed uploader sends what it recorded."""
    tlog = FIXTURES / "signed_upload.tlog"
    m = Mission(items=tuple(fixture_mission(20)))
    assert link.compare_items(list(m.items), recorded_uploads(tlog)[0]) is None
    port = free_port()
    with ReplayVehicle(f"udpin:127.0.0.1:{port}", tlog, step_timeout_s=2.0,
                       signing_key=FIXTURE_SIGNING_KEY) as stub:
        with link.connect(f"udpout:127.0.0.1:{port}", timeout_s=5,
                          signing_key=FIXTURE_SIGNING_KEY) as conn:
            link.upload_mission(conn, m, retries=2)
        stub.wait(5.0)
    res = stub.result
    assert res.mismatches == [] and res.done and res.compared == res.expected > 30
    assert stub.signing is not None and stub.signing.stats.of(255).dropped == {}


# ------------------------------------------------------------------ failures named


@pytest.mark.slow
def test_wrong_key_exits_4_naming_signing(tmp_path: Path, vehicles: Any, run_cli: Any) -> None:
    _, key = new_key(tmp_path)
    wrong, _ = new_key(tmp_path, "wrong")
    _, port = vehicles(signing_key=key)
    wp = tmp_path / "m.waypoints"
    from stealthplan.formats import waypoints

    waypoints.write(wp, mission())
    code, _, err = run_cli("upload", wp, "--connect", f"udpout:127.0.0.1:{port}",
                           "--signing-key", wrong)
    assert code == 4 and SIGNING_FAILURE in err and "bad signature" in err


def test_cli_signed_transfers_report_counts(tmp_path: Path, vehicles: Any, run_cli: Any,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    path, key = new_key(tmp_path)
    vehicle, port = vehicles(signing_key=key)
    wp = tmp_path / "m.waypoints"
    from stealthplan.formats import waypoints

    waypoints.write(wp, mission())
    monkeypatch.setenv(signing.KEY_FILE_ENV, str(path))  # the key from the environment
    code, out, err = run_cli("upload", wp, "--connect", f"udpout:127.0.0.1:{port}", "-v")
    assert code == 0, err
    assert f"(signed, key {key.fingerprint})" in err
    assert "signing: system 1: " in err and "signed accepted, none dropped" in err
    assert key.secret.hex() not in out + err
    code, out, err = run_cli("download", "--out", tmp_path / "d.plan", "--connect",
                             f"udpout:127.0.0.1:{port}", "-v")
    assert code == 0, err
    assert "signing: system 1: " in err
    assert vehicle.signing is not None and vehicle.signing.stats.of(255).dropped == {}


def test_unsigned_vehicle_fails_naming_signing(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    _, port = vehicles()
    with pytest.raises(LinkError) as ei:
        upload(port, mission(), key, connect_timeout_s=2.0)
    assert ei.value.exit_code == 4 and SIGNING_FAILURE in str(ei.value)
    assert "unsigned" in str(ei.value) and ei.value.result == "signing"


@pytest.mark.slow
def test_key_changed_mid_session_fails_naming_signing(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    _, other = new_key(tmp_path, "other")
    vehicle, port = vehicles(signing_key=key)
    url = f"udpout:127.0.0.1:{port}"
    with link.connect(url, signing_key=key) as conn:
        # another ground station rotates the vehicle's key (SETUP_SIGNING signed with the
        # current one) while this session still holds the old key
        put_key_on_vehicle(url, other, current_key=key)
        assert vehicle.signing is not None and vehicle.signing.key == other
        with pytest.raises(LinkError) as ei:
            link.upload_mission(conn, mission(), timeout_s=3.0, **FAST)
        with pytest.raises(LinkError) as ei2:  # a command (replan's set-current) too
            link.set_current(conn, 2, timeout_s=0.3, retries=2)
    assert SIGNING_FAILURE in str(ei.value) and ei.value.result == "signing"
    assert isinstance(ei.value, link.TransferError)  # still says what the vehicle holds
    assert SIGNING_FAILURE in str(ei2.value) and ei2.value.stage == "set_current"


def test_unsigned_uploader_to_signing_vehicle_is_told_why(tmp_path: Path,
                                                          vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    vehicle, port = vehicles(signing_key=key)
    with link.connect(f"udpout:127.0.0.1:{port}") as conn:
        assert conn.vehicle_signs
        with pytest.raises(LinkError) as ei:
            link.download(conn, timeout_s=1.0, count_timeout_s=0.2, retries=3)
        err = signing.explain(conn, ei.value)
    assert "signs its messages" in str(err) and "--signing-key" in str(err)
    assert dropped(vehicle, UNSIGNED) > 0


# ------------------------------------------------------------------ setup-signing


def test_setup_signing_then_vehicle_enforces(tmp_path: Path, vehicles: Any,
                                             run_cli: Any) -> None:
    path, key = new_key(tmp_path)
    new_path, new = new_key(tmp_path, "new")
    vehicle, port = vehicles()
    url = f"udpout:127.0.0.1:{port}"
    code, out, err = run_cli("setup-signing", "--connect", url, "--signing-key", path)
    assert code == 0, err
    assert f"now signs with key {key.fingerprint}" in err + out
    assert key.secret.hex() not in err + out
    assert vehicle.signing is not None and vehicle.signing.key == key
    m = mission(9)
    upload(port, m, key)
    inj = _inject(port, "clear_all", None)
    inj.close()
    assert wait_until(lambda: dropped(vehicle, UNSIGNED) >= 3)
    assert same_items(m, download(port, key))
    # a vehicle with a key ignores an unsigned SETUP_SIGNING: told how to rotate
    code, _, err = run_cli("setup-signing", "--connect", url, "--signing-key", new_path)
    assert code == 4 and "--current-key" in err and vehicle.signing.key == key
    code, _, err = run_cli("setup-signing", "--connect", url, "--signing-key", new_path,
                           "--current-key", path)
    assert code == 0, err
    assert vehicle.signing.key == new
    upload(port, m, new)


def test_setup_signing_refused_while_armed(tmp_path: Path, vehicles: Any) -> None:
    _, key = new_key(tmp_path)
    vehicle, port = vehicles(fly=True, autostart=True)
    upload(port, mission(12), None)
    assert wait_until(lambda: vehicle.flight is not None)
    with pytest.raises(LinkError) as ei:
        put_key_on_vehicle(f"udpout:127.0.0.1:{port}", key, retries=1,
                                   answer_timeout_s=1.0)
    assert "Won't setup signing when armed" in str(ei.value)
    assert vehicle.signing is None
