"""report.json ``replan`` (SPEC section 4, issue 14) as typed values: the vehicle state read,
the predicted start, the latency and what happened on board. ``as_dict`` gives the JSON block,
its keys in a fixed order; sections not reached (a failed upload has no switch) are left out."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from ..link.telemetry import VehicleState


@dataclass(frozen=True)
class PredictedStart:
    """Where the new route departs: local metres, WGS84, the course (deg from north,
    clockwise), how far ahead of the vehicle (its seconds) and the lead-in length."""

    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    course_deg: float
    ahead_vehicle_s: float
    lead_in_m: float

    def as_dict(self) -> dict[str, Any]:
        return {"x_m": self.x_m, "y_m": self.y_m, "lat_deg": self.lat_deg,
                "lon_deg": self.lon_deg, "course_deg": self.course_deg,
                "ahead_vehicle_s": self.ahead_vehicle_s, "lead_in_m": self.lead_in_m}


@dataclass(frozen=True)
class Latency:
    """The prediction (our seconds) and, once the new mission is verified on board, what was
    measured: from the state read (``measured_s``), the upload, in vehicle seconds, from the
    threat's notice, the vehicle's clock rate and the wait for the switch."""

    predicted_s: float
    plan_s: float
    plan_rounds: int
    departure_slack_s: float
    measured_s: float | None = None
    upload_s: float | None = None
    vehicle_s: float | None = None
    from_threat_s: float | None = None
    clock_rate: float | None = None
    switch_wait_s: float | None = None
    switched_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"predicted_s": self.predicted_s, "plan_s": self.plan_s,
                               "plan_rounds": self.plan_rounds,
                               "departure_slack_s": self.departure_slack_s}
        if self.measured_s is not None:
            out.update({"measured_s": self.measured_s, "upload_s": self.upload_s,
                        "vehicle_s": self.vehicle_s, "from_threat_s": self.from_threat_s,
                        "clock_rate": self.clock_rate, "switch_wait_s": self.switch_wait_s,
                        "switched_s": self.switched_s})
        return out


_UNSET: Any = object()


@dataclass(frozen=True)
class Outcome:
    """What happened on board. ``set_current`` is the item made current, or False where the
    switch failed; ``holds`` what a failed upload left ("new", "old", "mixed", "unknown");
    ``action`` the on-fail action taken, in words. Fields not reached stay unset and are left
    out of the JSON."""

    uploaded: bool
    set_current: int | bool = _UNSET
    attempts: int = _UNSET
    errors: tuple[str, ...] = _UNSET
    holds: str = _UNSET
    action: str = _UNSET
    prediction_error_m: float = _UNSET
    vehicle_mode: str = _UNSET

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in ("uploaded", "set_current", "attempts", "errors", "holds", "action",
                     "prediction_error_m", "vehicle_mode"):
            v = getattr(self, name)
            if v is not _UNSET:
                out[name] = list(v) if name == "errors" else v
        return out


@dataclass(frozen=True)
class ReplanReport:
    """The ``replan`` block. Before a plan exists (the old mission could not be read) only
    ``outcome`` is set. A re-plan on a rolling route (``guard --rolling``) reads no
    ``state``: it departs from a route waypoint ahead, chosen from what the feed follows."""

    outcome: Outcome | None = None
    state: VehicleState | None = None
    predicted_start: PredictedStart | None = None
    kept_items: int = 0
    uploaded_items: int = 0
    rejoins_item: int | None = None
    popup_radars: tuple[str, ...] = ()
    on_fail: str = "loiter"
    search_window: tuple[int, ...] = field(default_factory=tuple)
    latency: Latency | None = None

    def with_outcome(self, outcome: Outcome, *, latency: Latency | None = None
                     ) -> ReplanReport:
        return replace(self, outcome=outcome, latency=latency or self.latency)

    def as_dict(self) -> dict[str, Any]:
        if self.predicted_start is None or self.latency is None:
            return {} if self.outcome is None else {"outcome": self.outcome.as_dict()}
        out: dict[str, Any] = {} if self.state is None else {"state": self.state.as_dict()}
        out |= {
            "predicted_start": self.predicted_start.as_dict(),
            "kept_items": self.kept_items, "uploaded_items": self.uploaded_items,
            "rejoins_item": self.rejoins_item, "popup_radars": list(self.popup_radars),
            "on_fail": self.on_fail, "search_window": list(self.search_window),
            "latency": self.latency.as_dict(),
        }
        if self.outcome is not None:
            out["outcome"] = self.outcome.as_dict()
        return out
