"""Re-plan in flight (SPEC section 4 ``replan``, issue 14): read the vehicle, predict where it
will be when the new mission is on board, plan from there, upload with read-back and make the
vehicle fly the new route at once, in AUTO, without a stop, a loiter or a mode change.

Never a mixed mission. ArduPilot writes uploaded items over the stored ones as they arrive and
keeps flying (see ``vehicle/server.py``): an upload that stops at item k leaves new items before
k and old ones after, and the vehicle reads them as it reaches them. So:

- the uploaded list starts with the vehicle's own items 0..j-1, unchanged, where j lies beyond
  everything the vehicle can reach during the upload (dead reckoning with the measured latency
  and a margin); the new route follows from j. Rewriting an item with itself changes nothing,
  so while the transfer runs, and after any failure before item j, the vehicle flies exactly
  its old mission;
- after a read-back that matches, MISSION_SET_CURRENT makes the first new waypoint ahead of the
  vehicle current (confirmed by MISSION_CURRENT), which ArduPilot starts at once in AUTO;
- a failed upload is retried; if it still fails, what the vehicle holds is read back and the
  ``on_fail`` action runs: ``loiter`` (the default) circles where the aircraft is, which was
  checked out of every radar's coverage, the new one included, and holds it there until the
  crew decides: a half-written mission, or the old one that flies into the new radar, is what
  a crew would least want flown, and one mode command gets through a failing link far more
  easily than a mission. ``rtl`` flies straight home (ArduPlane's RTL, not a planned route:
  it may cross coverage); ``keep`` restores the old mission (re-uploads it if it is no longer
  intact, and loiters if even that fails).

Latency (from the state read to the new mission verified on board) is measured, never guessed:
the plan time and the upload time per item come from the previous re-plans of the session (at
first: the session's own preparation time and the link's probed round trip and loss), converted
to vehicle seconds by the vehicle's measured clock rate. After each plan the measured plan time
is checked: if the vehicle would have passed the departure by the end of the upload, the plan
is made again from a new prediction (at most ``plan_rounds`` times).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..arrays import FloatArray
from ..errors import LinkError
from ..link import Link, download, set_current, upload
from ..link.telemetry import RoundTrip, StateTracker, VehicleState, read_vehicle_state, set_mode
from ..mission import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MissionItem,
)
from ..radar import Radar
from .prediction import (
    Prediction,
    distance_to_item,
    first_waypoint_ahead,
    positions,
    predict,
    route_distance,
    splice,
)
from .report import Latency, Outcome, PredictedStart, ReplanReport
from .session import Planner, Replanned

OnFail = str  # "loiter" | "rtl" | "keep"
ON_FAIL_CHOICES = ("loiter", "rtl", "keep")
#: how far beyond the predicted position a re-planned route departs, in turn radii
SLACK_R_MIN = 0.75
#: the plan time predicted, in the model's (the last, or the longest lately)
PLAN_SAFETY = 1.5
_END_COMMANDS = {MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH}



@dataclass
class LatencyModel:
    """What a re-plan costs on this link, in our seconds: plan time and upload time per item
    (upload and read-back), EWMAs of the measured ones (``alpha`` the weight of the newest)."""

    plan_s: float
    per_item_s: float
    fixed_s: float
    alpha: float = 0.5
    samples: int = 0

    @classmethod
    def from_probe(cls, plan_s: float, rt: RoundTrip, *, item_timeout_s: float) -> LatencyModel:
        """From a probe re-plan's time and the probed link: an item costs two round trips
        (upload and read-back), plus a resend timeout for each lost one."""
        delivered = max(1.0 - rt.lost_fraction, 0.2)
        per_item = 2.0 * (rt.rtt_s / delivered + rt.lost_fraction / delivered * item_timeout_s)
        return cls(plan_s=plan_s, per_item_s=per_item, fixed_s=4.0 * rt.rtt_s / delivered)

    def predict_s(self, items: int, *, plan_floor_s: float = 0.0) -> float:
        """The latency of a re-plan uploading ``items``, its plan time ``PLAN_SAFETY`` times
        the model's and at least ``plan_floor_s`` (the planner's time bound): an early
        estimate costs nothing, the switch waits for the departure's leg, while a late one
        means planning again (re-plans differ: one that goes to the goal takes twice as long
        as a local one)."""
        return (max(PLAN_SAFETY * self.plan_s, plan_floor_s) + self.fixed_s
                + self.per_item_s * items)

    def update_plan(self, plan_s: float) -> None:
        """A measured plan time: a longer one is taken at once (an underestimate flies the
        vehicle past the departure), a shorter one by the EWMA."""
        a = self.alpha
        self.plan_s = plan_s if plan_s > self.plan_s else a * plan_s + (1 - a) * self.plan_s

    def update(self, *, upload_s: float, items: int) -> None:
        a = self.alpha
        per_item = max(upload_s - self.fixed_s, 0.0) / max(items, 1)
        self.per_item_s = a * per_item + (1 - a) * self.per_item_s
        self.samples += 1


@dataclass(frozen=True)
class LinkSettings:
    """Transfer timeouts for a vehicle in the air: short, so a dead link is found quickly."""

    count_timeout_s: float = 0.5
    item_timeout_s: float = 0.2
    #: resends in a row before an upload or a command is given up: few, since while an
    #: upload waits the vehicle flies on toward the items it may replace
    retries: int = 8
    #: resends in a row before reading the vehicle's mission is given up: nothing is on
    #: board yet and the prediction is made after the read, so a stall costs only time.
    #: 20 x 0.2 s lets an answering vehicle stall 4 s (with 8, a loaded CI machine lost the
    #: read at item 11 after 1.8 s of 20 % loss, issue 23); the read's budget is 10 s
    read_retries: int = 20
    upload_attempts: int = 3
    state_timeout_s: float = 3.0
    #: the longest wait for the vehicle to reach the departure's leg before the switch
    switch_wait_s: float = 60.0
    #: plans at most: the first from the model's prediction, the next if the vehicle would
    #: have passed the departure by the end of the upload
    plan_rounds: int = 3


@dataclass(frozen=True, eq=False)
class ReplanOutcome:
    """A re-plan that reached the vehicle: the plan, the uploaded items, the item made
    current, and the report.json ``replan`` block."""

    replanned: Replanned
    items: tuple[MissionItem, ...]
    current_seq: int
    report: ReplanReport


class ReplanFailed(LinkError):
    """The new mission could not be put on board; ``report`` says what the vehicle does now
    (the on-fail action taken) for report.json."""

    def __init__(self, message: str, *, report: ReplanReport, replanned: Replanned | None,
                 result: str = "", stage: str = "") -> None:
        super().__init__(message, result=result, stage=stage)
        self.report = report
        self.replanned = replanned


def _holds(link: Link, want: Sequence[MissionItem], old: Sequence[MissionItem],
           ls: LinkSettings) -> str:
    """What the vehicle holds: "new", "old", "mixed" or "unknown" (no read-back)."""
    from ..link import compare_items

    try:
        got = download(link, timeout_s=8.0, count_timeout_s=ls.count_timeout_s,
                       item_timeout_s=ls.item_timeout_s, retries=ls.retries)
    except LinkError:
        return "unknown"
    if compare_items(list(want), got) is None:
        return "new"
    if compare_items(list(old), got) is None:
        return "old"
    return "mixed"


def _fall_back(link: Link, on_fail: OnFail, old: Sequence[MissionItem] | None, holds: str,
               ls: LinkSettings) -> str:
    """Run ``on_fail``; return what was done."""
    if on_fail == "keep":
        if holds == "old":
            return "kept: the vehicle holds and flies its previous mission, intact"
        if old is None:
            return "kept: the vehicle flies whatever it holds (not read)"
        try:
            upload(link, old, count_timeout_s=ls.count_timeout_s,
                   item_timeout_s=ls.item_timeout_s, retries=ls.retries)
            return "kept: the previous mission was uploaded again and verified"
        except LinkError as exc:
            note = f"restoring the previous mission failed too ({exc}); "
            on_fail = "loiter"
    else:
        note = ""
    mode = "LOITER" if on_fail == "loiter" else "RTL"
    try:
        set_mode(link, mode)
    except LinkError as exc:
        return f"{note}commanding {mode} failed too ({exc}); the vehicle holds a {holds} mission"
    return f"{note}the vehicle was commanded to {mode} (it holds a {holds} mission)"


@dataclass(frozen=True, eq=False)
class _Planned:
    """The plan round's result: the state it started from, the prediction and the plan."""

    state: VehicleState
    pred: Prediction
    replanned: Replanned
    predicted_s: float
    slack_s: float
    plan_s: float
    rounds: int


