"""The link commands of the CLI: ``upload``, ``download``, ``fake-vehicle``, ``setup-signing``
and ``plan --upload``.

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
    from .signing import SigningKey

SIGNING_KEY_HELP = ("MAVLink 2 signing key file (32 raw bytes or 64 hex digits, mode 600): "
                    "sign everything sent and accept only correctly signed, fresh messages "
                    "(default: $STEALTHPLAN_SIGNING_KEY_FILE if set)")


def add_signing_key(p: argparse.ArgumentParser, help_text: str = SIGNING_KEY_HELP) -> None:
    """The ``--signing-key FILE`` option (the key itself is never taken on the command line)."""
    p.add_argument("--signing-key", type=Path, metavar="FILE", help=help_text)


def signing_key(args: argparse.Namespace) -> SigningKey | None:
    """The key of ``--signing-key`` or $STEALTHPLAN_SIGNING_KEY_FILE, loaded (exit 2 on a bad
    file), or None."""
    from .signing import resolve_key

    return resolve_key(getattr(args, "signing_key", None))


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
    add_signing_key(up)
    common(up)
    up.set_defaults(handler=cmd_upload)

    down = sub.add_parser("download", help="read the vehicle's mission into a file")
    down.add_argument("--connect", required=True, metavar="URL")
    down.add_argument("--out", type=Path, required=True, metavar="FILE",
                      help=".waypoints or .plan (a fence goes beside a .waypoints file)")
    _target_ids(down)
    add_signing_key(down)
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
    add_signing_key(fv, "enforce MAVLink 2 signing with this key file as ArduPilot does once "
                    "it has a key: unsigned or wrongly signed mission messages and commands, "
                    "and replayed ones, are ignored (default: $STEALTHPLAN_SIGNING_KEY_FILE)")
    common(fv)
    fv.set_defaults(handler=cmd_fake_vehicle)

    ss = sub.add_parser("setup-signing", help="put a MAVLink 2 signing key on a vehicle",
                        description="Send SETUP_SIGNING (the key and a first timestamp) to the "
                        "vehicle, as MAVProxy's 'signing setup' does, and check that it then "
                        "signs with the key. The key crosses the link in clear: use a trusted, "
                        "wired link (USB), never the radio.")
    ss.add_argument("--connect", required=True, metavar="URL")
    add_signing_key(ss, "the key file to put on the vehicle (32 raw bytes or 64 hex digits, "
                    "mode 600; default: $STEALTHPLAN_SIGNING_KEY_FILE)")
    ss.add_argument("--current-key", type=Path, metavar="FILE",
                    help="the key the vehicle has now, to sign the SETUP_SIGNING with (a "
                    "vehicle with a key ignores an unsigned one, except over ArduPilot's USB)")
    _target_ids(ss)
    common(ss)
    ss.set_defaults(handler=cmd_setup_signing)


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
                  target_component: int | None = None,
                  key: SigningKey | None = None) -> int:
    """Upload ``mission`` and report; LinkError propagates (exit 4)."""
    from .link import connect, upload_mission

    con.info(f"connecting to {url} ..." + (f" (signed, key {key.fingerprint})" if key else ""))
    link = connect(url, target_system=target_system, target_component=target_component,
                   signing_key=key)
    try:
        report = upload_mission(link, mission, timeout_s=timeout_s, verify=verify,
                                clear_on_failure=clear_on_failure, check_home=check_home,
                                progress=_bar(con, "upload"))
    finally:
        _signing_summary(link, con)
        link.close()
    for note in report.notes:
        con.info(note)
    con.info(_summary(report, verify))
    return 0


def _signing_summary(link: Any, con: Console) -> None:
    if link.signing is not None:
        con.debug(link.signing.stats.summary())


def cmd_upload(args: argparse.Namespace, con: Console) -> int:
    from .formats import read_mission
    from .formats.waypoints import read_fence

    mission = read_mission(args.file, autopilot=args.autopilot)
    if args.fence is not None:
        mission = dataclasses.replace(mission, fence=tuple(read_fence(args.fence)))
    if not mission.items:
        raise InputError("no mission items to upload", file=str(args.file))
    key = signing_key(args)
    return upload_result(mission, args.connect, con, timeout_s=args.timeout,
                         verify=not args.no_verify, clear_on_failure=args.clear_on_failure,
                         check_home=not args.ignore_home, target_system=args.system,
                         target_component=args.component, key=key)


def cmd_download(args: argparse.Namespace, con: Console) -> int:
    from .formats import plan, waypoints
    from .link import connect, download_mission

    out: Path = args.out
    suffix = out.suffix.lower()
    if suffix not in (".plan", ".waypoints"):
        raise InputError(f"unknown mission file type {suffix!r} (expected .waypoints or .plan)",
                         file=str(out))
    key = signing_key(args)
    con.info(f"connecting to {args.connect} ..."
             + (f" (signed, key {key.fingerprint})" if key else ""))
    link = connect(args.connect, target_system=args.system, target_component=args.component,
                   signing_key=key)
    try:
        mission = download_mission(link, timeout_s=args.timeout, progress=_bar(con, "download"))
    finally:
        _signing_summary(link, con)
        link.close()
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
    from .signing import TimestampStore
    from .vehicle import FlightParams, load_script, run_vehicle

    script = load_script(args.script) if args.script is not None else None
    if not 0 < args.max_bank < 90:
        raise InputError(f"must be in (0, 90), got {args.max_bank:g}", key="--max-bank")
    key = signing_key(args)
    store = TimestampStore.for_key(key, role="vehicle") if key is not None else None
    con.info(f"fake vehicle listening on {args.connect}"
             + (f", enforcing signing with key {key.fingerprint}" if key else "")
             + " (Ctrl-C to stop)")
    v = run_vehicle(args.connect, script=script, fly=args.fly or args.autostart,
                    autostart=args.autostart, time_scale=args.time_scale,
                    flight_params=FlightParams(speed_mps=args.speed, max_bank_deg=args.max_bank),
                    track_out=args.track_out, record=args.record, duration_s=args.duration,
                    exit_after_flight=args.exit_after_flight, on_event=con.debug,
                    signing_key=key, signing_store=store)
    if v.signing is not None:
        con.debug(v.signing.stats.summary())
    return 0


def cmd_setup_signing(args: argparse.Namespace, con: Console) -> int:
    from .signing import load_key, put_key_on_vehicle

    key = signing_key(args)
    if key is None:
        raise InputError("give the key file to put on the vehicle", key="--signing-key")
    current = load_key(args.current_key) if args.current_key is not None else None
    con.info(f"connecting to {args.connect} ... (SETUP_SIGNING carries the key in clear: "
             "wired links only)")
    r = put_key_on_vehicle(args.connect, key, current_key=current,
                           timeout_s=args.timeout or 10.0, target_system=args.system,
                           target_component=args.component)
    con.info(f"system {r.target_system} component {r.target_component} now signs with key "
             f"{r.fingerprint} (after {r.attempts} SETUP_SIGNING)")
    return 0
