"""``guard --rolling`` (issue 25 item 5): the rolling feed runs in a thread and keeps the
vehicle's store ahead of the aircraft; the threats directory is watched here, and each
re-plan is handed to the feed as the new route ahead (``replan.rolling``). The feed follows
the aircraft until it flies the route's last item, so a pop-up in the last window is taken
too; ``--max-replans`` and ``--duration`` end the watching, never the feed. Each window's
hold circle is checked against the scenario's radars and every threat read so far.

Exit codes as ``guard``: the worst of the re-plans' (3 no route from the departure, the
vehicle keeps its route; 4 the feed did not take it) and the feed's (4, saying where the
vehicle holds).
"""

from __future__ import annotations

import argparse
import math
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import LinkError, NoPathError, RollingError
from .console import Console

if TYPE_CHECKING:
    from ..link import Link
    from ..link.ring import Hold
    from ..link.rolling import RollingUpload
    from ..mission import Mission, MissionItem
    from ..pipeline import World
    from ..replan.rolling import RollingReplan
    from ..replan.session import Planner
    from .replan import _Watched

#: re-plans tried for one threats file when the aircraft came too close to the departure
#: (each with twice the plan time expected)
ROUNDS = 3


class _Holds:
    """The feed's hold chooser: a circle clear of the scenario's radars and of every threat
    read so far (``world`` is replaced when a threat is read; the feed's thread reads it)."""

    def __init__(self, world: World) -> None:
        self.world = world

    def __call__(self, route: Sequence[MissionItem], last: int) -> Hold:
        from .link import hold_chooser_for

        return hold_chooser_for(self.world)(route, last)


def guard_rolling(link: Link, planner: Planner, watched: _Watched, args: argparse.Namespace,
                  con: Console, *, route: Mission | None) -> bool:
    """Feed ``route`` (default: the scenario's plan) and re-plan on each threats file until
    the feed ends. Returns True only when the route fits the vehicle whole (nothing to roll:
    the caller guards as without --rolling); the exit code is folded into ``watched.worst``."""
    from ..link.rolling import RollingUpload

    if route is None:
        from ..pipeline import plan_mission

        con.stage("planning the route")
        route = plan_mission(planner.scenario, world=planner.world).mission
        con.close()
    holds = _Holds(planner.world)
    feed = RollingUpload(link, route.items, max_items=args.max_items, hold_for=holds,
                         replace_other=args.replace, follow=True, log=con.info)
    result: dict[str, Any] = {}

    def run() -> None:
        try:
            result["report"] = feed.run()
        except LinkError as exc:
            result["error"] = exc

    thread = threading.Thread(target=run, name="rolling-feed", daemon=True)
    thread.start()
    con.info(f"guarding: watching {args.threats}/ for threats files while the rolling feed "
             "keeps the store ahead (Ctrl-C to stop)")
    plan_s = max(sum(planner.world.timings_s.values()), 0.2)
    while thread.is_alive():
        name = watched.poll(con) if watched.watching() else None
        if name is None:
            thread.join(args.poll)
            continue
        holds.world = planner.world_with(watched.threats)
        plan_s = _replan(feed, planner, watched, args, con, args.out / name, plan_s)
    thread.join()
    error = result.get("error")
    if error is not None:
        con.error(str(error))
        watched.worst = max(watched.worst, error.exit_code)
        return False
    rep = result["report"]
    if rep.start in ("fits", "on board"):
        con.info("the whole route is on board: guarding it as without --rolling")
        return True
    con.info(f"rolling feed done ({rep.start}): {rep.items} route items on a "
             f"{rep.capacity}-item {rep.autopilot} vehicle in {rep.windows} windows, "
             f"{len(feed.route_changes)} new route(s) taken")
    return False


def _replan(feed: RollingUpload, planner: Planner, watched: _Watched,
            args: argparse.Namespace, con: Console, out: Path, plan_s: float) -> float:
    """One re-plan against every threat so far; returns the plan time to expect next."""
    from ..replan.rolling import replan_rolling

    for rounds in range(1, ROUNDS + 1):
        try:
            got = replan_rolling(feed, planner, watched.threats, plan_s=plan_s, say=con.stage)
        except NoPathError as exc:
            con.close()
            con.error(f"{exc}; the vehicle keeps its route")
            watched.worst = max(watched.worst, exc.exit_code)
            return plan_s
        except RollingError as exc:
            con.close()
            if exc.result == "refused" and rounds < ROUNDS and "two items ahead" in str(exc):
                plan_s *= 2.0
                con.info(f"{exc}: planning again, further ahead")
                continue
            con.error(f"{exc}; the vehicle keeps its route")
            watched.worst = max(watched.worst, exc.exit_code)
            return plan_s
        con.close()
        _write(out, got, watched.threats, rounds=rounds, plot=not args.no_plot)
        rejoin = ("goes to the goal" if got.rejoins_item is None
                  else f"rejoins the route at item {got.rejoins_item}")
        con.info(f"re-planned around {len(watched.threats)} pop-up radar(s): the new route "
                 f"departs at item {got.first_new} ({got.ahead_m:.0f} m ahead of the aircraft "
                 f"at item {got.flying}) and {rejoin}; {len(got.route)} route items; plan "
                 f"{got.plan_s:.2f} s")
        con.info(f"wrote {out}/")
        return max(plan_s, got.plan_s)
    return plan_s


def _write(out: Path, got: RollingReplan, radars: Sequence[Any], *, rounds: int,
           plot: bool) -> None:
    """DIR as ``plan`` writes it for the detour, report.json with a ``replan`` block, and
    ``route.waypoints``: the whole route the feed now flies (``--mission`` for a restart)."""
    from dataclasses import replace

    from ..formats import waypoints
    from ..outputs import atomic_dir, write_plan_outputs
    from ..replan.report import Latency, Outcome, PredictedStart, ReplanReport
    from ..replan.rolling import SLACK_S

    rp = got.replanned
    plan, dep = rp.plan, rp.departure
    lat, lon = plan.world.terrain.frame.point_to_wgs84(dep.x_m, dep.y_m)
    block = ReplanReport(
        outcome=Outcome(uploaded=True, action=f"the rolling feed took the new route from "
                        f"route item {got.first_new}"),
        predicted_start=PredictedStart(
            x_m=dep.x_m, y_m=dep.y_m, lat_deg=lat, lon_deg=lon,
            course_deg=(90.0 - math.degrees(dep.course_rad)) % 360.0,
            ahead_vehicle_s=got.ahead_m / max(got.speed_mps, 1.0), lead_in_m=rp.lead_in_m),
        latency=Latency(predicted_s=got.predicted_s, plan_s=got.plan_s, plan_rounds=rounds,
                        departure_slack_s=SLACK_S),
        kept_items=got.first_new, uploaded_items=len(got.route),
        rejoins_item=got.rejoins_item, popup_radars=tuple(r.name for r in radars),
        search_window=tuple(rp.window))
    plan = replace(plan, report=replace(plan.report, replan=block))
    with atomic_dir(out) as tmp:
        write_plan_outputs(plan, tmp, plot=plot)
        waypoints.write(tmp / "route.waypoints", replace(plan.mission, items=got.route))
