"""The link commands of the CLI: ``upload``, ``download``, ``fake-vehicle`` and ``plan --upload``.

A thin layer over :mod:`stealthplan.link` and :mod:`stealthplan.vehicle`; exit 4 on any link
or vehicle failure (SPEC section 4).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .cli import positive_float as _positive
from .errors import InputError

if TYPE_CHECKING:
    from .cli import Console
    from .mission import Mission


def _target_ids(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", type=int, metavar="N",
                   help="target system id (default: from the autopilot's heartbeat)")
    p.add_argument("--component", type=int, metavar="N",
                   help="target component id (default: from the autopilot's heartbeat)")
    p.add_argument("--timeout", type=_positive, metavar="S",
                   help="overall timeout in seconds (default: 20 s + 0.5 s per item)")


def add_commands(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register the link subcommands on the main parser's subparsers."""
    up = sub.add_parser("upload", help="upload a .waypoints or .plan file and verify it",
                        description="Upload a mission over the MAVLink mission protocol. "
                        "Success only after MISSION_ACK ACCEPTED and, unless --no-verify, a "
                        "read-back that matches the file.")
    up.add_argument("file", type=Path, help="mission file (.waypoints or .plan)")
    up.add_argument("--connect", required=True, metavar="URL",
                    help="pymavlink connection string (udpout:HOST:PORT, udpin:, tcp:, /dev/tty..)")
    up.add_argument("--fence", type=Path, metavar="FILE",
                    help="also upload this fence file (.waypoints, MAV_MISSION_TYPE_FENCE)")
    up.add_argument("--no-verify", action="store_true", help="skip the read-back check")
    up.add_argument("--clear-on-failure", action="store_true",
                    help="after a failed upload leave the vehicle empty rather than partial")
    up.add_argument("--ignore-home", action="store_true",
                    help="do not compare item 0 (a real ArduPilot replaces it with its home)")
    up.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                    help="convention of a .waypoints file (a .plan records its own)")
    _target_ids(up)
    common(up)
    up.set_defaults(handler=cmd_upload)

    down = sub.add_parser("download", help="read the vehicle's mission into a file")
    down.add_argument("--connect", required=True, metavar="URL")
    down.add_argument("--out", type=Path, required=True, metavar="FILE",
                      help=".waypoints or .plan (a fence goes beside a .waypoints file)")
    _target_ids(down)
    common(down)
    down.set_defaults(handler=cmd_download)

    fv = sub.add_parser("fake-vehicle", help="run the scripted fake ArduPilot-like vehicle",
                        description="The vehicle side of the mission protocol over a real "
                        "pymavlink connection, with scripted faults; --fly flies the accepted "
                        "mission with the paper's bank-to-turn model (eq. 1).")
    fv.add_argument("--connect", required=True, metavar="URL",
                    help="where to listen, e.g. udpin:127.0.0.1:14550 (pairs with an uploader's "
                    "udpout:127.0.0.1:14550) or tcpin:127.0.0.1:5760")
    fv.add_argument("--script", type=Path, metavar="TOML", help="fault script (sitl_fixtures/)")
    fv.add_argument("--fly", action="store_true", help="fly the mission on MISSION_START")
    fv.add_argument("--autostart", action="store_true",
                    help="start flying as soon as a mission is accepted")
    fv.add_argument("--time-scale", type=_positive, default=1.0, metavar="X",
                    help="simulated seconds per real second (default 1)")
    fv.add_argument("--speed", type=_positive, default=25.0, metavar="MPS")
    fv.add_argument("--max-bank", type=_positive, default=30.0, metavar="DEG")
    fv.add_argument("--track-out", type=Path, metavar="STEM",
                    help="write the flown track to STEM.geojson and STEM.csv")
    fv.add_argument("--record", type=Path, metavar="TLOG", help="record the exchange as a tlog")
    fv.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds")
    fv.add_argument("--exit-after-flight", action="store_true")
    common(fv)
    fv.set_defaults(handler=cmd_fake_vehicle)


def _bar(con: Console, label: str) -> Callable[[int, int], None]:
    def progress(done: int, total: int) -> None:
        con.bar(done, total, label)

    return progress


def _summary(report: Any, verified: bool) -> str:
    from .link import mission_type_name

    parts = [f"{r.count} {mission_type_name(r.mission_type)} items" for r in report.results]
    check = "verified by read-back" if verified else "not verified (--no-verify)"
    return (f"uploaded {', '.join(parts) or 'nothing'} to system {report.target_system} "
            f"component {report.target_component} in {report.duration_s:.1f} s; {check}")


def upload_result(mission: Mission, url: str, con: Console, *, timeout_s: float | None = None,
                  verify: bool = True, clear_on_failure: bool = False, check_home: bool = True,
                  target_system: int | None = None,
                  target_component: int | None = None) -> int:
    """Upload ``mission`` and report; LinkError propagates (exit 4)."""
    from .link import upload_mission

    con.info(f"connecting to {url} ...")
    report = upload_mission(url, mission, timeout_s=timeout_s, verify=verify,
                            clear_on_failure=clear_on_failure, check_home=check_home,
                            progress=_bar(con, "upload"), target_system=target_system,
                            target_component=target_component)
    con.info(_summary(report, verify))
    return 0


def cmd_upload(args: argparse.Namespace, con: Console) -> int:
    from .formats import read_mission
    from .formats.waypoints import read_fence

    mission = read_mission(args.file, autopilot=args.autopilot)
    if args.fence is not None:
        mission = dataclasses.replace(mission, fence=tuple(read_fence(args.fence)))
    if not mission.items:
        raise InputError("no mission items to upload", file=str(args.file))
    return upload_result(mission, args.connect, con, timeout_s=args.timeout,
                         verify=not args.no_verify, clear_on_failure=args.clear_on_failure,
                         check_home=not args.ignore_home, target_system=args.system,
                         target_component=args.component)


def cmd_download(args: argparse.Namespace, con: Console) -> int:
    from .formats import plan, waypoints
    from .link import download_mission

    out: Path = args.out
    suffix = out.suffix.lower()
    if suffix not in (".plan", ".waypoints"):
        raise InputError(f"unknown mission file type {suffix!r} (expected .waypoints or .plan)",
                         file=str(out))
    con.info(f"connecting to {args.connect} ...")
    mission = download_mission(args.connect, timeout_s=args.timeout,
                               target_system=args.system, target_component=args.component,
                               progress=_bar(con, "download"))
    if suffix == ".plan":
        plan.write(out, mission)
    else:
        waypoints.write(out, mission)
        if mission.fence:
            waypoints.write_fence(out.with_name(out.stem + ".fence.waypoints"), mission)
    con.info(f"downloaded {len(mission.items)} mission items, {len(mission.fence)} fence "
             f"items, {len(mission.rally)} rally points to {out}")
    return 0


def cmd_fake_vehicle(args: argparse.Namespace, con: Console) -> int:
    from .vehicle import FlightParams, load_script, run_vehicle

    script = load_script(args.script) if args.script is not None else None
    if not 0 < args.max_bank < 90:
        raise InputError(f"must be in (0, 90), got {args.max_bank:g}", key="--max-bank")
    con.info(f"fake vehicle listening on {args.connect} (Ctrl-C to stop)")
    run_vehicle(args.connect, script=script, fly=args.fly or args.autostart,
                autostart=args.autostart, time_scale=args.time_scale,
                flight_params=FlightParams(speed_mps=args.speed, max_bank_deg=args.max_bank),
                track_out=args.track_out, record=args.record, duration_s=args.duration,
                exit_after_flight=args.exit_after_flight, on_event=con.debug)
    return 0
