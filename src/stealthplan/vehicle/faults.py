"""Fault scripts for the fake vehicle (TOML in sitl_fixtures/) and the seeded link faults.

A script looks like::

    seed = 3
    [link]                 # both directions; [to_vehicle] / [from_vehicle] override
    drop = 0.2             # probability a message is lost
    duplicate = 0.05       # ... delivered twice
    delay = 0.1            # ... held back by up to delay_s seconds
    delay_s = 0.05
    reorder = 0.05         # ... swapped with the next message
    [vehicle]
    max_items = 700        # MISSION_COUNT above this -> MAV_MISSION_NO_SPACE
    nack_at = 7            # answer item 7 with MISSION_ACK nack_code
    nack_times = 1         # ... only this many times (default: every time)
    nack_code = "MAV_MISSION_INVALID_PARAM1"
    reboot_at = 40         # reboot on receiving item 40 (once)
    reboot_s = 1.0         # silent this long while "booting"
    legacy_requests = true # ask with MISSION_REQUEST instead of MISSION_REQUEST_INT
    silent = false         # heartbeat but never answer the mission protocol
    rerequest_s = 1.0      # re-request the awaited item after 1 s (ArduPilot's; a PX4's
                           # default is PX4's own 0.25 s) ...
    give_up_s = 8.0        # ... and cancel the upload after 8 s without an item (PX4: 5 s)
    storage = "atomic"     # or "in_place": items written as they arrive (ArduPilot)
    corrupt_at = 3         # store item 3 with its latitude 100 degE7 off (yet ACK it)
    opaque_id = "crc"      # a PX4's plan id (--autopilot px4): the mission's CRC32, as PX4;
                           # "none": 0, as a PX4 before the ids; "wrong": the CRC32 xor 1
"""

from __future__ import annotations

import heapq
import itertools
import random
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..mavlink import mavlink

# Every MAV_MISSION_RESULT but ACCEPTED, by pymavlink's name (MAV_MISSION_ERROR = 1 ... 15).
NACK_CODES = {e.name: code for code, e in mavlink.enums["MAV_MISSION_RESULT"].items()
              if mavlink.MAV_MISSION_ACCEPTED < code <= mavlink.MAV_MISSION_OPERATION_CANCELLED}


@dataclass(frozen=True)
class LinkFaults:
    """Per-direction message fault probabilities (0..1) and the delay bound (s)."""

    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.05
    reorder: float = 0.0

    @property
    def any(self) -> bool:
        return any((self.drop, self.duplicate, self.delay, self.reorder))


@dataclass(frozen=True)
class VehicleFaults:
    """Mission-server behaviour and scripted failures of the fake vehicle."""

    max_items: int = 1000
    nack_at: int | None = None
    nack_times: int | None = None
    nack_code: int = 1
    nack_mission_type: int = 0
    reboot_at: int | None = None
    reboot_s: float = 1.0
    legacy_requests: bool = False
    silent: bool = False
    #: None: the autopilot's own (``protocol.REREQUEST_S``, ``protocol.GIVE_UP_S``)
    rerequest_s: float | None = None
    give_up_s: float | None = None
    storage: str = "atomic"
    corrupt_at: int | None = None
    opaque_id: str = "crc"


@dataclass(frozen=True)
class FaultScript:
    """A whole fault script: seed, both link directions, vehicle behaviour."""

    seed: int = 0
    to_vehicle: LinkFaults = field(default_factory=LinkFaults)
    from_vehicle: LinkFaults = field(default_factory=LinkFaults)
    vehicle: VehicleFaults = field(default_factory=VehicleFaults)
    name: str = ""


def _num(path: str, key: str, value: Any, *, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"must be a number, got {value!r}", file=path, key=key)
    if isinstance(value, int) and not lo <= value <= hi:  # float() of a huge int overflows
        raise InputError(f"must be in [{lo:g}, {hi:g}]", file=path, key=key)
    if not lo <= float(value) <= hi:
        raise InputError(f"must be in [{lo:g}, {hi:g}], got {value!r}", file=path, key=key)
    return float(value)


def _int(path: str, key: str, value: Any, *, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"must be an integer, got {value!r}", file=path, key=key)
    if value < lo:
        raise InputError(f"must be >= {lo}, got {value}", file=path, key=key)
    return value


