"""The fake ArduPilot's MAVLink FTP server and its ``@MISSION/mission.dat`` file (issue 25),
written from ArduPilot's source: ``libraries/GCS_MAVLink/GCS_FTP.cpp`` (``ftp_worker``) and
``libraries/AP_Filesystem/AP_Filesystem_Mission.cpp``. What it keeps of them:

- the last reply is sent again for a request numbered one below it from the same sender
  and session; every other request is carried out;
- one file open at a time, owned by the session that opened it; another session is refused
  (InvalidSession) while that one's last reply is under ``SESSION_TIMEOUT_S`` old, and after
  that its file is closed when another session's request arrives (OpenFileRO closes it
  after the same idle time); terminate or reset of another session is only acknowledged;
- OpenFileRO answers the size ``stat`` gives, a fixed 1 MiB; ReadFile reads the header,
  then the stored items as they are at the moment of reading, and NAKs EndOfFile past them;
- CreateFile / OpenFileWO start an empty buffer (a second upload while one is open: Fail);
  WriteFile fills it at the offset, expanded to the header's size on the header's write;
- the file is applied when it is closed (TerminateSession, ResetSessions, or the idle
  close), by ``finish_upload``'s rules: magic, exactly ``num_items`` whole items, none all
  zero, no DO_JUMP at or beyond the file's own count or to 0; without NO_CLEAR the mission
  is cleared first, unless it runs (``AP_Mission::clear``); item ``i`` replaces slot
  ``start + i`` or is appended at the count; the first failure stops it, with the items
  before it already written. The outcome is not told: TerminateSession is ACKed anyway.

Left out: directories, removal, CRC, burst reads (NAK Fail, as an unsupported opcode), and
any file but the mission.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from ..link.ftp import (
    DATA_BYTES,
    ERR_EOF,
    ERR_FAIL,
    ERR_FAIL_ERRNO,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_DATA_SIZE,
    ERR_INVALID_SESSION,
    OP_ACK,
    OP_CREATE_FILE,
    OP_NAK,
    OP_NONE,
    OP_OPEN_FILE_RO,
    OP_OPEN_FILE_WO,
    OP_READ_FILE,
    OP_RESET_SESSIONS,
    OP_TERMINATE_SESSION,
    OP_WRITE_FILE,
    FtpPacket,
)
from ..link.ring import MAV_CMD_DO_JUMP
from ..mavlink.mission_file import (
    HEADER,
    ITEM_BYTES,
    MISSION_FILE,
    MISSION_MAGIC,
    OPTION_NO_CLEAR,
    pack_item,
    unpack_item,
)
from ..mission import MAV_MISSION_TYPE_MISSION
from .storage import MissionStorage

#: GCS_FTP.cpp's FTP_SESSION_TIMEOUT (3000 ms)
SESSION_TIMEOUT_S = 3.0
#: AP_Filesystem_Mission::stat: "give fixed size to avoid needing to scan entire file"
STAT_SIZE = 1024 * 1024
ENOSPC = 28


@dataclass
class _OpenFile:
    write: bool
    num_items: int
    buf: bytearray
    ofs: int = 0


class FtpServer:
    """The FTP server of a fake ArduPilot whose mission is ``storage``; ``running()`` says
    whether its mission runs (then a clearing file is not cleared), ``send(payload, sysid,
    compid)`` sends a reply, ``event`` notes what a closed file did."""

    def __init__(self, storage: MissionStorage, running: Callable[[], bool],
                 send: Callable[[list[int], int, int], None],
                 event: Callable[[str], None],
                 fault: Callable[[range], str | None] | None = None) -> None:
        self.storage = storage
        self.running = running
        self.send = send
        self.event = event
        #: the fault script's say on a WriteFile carrying these slots: "reboot" (the
        #: vehicle reboots and hears nothing of it), "nak" (refused, FailErrno ENOSPC)
        self.fault = fault
        self.file: _OpenFile | None = None
        self.session = -1
        self.last_send = -1e9
        self._last: tuple[int, int, FtpPacket] | None = None  # (sysid, compid, reply)
        self.applied = 0
        self.rejected = 0
        #: the files applied since the owner last took them: (start, items, cleared first)
        self.done: list[tuple[int, int, bool]] = []

    def reset(self) -> None:
        """A reboot: the open file, its buffer and the last reply are gone (RAM)."""
        self.file, self.session, self._last = None, -1, None

    def handle(self, payload: list[int], sysid: int, compid: int,
               now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        req = FtpPacket.unpack(payload)
        last = self._last
        if (last is not None and last[0] == sysid and last[2].session == req.session
                and (req.seq + 1) & 0xFFFF == last[2].seq):
            self._reply(last[2], sysid, compid, now)  # a re-request
            return
        rep = self._carry_out(req, now)
        if rep is not None:
            self._reply(rep, sysid, compid, now)

    def _reply(self, rep: FtpPacket, sysid: int, compid: int, now: float) -> None:
        self._last = (sysid, compid, rep)
        self.last_send = now
        self.send(rep.pack(), sysid, compid)

    def _carry_out(self, req: FtpPacket, now: float) -> FtpPacket | None:
        def ack(size: int = 0, offset: int = 0, data: bytes = b"") -> FtpPacket:
            return FtpPacket((req.seq + 1) & 0xFFFF, req.session, OP_ACK, size, req.opcode,
                             0, offset, data)

        def nak(code: int) -> FtpPacket:
            return FtpPacket((req.seq + 1) & 0xFFFF, req.session, OP_NAK, 1, req.opcode,
                             0, 0, bytes([code]))

        op = req.opcode
        if req.size > DATA_BYTES:
            return nak(ERR_INVALID_DATA_SIZE)
        other = req.session != self.session
        if other and op in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
            return ack()  # "terminating a different session, just ack"
        idle = now - self.last_send >= SESSION_TIMEOUT_S
        if self.file is not None and other and not idle:
            return nak(ERR_INVALID_SESSION)
        if self.file is not None and other:
            self._close()  # the old session idled out: its file is closed (and applied)
        if op == OP_NONE:
            return ack()
        if op in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
            self._close()
            return ack()
        if op in (OP_OPEN_FILE_RO, OP_CREATE_FILE, OP_OPEN_FILE_WO):
            if op == OP_OPEN_FILE_RO and self.file is not None and now - self.last_send > \
                    SESSION_TIMEOUT_S:
                self._close()
            if self.file is not None:
                return nak(ERR_FAIL)
            name = req.data.split(b"\0", 1)[0]
            if len(name) != req.size or req.size == 0:
                return nak(ERR_INVALID_DATA_SIZE)
            if name.decode(errors="replace") != MISSION_FILE:
                return nak(ERR_FILE_NOT_FOUND)
            write = op != OP_OPEN_FILE_RO
            self.file = _OpenFile(write, len(self.storage.items), bytearray())
            self.session = req.session
            return ack() if write else ack(4, 0, struct.pack("<I", STAT_SIZE))
        if op in (OP_READ_FILE, OP_WRITE_FILE):
            f = self.file
            if f is None:
                return nak(ERR_FILE_NOT_FOUND)
            if f.write != (op == OP_WRITE_FILE):
                return nak(ERR_FAIL)
            if op == OP_WRITE_FILE:
                what = (self.fault(self._slots(f, req.offset, req.data[:req.size]))
                        if self.fault else None)
                if what == "reboot":
                    return None  # rebooting: the request is lost with the session
                if what == "nak":
                    return FtpPacket((req.seq + 1) & 0xFFFF, req.session, OP_NAK, 2,
                                     req.opcode, 0, 0, bytes([ERR_FAIL_ERRNO, ENOSPC]))
                self._write(f, req.offset, req.data[:req.size])
                return ack(0, req.offset)
            data = self._read(f, req.offset, req.size)
            if not data:
                return nak(ERR_EOF)
            return ack(len(data), req.offset, data)
        return nak(ERR_FAIL)  # "Unsupported FTP"

    # ------------------------------------------------------------- the mission file

    def _read(self, f: _OpenFile, offset: int, count: int) -> bytes:
        """AP_Filesystem_Mission::read from ``offset``: header bytes, then live items."""
        out = bytearray()
        if offset < HEADER.size:
            head = HEADER.pack(MISSION_MAGIC, MAV_MISSION_TYPE_MISSION, 0, 0, f.num_items)
            part = head[offset:offset + count]
            out += part
            count -= len(part)
            offset += len(part)
            if count == 0:
                return bytes(out)
        data_ofs = offset - HEADER.size
        items = self.storage.items
        while count > 0:
            idx = data_ofs // ITEM_BYTES
            if idx >= len(items):
                break
            raw = pack_item(items[idx], idx)
            part = raw[data_ofs % ITEM_BYTES:][:count]
            out += part
            count -= len(part)
            data_ofs += len(part)
        return bytes(out)

    @staticmethod
    def _slots(f: _OpenFile, offset: int, data: bytes) -> range:
        """The mission slots a write of ``data`` at ``offset`` carries (the header's
        ``start`` from this write or the buffer, 0 before the header came)."""
        size = len(data)
        head = data if offset == 0 and size >= HEADER.size else bytes(f.buf)
        start = HEADER.unpack_from(head)[3] if len(head) >= HEADER.size else 0
        first = max(0, offset - HEADER.size) // ITEM_BYTES
        last = max(0, offset + size - 1 - HEADER.size) // ITEM_BYTES
        return range(start + first, start + last + 1) if offset + size > HEADER.size \
            else range(0)

    @staticmethod
    def _write(f: _OpenFile, offset: int, data: bytes) -> None:
        """AP_Filesystem_Mission::write: the buffer expanded to the header's size when the
        header arrives at offset 0, and to whatever a write reaches."""
        if offset == 0 and len(data) >= HEADER.size:
            num_items = HEADER.unpack_from(data)[4]
            if num_items < 0xFFFF:
                want = HEADER.size + num_items * ITEM_BYTES
                if want > len(f.buf):
                    f.buf.extend(bytes(want - len(f.buf)))
        if offset + len(data) > len(f.buf):
            f.buf.extend(bytes(offset + len(data) - len(f.buf)))
        f.buf[offset:offset + len(data)] = data

    def _close(self) -> None:
        f, self.file, self.session = self.file, None, -1
        if f is None or not f.write:
            return
        why = self._finish_upload(bytes(f.buf))
        if why is None:
            self.applied += 1
        else:
            self.rejected += 1
            self.event(f"mission file not applied: {why}")

    def _finish_upload(self, b: bytes) -> str | None:
        """AP_Filesystem_Mission::finish_upload; why it failed, or None."""
        if len(b) < HEADER.size:
            return "shorter than its header"
        nitems = (len(b) - HEADER.size) // ITEM_BYTES
        magic, _dtype, options, start, num_items = HEADER.unpack_from(b)
        if magic != MISSION_MAGIC:
            return f"magic {magic:#06x}"
        if nitems != num_items:
            return f"{nitems} items for a header of {num_items}"
        raw = [b[HEADER.size + i * ITEM_BYTES:HEADER.size + (i + 1) * ITEM_BYTES]
               for i in range(nitems)]
        if any(not any(r) for r in raw):
            return "an item is all zero"
        items = self.storage.items
        cleared = not options & OPTION_NO_CLEAR and not self.running()
        if cleared:
            del items[:]  # AP_Mission::clear (refused while the mission runs)
        for i, r in enumerate(raw):
            it = unpack_item(r)
            if it.command == MAV_CMD_DO_JUMP and (int(it.param1) >= nitems
                                                  or int(it.param1) == 0):
                return f"DO_JUMP to {int(it.param1)} in a file of {nitems} items"
            idx = start + i
            item = replace(it, seq=idx, current=0)
            if idx == len(items):
                if len(items) >= self.storage.capacity:
                    return f"no room for item {idx}"
                items.append(item)  # add_cmd
            elif idx < len(items):
                items[idx] = item  # replace_cmd
            else:
                return f"item {idx} beyond the {len(items)} stored"
        self.done.append((start, nitems, cleared))
        return None
