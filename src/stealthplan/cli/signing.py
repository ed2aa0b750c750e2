"""MAVLink 2 signing in the CLI: the ``--signing-key FILE`` option of every command that
talks to a vehicle, and ``setup-signing`` (SPEC section 4; :mod:`stealthplan.signing`).

The key is only ever read from a file (or the file named by $STEALTHPLAN_SIGNING_KEY_FILE),
never taken on the command line, and never printed: output names it by its fingerprint.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from .args import Subcommands, add_command, add_connect, positive_float
from .console import Console

if TYPE_CHECKING:
    from ..mavlink.signing import SigningKey

KEY_HELP = ("MAVLink 2 signing key file (32 raw bytes or 64 hex digits, mode 600): sign "
            "everything sent and accept only correctly signed, fresh messages (default: "
            "$STEALTHPLAN_SIGNING_KEY_FILE if set)")


def add_signing_key(p: argparse.ArgumentParser, help_text: str = KEY_HELP) -> None:
    """The ``--signing-key FILE`` option."""
    p.add_argument("--signing-key", type=Path, metavar="FILE", help=help_text)


def signing_key(args: argparse.Namespace) -> SigningKey | None:
    """The key of ``--signing-key`` or $STEALTHPLAN_SIGNING_KEY_FILE, loaded (exit 2 on a bad
    file, naming it), or None: no signing."""
    from ..mavlink.signing import resolve_key

    return resolve_key(getattr(args, "signing_key", None))


def describe(key: SigningKey | None) -> str:
    """`` (signed, key FINGERPRINT)`` for a connecting line, or nothing."""
    return f" (signed, key {key.fingerprint})" if key is not None else ""


def report_drops(link: Any, con: Console) -> None:
    """The signing counters of ``link`` in verbose output: what was accepted, what dropped
    and why (unsigned, bad signature, replayed, stale)."""
    if getattr(link, "signing", None) is not None:
        con.debug(link.signing.stats.summary())


def register(sub: Subcommands) -> None:
    """Add ``setup-signing`` to the main parser's subcommands."""
    ss = add_command(sub, "setup-signing", cmd_setup_signing,
                     help="put a MAVLink 2 signing key on a vehicle (wired links only)",
                     description="Send SETUP_SIGNING (the key and a first timestamp) to the "
                     "vehicle, as MAVProxy's 'signing setup' does, and check that it then "
                     "signs with the key. The key crosses the link in clear: use a trusted, "
                     "wired link (USB), never the radio.")
    add_connect(ss, "a trusted, wired link to the vehicle (a USB serial device, or tcp: "
                    "to SITL)")
    add_signing_key(ss, "the key file to put on the vehicle (32 raw bytes or 64 hex digits, "
                    "mode 600; default: $STEALTHPLAN_SIGNING_KEY_FILE)")
    ss.add_argument("--current-key", type=Path, metavar="FILE",
                    help="the key the vehicle has now, to sign the SETUP_SIGNING with (a "
                    "vehicle with a key ignores an unsigned one, except over ArduPilot's USB)")
    ss.add_argument("--system", type=int, metavar="N",
                    help="target system id (default: the only autopilot heard; with several "
                    "on the link, exit 4 naming each)")
    ss.add_argument("--component", type=int, metavar="N",
                    help="target component id (default: the only autopilot component of the "
                    "system)")
    ss.add_argument("--timeout", type=positive_float, default=10.0, metavar="S",
                    help="wait this long for the vehicle's heartbeat (default 10 s)")


def cmd_setup_signing(args: argparse.Namespace, con: Console) -> int:
    from ..link.setup_signing import put_key_on_vehicle
    from ..mavlink.signing import load_key

    key = signing_key(args)
    if key is None:
        raise InputError("give the key file to put on the vehicle", key="--signing-key")
    current = load_key(args.current_key) if args.current_key is not None else None
    con.info(f"connecting to {args.connect} ... (SETUP_SIGNING carries the key in clear: "
             "wired links only)")
    r = put_key_on_vehicle(args.connect, key, current_key=current, timeout_s=args.timeout,
                           target_system=args.system, target_component=args.component)
    con.info(f"system {r.target_system} component {r.target_component} now signs with key "
             f"{r.fingerprint} (after {r.attempts} SETUP_SIGNING)")
    return 0