def _bool(path: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise InputError(f"must be true or false, got {value!r}", file=path, key=key)
    return value


def _link(path: str, section: str, table: Any, base: LinkFaults) -> LinkFaults:
    if not isinstance(table, dict):
        raise InputError("must be a table", file=path, key=section)
    known = {f.name for f in fields(LinkFaults)}
    values: dict[str, float] = {}
    for key, value in table.items():
        if key not in known:
            raise InputError(f"unknown key (expected one of {sorted(known)})",
                             file=path, key=f"{section}.{key}")
        hi = 10.0 if key == "delay_s" else 1.0
        values[key] = _num(path, f"{section}.{key}", value, lo=0.0, hi=hi)
    return LinkFaults(**{**base.__dict__, **values})


_MISSION_TYPES = {"mission": 0, "fence": 1, "rally": 2}
#: what a PX4 fake vehicle reports as its plan id (``vehicle.opaque_id``)
OPAQUE_ID_MODES = ("crc", "none", "wrong")


def _vehicle(path: str, table: Any) -> VehicleFaults:
    if not isinstance(table, dict):
        raise InputError("must be a table", file=path, key="vehicle")
    out: dict[str, Any] = {}
    for key, value in table.items():
        k = f"vehicle.{key}"
        if key == "max_items":
            out[key] = _int(path, k, value, lo=0)
        elif key in ("nack_at", "reboot_at", "corrupt_at", "nack_times"):
            out[key] = _int(path, k, value, lo=0)
        elif key == "nack_code":
            if isinstance(value, str):
                if value not in NACK_CODES:
                    raise InputError(f"unknown MAV_MISSION_RESULT {value!r}", file=path, key=k)
                out[key] = NACK_CODES[value]
            else:
                out[key] = _int(path, k, value, lo=1)
                if out[key] > 15:
                    raise InputError(f"must be a MAV_MISSION_RESULT 1..15, got {value}",
                                     file=path, key=k)
        elif key == "nack_mission_type":
            if not isinstance(value, str) or value not in _MISSION_TYPES:
                raise InputError(f"must be one of {sorted(_MISSION_TYPES)}, got {value!r}",
                                 file=path, key=k)
            out[key] = _MISSION_TYPES[value]
        elif key in ("reboot_s", "rerequest_s", "give_up_s"):
            out[key] = _num(path, k, value, lo=0.0 if key == "reboot_s" else 0.01, hi=600.0)
        elif key in ("legacy_requests", "silent"):
            out[key] = _bool(path, k, value)
        elif key == "storage":
            if value not in ("atomic", "in_place"):
                raise InputError(f"must be 'atomic' or 'in_place', got {value!r}",
                                 file=path, key=k)
            out[key] = value
        elif key == "opaque_id":
            if not isinstance(value, str) or value not in OPAQUE_ID_MODES:
                raise InputError(f"must be one of {list(OPAQUE_ID_MODES)}, got {value!r}",
                                 file=path, key=k)
            out[key] = value
        else:
            raise InputError("unknown key", file=path, key=k)
    return VehicleFaults(**out)


def load_script(path: str | Path) -> FaultScript:
    """Read and validate a fault script; InputError names the file and the key."""
    p = str(path)
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", file=p) from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", file=p) from exc
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", file=p) from None
    return parse_script(data, path=p)


def parse_script(data: dict[str, Any], *, path: str = "<script>") -> FaultScript:
    """Validate an already-parsed fault script table."""
    for key in data:
        if key not in ("seed", "name", "link", "to_vehicle", "from_vehicle", "vehicle"):
            raise InputError("unknown key", file=path, key=key)
    seed = _int(path, "seed", data.get("seed", 0), lo=0)
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str):
        raise InputError("must be a string", file=path, key="name")
    both = _link(path, "link", data.get("link", {}), LinkFaults())
    return FaultScript(
        seed=seed,
        to_vehicle=_link(path, "to_vehicle", data.get("to_vehicle", {}), both),
        from_vehicle=_link(path, "from_vehicle", data.get("from_vehicle", {}), both),
        vehicle=_vehicle(path, data.get("vehicle", {})),
        name=name,
    )


class FaultyPipe:
    """Applies one direction's LinkFaults to a stream of items, seeded.

    ``push(item, now)`` takes an item; ``pop_ready(now)`` returns the items due by ``now``
    in delivery order (dropped ones never, duplicated ones twice, delayed ones later, a
    reordered one after the next item).
    """

    def __init__(self, faults: LinkFaults, rng: random.Random) -> None:
        self.faults = faults
        self.rng = rng
        self._heap: list[tuple[float, int, Any]] = []
        self._held: Any = None
        self._count = itertools.count()
        self.dropped = self.duplicated = self.delayed = self.reordered = 0

    def push(self, item: Any, now: float) -> None:
        f, r = self.faults, self.rng
        if f.drop and r.random() < f.drop:
            self.dropped += 1
            return
        copies = 1
        if f.duplicate and r.random() < f.duplicate:
            copies = 2
            self.duplicated += 1
        for _ in range(copies):
            due = now
            if f.delay and r.random() < f.delay:
                due = now + r.uniform(0.0, f.delay_s)
                self.delayed += 1
            if self._held is None and f.reorder and r.random() < f.reorder:
                self._held = item
                self.reordered += 1
                continue
            heapq.heappush(self._heap, (due, next(self._count), item))
            if self._held is not None:
                heapq.heappush(self._heap, (due, next(self._count), self._held))
                self._held = None

    def pop_ready(self, now: float) -> list[Any]:
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def flush_held(self, now: float) -> None:
        """Release a message held for reordering when nothing followed it for a while."""
        if self._held is not None:
            heapq.heappush(self._heap, (now, next(self._count), self._held))
            self._held = None

    def clear(self) -> None:
        self._heap.clear()
        self._held = None
