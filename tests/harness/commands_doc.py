"""Regenerate the per-command reference of docs/commands.md from the CLI's own parser.

``PYTHONPATH=src:tests python3 -m harness.commands_doc`` rewrites, in each ``## COMMAND``
section, the description, the usage block and the argument table (the part argparse knows),
and keeps the hand-written text after the table; a command with no section yet gets one at
the end. tests/test_readme.py checks that every flag is listed."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from stealthplan.cli.main import build_parser

PAGE = Path(__file__).resolve().parents[2] / "docs" / "commands.md"


def _row(action: argparse.Action) -> str:
    if action.option_strings:
        opt = next((o for o in action.option_strings if o.startswith("--")),
                   action.option_strings[0])
        if action.nargs == 0:
            name = opt
        elif action.choices is not None:
            name = f"{opt} {{{'|'.join(map(str, action.choices))}}}"
        else:
            name = f"{opt} {action.metavar or action.dest.upper()}"
    else:
        name = (action.metavar or action.dest).upper()
    if action.required and action.option_strings:
        default = "required"
    elif isinstance(action.default, list | tuple) and action.default:
        default = "`" + ",".join(f"{v:g}" if isinstance(v, float) else str(v)
                                 for v in action.default) + "`"
    elif (action.default is not None and action.default is not False
          and action.default != [] and action.default is not argparse.SUPPRESS
          and action.nargs != 0):
        default = f"`{action.default}`"
    else:
        default = ""
    text = (action.help or "").replace("%%", "%").replace("|", "\\|")
    if action.choices is not None and action.option_strings:
        text += " (" + ", ".join(f"`{c}`" for c in action.choices) + ")"
    name = name.replace("|", "\\|")
    return f"| `{name}` | {default} | {text} |"


def generated(name: str, sp: argparse.ArgumentParser) -> str:
    usage = " ".join(sp.format_usage().replace("usage: ", "").split())
    rows = [_row(a) for a in sp._actions
            if not isinstance(a, argparse._HelpAction)
            and not set(a.option_strings) & {"-q", "--quiet", "-v", "--verbose"}]
    desc = " ".join((sp.description or "").split())
    return (f"## {name}\n\n{desc}\n\n```\n{usage}\n```\n\n| argument | default | meaning |\n"
            "|---|---|---|\n" + "\n".join(rows) + "\n")


def regenerate(page: str) -> str:
    sub = next(a for a in build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    for name, sp in sub.choices.items():
        new = generated(name, sp)
        m = re.search(rf"\n## {re.escape(name)}\n.*?\n\|---\|---\|---\|\n(?:\|[^\n]*\n)*",
                      page, re.S)
        if m is None:
            page = page.rstrip("\n") + "\n\n" + new
        else:
            page = page[:m.start()] + "\n" + new + page[m.end():]
    return page


if __name__ == "__main__":
    PAGE.write_text(regenerate(PAGE.read_text()))
    sys.exit(0)
