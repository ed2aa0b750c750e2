"""ArduPilot's mission file over MAVLink FTP (issue 25): the file layout and the FTP packet as
properties, the fake's server by ArduPilot's rules (GCS_FTP.cpp, AP_Filesystem_Mission.cpp),
then the client over real loopback sockets, clean and through the lossy relay."""

from __future__ import annotations

import struct
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import free_port
from harness.relays import lossy_relay
from harness.routes import long_route
from stealthplan.errors import LinkError
from stealthplan.link import connect
from stealthplan.link.ftp import (
    DATA_BYTES,
    ERR_EOF,
    ERR_FAIL,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_SESSION,
    OP_ACK,
    OP_CREATE_FILE,
    OP_NAK,
    OP_OPEN_FILE_RO,
    OP_READ_FILE,
    OP_TERMINATE_SESSION,
    OP_WRITE_FILE,
    FtpClient,
    FtpNak,
    FtpPacket,
)
from stealthplan.link.mission_ftp import MissionFile, ftp_capable
from stealthplan.link.verify import compare_items, item_difference
from stealthplan.mavlink.mission_file import (
    HEADER,
    ITEM_BYTES,
    MISSION_FILE,
    MISSION_MAGIC,
    item_offset,
    pack_item,
    pack_mission,
    unpack_header,
    unpack_item,
    unpack_mission,
)
from stealthplan.mission import MissionItem
from stealthplan.vehicle import FakeVehicle
from stealthplan.vehicle.ftp_server import SESSION_TIMEOUT_S, FtpServer
from stealthplan.vehicle.storage import ArduPilotStorage

f32 = st.floats(width=32, allow_nan=False)
i32 = st.integers(-2**31, 2**31 - 1)
u8 = st.integers(0, 255)
items_st = st.builds(
    MissionItem, seq=st.integers(0, 0xFFFF), command=st.integers(0, 0xFFFF), frame=u8,
    param1=f32, param2=f32, param3=f32, param4=f32, lat_e7=i32, lon_e7=i32, alt_m=f32,
    current=u8, autocontinue=u8, mission_type=u8)


# --------------------------------------------------------------------------- the layout


@settings(max_examples=200, deadline=None)
@given(item=items_st, seq=st.integers(0, 0xFFFF), ts=u8, tc=u8)
def test_an_item_packs_as_arduPilots_mavlink_mission_item_int_t(item: MissionItem, seq: int,
                                                                 ts: int, tc: int) -> None:
    """38 bytes in MAVLink's wire order (mavlink_mission_item_int_t: the four params, x, y,
    z, seq, command, the target ids, frame, current, autocontinue, mission_type), written
    here field by field from that order, and back."""
    raw = pack_item(item, seq, ts, tc)
    assert len(raw) == ITEM_BYTES == 38
    want = (struct.pack("<4f", item.param1, item.param2, item.param3, item.param4)
            + struct.pack("<iif", item.lat_e7, item.lon_e7, item.alt_m)
            + struct.pack("<HH", seq, item.command)
            + bytes([ts, tc, item.frame, item.current, item.autocontinue, item.mission_type]))
    assert raw == want
    back = unpack_item(raw)
    assert back == replace(item, seq=seq)


@settings(max_examples=100, deadline=None)
@given(items=st.lists(items_st, min_size=1, max_size=20), start=st.integers(0, 3000),
       in_place=st.booleans())
def test_a_mission_file_round_trips(items: list[MissionItem], start: int,
                                    in_place: bool) -> None:
    start = start if in_place else 0
    data = pack_mission(items, start=start, in_place=in_place)
    assert len(data) == HEADER.size + len(items) * ITEM_BYTES == item_offset(len(items))
    assert HEADER.unpack_from(data) == (MISSION_MAGIC, 0, int(in_place), start, len(items))
    head, back = unpack_mission(data)
    assert (head.start, head.num_items, head.options) == (start, len(items), int(in_place))
    assert back == [replace(it, seq=start + i) for i, it in enumerate(items)]
    with pytest.raises(ValueError, match="bytes of items"):
        unpack_mission(data[:-1])
    with pytest.raises(ValueError, match="magic"):
        unpack_header(b"\x1b\x67" + data[2:])  # the layout before options and start
    with pytest.raises(ValueError, match="clears the mission starts at slot 0"):
        pack_mission(items, start=1, in_place=False)


