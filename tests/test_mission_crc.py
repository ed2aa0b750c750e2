"""PX4's mission CRC32 (the ``opaque_id`` of its MISSION_ACK, ``mavlink.mission_crc``), the
plan-id extension fields given to the pymavlink dialect (``mavlink.extensions``), and the fake
vehicle's PX4 answering with them over loopback.

The CRC is checked against a reference written here from PX4's source, not from our module:
the table loop of ``crc32part`` in PX4's ``platforms/posix/src/px4/common/lib_crc32.c``
(NuttX's), its table generated from the polynomial its comment names, and the item bytes of
``crc32_for_mission_item`` laid out by hand."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import free_port
from harness.routes import long_route
from stealthplan.errors import InputError
from stealthplan.link import connect, upload
from stealthplan.link.verify import compare_items, mission_crc32
from stealthplan.mavlink import mavlink
from stealthplan.mavlink.mission_crc import (
    CRC_ITEM_SIZE,
    crc32_for_message,
    crc32part,
    crc_item_bytes,
)
from stealthplan.mavlink.wire import item_args
from stealthplan.mission import MissionItem
from stealthplan.vehicle import FakeVehicle, parse_script


def _nuttx_table() -> list[int]:
    """lib_crc32.c's ``crc32_tab``: the reflected table of X^32+X^26+...+X+1 (0xEDB88320)."""
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    return table


_TAB = _nuttx_table()


def _reference_crc32part(data: bytes, crc: int) -> int:
    """lib_crc32.c's loop, as written there: no inversion before or after."""
    for b in data:
        crc = _TAB[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc


def test_crc32part_is_px4s_table_loop() -> None:
    """The table equals the entries printed in PX4's lib_crc32.c (first, second, a middle one
    and last); ``crc32part`` with 0xFFFFFFFF in and out is zlib's CRC-32, and without them
    (PX4's use) the published check values of "123456789" hold: CRC-32/ISO-HDLC 0xCBF43926
    and CRC-32/JAMCRC (init 0xFFFFFFFF, no final XOR) 0x340BC6D9."""
    assert (_TAB[0], _TAB[1], _TAB[2], _TAB[128], _TAB[255]) == (
        0x00000000, 0x77073096, 0xEE0E612C, 0xEDB88320, 0x2D02EF8D)
    check = b"123456789"
    assert crc32part(check, 0xFFFFFFFF) ^ 0xFFFFFFFF == 0xCBF43926
    assert crc32part(check, 0xFFFFFFFF) == 0x340BC6D9
    assert crc32part(check, 0) == _reference_crc32part(check, 0)


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=200), split=st.integers(0, 200),
       crc=st.integers(0, 0xFFFFFFFF))
def test_crc32part_matches_the_reference_and_chains(data: bytes, split: int, crc: int) -> None:
    assert crc32part(data, crc) == _reference_crc32part(data, crc)
    # ``crc32part(u.raw, sizeof(u), prev_crc32)`` item after item is one run over them all
    assert crc32part(data[split:], crc32part(data[:split], crc)) == crc32part(data, crc)


def _item(**kw: object) -> MissionItem:
    base: dict[str, object] = dict(seq=4, command=16, frame=6, param1=0.0, param2=2.5,
                                   param3=0.0, param4=math.nan, lat_e7=473977420,
                                   lon_e7=-1220841250, alt_m=100.0, autocontinue=1)
    base.update(kw)
    return MissionItem(**base)  # type: ignore[arg-type]


