"""ArduPilot's stored mission as the file ``@MISSION/mission.dat`` over MAVLink FTP: the rolling
feed's bulk writes and read-backs (issue 25; ``link.slots`` chooses, ``docs/rolling.md``
has the lines relied on and the bytes measured).

Why: the mission protocol pulls every item with its own request, and ArduPilot has no plan
id, so a verified write costs the items twice and a request each way (2.66x their own
bytes). The file carries 6.3 items per FILE_TRANSFER_PROTOCOL frame, one small ACK or
request each, both ways.

What ArduPilot does with the file (``libraries/AP_Filesystem/AP_Filesystem_Mission.cpp``,
layout in ``mavlink.mission_file``):

- ``read``: the header (the stored count), then each item as ``mission->get_item`` gives
  it, the same conversion a MISSION_REQUEST_INT is answered with, from any offset.
- ``write`` only fills a buffer; ``close`` (FTP TerminateSession) runs ``finish_upload``,
  under the mission's semaphore: the header must carry the magic and exactly the items
  sent, no item may be all zero, a DO_JUMP's target must lie below the file's own item
  count; then, with NO_CLEAR, item ``i`` replaces slot ``start + i`` (``replace_cmd``, or
  ``add_cmd`` at the count), else the mission is cleared first (``clear``, refused while
  it runs). Its result never reaches the ground station: GCS_FTP.cpp's TerminateSession
  answers ACK whatever ``close`` returned, so every write is read back.
- A mission file with no NO_CLEAR, an older layout, or no @MISSION backend at all: the
  header read first (``MissionFile.probe``) shows it, and the feed keeps to the mission
  protocol.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

from ..errors import LinkError
from ..mavlink import mavlink
from ..mavlink.mission_file import (
    HEADER,
    ITEM_BYTES,
    MISSION_FILE,
    FileHeader,
    item_offset,
    pack_mission,
    unpack_header,
    unpack_items,
)
from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from .connection import Link
from .ftp import NO_ANSWER_S, NO_ANSWER_SENDS, FtpClient
from .telemetry import MAV_CMD_REQUEST_MESSAGE

#: how long AUTOPILOT_VERSION is waited for (s): a vehicle that sends none has no FTP here
VERSION_WAIT_S = 1.0
#: the header's read, the probe, gives up sooner than a transfer (s, sends)
PROBE_NO_ANSWER_S = 2.0
PROBE_NO_ANSWER_SENDS = 6


def ftp_capable(link: Link, wait_s: float = VERSION_WAIT_S) -> bool:
    """Whether the vehicle says it serves MAVLink FTP: MAV_PROTOCOL_CAPABILITY_FTP in the
    AUTOPILOT_VERSION it sends on MAV_CMD_REQUEST_MESSAGE (asked twice within ``wait_s``;
    a refusal, or nothing, is a no)."""
    end = time.monotonic() + wait_s
    asked = 0
    next_ask = 0.0
    while (now := time.monotonic()) < end:
        if now >= next_ask and asked < 2:
            link.send("command_long", MAV_CMD_REQUEST_MESSAGE, 0,
                      mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            asked += 1
            next_ask = now + wait_s / 2
        msg = link.recv(min(0.05, max(0.0, end - now)))
        if msg is None:
            continue
        t = msg.get_type()
        if t == "AUTOPILOT_VERSION":
            return bool(int(msg.capabilities) & mavlink.MAV_PROTOCOL_CAPABILITY_FTP)
        if (t == "COMMAND_ACK" and int(msg.command) == MAV_CMD_REQUEST_MESSAGE
                and int(msg.result) not in (mavlink.MAV_RESULT_ACCEPTED,
                                            mavlink.MAV_RESULT_IN_PROGRESS)):
            return False
    return False


class MissionFile:
    """The vehicle's ``@MISSION/mission.dat`` through ``client``."""

    def __init__(self, link: Link, client: FtpClient | None = None) -> None:
        self.link = link
        self.ftp = client or FtpClient(link)

    @classmethod
    def probe(cls, link: Link, log: Callable[[str], None]) -> MissionFile | None:
        """A MissionFile if the vehicle serves FTP and its mission file has the layout
        written here (read its header), else None (said in ``log``)."""
        if not ftp_capable(link):
            return None
        mf = cls(link)
        ftp = mf.ftp
        # a vehicle that says FTP but does not answer it costs the feed a few seconds only
        ftp.no_answer_s, ftp.no_answer_sends = PROBE_NO_ANSWER_S, PROBE_NO_ANSWER_SENDS
        try:
            head = mf.header()
        except (LinkError, ValueError) as exc:
            log(f"the vehicle serves FTP, but not its mission as {MISSION_FILE} ({exc}): "
                "the mission protocol only")
            return None
        ftp.no_answer_s, ftp.no_answer_sends = NO_ANSWER_S, NO_ANSWER_SENDS
        log(f"the vehicle serves its mission as {MISSION_FILE} over FTP ({head.num_items} "
            "items): windows are written and read back through it")
        return mf

    @contextmanager
    def _session(self, *, write: bool) -> Iterator[int]:
        """An FTP session with the mission file open (for ``write``: created), terminated
        on leaving, whatever happened (ArduPilot applies a written file then)."""
        session, _ = self.ftp.open(MISSION_FILE, write=write)
        try:
            yield session
        finally:
            self.ftp.terminate(session)

    def header(self) -> FileHeader:
        """The stored mission's header (its item count)."""
        with self._session(write=False) as session:
            head = unpack_header(self.ftp.read(session, 0, HEADER.size))
        if head.data_type != MAV_MISSION_TYPE_MISSION:
            raise ValueError(f"the file holds mission type {head.data_type}")
        return head

    def read_all(self) -> list[MissionItem]:
        """The whole stored mission, in one session: its header, then its items."""
        with self._session(write=False) as session:
            head = unpack_header(self.ftp.read(session, 0, HEADER.size))
            data = self.ftp.read(session, item_offset(0), head.num_items * ITEM_BYTES)
        items = unpack_items(data)
        if len(items) != head.num_items:
            raise LinkError(f"the vehicle's mission file ended after {len(items)} of its "
                            f"{head.num_items} items", result="mismatch", stage="download")
        return items

    def read(self, start: int, count: int) -> list[MissionItem]:
        """Stored items ``start`` .. ``start + count - 1``; LinkError "mismatch" if the
        vehicle holds fewer."""
        with self._session(write=False) as session:
            data = self.ftp.read(session, item_offset(start), count * ITEM_BYTES)
        items = unpack_items(data, start)
        if len(items) < count:
            raise LinkError(f"the vehicle holds items up to {start + len(items) - 1}, not "
                            f"{start + count - 1}", result="mismatch", stage="verify")
        return items

    def write(self, start: int, items: Sequence[MissionItem], *, in_place: bool = True) -> None:
        """Write ``items`` to slots ``start``.. (``in_place``: the rest kept; else the whole
        mission, cleared first). The vehicle applies it when the session ends and says
        nothing of the outcome: the caller reads it back."""
        data = pack_mission(items, start=start, in_place=in_place,
                            target_system=self.link.target_system,
                            target_component=self.link.target_component)
        with self._session(write=True) as session:
            self.ftp.write(session, 0, data)
