"""What every command shares: argument types, ``-q``/``-v`` and :func:`add_command`, the one
way a command is registered (its handler rides on the parsed arguments)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TextIO, TypeAlias

if TYPE_CHECKING:
    from .console import Console

#: A command's handler: the parsed arguments and the console in, an exit code out.
Handler: TypeAlias = Callable[[argparse.Namespace, "Console"], int]
#: What ``ArgumentParser.add_subparsers`` returns (argparse's own type is private).
Subcommands: TypeAlias = Any


def add_command(sub: Subcommands, name: str, handler: Handler, **kwargs: Any
                ) -> argparse.ArgumentParser:
    """A subcommand ``name`` (``help=``, ``description=`` as for ``add_parser``) with ``-q`` and
    ``-v``, dispatched to ``handler``."""
    p: argparse.ArgumentParser = sub.add_parser(name, **kwargs)
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_true", help="print stage timings and details")
    p.set_defaults(handler=handler)
    return p


#: The help of ``--format`` where json is an array of rows (``sweep``, ``tradeoff``).
FORMAT_HELP = "output format on stdout (default table; json: an array of rows)"
#: The help of ``--connect`` for a ground-station command (``upload``, ``download``).
CONNECT_HELP = "pymavlink connection string (udpout:HOST:PORT, udpin:, tcp:, /dev/tty..)"


def add_format(p: argparse.ArgumentParser, help_text: str = FORMAT_HELP) -> None:
    """``--format table|csv|json``: how a command that prints rows prints them."""
    p.add_argument("--format", choices=("table", "csv", "json"), default="table",
                   help=help_text)


def _csv_cell(key: str, value: Any) -> str:
    return "" if value is None else str(value)


def write_rows(out: TextIO, fmt: str, rows: list[dict[str, Any]], columns: Sequence[str], *,
               cell: Callable[[str, Any], str] = _csv_cell) -> bool:
    """Write ``rows`` as ``--format`` json (an array of them) or csv (a header of ``columns``,
    then each row's values through ``cell(column, value)``); False for table, which each
    command lays out itself."""
    if fmt == "json":
        json.dump(rows, out, indent=1, allow_nan=False)
        out.write("\n")
    elif fmt == "csv":
        out.write(",".join(columns) + "\n")
        for r in rows:
            out.write(",".join(cell(k, r[k]) for k in columns) + "\n")
    else:
        return False
    return True


def add_max_memory(p: argparse.ArgumentParser) -> None:
    """``--max-memory SIZE``: the ceiling on the grids' memory (:func:`parse_size`)."""
    p.add_argument("--max-memory", type=parse_size, metavar="SIZE",
                   help="refuse grids needing more than this (default: 60%% of free RAM)")


def add_connect(p: argparse.ArgumentParser, help_text: str = CONNECT_HELP) -> None:
    """``--connect URL`` (required): the pymavlink connection string of the link."""
    p.add_argument("--connect", required=True, metavar="URL", help=help_text)


def parse_size(text: str) -> int:
    """argparse type: a byte count such as ``4G``, ``512M`` or ``1.5GiB``."""
    units = {"k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}
    t = text.strip().lower().removesuffix("b").removesuffix("i")
    mult = 1
    if t and t[-1] in units:
        mult = units[t[-1]]
        t = t[:-1]
    try:
        value = float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (e.g. 4G, 512M)") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return int(value * mult)


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def parse_ws(text: str) -> list[float]:
    """argparse type: a comma-separated list of w values in [0, 1]."""
    out: list[float] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "..." in part or part == "...":
            raise argparse.ArgumentTypeError("list every w, e.g. 0,0.1,0.2 (or use the default)")
        try:
            w = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {part!r}") from None
        if not 0.0 <= w <= 1.0:
            raise argparse.ArgumentTypeError(f"w must be in [0, 1], got {w:g}")
        out.append(w)
    if not out:
        raise argparse.ArgumentTypeError("empty w list")
    return out