@settings(max_examples=200, deadline=None)
@given(seq=st.integers(0, 0xFFFF), session=u8, opcode=u8, req=u8, burst=st.integers(0, 1),
       offset=st.integers(0, 2**32 - 1), data=st.binary(max_size=DATA_BYTES))
def test_an_ftp_packet_round_trips(seq: int, session: int, opcode: int, req: int, burst: int,
                                   offset: int, data: bytes) -> None:
    """The devguide's header: seq (uint16), session, opcode, size, req_opcode,
    burst_complete, a padding byte, offset (uint32), then the data, in 251 bytes."""
    p = FtpPacket(seq, session, opcode, len(data), req, burst, offset, data)
    raw = p.pack()
    assert len(raw) == 251
    assert bytes(raw[:12]) == struct.pack("<HBBBBBBI", seq, session, opcode, len(data), req,
                                          burst, 0, offset)
    assert FtpPacket.unpack(raw) == p
    with pytest.raises(ValueError):
        FtpPacket(seq, session, opcode, data=bytes(DATA_BYTES + 1)).pack()


# --------------------------------------------------------------------------- the server


class _Gcs:
    """Drives a FtpServer directly, with its clock."""

    def __init__(self, capacity: int = 50, running: bool = False) -> None:
        self.storage = ArduPilotStorage(capacity)
        self.replies: list[FtpPacket] = []
        self.events: list[str] = []
        self.running = running
        self.server = FtpServer(self.storage, lambda: self.running,
                                lambda payload, s, c: self.replies.append(
                                    FtpPacket.unpack(payload)), self.events.append)
        self.seq = 0
        self.now = 100.0

    def ask(self, session: int, op: int, *, offset: int = 0, data: bytes = b"",
            size: int | None = None, seq: int | None = None) -> FtpPacket:
        if seq is None:
            self.seq += 1
            seq = self.seq
        p = FtpPacket(seq, session, op, len(data) if size is None else size, offset=offset,
                      data=data)
        self.server.handle(p.pack(), 255, 190, self.now)
        rep = self.replies[-1]
        assert rep.seq == (seq + 1) & 0xFFFF and rep.req_opcode == op
        return rep

    def upload(self, session: int, data: bytes, *, close: bool = True) -> None:
        name = MISSION_FILE.encode()
        assert self.ask(session, OP_CREATE_FILE, data=name).opcode == OP_ACK
        for k in range(0, len(data), DATA_BYTES):
            assert self.ask(session, OP_WRITE_FILE, offset=k,
                            data=data[k:k + DATA_BYTES]).opcode == OP_ACK
        if close:
            assert self.ask(session, OP_TERMINATE_SESSION).opcode == OP_ACK


def _nak(rep: FtpPacket) -> int:
    assert rep.opcode == OP_NAK
    return rep.data[0]


def test_the_server_applies_a_file_by_finish_uploads_rules() -> None:
    g = _Gcs()
    route = long_route(30)
    g.upload(1, pack_mission(route))
    assert compare_items(route, g.storage.items) is None and g.server.applied == 1
    # in place (NO_CLEAR): slots 10..14 replaced, the rest kept; at the count: appended
    new = [replace(it, lat_e7=it.lat_e7 + 500) for it in route[20:25]]
    g.upload(2, pack_mission(new, start=10, in_place=True))
    assert compare_items(new, g.storage.items[10:15]) is None
    assert compare_items(route[:10] + route[15:], g.storage.items[:10] + g.storage.items[15:]) \
        is None
    g.upload(3, pack_mission(route[:2], start=30, in_place=True))
    assert len(g.storage.items) == 32
    before = list(g.storage.items)
    # rejected whole: a bad magic, an item missing (all zero), a DO_JUMP to the file's own
    # count or beyond (its target counted in the file, not the mission), a file one item
    # short (the header's write expanded the buffer to its count: that item is all zero)
    bad = bytearray(pack_mission(new, start=0, in_place=True))
    bad[0] ^= 0xFF
    g.upload(4, bytes(bad))
    missing = bytearray(pack_mission(new, start=0, in_place=True))
    missing[item_offset(2):item_offset(3)] = bytes(ITEM_BYTES)
    g.upload(5, bytes(missing))
    jump = MissionItem(seq=0, command=177, frame=2, param1=3.0, param2=-1.0)
    g.upload(6, pack_mission([jump, route[5], route[6]], start=3, in_place=True))
    g.upload(7, pack_mission(new, start=0, in_place=True)[:-ITEM_BYTES])
    assert g.storage.items == before and g.server.rejected == 4 and g.server.applied == 3
    assert [e.split(":")[1].strip().split()[0] for e in g.events] == ["magic", "an", "DO_JUMP",
                                                                       "an"]
    # the first item that fails stops it, the ones before it written: slot 40 lies beyond
    # the 32 stored (nothing written); then 31 replaced, 32..49 appended, 50 beyond the 50
    # the vehicle stores
    g.upload(8, pack_mission(new[:2], start=40, in_place=True))
    assert g.storage.items == before and g.server.rejected == 5
    fill = long_route(20)
    g.upload(9, pack_mission(fill, start=31, in_place=True))
    assert len(g.storage.items) == 50 and g.server.rejected == 6
    assert compare_items(fill[:19], g.storage.items[31:]) is None
    assert "no room for item 50" in g.events[-1]


