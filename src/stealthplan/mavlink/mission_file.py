"""ArduPilot's mission as a file, ``@MISSION/mission.dat``, read and written over MAVLink FTP
(issue 25; ``link.mission_ftp`` moves it, ``docs/rolling.md`` says why).

The layout is ArduPilot's ``libraries/AP_Filesystem/AP_Filesystem_Mission.{h,cpp}``:

- a header of five uint16, little-endian: ``magic`` 0x763d, ``data_type`` (MAV_MISSION_TYPE),
  ``options`` (bit 0 NO_CLEAR: "don't clear the old mission"), ``start`` ("first WP num, 0
  for full upload") and ``num_items``;
- then each item as the packed MISSION_ITEM_INT payload, MAVLINK_MSG_ID_MISSION_ITEM_INT_LEN
  (38) bytes in MAVLink's wire order, never truncated.

On a read the header's ``num_items`` is the stored count and ``options`` and ``start`` are 0
(``AP_Filesystem_Mission::read``); an upload is applied when its file is closed
(``finish_upload``), items ``start`` .. ``start + num_items - 1`` each replacing its slot
(``replace_cmd``) or, at the count, appended (``add_cmd``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace

from ..mission import MAV_MISSION_TYPE_MISSION, MissionItem
from . import mavlink

#: the file's name on the vehicle (AP_Filesystem's "@MISSION/" backend)
MISSION_FILE = "@MISSION/mission.dat"
MISSION_MAGIC = 0x763D
#: header ``options`` bit: keep the stored mission and write the items in place from ``start``
OPTION_NO_CLEAR = 1
HEADER = struct.Struct("<HHHHH")
#: one item: the MISSION_ITEM_INT payload as pymavlink packs it (param1..4, x, y, z, seq,
#: command, target_system, target_component, frame, current, autocontinue, mission_type)
ITEM = mavlink.MAVLink_mission_item_int_message.unpacker
ITEM_BYTES = ITEM.size  # 38, MAVLINK_MSG_ID_MISSION_ITEM_INT_LEN


@dataclass(frozen=True)
class FileHeader:
    """The file's header (``magic`` checked on reading)."""

    data_type: int
    options: int
    start: int
    num_items: int


def item_offset(seq: int) -> int:
    """Byte offset of stored item ``seq`` in the file."""
    return HEADER.size + seq * ITEM_BYTES


def pack_item(item: MissionItem, seq: int, target_system: int = 0,
              target_component: int = 0) -> bytes:
    """``item`` as the file holds it, numbered ``seq``."""
    return ITEM.pack(item.param1, item.param2, item.param3, item.param4, item.lat_e7,
                     item.lon_e7, item.alt_m, seq, item.command, target_system,
                     target_component, item.frame, item.current, item.autocontinue,
                     item.mission_type)


def unpack_item(data: bytes) -> MissionItem:
    """The item in ``data`` (ITEM_BYTES)."""
    (p1, p2, p3, p4, x, y, z, seq, command, _ts, _tc, frame, current, autocontinue,
     mission_type) = ITEM.unpack(data)
    return MissionItem(seq=seq, command=command, frame=frame, param1=p1, param2=p2,
                       param3=p3, param4=p4, lat_e7=x, lon_e7=y, alt_m=z, current=current,
                       autocontinue=autocontinue, mission_type=mission_type)


def pack_mission(items: Sequence[MissionItem], *, start: int = 0, in_place: bool = False,
                 target_system: int = 0, target_component: int = 0) -> bytes:
    """The file that writes ``items`` to slots ``start``.. : ``in_place`` keeps the rest of
    the stored mission (NO_CLEAR), else the vehicle clears it first (``start`` must be 0)."""
    if not in_place and start != 0:
        raise ValueError("a mission file that clears the mission starts at slot 0")
    head = HEADER.pack(MISSION_MAGIC, MAV_MISSION_TYPE_MISSION,
                       OPTION_NO_CLEAR if in_place else 0, start, len(items))
    return head + b"".join(pack_item(it, start + i, target_system, target_component)
                           for i, it in enumerate(items))


def unpack_header(data: bytes) -> FileHeader:
    """The header at the front of ``data``; ValueError if it is not a mission file's."""
    if len(data) < HEADER.size:
        raise ValueError(f"a mission file has a {HEADER.size}-byte header, got {len(data)} bytes")
    magic, data_type, options, start, num_items = HEADER.unpack_from(data)
    if magic != MISSION_MAGIC:
        raise ValueError(f"not a mission file: magic {magic:#06x}, not {MISSION_MAGIC:#06x}")
    return FileHeader(data_type, options, start, num_items)


def unpack_items(data: bytes, first_seq: int = 0) -> list[MissionItem]:
    """The items in ``data`` (whole items only; a trailing part is ignored), renumbered from
    ``first_seq`` (their place in the file, whatever seq they carry)."""
    n = len(data) // ITEM_BYTES
    out = []
    for i in range(n):
        it = unpack_item(data[i * ITEM_BYTES:(i + 1) * ITEM_BYTES])
        out.append(it if it.seq == first_seq + i else replace(it, seq=first_seq + i))
    return out


def unpack_mission(data: bytes) -> tuple[FileHeader, list[MissionItem]]:
    """Header and items of a whole file; ValueError if its length is not the header's."""
    head = unpack_header(data)
    body = data[HEADER.size:]
    if len(body) != head.num_items * ITEM_BYTES:
        raise ValueError(f"a mission file of {head.num_items} items has "
                         f"{head.num_items * ITEM_BYTES} bytes of items, got {len(body)}")
    return head, unpack_items(body, head.start)
