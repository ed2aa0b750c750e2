"""MAVLink 2 extension fields that common.xml has and the pinned pymavlink's ardupilotmega
dialect lacks: the plan ids of mavlink/mavlink PR #2012 ("Opaque IDs for detecting plan
changes"), which PX4 sends (PX4-Autopilot PR #21839, ``mavlink_mission.cpp``):

- MISSION_ACK ``opaque_id`` (uint32): on the ACK that completes an upload, the id of the plan
  the vehicle now holds; 0 on every other ACK and where ids are not supported;
- MISSION_COUNT ``opaque_id`` (uint32): on download, the id of the plan the vehicle holds;
- MISSION_CURRENT ``mission_id``, ``fence_id``, ``rally_points_id`` (uint32 each).

ArduPilot's fork of the message definitions (from which pymavlink generates ardupilotmega)
does not carry them: pymavlink decodes a PX4 ACK of 8 payload bytes by cutting it to the 4
it knows (``MAVLink.decode``: ``mbuf = mbuf[:csize]``), so ``opaque_id`` is lost. Extension
fields are outside CRC_EXTRA (the MAVLink 2 rule), so adding them to the generated classes
changes neither the checksum nor any frame whose new fields are 0: MAVLink 2 strips a
payload's trailing zero bytes, and a shorter payload is zero-padded on decode (an
ArduPilot's ACK, a MAVLink 1 frame, or an older PX4 decode with ``opaque_id == 0``).

``add_plan_ids`` extends the generated classes in place (``mavlink_map`` and ``isinstance``
keep working) and their ``*_encode`` methods; a dialect that already has a field keeps it.
"""

from __future__ import annotations

import struct
from typing import Any

#: message -> the extension fields added after its own, in common.xml's order:
#: (name, C type, struct format)
PLAN_ID_FIELDS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "mission_ack": (("opaque_id", "uint32_t", "I"),),
    "mission_count": (("opaque_id", "uint32_t", "I"),),
    "mission_current": (("mission_id", "uint32_t", "I"), ("fence_id", "uint32_t", "I"),
                        ("rally_points_id", "uint32_t", "I")),
}


def _extend(dialect: Any, name: str, extra: tuple[tuple[str, str, str], ...]) -> None:
    cls = getattr(dialect, f"MAVLink_{name}_message")
    extra = tuple(f for f in extra if f[0] not in cls.fieldnames)
    if not extra:
        return
    names = [f[0] for f in extra]
    n_old = len(cls.fieldnames)
    old_init, old_encode = cls.__init__, getattr(dialect.MAVLink, f"{name}_encode")
    fmt = bytes(cls.native_format).decode() + "".join(f[2] for f in extra)
    cls.fieldnames = [*cls.fieldnames, *names]
    cls.ordered_fieldnames = [*cls.ordered_fieldnames, *names]
    cls.fieldtypes = [*cls.fieldtypes, *(f[1] for f in extra)]
    cls.native_format = bytearray(fmt.encode())
    # extensions go on the wire in definition order, after the sorted base fields
    cls.orders = [*cls.orders, *range(len(cls.ordered_fieldnames) - len(extra),
                                      len(cls.ordered_fieldnames))]
    cls.lengths = [*cls.lengths, *([1] * len(extra))]
    cls.array_lengths = [*cls.array_lengths, *([0] * len(extra))]
    cls.unpacker = struct.Struct(fmt)

    def __init__(self: Any, *args: Any, **kw: Any) -> None:
        values = {k: kw.pop(k, 0) for k in names}
        values.update(zip(names, args[n_old:], strict=False))
        old_init(self, *args[:n_old], **kw)
        for k, v in values.items():
            setattr(self, k, v)

    def pack(self: Any, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(*(getattr(self, k) for k in self.ordered_fieldnames))
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))

    def encode(mav: Any, *args: Any, **kw: Any) -> Any:
        values = {k: kw.pop(k, 0) for k in names}
        values.update(zip(names, args[n_old:], strict=False))
        msg = old_encode(mav, *args[:n_old], **kw)
        for k, v in values.items():
            setattr(msg, k, v)
        return msg

    cls.__init__ = __init__
    cls.pack = pack
    setattr(dialect.MAVLink, f"{name}_encode", encode)


def add_plan_ids(dialect: Any) -> None:
    """Give ``dialect``'s MISSION_ACK, MISSION_COUNT and MISSION_CURRENT their plan-id
    extension fields (``PLAN_ID_FIELDS``), where it lacks them."""
    for name, extra in PLAN_ID_FIELDS.items():
        _extend(dialect, name, extra)
