"""PX4's mission CRC32, the ``opaque_id`` of the MISSION_ACK that completes an upload, from
the fields of each MISSION_ITEM(_INT) as they are on the wire; shared by both sides of the
link (the ground station's check, ``link.verify.mission_crc32``, and the fake vehicle's PX4).

What PX4 computes (``PX4/PX4-Autopilot``, stored copies of ``src/modules/mavlink/``):

- ``mavlink_mission.cpp``, ``handle_mission_count``: an accepted MISSION_COUNT starts the
  transfer with ``_transfer_current_crc32 = 0``;
- same file, ``handle_mission_item_both``: each item received in sequence, once
  ``parse_mavlink_mission_item`` accepted it and before it is written to the dataman, is
  added with ``_transfer_current_crc32 = crc32_for_mission_item(wp, _transfer_current_crc32)``;
  ``wp`` is the message decoded as a float ``mavlink_mission_item_t`` even when it came as
  MISSION_ITEM_INT ("we ignore that here"): both have ``x``, ``y`` at the same offset, so an
  _INT item's int32 latitude and longitude are hashed as their own four bytes;
- same file, ``crc32_for_mission_item``: a ``CrcMissionItem_t`` is filled with ``frame``,
  ``command``, ``autocontinue``, ``params[0..3] = param1..param4``, ``params[4] = x``,
  ``params[5] = y``, ``params[6] = z``, and ``crc32part(u.raw, sizeof(u), prev_crc32)`` runs
  over its bytes; ``seq``, ``current``, the target ids and ``mission_type`` are not hashed;
- when ``_transfer_seq == _transfer_count`` the mission is made active only "if the mission
  actually changed" (``_transfer_current_crc32 != _crc32[MAV_MISSION_TYPE_MISSION]``:
  ``update_active_mission(..., _transfer_current_crc32)``) and answered
  ``send_mission_ack(..., MAV_MISSION_ACCEPTED, _transfer_current_crc32)``; a dataman write
  failure answers MAV_MISSION_ERROR, and ``send_mission_ack``'s ``opaque_id`` defaults to 0
  (header: ``uint32_t opaque_id = 0U``), so every other ACK (errors, NO_SPACE, a count of 0,
  MISSION_CLEAR_ALL) carries 0. A repeated last item after the upload completed is answered
  ACCEPTED with the same CRC (``_transfer_seq == wp.seq + 1`` in the IDLE state);
- ``handle_mission_request_list`` answers ``send_mission_count(..., _transfer_count,
  _mission_type, get_current_mission_type_crc())``: a download's MISSION_COUNT carries the
  active mission's CRC (``_crc32[...]``), also streamed as MISSION_CURRENT ``mission_id``.
- ``crc32part`` (``platforms/posix/src/px4/common/lib_crc32.c``, NuttX's
  ``libc/misc/lib_crc32.c``): the reflected CRC-32 table of polynomial 0xEDB88320 (Gary S.
  Brown's), ``crc32val = crc32_tab[(crc32val ^ src[i]) & 0xff] ^ (crc32val >> 8)`` per byte,
  with no inversion before or after: zlib's CRC-32 with the initial and final XOR of
  0xFFFFFFFF undone (``crc32part``, below).

The layout of ``CrcMissionItem_t`` (its definition is in PX4's ``navigator/navigation.h``;
no stored copy of that header had it, so this is inferred, not read): ``uint8_t frame``,
``uint16_t command``, ``uint8_t autocontinue``, ``float params[7]``, packed (32 bytes,
little endian). The union ``u`` is not initialised, so an unpacked struct would hash its
padding bytes, whatever the stack held, and no two uploads of one mission would agree; the
ids PX4 streams are stable, so it is packed. MAVLink's MISSION_CHECKSUM definition (mavlink
PR #1611) names the same fields in the same order. If a PX4 hashed otherwise, its ids would
not match ours: the rolling feed then reads the ring back (``link.rolling``), it never
accepts a window on a mismatch.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from typing import Any

#: ``CrcMissionItem_t`` with x and y as MISSION_ITEM_INT carries them (int32), and as the
#: float MISSION_ITEM does
_ITEM_INT = struct.Struct("<BHB4fiif")
_ITEM_FLOAT = struct.Struct("<BHB4ffff")
CRC_ITEM_SIZE = _ITEM_INT.size  # 32 bytes

_MASK = 0xFFFFFFFF


def crc32part(data: bytes, crc: int = 0) -> int:
    """NuttX's (and PX4's) ``crc32part(src, len, crc32val)``: the table CRC-32 over ``data``
    continued from ``crc``, without zlib's inversion of the register before and after."""
    return zlib.crc32(data, crc ^ _MASK) ^ _MASK


def crc_item_bytes(frame: int, command: int, autocontinue: int,
                   params: Sequence[float], x: int | float, y: int | float, z: float, *,
                   int_xy: bool = True) -> bytes:
    """The 32 bytes of PX4's ``CrcMissionItem_t`` for one item: ``params`` are param1..4;
    ``x``, ``y`` the int32 degE7 of MISSION_ITEM_INT (``int_xy``) or the floats of
    MISSION_ITEM; floats as the float32 the wire carries."""
    packer = _ITEM_INT if int_xy else _ITEM_FLOAT
    return packer.pack(int(frame) & 0xFF, int(command) & 0xFFFF, int(autocontinue) & 0xFF,
                       *(float(p) for p in params), x, y, float(z))


def crc32_for_mission_item(frame: int, command: int, autocontinue: int,
                           params: Sequence[float], x: int | float, y: int | float, z: float,
                           prev_crc32: int = 0, *, int_xy: bool = True) -> int:
    """PX4's ``crc32_for_mission_item``: ``prev_crc32`` continued over one item's fields."""
    return crc32part(crc_item_bytes(frame, command, autocontinue, params, x, y, z,
                                    int_xy=int_xy), prev_crc32)


def crc32_for_message(msg: Any, prev_crc32: int = 0) -> int:
    """``crc32_for_mission_item`` of a received MISSION_ITEM_INT or MISSION_ITEM."""
    return crc32_for_mission_item(
        msg.frame, msg.command, msg.autocontinue,
        (msg.param1, msg.param2, msg.param3, msg.param4), msg.x, msg.y, msg.z, prev_crc32,
        int_xy=msg.get_type() != "MISSION_ITEM")