def test_one_item_by_hand() -> None:
    """The bytes PX4 hashes for one MISSION_ITEM_INT, written out by hand from
    ``crc32_for_mission_item`` (frame, command, autocontinue, param1..4, x, y, z into a
    packed CrcMissionItem_t, little endian; x and y the int32 degE7 as their own bytes), and
    its CRC by the reference loop from 0 (``_transfer_current_crc32 = 0`` at
    MISSION_COUNT). The golden value pins that layout: it changes if the order, the packing
    or the types of the hashed fields do."""
    it = _item()
    by_hand = (bytes([6]) + bytes([16, 0]) + bytes([1])
               + bytes(4) + bytes.fromhex("00002040") + bytes(4)  # 0.0, 2.5, 0.0
               + bytes.fromhex("0000c07f")  # param4 NaN, as struct packs float("nan")
               + (473977420).to_bytes(4, "little")
               + (-1220841250).to_bytes(4, "little", signed=True)
               + bytes.fromhex("0000c842"))  # 100.0
    assert len(by_hand) == CRC_ITEM_SIZE == 32
    assert crc_item_bytes(6, 16, 1, (0.0, 2.5, 0.0, math.nan), 473977420, -1220841250,
                          100.0) == by_hand
    assert mission_crc32([it]) == _reference_crc32part(by_hand, 0) == 0x8EA7EF5F
    # two items: the second continues from the first's CRC
    it2 = _item(seq=5, lat_e7=473980000, alt_m=120.0)
    two = by_hand + crc_item_bytes(6, 16, 1, (0.0, 2.5, 0.0, math.nan), 473980000,
                                   -1220841250, 120.0)
    assert mission_crc32([it, it2]) == _reference_crc32part(two, 0)


_F32 = st.floats(-1e6, 1e6, allow_nan=False, width=32)
_ITEMS = st.builds(
    MissionItem, seq=st.integers(0, 65535), command=st.integers(0, 65535),
    frame=st.integers(0, 255), param1=_F32, param2=_F32, param3=_F32, param4=_F32,
    lat_e7=st.integers(-900_000_000, 900_000_000), lon_e7=st.integers(-1_800_000_000,
                                                                      1_800_000_000),
    alt_m=_F32, current=st.integers(0, 1), autocontinue=st.integers(0, 1))


def _changed(it: MissionItem, field: str, delta: int) -> MissionItem:
    """``it`` with one hashed field changed on the wire (a float by ``delta`` float32 steps)."""
    v = getattr(it, field)
    if isinstance(v, float):
        bits = struct.unpack("<I", struct.pack("<f", v))[0]
        new = struct.unpack("<f", struct.pack("<I", (bits + delta) & 0xFFFFFFFF))[0]
        if math.isnan(new) or new == v:  # a step into NaN, or -0.0 and 0.0
            new = v + 1.0
        return replace(it, **{field: new})
    limit = {"frame": 255, "command": 65535, "autocontinue": 255}.get(field)
    if limit is not None:
        new_int = (v + delta) % (limit + 1)
        return replace(it, **{field: new_int if new_int != v else v ^ 1})
    return replace(it, **{field: v + delta if abs(v + delta) < 2**31 else v - delta})


@settings(max_examples=150, deadline=None)
@given(items=st.lists(_ITEMS, min_size=1, max_size=8), data=st.data())
def test_crc_is_deterministic_and_sees_every_hashed_field(items: list[MissionItem],
                                                          data: st.DataObject) -> None:
    """Deterministic (the same list twice, a copy, and seq, current and mission_type, which
    PX4 does not hash, changed); different when any one field PX4 hashes changes in any one
    item. The second is guaranteed, not likely: such a change alters at most 32 consecutive
    bits of the hashed bytes, and a CRC-32 detects every burst that short."""
    crc = mission_crc32(items)
    assert crc == mission_crc32(list(items)) == mission_crc32([replace(it) for it in items])
    assert crc == mission_crc32([replace(it, seq=it.seq ^ 7, current=1 - it.current,
                                         mission_type=2) for it in items])
    k = data.draw(st.integers(0, len(items) - 1), label="k")
    field = data.draw(st.sampled_from(["frame", "command", "autocontinue", "param1", "param2",
                                       "param3", "param4", "lat_e7", "lon_e7", "alt_m"]),
                      label="field")
    delta = data.draw(st.integers(1, 1000), label="delta")
    other = [*items[:k], _changed(items[k], field, delta), *items[k + 1:]]
    assert mission_crc32(other) != crc


def test_floats_are_hashed_as_the_float32_on_the_wire() -> None:
    """A float64 that rounds to the same float32 is the same item on the wire: same CRC."""
    it = _item(param2=2.5, alt_m=100.0)
    assert mission_crc32([replace(it, param2=2.5 + 1e-12, alt_m=100.0 + 1e-9)]) == \
        mission_crc32([it])


