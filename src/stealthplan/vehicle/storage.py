"""What an autopilot stores of a mission and how an upload changes it: the fake vehicle's
storage rules per autopilot (issue 25), selected by ``fake-vehicle --autopilot`` and
``--capacity``. Read in the autopilots' sources (file and lines in ``docs/rolling.md``):

ArduPilot (``libraries/GCS_MAVLink/MissionItemProtocol.cpp``, ``libraries/AP_Mission``):

- MISSION_COUNT above ``max_items()`` is answered MAV_MISSION_NO_SPACE and the STATUSTEXT
  "Only N items are supported"; otherwise ``truncate`` shrinks the stored list to the count
  at once, and each item overwrites its slot as it arrives (``replace_item``) or appends
  (``append_item``). Nothing is rolled back on a failure.
- MISSION_WRITE_PARTIAL_LIST (start, end) with start, end <= the item count writes that range
  in place, item by item, the count unchanged (an item at the count appends).
- The flight keeps the active NAV command in RAM and reads the next one from storage when it
  completes; DO_JUMP jumps with a repeat count (-1: forever); past the last item the mission
  ends and ArduPlane flies RTL (``exit_mission_callback``).

PX4 (``src/modules/mavlink/mavlink_mission.cpp``, ``src/modules/navigator/mission_base.cpp``):

- MISSION_COUNT above the capacity is answered MAV_MISSION_NO_SPACE, with no STATUSTEXT.
- The items go to the inactive one of two dataman buffers; only a complete upload switches
  the active buffer (``update_active_mission``). The current index becomes the item uploaded
  with ``current = 1``, else it is kept (constrained to the new count), and an active mission
  restarts its current item from where the vehicle is (``reset_triplets``,
  ``set_mission_items``). MISSION_WRITE_PARTIAL_LIST is not handled at all.
- Past the last item the mission is finished and the vehicle loiters where it is.
- The plan id (``mavlink_mission.cpp``; ``mavlink.mission_crc`` has the lines): the CRC32 of
  the items as received (``_transfer_current_crc32``) is the new mission's id; the upload is
  made active only if it differs from the active one's ("Only need to update if the mission
  actually changed"), and its MISSION_ACK ACCEPTED carries it as ``opaque_id``. A download's
  MISSION_COUNT and MISSION_CURRENT carry the active mission's id; a cleared mission's is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..mission import MissionItem

AUTOPILOT_KINDS = ("ardupilot", "px4")


@dataclass(frozen=True)
class Refusal:
    """A MISSION_COUNT refused: the MAV_MISSION_RESULT and the STATUSTEXT sent with it."""

    result: int
    statustext: str | None


class MissionStorage:
    """One autopilot's storage of the mission list (mission_type 0).

    ``items`` is the list the flight reads (the same object is handed to it). The server calls
    ``refuse_count`` on MISSION_COUNT, ``begin`` when an upload starts, ``write`` for each
    item as it arrives and ``complete`` when the last one did.
    """

    kind = ""
    partial_writes = False
    mission_end = "done"  # what the flight does past the last item: "rtl", "loiter"

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"invalid value for 'capacity'; must be >= 1, got {capacity}")
        self.capacity = capacity
        self.items: list[MissionItem] = []
        #: the active mission's plan id (PX4: its CRC32; 0: none, as ArduPilot has)
        self.crc32 = 0

    def clear(self) -> None:
        """MISSION_CLEAR_ALL or a MISSION_COUNT of 0: no mission, and no plan id."""
        self.items = []
        self.crc32 = 0

    def refuse_count(self, count: int) -> Refusal | None:
        raise NotImplementedError

    def begin(self, count: int) -> None:
        raise NotImplementedError

    def write(self, seq: int, item: MissionItem) -> None:
        raise NotImplementedError

    def complete(self, received: list[MissionItem], crc32: int = 0) -> bool:
        """The upload's last item arrived (``crc32``: PX4's CRC32 of the items as received);
        True if the list flown was switched (PX4)."""
        raise NotImplementedError

    def partial_ok(self, start: int, end: int) -> bool:
        """Whether MISSION_WRITE_PARTIAL_LIST (start, end) is accepted."""
        return False


class ArduPilotStorage(MissionStorage):
    """In place: truncate on MISSION_COUNT, each item written as it arrives, partial writes."""

    kind = "ardupilot"
    partial_writes = True
    mission_end = "rtl"

    def refuse_count(self, count: int) -> Refusal | None:
        from ..mavlink import mavlink

        if count > self.capacity:
            return Refusal(mavlink.MAV_MISSION_NO_SPACE,
                           f"Only {self.capacity} items are supported")
        return None

    def begin(self, count: int) -> None:
        del self.items[count:]  # AP_Mission::truncate, in the list flown

    def write(self, seq: int, item: MissionItem) -> None:
        if seq < len(self.items):
            self.items[seq] = item  # replace_cmd
        elif seq == len(self.items) and seq < self.capacity:
            self.items.append(item)  # add_cmd

    def complete(self, received: list[MissionItem], crc32: int = 0) -> bool:
        return False  # already written, slot by slot

    def partial_ok(self, start: int, end: int) -> bool:
        n = len(self.items)
        return 0 <= start <= n and end <= n and end >= start


class PX4Storage(MissionStorage):
    """Double buffer: items go to the inactive buffer, a complete upload switches."""

    kind = "px4"
    mission_end = "loiter"

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity)
        self.staging: list[MissionItem] = []

    def refuse_count(self, count: int) -> Refusal | None:
        from ..mavlink import mavlink

        if count > self.capacity:
            return Refusal(mavlink.MAV_MISSION_NO_SPACE, None)
        return None

    def begin(self, count: int) -> None:
        self.staging = []

    def write(self, seq: int, item: MissionItem) -> None:
        self.staging.append(item)

    def complete(self, received: list[MissionItem], crc32: int = 0) -> bool:
        """``crc32`` 0: a PX4 without plan ids, which switched on every complete upload."""
        self.staging = []
        if crc32 != 0 and crc32 == self.crc32:
            return False  # "Only need to update if the mission actually changed"
        self.items = list(received)
        self.crc32 = crc32
        return True


def new_current_index(kind: str, *, flagged: int | None, current: int, count: int) -> int:
    """The current index after a complete upload of ``count`` items: PX4's
    ``updateMavlinkMission`` takes the item flagged current, else keeps the index constrained to
    [0, count - 1]; ArduPilot never touches it."""
    if kind == "px4":
        if flagged is not None and 0 <= flagged < count:
            return flagged
        return max(0, min(current, count - 1))
    return current


def make_storage(kind: str, capacity: int) -> MissionStorage:
    """The storage of autopilot ``kind`` ("ardupilot" or "px4") holding ``capacity`` items."""
    if kind == "ardupilot":
        return ArduPilotStorage(capacity)
    if kind == "px4":
        return PX4Storage(capacity)
    raise ValueError(f"invalid value for 'autopilot'; must be one of {AUTOPILOT_KINDS}, "
                     f"got {kind!r}")
