"""The in-flight commands of the CLI: ``replan`` (once) and ``guard`` (a warm session that
re-plans whenever a threats file appears). Thin: :mod:`stealthplan.replan` does the work.

Exit codes as ``upload`` (SPEC section 4): 2 a bad scenario or threats file (read before the
link is touched), 3 no stealthy route from where the vehicle is (its mission untouched unless
``--on-fail`` is given), 4 no vehicle, no state, not in AUTO, or the new mission could not be put
on board (then ``--on-fail``, default loiter, has run and the message says what it did).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import NoPathError
from .args import Subcommands, add_command, add_connect, add_max_memory, positive_float
from .console import Console

if TYPE_CHECKING:
    from ..link import Link
    from ..radar import Radar
    from ..replan.inflight import LatencyModel
    from ..replan.report import ReplanReport
    from ..replan.session import Planner, Replanned


def register(sub: Subcommands) -> None:
    """Add ``replan`` and ``guard`` to the main parser's subcommands."""
    rp = add_command(
        sub, "replan", cmd_replan,
        help="re-plan in flight around pop-up radars and fly the new route at once",
        description="Read the vehicle's position, velocity and current item, plan from where "
        "it will be when the new mission is on board to the scenario's goal against the "
        "scenario's radars plus each --radar file, write --out as plan does (report.json gains "
        "a replan block), upload with read-back and make the first new waypoint current, "
        "without a stop, a loiter or a mode change.")
    rp.add_argument("scenario", type=Path, help="scenario TOML file")
    add_connect(rp, "pymavlink connection")
    rp.add_argument("--radar", type=Path, action="append", default=[], metavar="FILE",
                    help="a threats file of [[radar]] tables (repeatable)")
    rp.add_argument("--out", type=Path, required=True, help="output directory")
    _shared(rp)

    gd = add_command(
        sub, "guard", cmd_guard, help="keep a planner warm and re-plan when a threats file appears",
        description="Watch --threats for new *.toml threats files; on each, re-plan in flight "
        "against every threat seen so far (as replan does) and write DIR/NNN-NAME/. A bad file "
        "is reported and skipped; the vehicle is not touched for it.")
    gd.add_argument("scenario", type=Path, help="scenario TOML file")
    add_connect(gd, "pymavlink connection")
    gd.add_argument("--threats", type=Path, required=True, metavar="DIR",
                    help="directory watched for threats files")
    gd.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="one sub-directory per re-plan")
    gd.add_argument("--poll", type=positive_float, default=0.1, metavar="S",
                    help="how often to look for new files (default 0.1 s)")
    gd.add_argument("--max-replans", type=int, metavar="N", help="stop after N re-plans")
    gd.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds")
    gd.add_argument("--rolling", action="store_true",
                    help="for a route longer than the vehicle stores: run the rolling feed "
                    "(as upload --rolling) and hand each re-plan to it as the new route "
                    "ahead; runs until the aircraft flies the route's last item "
                    "(--max-replans and --duration stop only the watching)")
    gd.add_argument("--mission", type=Path, metavar="FILE",
                    help="with --rolling: the route being fed (.waypoints or .plan; "
                    "default: the scenario's plan, as plan --upload --rolling put it on board)")
    gd.add_argument("--max-items", type=int, metavar="N",
                    help="with --rolling: the vehicle's capacity (default: learnt from it)")
    gd.add_argument("--replace", action="store_true",
                    help="with --rolling: overwrite another mission found on board")
    _shared(gd)


def _shared(p: argparse.ArgumentParser) -> None:
    p.add_argument("--on-fail", choices=("loiter", "rtl", "keep"), default=None,
                   help="if the new mission cannot be put on board: loiter where the vehicle "
                   "is (default), rtl, or keep the previous mission; with no route (exit 3) "
                   "the vehicle keeps its mission unless this is given")
    p.add_argument("--connect-timeout", type=positive_float, default=5.0, metavar="S",
                   help="wait this long for the vehicle's heartbeat (default 5 s)")
    p.add_argument("--no-plot", action="store_true", help="skip plot.png")
    add_max_memory(p)  # the warm session's: the briefed field and one pop-up set's
    from .link import add_target_ids

    add_target_ids(p)
    from .signing import add_signing_key

    add_signing_key(p)


