"""Which vehicle a ground station talks to on a link that others share (issue 30).

A telemetry link may carry more than one autopilot: a second aircraft, a relay with its own
flight controller, or someone sending heartbeats on purpose. ``connect`` listens for
``survey_s`` after the first autopilot heartbeat (heartbeats come at 1 Hz on telemetry
links, mavlink.io "Heartbeat/Connection Protocol"), collects every autopilot it heard
(:func:`autopilot_of`) and lets :func:`choose` pick the target: exactly one candidate, or the
one the user named; more than one unnamed is an :class:`AmbiguousTargetError` (exit 4),
never a guess.

An autopilot is a HEARTBEAT whose MAV_AUTOPILOT is not INVALID (mavlink.io: "Set to
MAV_AUTOPILOT_INVALID for components that are not flight controllers") and whose MAV_TYPE
is a vehicle, not a ground station, companion computer, gimbal, camera or other peripheral;
heartbeats from our own system id never count (an echo of ours, or someone using it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import LinkError
from ..mavlink import mavlink

#: Time listened after the first autopilot heartbeat for others (s): one 1 Hz heartbeat
#: period with room for jitter.
DEFAULT_SURVEY_S = 1.2
#: Environment variable overriding it (s), e.g. 0 on a link known to carry one vehicle; the
#: test suite shortens it where a test does not share the link (tests/conftest.py).
SURVEY_ENV = "STEALTHPLAN_SURVEY_S"


def survey_s_default() -> float:
    """``$STEALTHPLAN_SURVEY_S`` if set to a number >= 0, else :data:`DEFAULT_SURVEY_S`."""
    import math
    import os

    raw = os.environ.get(SURVEY_ENV, "").strip()
    try:
        v = float(raw)
    except ValueError:
        return DEFAULT_SURVEY_S
    return v if math.isfinite(v) and v >= 0 else DEFAULT_SURVEY_S

#: MAV_TYPE values of components that are not vehicles (names missing from an older
#: dialect are skipped).
NON_VEHICLE_TYPES: frozenset[int] = frozenset(
    int(getattr(mavlink, f"MAV_TYPE_{name}"))
    for name in ("ANTENNA_TRACKER", "GCS", "ONBOARD_CONTROLLER", "GIMBAL", "ADSB", "CAMERA",
                 "CHARGING_STATION", "FLARM", "SERVO", "ODID", "BATTERY", "PARACHUTE", "LOG",
                 "OSD", "IMU", "GPS", "WINCH", "ILLUMINATOR", "GRIPPER")
    if hasattr(mavlink, f"MAV_TYPE_{name}")
)


def _enum_name(enum: str, prefix: str, value: int) -> str:
    entry = mavlink.enums.get(enum, {}).get(value)
    if entry is None:
        return f"{enum} {value}"
    return str(entry.name).removeprefix(prefix)


@dataclass(frozen=True)
class Autopilot:
    """One autopilot heard on a link: its ids and what its HEARTBEAT says it is."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int

    @property
    def ids(self) -> tuple[int, int]:
        return (self.system_id, self.component_id)

    @property
    def type_name(self) -> str:
        """The MAV_TYPE without its prefix, e.g. 'FIXED_WING'."""
        return _enum_name("MAV_TYPE", "MAV_TYPE_", self.mav_type)

    @property
    def autopilot_name(self) -> str:
        """The MAV_AUTOPILOT without its prefix, e.g. 'ARDUPILOTMEGA', 'PX4'."""
        return _enum_name("MAV_AUTOPILOT", "MAV_AUTOPILOT_", self.autopilot)

    def describe(self) -> str:
        return (f"system {self.system_id} component {self.component_id} "
                f"({self.type_name}, {self.autopilot_name})")


def autopilot_of(msg: Any, *, own_system: int) -> Autopilot | None:
    """The Autopilot a HEARTBEAT announces, or None when it is not one (not a heartbeat, a
    ground station, a peripheral, or from our own system id)."""
    if msg.get_type() != "HEARTBEAT":
        return None
    if msg.get_srcSystem() == own_system:
        return None
    if int(msg.autopilot) == mavlink.MAV_AUTOPILOT_INVALID or int(msg.type) in NON_VEHICLE_TYPES:
        return None
    return Autopilot(system_id=int(msg.get_srcSystem()), component_id=int(msg.get_srcComponent()),
                     mav_type=int(msg.type), autopilot=int(msg.autopilot))


def wanted(ap: Autopilot, system: int | None, component: int | None) -> bool:
    """Whether ``ap`` matches the ids the user gave (None: any)."""
    return (system is None or ap.system_id == system) and \
        (component is None or ap.component_id == component)


class AmbiguousTargetError(LinkError):
    """More than one autopilot could be the target and none was named. Exit 4; ``candidates``
    holds them, ``heard`` every autopilot on the link."""

    def __init__(self, message: str, *, candidates: Sequence[Autopilot],
                 heard: Sequence[Autopilot]) -> None:
        self.candidates = tuple(candidates)
        self.heard = tuple(heard)
        super().__init__(message, result="ambiguous", stage="connect")


#: Autopilots named in one message; more are counted.
MAX_NAMED = 8


def describe_all(aps: Iterable[Autopilot]) -> str:
    """``aps`` named one by one, in id order (at most MAX_NAMED, then how many more)."""
    ordered = sorted(aps, key=lambda a: a.ids)
    text = ", ".join(a.describe() for a in ordered[:MAX_NAMED])
    if len(ordered) > MAX_NAMED:
        text += f" and {len(ordered) - MAX_NAMED} more"
    return text


def choose(heard: Sequence[Autopilot], *, system: int | None, component: int | None,
           url: str) -> Autopilot | None:
    """The one autopilot in ``heard`` that matches ``system``/``component``; None when none
    does; AmbiguousTargetError when several do."""
    candidates = sorted((a for a in heard if wanted(a, system, component)), key=lambda a: a.ids)
    if len(candidates) <= 1:
        return candidates[0] if candidates else None
    systems = sorted({a.system_id for a in candidates})
    several = [s for s in systems if sum(a.system_id == s for a in candidates) > 1]
    if len(systems) > 1:
        how = "choose the target with --system N"
        if several:
            how += (f", and --component N for system {', '.join(map(str, several))}, which "
                    "has several autopilot components")
    else:
        how = f"choose the component of system {systems[0]} with --component N"
    raise AmbiguousTargetError(
        f"{len(candidates)} autopilots on {url}: {describe_all(candidates)}; {how} "
        "(only ground-station heartbeats were sent: each vehicle keeps what it holds)",
        candidates=candidates, heard=heard,
    )


def not_found(heard: Sequence[Autopilot], *, system: int | None, component: int | None,
              url: str, timeout_s: float) -> str:
    """The message of a connect that heard no matching autopilot within ``timeout_s``."""
    if system is None and component is None:
        return f"no autopilot heartbeat on {url} within {timeout_s:g} s"
    ids = " ".join(f"{k} {v}" for k, v in (("system", system), ("component", component))
                   if v is not None)
    others = f"; autopilots heard: {describe_all(heard)}" if heard else ""
    return f"no autopilot heartbeat from {ids} on {url} within {timeout_s:g} s{others}"
