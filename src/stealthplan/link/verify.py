"""What the vehicle holds: the comparison rules (SPEC section 6), the read-back step that
every verified upload and every failure report uses (``read_back``), and PX4's CRC32 of a
mission (``mission_crc32``), which its MISSION_ACK returns as ``opaque_id``."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace

from ..errors import LinkError
from ..mavlink.mission_crc import crc32_for_mission_item
from ..mavlink.wire import item_args
from ..mission import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
)
from .connection import Link
from .download import download, download_first
from .transfer import DEFAULT_ITEM_TIMEOUT_S, DEFAULT_RETRIES, DEFAULT_TIMEOUT_S

# Frames that mean the same altitude reference, float and _INT variants (SPEC section 6).
_FRAME_CLASS = {
    MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT: MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: MAV_FRAME_GLOBAL_TERRAIN_ALT,
}

ALT_TOLERANCE_M = 0.01
LATLON_TOLERANCE_E7 = 1


# --------------------------------------------------------------------------- comparison


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _same_f32(a: float, b: float) -> bool:
    fa, fb = _f32(a), _f32(b)
    return fa == fb or (math.isnan(fa) and math.isnan(fb))


def item_difference(sent: MissionItem, got: MissionItem) -> str | None:
    """Why ``got`` (read back) differs from ``sent``, or None if they are the same item.

    Frames 0/5, 3/6, 10/11 are equal; lat/lon within 1 degE7 (1e-7 deg); altitude within
    1 cm; params compared as the float32 the wire carries; ``current`` is ignored (the
    vehicle owns it).
    """
    if sent.command != got.command:
        return f"command {got.command} on the vehicle, {sent.command} in the file"
    fs, fg = _FRAME_CLASS.get(sent.frame, sent.frame), _FRAME_CLASS.get(got.frame, got.frame)
    if fs != fg:
        return f"frame {got.frame} on the vehicle, {sent.frame} in the file"
    for name in ("param1", "param2", "param3", "param4"):
        a, b = getattr(sent, name), getattr(got, name)
        if not _same_f32(a, b):
            return f"{name} {b!r} on the vehicle, {a!r} in the file"
    for name in ("lat_e7", "lon_e7"):
        a, b = getattr(sent, name), getattr(got, name)
        if abs(a - b) > LATLON_TOLERANCE_E7:
            return f"{name} {b} on the vehicle, {a} in the file"
    if not abs(_f32(sent.alt_m) - got.alt_m) <= ALT_TOLERANCE_M:
        if not (math.isnan(sent.alt_m) and math.isnan(got.alt_m)):
            return f"altitude {got.alt_m!r} m on the vehicle, {sent.alt_m!r} m in the file"
    if sent.autocontinue != got.autocontinue:
        return f"autocontinue {got.autocontinue} on the vehicle, {sent.autocontinue} in the file"
    return None


def count_difference(sent: int, held: int) -> tuple[int, str]:
    """The first difference (seq, reason) of a list of ``sent`` items held as ``held``."""
    return min(sent, held), f"the vehicle holds {held} items, the file has {sent}"


def compare_items(
    sent: Sequence[MissionItem], got: Sequence[MissionItem], *, check_home: bool = True
) -> tuple[int, str] | None:
    """First difference between two item lists as (seq, reason), or None if they match.

    ``check_home=False`` skips the position of seq 0 of a mission list, which ArduPilot
    overwrites with its actual home once it has a position fix.
    """
    if len(sent) != len(got):
        return count_difference(len(sent), len(got))
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        if i == 0 and not check_home and a.mission_type == MAV_MISSION_TYPE_MISSION:
            b = replace(b, lat_e7=a.lat_e7, lon_e7=a.lon_e7, alt_m=a.alt_m, frame=a.frame)
        why = item_difference(a, b)
        if why is not None:
            return i, why
    return None


# --------------------------------------------------------------------------- PX4's CRC


def mission_crc32(items: Sequence[MissionItem]) -> int:
    """PX4's CRC32 of ``items`` uploaded as MISSION_ITEM_INT in this order (seq 0..n-1): the
    ``opaque_id`` a PX4 answers the upload's last item with (``mavlink_mission.cpp``
    ``crc32_for_mission_item``, chained from 0 over every item received;
    ``mavlink.mission_crc`` has the source lines). Hashed per item: frame, command,
    autocontinue, param1..4 (float32), x and y (the int32 degE7), z (float32); not seq,
    current or mission_type. A uint32; 0 only by chance (PX4's 0 means "no id")."""
    crc = 0
    for seq, it in enumerate(items):
        (_, frame, command, _current, autocontinue, p1, p2, p3, p4, x, y, z,
         _mt) = item_args(it, seq, it.mission_type)
        crc = crc32_for_mission_item(frame, command, autocontinue, (p1, p2, p3, p4), x, y, z,
                                     crc)
    return crc


# --------------------------------------------------------------------------- read-back


@dataclass(frozen=True)
class ReadBack:
    """What a read-back of one list found: the items (None if the download failed, then
    ``error`` says why) and the first difference from the wanted list (None: exact)."""

    mission_type: int
    items: tuple[MissionItem, ...] | None
    difference: tuple[int, str] | None
    error: LinkError | None = None

    @property
    def exact(self) -> bool:
        return self.items is not None and self.difference is None

    def holds(self, kind: str) -> str:
        """What the vehicle holds, in words, for an error message."""
        if self.items is None:
            return f"a read-back failed too ({self.error}), so what it holds is unknown"
        if self.items and self.exact:
            return f"read back, the vehicle holds exactly this {kind} ({len(self.items)} items)"
        return f"read back, the vehicle holds {len(self.items)} {kind} items"


def read_back(
    link: Link,
    items: Sequence[MissionItem],
    *,
    mission_type: int = MAV_MISSION_TYPE_MISSION,
    check_home: bool = True,
    attempts: int = 1,
    timeout_s: float = 30.0,
    count_timeout_s: float = DEFAULT_TIMEOUT_S,
    item_timeout_s: float = DEFAULT_ITEM_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    first: int | None = None,
) -> ReadBack:
    """Download the vehicle's ``mission_type`` list (up to ``attempts`` times: a vehicle may
    abandon its side of a download, MAVSDK does) and compare it with ``items``
    (resequenced 0..n-1). ``first``: its count and only its first items are read and
    compared (``ReadBack.items`` then holds those). Never raises LinkError: a failed
    download is in the result."""
    error: LinkError | None = None
    want = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
    for _ in range(attempts):
        try:
            if first is None:
                got = download(link, mission_type=mission_type, timeout_s=timeout_s,
                               count_timeout_s=count_timeout_s,
                               item_timeout_s=item_timeout_s, retries=retries)
            else:
                count, got = download_first(link, first, mission_type=mission_type,
                                            timeout_s=timeout_s,
                                            count_timeout_s=count_timeout_s,
                                            item_timeout_s=item_timeout_s, retries=retries)
        except LinkError as exc:
            error = exc
            continue
        if first is None:
            return ReadBack(mission_type, tuple(got),
                            compare_items(want, got, check_home=check_home))
        if count != len(want):
            return ReadBack(mission_type, tuple(got), count_difference(len(want), count))
        return ReadBack(mission_type, tuple(got),
                        compare_items(want[:len(got)], got, check_home=check_home))
    return ReadBack(mission_type, None, None, error)