def _radars(planner: Planner, files: Sequence[Path]) -> tuple[Radar, ...]:
    from ..scenario import load_radar_file

    out: list[Radar] = []
    for f in files:
        out.extend(planner.radars_from_specs(load_radar_file(f), source=str(f)))
    return tuple(out)


def _probe(link: Link, planner: Planner, con: Console) -> LatencyModel:
    """The first latency model: the link's probed round trip and loss, and as the plan time
    the session's own preparation time on this machine (a first estimate: replan_in_flight
    plans again if the measured plan time shows it was short)."""
    from ..link.telemetry import probe_round_trip, read_vehicle_state
    from ..replan.inflight import LatencyModel, LinkSettings

    read_vehicle_state(link, mode="AUTO")
    rt = probe_round_trip(link)
    plan_s = max(sum(planner.world.timings_s.values()), 0.2)
    con.debug(f"probe: round trip {rt.rtt_s * 1000:.1f} ms, {rt.lost_fraction:.0%} lost; "
              f"first plan-time estimate {plan_s:.2f} s")
    return LatencyModel.from_probe(plan_s, rt, item_timeout_s=LinkSettings().item_timeout_s)


def _write(out: Path, replanned: Replanned, block: ReplanReport, *, plot: bool) -> None:
    from dataclasses import replace

    from ..outputs import atomic_dir, write_plan_outputs

    plan = replace(replanned.plan, report=replace(replanned.plan.report, replan=block))
    with atomic_dir(out) as tmp:
        write_plan_outputs(plan, tmp, plot=plot)


def _no_path(link: Link, args: argparse.Namespace, exc: NoPathError, con: Console) -> int:
    """No route: the vehicle keeps its mission unless --on-fail was given."""
    from ..errors import LinkError
    from ..link.telemetry import set_mode

    if args.on_fail in ("loiter", "rtl"):
        mode = "LOITER" if args.on_fail == "loiter" else "RTL"
        try:
            set_mode(link, mode)
            con.error(f"{exc}; the vehicle was commanded to {mode} (--on-fail)")
        except LinkError as err:
            con.error(f"{exc}; commanding {mode} failed too ({err})")
    else:
        con.error(f"{exc}; the vehicle keeps its mission")
    return exc.exit_code


def _run_once(link: Link, planner: Planner, radars: Sequence[Radar], model: LatencyModel,
              args: argparse.Namespace, con: Console, out: Path, *, t_event: float,
              old: Any = None, tracker: Any = None) -> tuple[int, Any]:
    from ..errors import LinkError
    from ..replan.inflight import ReplanFailed, replan_in_flight

    try:
        outcome = replan_in_flight(link, planner, radars, model=model, old_items=old,
                                   on_fail=args.on_fail or "loiter", t_event=t_event,
                                   tracker=tracker, on_stage=con.stage)
    except NoPathError as exc:
        con.close()
        return _no_path(link, args, exc, con), None
    except ReplanFailed as exc:
        con.close()
        if exc.replanned is not None:
            _write(out, exc.replanned, exc.report, plot=not args.no_plot)
        con.error(str(exc))
        return exc.exit_code, None
    except LinkError as exc:
        con.close()
        con.error(str(exc))
        return exc.exit_code, None
    block = outcome.report
    lat, result = block.latency, block.outcome
    assert lat is not None and lat.measured_s is not None and result is not None
    con.stage("writing files")
    _write(out, outcome.replanned, block, plot=not args.no_plot)
    con.close()
    t = outcome.replanned.plan.report.trajectory.as_dict()
    con.info(f"re-planned around {len(radars)} pop-up radar(s): {len(outcome.items)} items "
             f"({block.kept_items} kept), item {outcome.current_seq} current; latency "
             f"{lat.measured_s:.2f} s (predicted {lat.predicted_s:.2f} s), start off by "
             f"{result.prediction_error_m:.0f} m; trajectory "
             f"{t['length_m'] / 1000:.2f} km, exposure {t['exposure']:.3g}")
    con.info(f"wrote {out}/")
    return 0, outcome


