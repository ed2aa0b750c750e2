"""MAVLink FTP (https://mavlink.io/en/services/ftp.html), the client side of the operations a
mission file needs: open for reading, read, create, write, terminate (``link.mission_ftp``
uses them; issue 25).

Each request travels in FILE_TRANSFER_PROTOCOL's 251-byte payload: a 12-byte header (seq,
session, opcode, size, req_opcode, burst_complete, padding, offset) and up to 239 bytes of
data. The server answers request ``seq`` with ACK or NAK numbered ``seq + 1``, naming the
request's opcode. What ArduPilot's server (``libraries/GCS_MAVLink/GCS_FTP.cpp``) does that
this client relies on:

- ``ftp_worker``: a request whose ``seq + 1`` is the last reply's seq, from the same sender
  and session, gets that reply again ("if it's a rerequest and we still have the last
  response then send it"); any other request is carried out. Reads and writes name their
  offset, so carrying one out twice changes nothing: a request is resent, with its seq,
  until answered.
- ``handle_file_transfer_protocol`` queues at most 5 requests (``ObjectBuffer<pending_ftp>(5)``)
  and drops the rest "like lost data": at most ``IN_FLIGHT`` requests are outstanding.
- One file is open at a time, for the session that opened it; another session's request is
  refused (InvalidSession) until that one has been idle for ``FTP_SESSION_TIMEOUT`` (3 s),
  when it is closed; every reply it sends, a refusal too, restarts that time. Terminate or
  reset of another session is just acknowledged. So each session of this client has its
  own id, and an open refused as busy waits in silence before it asks again.
"""

from __future__ import annotations

import random
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import LinkError
from .connection import Link
from .transfer import RESYNC_AFTER

OP_NONE = 0
OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_OPEN_FILE_RO = 4
OP_READ_FILE = 5
OP_CREATE_FILE = 6
OP_WRITE_FILE = 7
OP_OPEN_FILE_WO = 11
OP_BURST_READ_FILE = 15
OP_ACK = 128
OP_NAK = 129

ERR_FAIL = 1
ERR_FAIL_ERRNO = 2
ERR_INVALID_DATA_SIZE = 3
ERR_INVALID_SESSION = 4
ERR_NO_SESSIONS = 5
ERR_EOF = 6
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_EXISTS = 8
ERR_FILE_PROTECTED = 9
ERR_FILE_NOT_FOUND = 10
ERROR_NAMES = {
    0: "None", ERR_FAIL: "Fail", ERR_FAIL_ERRNO: "FailErrno",
    ERR_INVALID_DATA_SIZE: "InvalidDataSize", ERR_INVALID_SESSION: "InvalidSession",
    ERR_NO_SESSIONS: "NoSessionsAvailable", ERR_EOF: "EndOfFile",
    ERR_UNKNOWN_COMMAND: "UnknownCommand", ERR_FILE_EXISTS: "FileExists",
    ERR_FILE_PROTECTED: "FileProtected", ERR_FILE_NOT_FOUND: "FileNotFound",
}

PAYLOAD_BYTES = 251
HEADER = struct.Struct("<HBBBBBxI")
DATA_BYTES = PAYLOAD_BYTES - HEADER.size  # 239
#: requests outstanding at once (ArduPilot queues 5)
IN_FLIGHT = 4
#: an FTP exchange with nothing back for this long fails (as ``slots.NO_ANSWER_S``), once
#: its oldest request went out NO_ANSWER_SENDS times: at 20 % loss each way a round trip
#: fails 36 % of the time, 8 in a row once in 3,600 (a 250-item write and read-back makes
#: about 100 exchanges: the suite saw it), 12 once in 200,000
NO_ANSWER_S = 5.0
NO_ANSWER_SENDS = 12
#: a request is resent after at most this long (s) without its reply
RESEND_CEILING_S = 1.0
#: an open refused as busy (another session's file is open: a stale copy of an open may
#: have opened one) waits this long in silence before it asks again, at most BUSY_RETRIES
#: times: ArduPilot closes a session's file once its last reply is 3 s old, and every reply
#: it sends, a refusal too, restarts that (``ftp.last_send_ms``)
BUSY_WAIT_S = 3.3
BUSY_RETRIES = 2
#: what an open refused as busy is answered (another session's file is open)
BUSY = (ERR_INVALID_SESSION, ERR_FAIL, ERR_NO_SESSIONS)


