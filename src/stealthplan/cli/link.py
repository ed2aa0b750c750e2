"""The link commands of the CLI: ``upload``, ``download`` and ``plan --upload``, signed with
``--signing-key`` (:mod:`.signing`).

A thin layer over :mod:`stealthplan.link`; exit 4 on any link or vehicle failure (SPEC
section 4).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from ..scenario.spec import AUTOPILOTS
from .args import Subcommands, add_command, add_connect, positive_float
from .console import Console
from .signing import add_signing_key, describe, report_drops, signing_key

if TYPE_CHECKING:
    from ..link.ring import HoldChooser
    from ..mavlink.signing import SigningKey
    from ..mission import Mission
    from ..pipeline import World


def add_target_ids(p: argparse.ArgumentParser, *, prefix: str = "") -> None:
    """``--system`` and ``--component``: which autopilot is the target where several share
    the link (without them: the only one heard, else exit 4 naming each)."""
    p.add_argument("--system", type=int, metavar="N",
                   help=f"{prefix}target system id (default: the only autopilot heard; "
                   "with several on the link, exit 4 naming each)")
    p.add_argument("--component", type=int, metavar="N",
                   help=f"{prefix}target component id (default: the only autopilot component "
                   "of the system)")


def _target_ids(p: argparse.ArgumentParser) -> None:
    add_target_ids(p)
    p.add_argument("--timeout", type=positive_float, metavar="S",
                   help="overall timeout in seconds, the wait for the vehicle's heartbeat "
                   "included (default: 10 s for the heartbeat, then 20 s + 0.5 s per item)")


def register(sub: Subcommands) -> None:
    """Add ``upload`` and ``download`` to the main parser's subcommands."""
    up = add_command(sub, "upload", cmd_upload,
                     help="upload a .waypoints or .plan file and verify it",
                     description="Upload a mission over the MAVLink mission protocol. "
                     "Success only after MISSION_ACK ACCEPTED and, unless --no-verify, a "
                     "read-back that matches the file.")
    up.add_argument("file", type=Path, help="mission file (.waypoints or .plan)")
    add_connect(up)
    up.add_argument("--fence", type=Path, metavar="FILE",
                    help="also upload this fence file (.waypoints, MAV_MISSION_TYPE_FENCE)")
    up.add_argument("--no-verify", action="store_true", help="skip the read-back check")
    up.add_argument("--clear-on-failure", action="store_true",
                    help="after a failed upload leave the vehicle empty rather than partial")
    up.add_argument("--ignore-home", action="store_true",
                    help="do not compare item 0 (a real ArduPilot replaces it with its home)")
    up.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                    help="convention of a .waypoints file (a .plan records its own)")
    _rolling_args(up)
    up.add_argument("--scenario", type=Path, metavar="TOML",
                    help="with --rolling: check each window's hold circle against this "
                    "scenario's terrain and radars (without it the hold is at a route "
                    "waypoint, unchecked)")
    _target_ids(up)
    add_signing_key(up)

    down = add_command(sub, "download", cmd_download,
                       help="read the vehicle's mission into a file",
                       description="Read the mission (and any fence and rally points) stored "
                       "on the vehicle over the MAVLink mission protocol and write it as a "
                       ".waypoints or .plan file.")
    add_connect(down)
    down.add_argument("--out", type=Path, required=True, metavar="FILE",
                      help=".waypoints or .plan (a fence goes beside a .waypoints file)")
    _target_ids(down)
    add_signing_key(down)


#: How long to wait for the vehicle's heartbeat when no --timeout is given (s).
HEARTBEAT_WAIT_S = 10.0


def _heartbeat_wait_s(timeout_s: float | None) -> float:
    """--timeout is the overall timeout: the wait for the heartbeat is part of it."""
    return HEARTBEAT_WAIT_S if timeout_s is None else timeout_s


def _left_s(timeout_s: float | None, t0: float) -> float | None:
    """What --timeout leaves for the transfer after the heartbeat came."""
    if timeout_s is None:
        return None
    return max(0.1, timeout_s - (time.monotonic() - t0))


def _rolling_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rolling", action="store_true",
                   help="for a mission longer than the vehicle stores: keep the stored mission "
                   "ahead of the aircraft, window by window, each ending in a hold, until the "
                   "last item is on board and verified (docs/rolling.md)")
    p.add_argument("--max-items", type=int, metavar="N",
                   help="with --rolling: the vehicle's capacity (default: learnt from its "
                   "NO_SPACE answer)")
    p.add_argument("--replace", action="store_true",
                   help="with --rolling: overwrite another mission found on board")


def check_rolling_args(args: argparse.Namespace,
                       names: tuple[str, ...] = ("max_items", "replace", "scenario")) -> None:
    """The options ``names`` (upload's: --max-items/--replace/--scenario) need --rolling;
    --max-items >= 5."""
    from ..link.ring import MIN_CAPACITY

    for name in names:
        if getattr(args, name, None) not in (None, False) and not args.rolling:
            raise InputError("needs --rolling", key="--" + name.replace("_", "-"))
    if args.max_items is not None and args.max_items < MIN_CAPACITY:
        raise InputError(f"must be >= {MIN_CAPACITY} (home, two route items, the hold and "
                         f"the jump), got {args.max_items}", key="--max-items")