def test_both_sides_agree_through_pymavlink() -> None:
    """What the fake vehicle hashes from the MISSION_ITEM_INT messages it decodes is what
    the ground station computes from the items it sends (negative longitudes, NaN, the
    float32 rounding of pymavlink's packing included)."""
    items = [*long_route(30), _item(), _item(seq=31, lon_e7=-1, param1=1e-45)]
    gcs, veh = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 1, 1)
    crc = 0
    for seq, it in enumerate(items):
        buf = gcs.mission_item_int_encode(1, 1, *item_args(it, seq, 0)).pack(gcs)
        crc = crc32_for_message(veh.decode(bytearray(buf)), crc)
    assert crc == mission_crc32(items)


# --------------------------------------------------------------------------- the dialect


def test_plan_id_fields_on_the_wire() -> None:
    """MISSION_ACK carries opaque_id; one of 0 is byte for byte the ACK the generated dialect
    sent (MAVLink 2 strips the trailing zeros), and a short ACK, as an ArduPilot, an older
    PX4 or the generated dialect send, decodes with opaque_id 0."""
    mav = mavlink.MAVLink(None, 1, 1)
    zero = mav.mission_ack_encode(255, 190, 0, 0).pack(mav)
    assert zero[1] == 2 and zero[10:12] == bytes([255, 190])  # payload: the two target ids
    mav.seq = 0
    with_id = mav.mission_ack_encode(255, 190, 0, 0, 0xDEADBEEF).pack(mav)
    assert with_id[1] == 8 and with_id[14:18] == (0xDEADBEEF).to_bytes(4, "little")
    rx = mavlink.MAVLink(None, 255, 190)
    assert rx.decode(bytearray(with_id)).opaque_id == 0xDEADBEEF
    assert rx.decode(bytearray(zero)).opaque_id == 0
    mav.seq = 0
    count = mav.mission_count_encode(255, 190, 12, 0, 77).pack(mav)
    m = rx.decode(bytearray(count))
    assert (m.count, m.opaque_id) == (12, 77)
    cur = rx.decode(bytearray(mav.mission_current_encode(3, 9, 0, 0, 5).pack(mav)))
    assert (cur.seq, cur.total, cur.mission_id, cur.fence_id) == (3, 9, 5, 0)


# --------------------------------------------------------------------------- the fake PX4


def test_fault_script_opaque_id() -> None:
    assert parse_script({}).vehicle.opaque_id == "crc"
    assert parse_script({"vehicle": {"opaque_id": "wrong"}}).vehicle.opaque_id == "wrong"
    for bad in ("crc32", 1, True):
        with pytest.raises(InputError, match="opaque_id"):
            parse_script({"vehicle": {"opaque_id": bad}})


def _mission_count_id(link: object) -> tuple[int, int]:
    """(count, opaque_id) of the vehicle's answer to MISSION_REQUEST_LIST."""
    link.send("mission_request_list", 0)  # type: ignore[attr-defined]
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        m = link.recv(0.5)  # type: ignore[attr-defined]
        if m is not None and m.get_type() == "MISSION_COUNT":
            link.send("mission_ack", mavlink.MAV_MISSION_ACCEPTED, 0)  # type: ignore[attr-defined]
            return int(m.count), int(m.opaque_id)
    raise AssertionError("no MISSION_COUNT")


@pytest.mark.parametrize("mode", ["crc", "none", "wrong"])
def test_fake_px4_reports_its_missions_crc(mode: str) -> None:
    """The fake PX4's MISSION_ACK completing an upload, and a download's MISSION_COUNT, carry
    the mission's CRC32 (``vehicle.opaque_id`` "crc"), 0 ("none") or the CRC32 xor 1
    ("wrong"); a cleared mission's id is 0. The same mission again is not switched to
    (PX4: "Only need to update if the mission actually changed"): an item flagged current
    in it does not move the current index."""
    port = free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", capacity_items=50,
                    script=parse_script({"vehicle": {"opaque_id": mode}})).start()
    link = connect(f"udpout:127.0.0.1:{port}")
    try:
        items = long_route(20)
        crc = mission_crc32(items)
        want = {"crc": crc, "none": 0, "wrong": crc ^ 1}[mode]
        assert upload(link, items, verify=False).opaque_id == want
        assert _mission_count_id(link) == (20, want)
        flagged = [*items[:5], replace(items[5], current=1), *items[6:]]
        assert mission_crc32(flagged) == crc  # ``current`` is not hashed
        upload(link, flagged, verify=False)
        assert v.current_seq == (5 if mode == "none" else 0)  # "none": switched, index 5
        link.send("mission_clear_all", 0)
        deadline = time.monotonic() + 5.0
        while v.mission() and time.monotonic() < deadline:
            link.recv(0.1)
        assert _mission_count_id(link) == (0, 0)
    finally:
        link.close()
        v.stop()