def _read_old(link: Link, old_items: Sequence[MissionItem] | None, on_fail: OnFail,
              ls: LinkSettings, say: Callable[[str], None]) -> tuple[MissionItem, ...]:
    """The vehicle's mission: as given, or read back. Without it no new mission can be put
    on board safely (the kept head must equal what it holds): the on-fail action, exit 4."""
    if old_items is not None:
        return tuple(old_items)
    say("reading the vehicle's mission")
    try:
        return tuple(download(link, timeout_s=10.0, count_timeout_s=ls.count_timeout_s,
                              item_timeout_s=ls.item_timeout_s, retries=ls.read_retries))
    except LinkError as exc:
        done = _fall_back(link, on_fail, None, "unknown", ls)
        raise ReplanFailed(f"cannot read the vehicle's mission ({exc}), so no new one can "
                           f"be put on board safely; {done}",
                           report=ReplanReport(outcome=Outcome(uploaded=False, action=done)),
                           replanned=None, result=exc.result, stage="download") from exc


def _plan(link: Link, planner: Planner, radars: Sequence[Radar], old: tuple[MissionItem, ...],
          state: VehicleState, *, model: LatencyModel, ls: LinkSettings,
          tracker: StateTracker | None, say: Callable[[str], None]) -> _Planned:
    """Predict with the model, plan, then check with what the plan really took that the
    vehicle will still be short of the departure when the upload is done; if not, the model
    has learnt the plan time: predict and plan again (at most ``ls.plan_rounds`` rounds)."""
    n_est = len(old) + 4
    rounds = 0
    while True:
        rounds += 1
        elapsed = time.monotonic() - state.received_s
        predicted_s = elapsed + model.predict_s(n_est,
                                                plan_floor_s=planner.margin_budget_s or 0.0)
        # the departure lies SLACK_R_MIN turn radii beyond the predicted position: the check
        # below wants half a radius to spare, and an early estimate costs nothing
        slack_s = SLACK_R_MIN * planner.min_turn_radius_m / max(
            state.ground_speed_mps * state.clock_rate, 1.0)
        pred = predict(planner, state, old, latency_s=predicted_s + slack_s,
                       margin_s=0.5 * predicted_s + 1.0)
        say("planning")
        t_plan = time.perf_counter()
        ahead = [(sq, xy) for sq, xy in positions(planner, old) if sq >= pred.leg_seq]
        rp = planner.replan(pred.departure, radars=radars, route_ahead=ahead)
        plan_s = time.perf_counter() - t_plan
        for why in rp.rejected:
            say(f"planning (rejected {why})")
        model.update_plan(plan_s)
        n_est = len(rp.route_items) + pred.keep_items + 1
        planned = _Planned(state=state, pred=pred, replanned=rp, predicted_s=predicted_s,
                           slack_s=slack_s, plan_s=plan_s, rounds=rounds)
        if rounds >= ls.plan_rounds:
            return planned
        # where the vehicle is now, dead-reckoned along its route as the prediction is (no
        # second state read: it would cost a position interval or more)
        v = state.ground_speed_mps * state.clock_rate
        to_go = (route_distance(planner, state, old, pred.departure)
                 - v * (time.monotonic() - state.received_s))
        then = v * (model.fixed_s + model.per_item_s * n_est)
        if to_go - then > 0.5 * planner.min_turn_radius_m:
            return planned
        past = ("is past the departure already" if to_go <= 0.0 else
                f"would be {then - to_go:.0f} m past the departure when the upload is done")
        say(f"planning again: the vehicle {past}")
        state = read_vehicle_state(link, timeout_s=ls.state_timeout_s, tracker=tracker,
                                   span_s=0.2, mode="AUTO")