def rolling_result(mission: Mission, url: str, con: Console, *, max_items: int | None,
                   replace_other: bool, hold_for: Any = None,
                   target_system: int | None = None, target_component: int | None = None,
                   key: SigningKey | None = None) -> int:
    """Feed ``mission`` to the vehicle window by window and report; LinkError propagates
    (exit 4, saying where the vehicle holds)."""
    from ..link import connect
    from ..link.rolling import rolling_upload

    con.info(f"connecting to {url} ...{describe(key)}")
    link = connect(url, target_system=target_system, target_component=target_component,
                   signing_key=key)
    try:
        rep = rolling_upload(link, mission.items, max_items=max_items, hold_for=hold_for,
                             replace_other=replace_other, log=con.info)
    finally:
        report_drops(link, con)
        link.close()
    lead = ("" if rep.min_lead_s is None
            else f"; closest to the end of storage: {rep.min_lead_s:.0f} s of flight")
    how = "read-back" if rep.crc_verified == 0 else (
        f"the vehicle's CRC32 of the ring ({rep.crc_verified}) or read-back "
        f"({rep.read_back_verified})")
    con.info(f"rolling upload done ({rep.start}): {rep.items} items on a {rep.capacity}-item "
             f"{rep.autopilot} vehicle in {rep.windows} windows, each verified by {how}{lead}")
    return 0


def scenario_holds(scenario_path: Path) -> Any:
    """The hold chooser of a scenario: circles checked against its terrain and radars."""
    from ..pipeline import prepare
    from ..scenario import load_scenario

    scenario = load_scenario(scenario_path)
    world = prepare(scenario)
    return hold_chooser_for(world)


def hold_chooser_for(world: World) -> HoldChooser:
    """The holds of a rolling upload with the scenario at hand: circles clear of its
    terrain and radars (``replan.holds``)."""
    from ..replan.holds import hold_radius_m, scenario_hold

    return scenario_hold(world, hold_radius_m(world))


def _bar(con: Console, label: str) -> Callable[[int, int], None]:
    def progress(done: int, total: int) -> None:
        con.bar(done, total, label)

    return progress


def _summary(report: Any, verified: bool) -> str:
    from ..link import mission_type_name

    parts = [f"{r.count} {mission_type_name(r.mission_type)} items" for r in report.results]
    check = "verified by read-back" if verified else "not verified (--no-verify)"
    return (f"uploaded {', '.join(parts) or 'nothing'} to system {report.target_system} "
            f"component {report.target_component} in {report.duration_s:.1f} s; {check}")


def upload_result(mission: Mission, url: str, con: Console, *, timeout_s: float | None = None,
                  verify: bool = True, clear_on_failure: bool = False, check_home: bool = True,
                  target_system: int | None = None,
                  target_component: int | None = None,
                  key: SigningKey | None = None) -> int:
    """Upload ``mission`` (signed with ``key``, if any) and report; LinkError propagates
    (exit 4)."""
    from ..link import connect, upload_mission

    con.info(f"connecting to {url} ...{describe(key)}")
    t0 = time.monotonic()
    link = connect(url, target_system=target_system, target_component=target_component,
                   signing_key=key, timeout_s=_heartbeat_wait_s(timeout_s))
    try:
        report = upload_mission(link, mission, timeout_s=_left_s(timeout_s, t0), verify=verify,
                                clear_on_failure=clear_on_failure, check_home=check_home,
                                progress=_bar(con, "upload"))
    finally:
        report_drops(link, con)
        link.close()
    con.info(_summary(report, verify))
    return 0


def cmd_upload(args: argparse.Namespace, con: Console) -> int:
    from ..formats import read_mission
    from ..formats.waypoints import read_fence

    key = signing_key(args)
    mission = read_mission(args.file, autopilot=args.autopilot)
    if args.fence is not None:
        mission = dataclasses.replace(mission, fence=tuple(read_fence(args.fence)))
    if not mission.items:
        raise InputError("no mission items to upload", file=str(args.file))
    check_rolling_args(args)
    if args.rolling:
        hold_for = scenario_holds(args.scenario) if args.scenario is not None else None
        return rolling_result(mission, args.connect, con, max_items=args.max_items,
                              replace_other=args.replace, hold_for=hold_for,
                              target_system=args.system, target_component=args.component,
                              key=key)
    return upload_result(mission, args.connect, con, timeout_s=args.timeout,
                         verify=not args.no_verify, clear_on_failure=args.clear_on_failure,
                         check_home=not args.ignore_home, target_system=args.system,
                         target_component=args.component, key=key)


def cmd_download(args: argparse.Namespace, con: Console) -> int:
    from ..formats import plan, waypoints
    from ..link import connect, download_mission

    out: Path = args.out
    suffix = out.suffix.lower()
    if suffix not in (".plan", ".waypoints"):
        raise InputError(f"unknown mission file type {suffix!r} (expected .waypoints or .plan)",
                         file=str(out))
    key = signing_key(args)
    con.info(f"connecting to {args.connect} ...{describe(key)}")
    t0 = time.monotonic()
    link = connect(args.connect, target_system=args.system, target_component=args.component,
                   signing_key=key, timeout_s=_heartbeat_wait_s(args.timeout))
    try:
        mission = download_mission(link, timeout_s=_left_s(args.timeout, t0),
                                   progress=_bar(con, "download"))
    finally:
        report_drops(link, con)
        link.close()
    if suffix == ".plan":
        if not mission.items:
            from ..errors import LinkError

            raise LinkError("the vehicle holds no mission items: a .plan needs the home item "
                            f"(seq 0), so nothing was written to {out} (a .waypoints file "
                            "takes an empty list)", result="empty", stage="download")
        plan.write(out, mission)
    else:
        waypoints.write(out, mission)
        if mission.fence:
            waypoints.write_fence(out.with_name(out.stem + ".fence.waypoints"), mission)
    con.info(f"downloaded {len(mission.items)} mission items, {len(mission.fence)} fence "
             f"items, {len(mission.rally)} rally points to {out}")
    return 0
