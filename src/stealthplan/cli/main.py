"""The ``stealthplan`` parser and the one place errors become messages and exit codes.

Exit codes (SPEC section 4): 0 ok, 2 bad input, 3 no feasible path, 4 vehicle/link failure,
1 a bug, 130 interrupted.

A command is a module with ``register(sub)``, which calls :func:`.args.add_command` for each
of its subcommands, and is listed once in :data:`COMMAND_MODULES`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from types import ModuleType

from .. import __version__
from ..errors import StealthplanError
from . import compare, events, fly, link, plan, replan, signing, tradeoff, vehicle
from .console import PROG, Console
from .interrupts import Interrupts, caused_by_interrupt

#: The command modules, in the order ``--help`` lists their commands.
COMMAND_MODULES: tuple[ModuleType, ...] = (plan, compare, link, vehicle, signing, replan,
                                            fly, tradeoff)


def build_parser() -> argparse.ArgumentParser:
    """The ``stealthplan`` argument parser."""
    p = argparse.ArgumentParser(prog=PROG, description="Stealthy, flyable MAVLink missions over "
                                "terrain with known radar sites.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(sub)
    return p


def _interrupted(con: Console) -> int:
    con.close()
    if con.written:
        con.error(f"interrupted; {', '.join(str(p) for p in con.written)} was written in full")
    else:
        con.error("interrupted; nothing was written")
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``stealthplan`` console script and of ``python -m stealthplan.cli``.

    Called without ``argv`` (as the program), it leaves SIGINT and SIGTERM at their default
    action when it returns, so a Ctrl-C during interpreter shutdown ends the process by the
    signal (the shell's 130) rather than with a traceback; called with ``argv`` (in-process),
    it restores the caller's handlers.
    """
    with Interrupts(leave_default=argv is None) as interrupts:
        con = Console()
        try:
            args = build_parser().parse_args(argv)
            con.quiet, con.verbose = args.quiet, args.verbose
            events.emit("ready")
            code: int = args.handler(args, con)
            interrupts.check()
            return code
        except StealthplanError as exc:
            con.close()
            con.error(str(exc))
            return exc.exit_code
        except KeyboardInterrupt:
            return _interrupted(con)
        except SystemError as exc:
            # Ctrl-C inside numba's C dispatcher surfaces as "returned a result with an
            # exception set", caused by the KeyboardInterrupt (kept should the handler's
            # frame test ever miss one)
            if not caused_by_interrupt(exc):
                raise
            return _interrupted(con)
        finally:
            con.close()