def test_a_clearing_file_keeps_what_lies_beyond_while_the_mission_runs() -> None:
    """AP_Mission::clear is refused while the mission runs: the file's items then replace
    the first slots and the rest stays (why the feed uploads a whole ring by file only on a
    vehicle that is not armed)."""
    g = _Gcs(running=True)
    route = long_route(30)
    g.storage.items.extend(route)
    short = [replace(it, alt_m=it.alt_m + 7.0) for it in route[:10]]
    g.upload(1, pack_mission(short))
    assert len(g.storage.items) == 30
    assert compare_items(short + route[10:], g.storage.items) is None


def test_the_server_answers_a_rerequest_with_its_last_reply_and_reads_live_items() -> None:
    g = _Gcs()
    route = long_route(20)
    g.storage.items.extend(route)
    name = MISSION_FILE.encode()
    rep = g.ask(9, OP_OPEN_FILE_RO, data=name)
    assert rep.opcode == OP_ACK and struct.unpack("<I", rep.data)[0] == 1024 * 1024
    r1 = g.ask(9, OP_READ_FILE, offset=0, size=DATA_BYTES)
    assert unpack_header(r1.data).num_items == 20
    head_and_items = r1.data
    # the same request again: the same reply, though the item changed meanwhile
    g.storage.items[1] = replace(route[1], lat_e7=route[1].lat_e7 + 9)
    again = g.ask(9, OP_READ_FILE, offset=0, size=DATA_BYTES, seq=g.seq)
    assert again == r1 and again.data == head_and_items
    # a new request reads what is stored now
    r2 = g.ask(9, OP_READ_FILE, offset=item_offset(1), size=ITEM_BYTES)
    assert unpack_item(r2.data).lat_e7 == route[1].lat_e7 + 9
    # an offset inside an item, across items; past the last item: EndOfFile
    r3 = g.ask(9, OP_READ_FILE, offset=item_offset(3) + 5, size=ITEM_BYTES * 2)
    three = pack_item(route[3], 3) + pack_item(route[4], 4) + pack_item(route[5], 5)
    assert r3.data == three[5:5 + 2 * ITEM_BYTES]
    assert _nak(g.ask(9, OP_READ_FILE, offset=item_offset(20), size=10)) == ERR_EOF
    assert _nak(g.ask(9, OP_WRITE_FILE, offset=0, data=b"x")) == ERR_FAIL  # read mode
    assert _nak(g.ask(9, OP_OPEN_FILE_RO, data=b"@PARAM/param.pck")) == ERR_FAIL  # one file
    assert g.ask(9, OP_TERMINATE_SESSION).opcode == OP_ACK
    assert _nak(g.ask(9, OP_OPEN_FILE_RO, data=b"@PARAM/param.pck")) == ERR_FILE_NOT_FOUND


def test_an_idle_session_is_refused_then_closed_and_its_file_applied() -> None:
    """GCS_FTP.cpp: another session is refused (InvalidSession) while the open file's last
    reply is under 3 s old; after that, another session's request closes it, and a write
    file is applied then. A ground station that died between its last write and its
    terminate has its file applied by the next session: the feed reads a window back only
    through a session of its own, which comes after that."""
    g = _Gcs()
    route = long_route(12)
    g.upload(1, pack_mission(route), close=False)
    assert g.storage.items == []
    name = MISSION_FILE.encode()
    g.now += SESSION_TIMEOUT_S - 0.5
    assert _nak(g.ask(2, OP_OPEN_FILE_RO, data=name)) == ERR_INVALID_SESSION
    assert g.ask(2, OP_TERMINATE_SESSION).opcode == OP_ACK  # another session's: only ACKed
    assert g.storage.items == []
    g.now += SESSION_TIMEOUT_S + 0.1
    assert g.ask(2, OP_OPEN_FILE_RO, data=name).opcode == OP_ACK
    assert compare_items(route, g.storage.items) is None