def _report(planner: Planner, planned: _Planned, items: Sequence[MissionItem],
            radars: Sequence[Radar], on_fail: OnFail) -> ReplanReport:
    """The ``replan`` block as far as the plan: state, predicted start, items, latency."""
    pred, rp = planned.pred, planned.replanned
    lat0, lon0 = planner.world.terrain.frame.point_to_wgs84(pred.departure.x_m,
                                                            pred.departure.y_m)
    return ReplanReport(
        state=planned.state,
        predicted_start=PredictedStart(
            x_m=pred.departure.x_m, y_m=pred.departure.y_m, lat_deg=lat0, lon_deg=lon0,
            course_deg=(90.0 - math.degrees(pred.departure.course_rad)) % 360.0,
            ahead_vehicle_s=pred.ahead_s, lead_in_m=rp.lead_in_m),
        kept_items=pred.keep_items, uploaded_items=len(items), rejoins_item=rp.rejoin_seq,
        popup_radars=tuple(r.name for r in radars), on_fail=on_fail,
        search_window=tuple(rp.window),
        latency=Latency(predicted_s=planned.predicted_s, plan_s=planned.plan_s,
                        plan_rounds=planned.rounds, departure_slack_s=planned.slack_s))


def _upload(link: Link, items: Sequence[MissionItem], old: tuple[MissionItem, ...],
            report: ReplanReport, rp: Replanned, *, planner: Planner, model: LatencyModel,
            keep: int, on_fail: OnFail, ls: LinkSettings, tracker: StateTracker | None,
            attempt_hook: Callable[[int], None] | None) -> list[str]:
    """Upload with read-back, ``ls.upload_attempts`` times at most; returns the errors of
    the attempts that failed. A retry starts only if the vehicle, flying on, will not reach
    the last kept item (``keep - 1``) before the retry is done by the latency model (with
    ``PLAN_SAFETY``): a failed attempt may have left new items after it, and the vehicle
    would read them from a mixed list. If all fail and the vehicle does not hold the new
    mission: the on-fail action, and ReplanFailed."""
    errors: list[str] = []
    attempts = 0
    for attempt in range(ls.upload_attempts):
        if attempt > 0:
            now = read_vehicle_state(link, timeout_s=ls.state_timeout_s, tracker=tracker,
                                     span_s=0.0)
            v = max(now.ground_speed_mps * now.clock_rate, 1.0)
            left_s = distance_to_item(planner, now, old, keep - 1) / v
            need_s = PLAN_SAFETY * (model.fixed_s + model.per_item_s * len(items))
            if now.mission_seq >= keep or left_s < need_s:
                errors.append(f"no retry: the vehicle flies toward item {now.mission_seq}, "
                              f"{left_s:.1f} s from the last kept one ({keep - 1}), and a "
                              f"retry takes {need_s:.1f} s")
                break
        if attempt_hook is not None:
            attempt_hook(attempt)
        attempts += 1
        try:
            upload(link, items, count_timeout_s=ls.count_timeout_s,
                   item_timeout_s=ls.item_timeout_s, retries=ls.retries,
                   timeout_s=10.0 + 0.3 * len(items))
            return errors
        except LinkError as exc:
            errors.append(str(exc))
    holds = _holds(link, items, old, ls)
    if holds != "new":
        done = _fall_back(link, on_fail, old, holds, ls)
        raise ReplanFailed(
            f"the new mission could not be put on board after {attempts} attempt(s) "
            f"({errors[-1]}); {done}",
            report=report.with_outcome(Outcome(uploaded=False, errors=tuple(errors),
                                               holds=holds, action=done)),
            replanned=rp, result="upload", stage="upload")
    return errors