@dataclass(frozen=True)
class FtpPacket:
    """One FTP request or reply (the payload of FILE_TRANSFER_PROTOCOL)."""

    seq: int
    session: int
    opcode: int
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    def pack(self) -> list[int]:
        """The 251 payload bytes."""
        if len(self.data) > DATA_BYTES:
            raise ValueError(f"an FTP packet carries at most {DATA_BYTES} bytes of data")
        raw = HEADER.pack(self.seq & 0xFFFF, self.session & 0xFF, self.opcode, self.size,
                          self.req_opcode, self.burst_complete, self.offset) + self.data
        return list(raw.ljust(PAYLOAD_BYTES, b"\0"))

    @classmethod
    def unpack(cls, payload: Sequence[int]) -> FtpPacket:
        raw = bytes(int(b) & 0xFF for b in payload).ljust(PAYLOAD_BYTES, b"\0")
        seq, session, opcode, size, req_opcode, burst, offset = HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, req_opcode, burst, offset,
                   raw[HEADER.size:HEADER.size + min(size, DATA_BYTES)])


class FtpNak(LinkError):
    """The vehicle's FTP server refused a request (``code``: its FTP error; ``opcode``: the
    request's)."""

    def __init__(self, message: str, code: int, opcode: int = OP_NONE) -> None:
        self.code = code
        self.opcode = opcode
        super().__init__(message, result=f"FTP {ERROR_NAMES.get(code, code)}", stage="ftp")


