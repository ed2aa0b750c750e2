"""Mission items on the wire: MISSION_ITEM_INT (or legacy MISSION_ITEM) fields from a MissionItem
and back, for both sides of the link."""

from __future__ import annotations

from typing import Any

from ..mission import MissionItem


def item_args(item: MissionItem, seq: int, mission_type: int, *,
              legacy: bool = False) -> tuple[Any, ...]:
    """MISSION_ITEM_INT fields after the target ids, for ``item`` sent as ``seq``; with
    ``legacy``, those of the float MISSION_ITEM (latitude and longitude in degrees)."""
    x, y = (item.lat_e7 / 1e7, item.lon_e7 / 1e7) if legacy else (item.lat_e7, item.lon_e7)
    return (
        seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4,
        x, y, item.alt_m, mission_type,
    )


def item_from_msg(msg: Any) -> MissionItem:
    """MissionItem from a received MISSION_ITEM_INT (or legacy float MISSION_ITEM)."""
    if msg.get_type() == "MISSION_ITEM":
        lat_e7, lon_e7 = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        lat_e7, lon_e7 = int(msg.x), int(msg.y)
    return MissionItem(
        seq=int(msg.seq), command=int(msg.command), frame=int(msg.frame),
        param1=float(msg.param1), param2=float(msg.param2),
        param3=float(msg.param3), param4=float(msg.param4),
        lat_e7=lat_e7, lon_e7=lon_e7, alt_m=float(msg.z),
        current=int(msg.current), autocontinue=int(msg.autocontinue),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )
