"""``compare``: the trajectory methods side by side on one scenario (every reading of the
paper's section 5.2 against the default fairing), as a table, CSV or JSON, and a
Figure-10-style plot."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from .args import Subcommands, add_command, add_format, add_max_memory, write_rows
from .console import Console

COLUMNS = ("method", "paper_fit", "paper_parametrization", "paper_vertices",
           "paper_smoothing_knots", "flyable", "failures", "exposure", "exposure_rcs",
           "length_m", "path_cost", "control_points", "waypoints", "required_turn_radius_m",
           "track_margin_m", "time_s", "problem")
#: The table's columns: the reading as one label, the figures, no problem text (below it).
TABLE = ("reading", "flyable", "failures", "exposure", "exposure_rcs", "length_m",
         "path_cost", "control_points", "waypoints", "required_turn_radius_m", "track_margin_m",
         "time_s")


def register(sub: Subcommands) -> None:
    """Add ``compare`` to the main parser's subcommands."""
    c = add_command(sub, "compare", cmd_compare,
                    help="the trajectory methods (fair, every paper reading) on one scenario",
                    description="Plan the scenario's grid path once and run the trajectory "
                    "methods on it: \"fair\" (the default: optimised and repaired) and "
                    "\"paper\" (section 5.2) under each of its readings (paper_fit, "
                    "paper_parametrization, paper_vertices), one row each. Prints flyable, "
                    "the failure kinds, exposure (eq. 9), length, path cost (length + lambda "
                    "* exposure), control points, waypoints (when flyable), the tightest "
                    "turn radius and time per row.")
    c.add_argument("scenario", type=Path, help="scenario TOML file")
    add_format(c, "output format on stdout (default table)")
    c.add_argument("--plot", type=Path, metavar="PNG",
                   help="also write a map with every row's curve (the paper's Figure 10)")
    add_max_memory(c)
    c.add_argument("--smoothing-knots", choices=("scenario", "off", "on", "both"),
                   default="scenario",
                   help="the paper readings with the smoothing knots off, on, or both (default: "
                   "the scenario's trajectory.paper_smoothing_knots)")


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, list):
        return ",".join(v) if v else "-"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _csv_cell(key: str, value: Any) -> str:
    """A CSV cell: lists joined by ``;``, the problem text quoted (it holds commas)."""
    if value is None:
        return ""
    text = ";".join(value) if isinstance(value, list) else str(value)
    return '"' + text.replace('"', '""') + '"' if key == "problem" and text else text


def cmd_compare(args: argparse.Namespace, con: Console) -> int:
    from ..scenario import load_scenario
    from ..studies import compare_methods
    from ..trajectory.paper import all_readings

    scenario = load_scenario(args.scenario)
    smoothing = {"scenario": [scenario.trajectory.paper.smoothing_knots], "off": [False],
                 "on": [True], "both": [False, True]}[args.smoothing_knots]
    readings = [r for sm in smoothing for r in all_readings(smoothing_knots=sm)]
    res = compare_methods(scenario, readings=readings, max_memory_bytes=args.max_memory,
                          on_stage=con.stage)
    if args.plot is not None:
        from ..plot import plot_plan

        con.stage("writing plot")
        step = max(res.world.terrain.cell_size_m / 4.0, 1.0)
        curves = [(r.trajectory.sample(step), f"{r.label}: {r.control_points} control points"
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
    labels = [r.label for r in res.rows]
    out = sys.stdout
    if not write_rows(out, args.format, rows, COLUMNS, cell=_csv_cell):
        for r, label in zip(rows, labels, strict=True):
            r["reading"] = label
        width = {k: max(len(k), *(len(_fmt(r[k])) for r in rows)) for k in TABLE}
        out.write("  ".join(k.ljust(width[k]) if k == "reading" else k.rjust(width[k])
                            for k in TABLE) + "\n")
        for r in rows:
            out.write("  ".join(_fmt(r[k]).ljust(width[k]) if k == "reading"
                                else _fmt(r[k]).rjust(width[k]) for k in TABLE) + "\n")
        for r in rows:
            if r["problem"]:
                out.write(f"{r['reading']}: {r['problem']}\n")
    return 0
