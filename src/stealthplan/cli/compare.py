"""``compare``: the trajectory methods side by side on one scenario (the paper's section 5.2
against the default fairing), as a table, CSV or JSON, and a Figure-10-style plot."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from .args import Subcommands, add_command, parse_size
from .console import Console

COLUMNS = ("method", "flyable", "exposure", "exposure_rcs", "length_m", "path_cost",
           "control_points", "waypoints", "time_s", "problem")


def register(sub: Subcommands) -> None:
    """Add ``compare`` to the main parser's subcommands."""
    c = add_command(sub, "compare", cmd_compare,
                    help="both trajectory methods (fair, paper) on one scenario",
                    description="Plan the scenario's grid path once and run both trajectory "
                    "methods on it: \"fair\" (the default: optimised and repaired) and "
                    "\"paper\" (section 5.2 as written). Prints flyable, exposure (eq. 9), "
                    "length, path cost (length + lambda * exposure), control points, "
                    "waypoints (when flyable) and time per method.")
    c.add_argument("scenario", type=Path, help="scenario TOML file")
    c.add_argument("--format", choices=("table", "csv", "json"), default="table",
                   help="output format on stdout (default table)")
    c.add_argument("--plot", type=Path, metavar="PNG",
                   help="also write a map with both curves (the paper's Figure 10)")
    c.add_argument("--max-memory", type=parse_size, metavar="SIZE",
                   help="refuse grids needing more than this (default: 60%% of free RAM)")


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def cmd_compare(args: argparse.Namespace, con: Console) -> int:
    from ..comparison import compare_methods
    from ..scenario import load_scenario

    scenario = load_scenario(args.scenario)
    res = compare_methods(scenario, max_memory_bytes=args.max_memory, on_stage=con.stage)
    if args.plot is not None:
        from ..plot import plot_plan

        con.stage("writing plot")
        step = max(res.world.terrain.cell_size_m / 4.0, 1.0)
        curves = [(r.trajectory.sample(step), f"{r.method}: {r.control_points} control points"
                   + ("" if r.flyable else " (NOT flyable)"))
                  for r in res.rows if r.trajectory is not None]
        target = args.plot.absolute()
        tmp = target.with_name(f".{target.stem}.{os.getpid()}.tmp.png")
        try:  # written whole or not at all
            plot_plan(tmp, world=res.world, grid_xy_m=res.grid_path.xy_m, curves=curves,
                      title=f"{scenario.name}: trajectory methods on one grid path")
            os.replace(tmp, target)
        except OSError as exc:
            raise InputError(f"cannot write the plot: {exc.strerror or exc}",
                             file=str(args.plot)) from None
        finally:
            tmp.unlink(missing_ok=True)
    con.close()
    rows = [r.as_dict() for r in res.rows]
    out = sys.stdout
    if args.format == "json":
        json.dump(rows, out, indent=1, allow_nan=False)
        out.write("\n")
    elif args.format == "csv":
        out.write(",".join(COLUMNS) + "\n")
        for r in rows:
            cells = ["" if r[k] is None else str(r[k]) for k in COLUMNS]
            cells[-1] = '"' + cells[-1].replace('"', '""') + '"' if cells[-1] else ""
            out.write(",".join(cells) + "\n")
    else:
        shown = COLUMNS[:-1]
        width = {k: max(len(k), *(len(_fmt(r[k])) for r in rows)) for k in shown}
        out.write("  ".join(k.rjust(width[k]) for k in shown) + "\n")
        for r in rows:
            out.write("  ".join(_fmt(r[k]).rjust(width[k]) for k in shown) + "\n")
        for r in rows:
            if r["problem"]:
                out.write(f"{r['method']}: {r['problem']}\n")
    return 0