class FtpClient:
    """Requests to the FTP server of the vehicle on ``link`` (component: the link's target)."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self._seq = random.randrange(0x10000)
        # a restarted ground station must not take up its predecessor's session
        self._session = random.randrange(0x100)
        self.requests = 0
        self.resends = 0
        self.busy_waits = 0
        #: an exchange fails with nothing back for this long and this many sends
        self.no_answer_s = NO_ANSWER_S
        self.no_answer_sends = NO_ANSWER_SENDS

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def new_session(self) -> int:
        self._session = (self._session + 1) & 0xFF
        return self._session

    def _send(self, pkt: FtpPacket) -> None:
        conn = self.link.conn
        msg = conn.mav.file_transfer_protocol_encode(
            0, self.link.target_system, self.link.target_component, pkt.pack())
        self.link.send_raw(msg)

    def exchange(self, requests: Sequence[FtpPacket], *, what: str,
                 eof_ends: bool = False) -> list[FtpPacket]:
        """Send ``requests`` (each numbered here), at most IN_FLIGHT at a time, each resent
        until its reply comes; the replies in order. FtpNak on the first NAK (with
        ``eof_ends``, an EndOfFile NAK is a reply with no data), LinkError "timeout" after
        NO_ANSWER_S with nothing back."""
        reqs = [FtpPacket(self._next_seq(), r.session, r.opcode, r.size, r.req_opcode,
                          r.burst_complete, r.offset, r.data) for r in requests]
        replies: dict[int, FtpPacket] = {}
        sent_at: dict[int, float] = {}
        sends: dict[int, int] = {}
        answered_at = time.monotonic()
        silent_rounds = 0
        rtt = self.link.rtt
        while len(replies) < len(reqs):
            now = time.monotonic()
            open_idx = [i for i in range(len(reqs)) if i not in replies][:IN_FLIGHT]
            if (now - answered_at > self.no_answer_s
                    and sends.get(open_idx[0], 0) >= self.no_answer_sends):
                raise LinkError(f"FTP {what}: no answer for {now - answered_at:.1f} s "
                                f"({sends[open_idx[0]]} sends)", result="timeout",
                                stage="ftp")
            rto = rtt.rto(RESEND_CEILING_S)
            due = [i for i in open_idx if i not in sent_at or now - sent_at[i] >= rto]
            if any(i in sent_at for i in due):
                rtt.expired()  # once a round, however many requests it resends
            if due and silent_rounds >= RESYNC_AFTER:
                self.link.resync()  # a stray start byte may be swallowing the requests
                silent_rounds = 0
            for i in due:
                self.resends += i in sent_at
                self._send(reqs[i])
                self.requests += 1
                sent_at[i] = time.monotonic()
                sends[i] = sends.get(i, 0) + 1
            wait_until = min(sent_at[i] for i in open_idx) + rto
            got_any = False
            while (left := wait_until - time.monotonic()) > 0:
                msg = self.link.recv(left)
                if msg is None:
                    break
                if msg.get_type() != "FILE_TRANSFER_PROTOCOL" or not self.link.is_for_us(msg):
                    continue
                if int(getattr(msg, "target_network", 0)) != 0:
                    continue
                rep = FtpPacket.unpack(msg.payload)
                k = self._match(reqs, rep, replies)
                if k is None:
                    continue  # a reply to a request answered already, or not ours
                i = k
                code = rep.data[0] if rep.data else 0
                if rep.opcode == OP_NAK and eof_ends and code == ERR_EOF:
                    rep = FtpPacket(rep.seq, rep.session, rep.opcode, 0, rep.req_opcode)
                elif rep.opcode == OP_NAK:
                    raise FtpNak(f"FTP {what}: the vehicle refused "
                                 f"({ERROR_NAMES.get(code, code)})", code, reqs[i].opcode)
                if sends.get(i) == 1:
                    rtt.sample(time.monotonic() - sent_at[i])  # Karn: sent once
                replies[i] = rep
                answered_at = time.monotonic()
                got_any = True
                if all(j in replies for j in open_idx):
                    break
            silent_rounds = 0 if got_any else silent_rounds + 1
        return [replies[i] for i in range(len(reqs))]

    @staticmethod
    def _match(reqs: Sequence[FtpPacket], rep: FtpPacket,
               replies: dict[int, FtpPacket]) -> int | None:
        if rep.opcode not in (OP_ACK, OP_NAK):
            return None
        for i, r in enumerate(reqs):
            if i in replies or rep.seq != (r.seq + 1) & 0xFFFF or rep.req_opcode != r.opcode:
                continue
            opening = r.opcode in (OP_OPEN_FILE_RO, OP_CREATE_FILE, OP_OPEN_FILE_WO)
            if opening or rep.session == r.session:  # PX4 names the session on opening
                return i
        return None

    def open(self, path: str, *, write: bool) -> tuple[int, int]:
        """Open ``path`` (created and truncated for ``write``): (session, size the server
        gives; 0 for a write). Refused as busy (another session's file is open), asked
        again with a new session after BUSY_WAIT_S of silence, BUSY_RETRIES times."""
        name = path.encode()
        op = OP_CREATE_FILE if write else OP_OPEN_FILE_RO
        busy = 0
        while True:
            session = self.new_session()
            try:
                (rep,) = self.exchange([FtpPacket(0, session, op, len(name), data=name)],
                                       what=f"open {path}")
            except FtpNak as exc:
                if exc.code not in BUSY or busy >= BUSY_RETRIES:
                    raise
                busy += 1
                self.busy_waits += 1
                self._pause(BUSY_WAIT_S)
                continue
            size = struct.unpack_from("<I", rep.data.ljust(4, b"\0"))[0] if not write else 0
            return rep.session, size

    def read(self, session: int, offset: int, size: int) -> bytes:
        """Bytes ``offset`` .. ``offset + size`` of the open file (as many as it has)."""
        reqs = [FtpPacket(0, session, OP_READ_FILE, min(DATA_BYTES, offset + size - o),
                          offset=o)
                for o in range(offset, offset + size, DATA_BYTES)]
        out = bytearray()
        for req, rep in zip(reqs, self.exchange(reqs, what="read", eof_ends=True),
                            strict=True):
            out += rep.data[:req.size]
            if len(rep.data) < req.size:
                break  # the file ends there
        return bytes(out)

    def write(self, session: int, offset: int, data: bytes) -> None:
        """Write ``data`` at ``offset`` of the open file."""
        reqs = [FtpPacket(0, session, OP_WRITE_FILE, len(chunk), offset=offset + k,
                          data=chunk)
                for k in range(0, len(data), DATA_BYTES)
                for chunk in (data[k:k + DATA_BYTES],)]
        self.exchange(reqs, what="write")

    def terminate(self, session: int) -> None:
        """End ``session`` (the server closes its file: ArduPilot applies a mission file then)."""
        self.exchange([FtpPacket(0, session, OP_TERMINATE_SESSION)], what="terminate")

    def _pause(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.link.recv(left)