@contextmanager
def _px4_losing_acks(lose: int | None) -> Iterator[tuple[Any, FakeVehicle, list[str],
                                                         list[int]]]:
    """A fake PX4 (50 items, not flying) and a link to it whose first ``lose`` MISSION_ACK
    ACCEPTED (all, if None) are lost on their way to the ground station; yields the link,
    the vehicle, the message types the ground station sent and the lost ACKs' opaque_ids."""
    port = free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", capacity_items=50,
                    script=parse_script({}), fly=False).start()
    link = connect(f"udpout:127.0.0.1:{port}")
    recv, send_raw = link.recv, link.send_raw
    dropped: list[int] = []
    sent: list[str] = []

    def lossy_recv(timeout_s: float) -> Any:
        m = recv(timeout_s)
        if (m is not None and m.get_type() == "MISSION_ACK"
                and int(m.type) == mavlink.MAV_MISSION_ACCEPTED
                and (lose is None or len(dropped) < lose)):
            dropped.append(int(m.opaque_id))
            return None
        return m

    def counted(m: Any) -> None:
        sent.append(m.get_type())
        send_raw(m)

    setattr(link, "recv", lossy_recv)  # noqa: B010
    setattr(link, "send_raw", counted)  # noqa: B010
    try:
        yield link, v, sent, dropped
    finally:
        link.close()
        v.stop()


def test_a_lost_final_ack_is_answered_again_by_the_repeated_last_item() -> None:
    """The final MISSION_ACK of a PX4 upload lost on its way to the ground station: the
    upload's quick resend of the last item reaches the PX4 in IDLE, which answers it
    ACCEPTED with the same CRC32 (``mavlink_mission.cpp``: "the GCS did not receive the last
    ack and sent the same item again"), so the upload ends with the id and no read-back
    (no MISSION_REQUEST_LIST sent)."""
    with _px4_losing_acks(1) as (link, v, sent, dropped):
        items = long_route(40)
        res = upload(link, items, verify=False, check_home=False)
        assert dropped == [mission_crc32(items)]
        assert res.opaque_id == mission_crc32(items) and not res.verified
        assert sent.count("MISSION_ITEM_INT") == len(items) + 1  # the last one twice
        assert "MISSION_REQUEST_LIST" not in sent
        assert compare_items(items, v.mission(), check_home=False) is None


@pytest.mark.parametrize("read_back_unconfirmed", [True, False])
def test_an_unacknowledged_upload_is_read_back_unless_the_caller_checks(
        read_back_unconfirmed: bool) -> None:
    """Every MISSION_ACK ACCEPTED lost: the upload ends unconfirmed. By default it reads the
    list back (MISSION_REQUEST_LIST sent, ``verified``); with ``read_back_unconfirmed=False``
    it says ``final_ack_lost`` and leaves the check to the caller (the rolling feed's plan
    id), sending no MISSION_REQUEST_LIST and claiming nothing."""
    with _px4_losing_acks(None) as (link, v, sent, dropped):
        items = long_route(30)
        res = upload(link, items, verify=False, check_home=False,
                     read_back_unconfirmed=read_back_unconfirmed)
        assert res.final_ack_lost and res.opaque_id == 0 and dropped
        assert res.verified is read_back_unconfirmed
        assert ("MISSION_REQUEST_LIST" in sent) is read_back_unconfirmed
        assert compare_items(items, v.mission(), check_home=False) is None