def _switch_seq(link: Link, planner: Planner, pred: Prediction, items: Sequence[MissionItem],
                *, ls: LinkSettings, tracker: StateTracker | None
                ) -> tuple[int, VehicleState, FloatArray, float]:
    """The item to make current, once the vehicle is on the leg holding the departure (or
    the wait is over): the departure's waypoint (straight ahead on that leg), or, if it is
    past it already, the first new waypoint ahead. Also the state then, where the vehicle was
    when the new mission was verified, and the time of the switch (our clock)."""
    frame = planner.world.terrain.frame
    wait_end = time.monotonic() + ls.switch_wait_s
    verified_at: FloatArray | None = None
    now_state: VehicleState | None = None
    while True:
        try:
            now_state = read_vehicle_state(link, timeout_s=ls.state_timeout_s,
                                           tracker=tracker, span_s=0.0)
        except LinkError:
            # a state missed on a lossy link: the vehicle answered before the upload, so
            # ask again until the wait is over rather than fail a verified mission
            if time.monotonic() > wait_end:
                if now_state is None:
                    raise
                break
            continue
        if verified_at is None:
            vx, vy = frame.point_from_wgs84(now_state.lat_deg, now_state.lon_deg)
            verified_at = np.array([vx, vy], dtype=np.float64)
        if now_state.mission_seq >= pred.leg_seq or time.monotonic() > wait_end:
            break
    assert verified_at is not None
    wx, wy = frame.point_from_wgs84(now_state.lat_deg, now_state.lon_deg)
    where = np.array([wx, wy], dtype=np.float64)
    t_switch = time.monotonic()
    dep_seq = pred.keep_items + 1  # DO_CHANGE_SPEED, then the departure's waypoint
    seq = first_waypoint_ahead(planner, items, pred.keep_items, pred.departure, where)
    course = np.array([math.cos(pred.departure.course_rad), math.sin(pred.departure.course_rad)])
    before = float(np.dot(np.array([pred.departure.x_m, pred.departure.y_m]) - where, course))
    if now_state.mission_seq <= pred.leg_seq and before > 0.5 * planner.min_turn_radius_m:
        seq = dep_seq
    return seq, now_state, verified_at, t_switch