def cmd_replan(args: argparse.Namespace, con: Console) -> int:
    from ..link import connect
    from ..replan.session import Planner
    from ..scenario import load_radar_file, load_scenario

    t_event = time.monotonic()
    scenario = load_scenario(args.scenario)
    for f in args.radar:
        load_radar_file(f)  # bad keys: exit 2 before anything else
    from .signing import describe, signing_key

    key = signing_key(args)  # a bad key file: exit 2 before the link is touched
    planner = Planner(scenario, on_stage=con.stage, max_memory_bytes=args.max_memory)
    radars = _radars(planner, args.radar)
    con.close()
    con.info(f"connecting to {args.connect}{describe(key)} ...")
    with connect(args.connect, timeout_s=args.connect_timeout, signing_key=key,
                 target_system=args.system, target_component=args.component) as link:
        model = _probe(link, planner, con)
        code, _ = _run_once(link, planner, radars, model, args, con, args.out,
                            t_event=t_event)
        return code


class _Watched:
    """The threats directory of ``guard``: the files seen (by modification time), the
    threats read so far, the re-plans made and the worst exit code of a skipped file."""

    def __init__(self, args: argparse.Namespace, planner: Planner) -> None:
        self.dir: Path = args.threats
        self.planner = planner
        self.seen = {p: p.stat().st_mtime for p in self.dir.glob("*.toml")}
        self.threats: list[Radar] = []
        self.done = 0
        self.worst = 0
        self.end = math.inf if args.duration is None else time.monotonic() + args.duration
        self.max_replans: int | None = args.max_replans

    def watching(self) -> bool:
        return time.monotonic() < self.end and (self.max_replans is None
                                                or self.done < self.max_replans)

    def poll(self, con: Console) -> Path | None:
        """Read new or changed threats files: a bad one is reported and skipped; if any
        new radar was read, count a re-plan and return its output directory's name."""
        from ..errors import StealthplanError

        new = [p for p in sorted(self.dir.glob("*.toml")) if self.seen.get(p) != p.stat().st_mtime]
        fresh: list[Radar] = []
        named: list[Path] = []
        for p in new:
            self.seen[p] = p.stat().st_mtime
            try:
                fresh.extend(_radars(self.planner, [p]))
                named.append(p)
            except StealthplanError as exc:
                con.error(f"{exc} (skipped; the vehicle is not touched)")
                self.worst = max(self.worst, exc.exit_code)
        if not fresh:
            return None
        self.threats.extend(fresh)
        self.done += 1
        return Path(f"{self.done:03d}-{named[-1].stem}")


def cmd_guard(args: argparse.Namespace, con: Console) -> int:
    from ..link import connect
    from ..link.telemetry import StateTracker
    from ..replan.session import Planner
    from ..scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if not args.threats.is_dir():
        from ..errors import InputError

        raise InputError("not a directory", file=str(args.threats))
    from .link import check_rolling_args

    check_rolling_args(args, ("mission", "max_items", "replace"))
    from .signing import describe, signing_key

    key = signing_key(args)
    route = _mission_file(args)  # a bad file: exit 2 before the planner's work
    planner = Planner(scenario, on_stage=con.stage, max_memory_bytes=args.max_memory)
    con.close()
    watched = _Watched(args, planner)
    con.info(f"connecting to {args.connect}{describe(key)} ...")
    old: Any = None  # the items last put on board (None: read them from the vehicle)
    with connect(args.connect, timeout_s=args.connect_timeout, signing_key=key,
                 target_system=args.system, target_component=args.component) as link:
        if args.rolling:
            from .guard_rolling import guard_rolling

            if not guard_rolling(link, planner, watched, args, con, route=route):
                return watched.worst  # the feed ended: the worst of its and the re-plans'
            # the whole route fits the vehicle: guarded as without --rolling
        tracker = StateTracker(link)
        model = _probe(link, planner, con)
        con.info(f"guarding: watching {args.threats}/ for threats files (Ctrl-C to stop)")
        while watched.watching():
            name = watched.poll(con)
            if name is None:
                msg = link.recv(args.poll)
                if msg is not None:
                    tracker.update(msg)
                continue
            t_event = time.monotonic()
            code, outcome = _run_once(link, planner, watched.threats, model, args, con,
                                      args.out / name, t_event=t_event, tracker=tracker,
                                      old=old)
            old = outcome.items if outcome is not None else None
            watched.worst = max(watched.worst, code)
    return watched.worst


def _mission_file(args: argparse.Namespace) -> Any:
    """The mission of ``--mission``, read before anything else (None without it)."""
    if getattr(args, "mission", None) is None:
        return None
    from ..errors import InputError
    from ..formats import read_mission

    mission = read_mission(args.mission)
    if len(mission.items) < 2:
        raise InputError("a rolling route needs at least 2 mission items",
                         file=str(args.mission))
    return mission