# --------------------------------------------------------------------------- over a link


def _vehicle(ftp: bool = True, loss: float = 0.0):
    port = free_port()
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", autopilot="ardupilot", capacity_items=300,
                    ftp=ftp).start()
    relay = None
    if loss:
        relay, port = lossy_relay(port, loss, seed=5)
    return v, relay, f"udpout:127.0.0.1:{port}"


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_the_mission_file_over_a_link_is_exact(loss: float) -> None:
    v, relay, url = _vehicle(loss=loss)
    link = connect(url)
    try:
        mf = MissionFile.probe(link, lambda _: None)
        assert mf is not None
        route = long_route(250)
        mf.write(0, route, in_place=False)
        assert compare_items(route, mf.read(0, 250), check_home=False) is None
        new = [replace(it, lat_e7=it.lat_e7 + 321) for it in route[100:160]]
        mf.write(40, new)
        stored = v.mission()
        assert compare_items(route[:40] + new + route[100:], stored) is None
        assert all(item_difference(a, b) is None for a, b in zip(new, mf.read(40, 60),
                                                                 strict=True))
        assert mf.header().num_items == 250
        with pytest.raises(LinkError, match="holds items up to 249"):
            mf.read(240, 20)
        assert mf.ftp.resends > 0 if loss else mf.ftp.resends == 0
    finally:
        link.close()
        if relay is not None:
            relay.stop()
        v.stop()


def test_a_vehicle_without_ftp_is_not_asked_for_files() -> None:
    v, _, url = _vehicle(ftp=False)
    link = connect(url)
    try:
        assert not ftp_capable(link)
        assert MissionFile.probe(link, lambda _: None) is None
        # asked anyway, it stays silent (the message is unknown to it): a timeout, no answer
        mf = MissionFile(link)
        mf.ftp.no_answer_s, mf.ftp.no_answer_sends = 1.0, 3
        with pytest.raises(LinkError, match=r"no answer for .* \(3 sends\)"):
            mf.header()
    finally:
        link.close()
        v.stop()


def test_a_refused_open_is_an_ftp_nak() -> None:
    v, _, url = _vehicle()
    link = connect(url)
    try:
        mf = MissionFile(link)
        with pytest.raises(FtpNak) as exc:
            mf.ftp.open("@PARAM/param.pck", write=False)
        assert exc.value.code == ERR_FILE_NOT_FOUND and exc.value.exit_code == 4
    finally:
        link.close()
        v.stop()


def test_a_vehicle_that_says_ftp_but_does_not_answer_it_keeps_to_the_protocol() -> None:
    """AUTOPILOT_VERSION says FTP, but FILE_TRANSFER_PROTOCOL goes unanswered (a board
    whose FTP thread failed to start: GCS_FTP.cpp's ``ftp_init`` then only says "failed to
    initialize MAVFTP"): the header read gives up after the probe's few sends, and the
    feed is told."""
    v, _, url = _vehicle()
    assert v.ftp is not None
    setattr(v.ftp, "handle", lambda *a, **k: None)  # noqa: B010
    link = connect(url)
    said: list[str] = []
    try:
        assert ftp_capable(link)
        assert MissionFile.probe(link, said.append) is None
        assert said and "but not its mission" in said[0] and "no answer" in said[0]
        assert "(6 sends)" in said[0]
    finally:
        link.close()
        v.stop()


def test_an_open_refused_as_busy_waits_for_the_vehicle_to_close_the_other_file() -> None:
    """A file left open by another session (a stale copy of an open delivered after its
    session ended, or a ground station killed mid-session): the next open is refused
    (InvalidSession) while the vehicle keeps answering, so the client waits in silence
    until ArduPilot's 3 s close, then gets in. The other file was empty: not applied."""
    v, _, url = _vehicle()
    link = connect(url)
    try:
        mf = MissionFile(link)
        route = long_route(40)
        mf.write(0, route, in_place=False)
        stray = FtpClient(link)
        stray.open(MISSION_FILE, write=True)  # never written, never terminated
        got = mf.read(0, 40)
        assert compare_items(route, got, check_home=False) is None
        assert mf.ftp.busy_waits == 1
        assert v.ftp is not None and v.ftp.rejected == 1 and v.ftp.applied == 1
    finally:
        link.close()
        v.stop()