def replan_in_flight(
    link: Link,
    planner: Planner,
    radars: Sequence[Radar],
    *,
    model: LatencyModel,
    old_items: Sequence[MissionItem] | None = None,
    on_fail: OnFail = "loiter",
    settings: LinkSettings = LinkSettings(),
    tracker: StateTracker | None = None,
    t_event: float | None = None,
    on_stage: Callable[[str], None] | None = None,
    attempt_hook: Callable[[int], None] | None = None,
) -> ReplanOutcome:
    """One re-plan of a vehicle flying in AUTO against ``radars`` (pop-ups, in the planner's
    local frame): read the state and the old mission, plan (:func:`_plan`), splice, upload
    (:func:`_upload`), switch (:func:`_switch_seq`). ``t_event`` (our monotonic clock) is when
    the threat became known, for the report. Raises LinkError (exit 4) for a vehicle not in
    AUTO or without state, NoPathError (exit 3) before anything is sent, ReplanFailed (exit 4)
    after an upload that failed and the on-fail action."""
    ls = settings
    say = on_stage or (lambda _s: None)
    say("vehicle state")
    state = read_vehicle_state(link, timeout_s=ls.state_timeout_s, tracker=tracker, mode="AUTO")
    old = _read_old(link, old_items, on_fail, ls, say)
    planned = _plan(link, planner, radars, old, state, model=model, ls=ls, tracker=tracker,
                    say=say)
    state, pred, rp = planned.state, planned.pred, planned.replanned
    t_state = state.received_s
    lat0, lon0 = planner.world.terrain.frame.point_to_wgs84(pred.departure.x_m,
                                                            pred.departure.y_m)
    rest = () if rp.rejoin_seq is None else old[rp.rejoin_seq:]
    items = splice(old, pred.keep_items, (*rp.route_items, *rest),
                   departure_latlon=(lat0, lon0))
    report = _report(planner, planned, items, radars, on_fail)
    say("uploading")
    t_up = time.monotonic()
    errors = _upload(link, items, old, report, rp, planner=planner, model=model,
                     keep=pred.keep_items, on_fail=on_fail, ls=ls, tracker=tracker,
                     attempt_hook=attempt_hook)
    upload_s = time.monotonic() - t_up
    # the switch: the kept items are the old ones, so the vehicle flies its old route until
    # it is on the leg holding the departure; then a waypoint of the new route is made current
    say("set current")
    try:
        seq, now_state, verified_at, t_switch = _switch_seq(link, planner, pred, items, ls=ls,
                                                            tracker=tracker)
    except LinkError as exc:
        done = _fall_back(link, on_fail, old, "new", ls)
        raise ReplanFailed(f"the new mission is on board but the vehicle sent no state within "
                           f"{ls.switch_wait_s:g} s to choose the item to make current "
                           f"({exc}); {done}",
                           report=report.with_outcome(Outcome(uploaded=True, set_current=False,
                                                              action=done)),
                           replanned=rp, result="timeout", stage="set_current") from exc
    try:
        set_current(link, seq, timeout_s=max(0.3, 4 * ls.item_timeout_s), retries=ls.retries)
    except LinkError as exc:
        done = _fall_back(link, on_fail, old, "new", ls)
        raise ReplanFailed(f"the new mission is on board but item {seq} was not made current "
                           f"({exc}); {done}",
                           report=report.with_outcome(Outcome(uploaded=True, set_current=False,
                                                              action=done)),
                           replanned=rp, result="timeout", stage="set_current") from exc
    t_done = t_up + upload_s  # the new mission verified on board
    model.update(upload_s=upload_s, items=len(items))
    err = float(np.hypot(verified_at[0] - pred.departure.x_m,
                         verified_at[1] - pred.departure.y_m))
    assert report.latency is not None
    latency = replace(
        report.latency, measured_s=t_done - t_state, upload_s=upload_s,
        vehicle_s=(t_done - t_state) * state.clock_rate,
        from_threat_s=None if t_event is None else t_done - t_event,
        clock_rate=state.clock_rate, switch_wait_s=t_switch - t_done,
        switched_s=time.monotonic() - t_state)
    outcome = Outcome(uploaded=True, set_current=seq, attempts=len(errors) + 1,
                      errors=tuple(errors), prediction_error_m=err,
                      vehicle_mode=now_state.mode)
    return ReplanOutcome(replanned=rp, items=items, current_seq=seq,
                         report=report.with_outcome(outcome, latency=latency))
