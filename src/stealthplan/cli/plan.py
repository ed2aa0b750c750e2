"""``plan`` and ``sweep``: plan a scenario and write its files; the paper's Table 1 over w."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError, NoPathError
from . import events
from .args import Subcommands, add_command, add_format, add_max_memory, parse_ws, positive_float
from .compiling import announce_compiles
from .console import Console

if TYPE_CHECKING:
    from ..pipeline import World


def register(sub: Subcommands) -> None:
    """Add ``plan`` and ``sweep`` to the main parser's subcommands."""
    pl = add_command(sub, "plan", cmd_plan, help="plan a mission and write its files",
                     description="Plan a scenario and write mission.waypoints, mission.plan, "
                     "path.geojson, report.json and plot.png to --out, atomically.")
    pl.add_argument("scenario", type=Path, help="scenario TOML file")
    pl.add_argument("--out", type=Path, required=True, help="output directory")
    pl.add_argument("--save-fields", action="store_true",
                    help="also write fields.npz and fields.tif (GeoTIFF)")
    pl.add_argument("--kml", action="store_true", help="also write mission.kml (Google Earth)")
    pl.add_argument("--no-plot", action="store_true", help="skip plot.png")
    pl.add_argument("--explain", type=Path, metavar="PNG",
                    help="also draw the passable regions, start, goal and what separates them "
                    "to PNG, written also when no path is found (not part of --out)")
    pl.add_argument("--upload", metavar="URL",
                    help="then upload the mission to this vehicle and verify it (exit 4 if not)")
    pl.add_argument("--timeout", type=positive_float, metavar="S",
                    help="with --upload: overall timeout of the upload, the wait for the "
                    "vehicle's heartbeat included")
    pl.add_argument("--signing-key", type=Path, metavar="FILE",
                    help="with --upload: MAVLink 2 signing key file (see upload --help)")
    from .link import add_target_ids

    add_target_ids(pl, prefix="with --upload: ")
    pl.add_argument("--rolling", action="store_true",
                    help="with --upload: a rolling upload for a mission longer than the "
                    "vehicle stores, each window's hold checked against this scenario")
    pl.add_argument("--max-items", type=int, metavar="N",
                    help="with --upload --rolling: the vehicle's capacity")
    add_max_memory(pl)
    _scheduler_args(pl)

    sw = add_command(sub, "sweep", cmd_sweep, help="the paper's Table 1 over w for a scenario",
                     description="Search the scenario's grid once per w (eq. 10) and once with "
                     "plain A* (the row 'w is not used'), and print explored nodes, path cost, "
                     "exposure (eq. 9), length and P_detect of each grid path: the paper's "
                     "Table 1 for this scenario. Writes no files.")
    sw.add_argument("scenario", type=Path, help="scenario TOML file")
    sw.add_argument("--w", type=parse_ws, default=[i / 10 for i in range(11)],
                    help="comma-separated w values (default 0,0.1,...,1)")
    sw.add_argument("--beta", type=float, metavar="B",
                    help="override search.node_risk_weight (0: w = 0.5 explores as plain A*)")
    add_format(sw)
    add_max_memory(sw)
    _scheduler_args(sw)


def _scheduler_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the independent pieces (radar viewsheds, corridor tiles, "
                   "uncertainty draws, sweep rows) on this Dask scheduler, e.g. "
                   "tcp://10.0.0.5:8786 (default: on this machine)")
    p.add_argument("--scheduler-timeout", type=positive_float, metavar="S", default=10.0,
                   help="with --scheduler: seconds to wait for it (default 10; exit 4)")


@contextmanager
def _runner(args: argparse.Namespace) -> Iterator[Any]:
    """The Dask runner for --scheduler (closed after the command), else None (local)."""
    if not args.scheduler:
        yield None
        return
    from ..distributed import DaskRunner
    from .extras import require_extra

    require_extra("cluster", "--scheduler")
    runner = DaskRunner(args.scheduler, timeout_s=args.scheduler_timeout)
    try:
        yield runner
    finally:
        runner.close()


def cmd_plan(args: argparse.Namespace, con: Console) -> int:
    from ..outputs import atomic_dir, write_plan_outputs
    from ..pipeline import plan_mission
    from ..scenario import load_scenario

    if (args.rolling or args.max_items is not None) and not args.upload:
        from ..errors import InputError

        raise InputError("needs --upload URL", key="--rolling" if args.rolling
                         else "--max-items")
    key = None
    if args.upload:  # a bad key file fails before any planning or writing
        from .signing import signing_key

        key = signing_key(args)
    scenario = load_scenario(args.scenario)
    from ..progress import reporting
    from .compile_ahead import compile_ahead

    try:
        with _runner(args) as runner, announce_compiles(con.info), compile_ahead() as ahead, \
                reporting(con.progress):
            result = plan_mission(scenario, max_memory_bytes=args.max_memory,
                                  on_stage=con.stage, runner=runner, on_grid=ahead.expect_grid)
    except NoPathError:
        if args.explain is not None:  # the picture of why, before the one-line error
            from ..pipeline import prepare

            _explain(args.explain, prepare(scenario, max_memory_bytes=args.max_memory), con)
        raise
    if args.explain is not None:
        _explain(args.explain, result.world, con)
    con.stage("writing files")
    notes: list[str] = []
    with atomic_dir(args.out, on_commit=con.committed) as tmp:
        write_plan_outputs(result, tmp, save_fields=args.save_fields, plot=not args.no_plot,
                           kml=args.kml, on_file=lambda p: events.emit(f"file {p.name}"),
                           on_note=notes.append)
    con.close()
    for note in notes:
        con.info(note)
    r = result.report.as_dict()
    s = r["search"]
    t = r.get("trajectory", {})
    m = r.get("mission", {})
    con.info(f"{scenario.name}: {s['explored_nodes']} nodes explored, path "
             f"{s['path_length_m'] / 1000:.2f} km (cost {s['path_cost'] / 1000:.2f} km)"
             + (f", trajectory {t['length_m'] / 1000:.2f} km, exposure "
                f"{t['exposure_m']:.3g} m" if t else "")
             + (f", {m['items']} mission items" if m else "")
             + _p_detect_text(r.get("detection")))
    crossed = [what for key, what in (("rtl_leg_intrudes_high_risk", "radar coverage"),
                                      ("rtl_leg_over_unflyable_terrain", "terrain above the "
                                       "threshold")) if m.get(key)]
    if crossed:
        con.info(f"warning: end = \"rtl\" flies straight home from the goal, across "
                 f"{' and '.join(crossed)} (report.json mission.rtl_leg_*); consider end = "
                 "\"loiter\" and plan the way back as its own mission")
    for note in _zone_notes(r.get("threats"), fence=scenario.mission.fence):
        con.info(f"warning: {note}")
    con.info(f"wrote {args.out}/")
    if args.upload and args.rolling:
        from .link import hold_chooser_for, rolling_result

        return rolling_result(result.mission, args.upload, con, max_items=args.max_items,
                              replace_other=False, hold_for=hold_chooser_for(result.world),
                              key=key)
    if args.upload:
        from .link import upload_result

        return upload_result(result.mission, args.upload, con, timeout_s=args.timeout, key=key,
                             target_system=args.system, target_component=args.component)
    return 0


def _explain(png: Path, world: World, con: Console) -> None:
    from ..explain import plot_explain

    plot_explain(png, world)
    con.close()
    con.info(f"wrote {png}")


def _zone_notes(threats: dict[str, Any] | None, *, fence: bool) -> list[str]:
    """What the threat files held that was left out, and zones left off the fence (issue 26)."""
    if not threats:
        return []
    out = list(threats.get("ignored", []))
    rtl = threats.get("rtl_leg_zones") or []
    if rtl:
        out.append("end = \"rtl\" flies straight home from the goal, into no-fly zone(s) "
                   f"{', '.join(map(repr, rtl))} (report.json threats.rtl_leg_zones); use "
                   "end = \"loiter\" or \"land\"")
    for z in threats.get("zones", []) if fence else []:
        f = z.get("fence")
        if f and f.get("note") and (f.get("kind") is None or f.get("simplified_outward")):
            what = "not fenced" if f.get("kind") is None else "fence"
            out.append(f"no-fly zone {z['name']!r} {what}: {f['note']}")
    return out


def _p_detect_text(det: dict[str, Any] | None) -> str:
    if not det:
        return ""
    text = f", P_detect {det['p_detect']:.3g}"
    if det.get("p_detect_max") is not None:  # the budget route (docs/detection.md)
        text += f" (budget {det['p_detect_max']:g}, mu {det['mu']:.3g})"
    unc = det.get("uncertain")
    if unc:
        text += (f" (over {unc['samples']} draws of the uncertain radars: mean "
                 f"{unc['p_detect_mean']:.3g}, 95th percentile {unc['p_detect_p95']:.3g})")
    return text


def cmd_sweep(args: argparse.Namespace, con: Console) -> int:
    from ..scenario import load_scenario
    from ..studies import sweep

    scenario = load_scenario(args.scenario)
    if args.beta is not None and not (args.beta >= 0 and args.beta < float("inf")):
        raise InputError(f"must be a finite number >= 0, got {args.beta}", key="--beta")
    from ..progress import reporting
    from .compile_ahead import compile_ahead

    with _runner(args) as runner, announce_compiles(con.info), compile_ahead() as ahead, \
            reporting(con.progress):
        rows = sweep(scenario, args.w, beta=args.beta, max_memory_bytes=args.max_memory,
                     on_stage=con.stage, runner=runner, on_grid=ahead.expect_grid)
    con.close()
    out = sys.stdout
    if args.format == "json":
        json.dump([r.__dict__ for r in rows], out, indent=1)
        out.write("\n")
    elif args.format == "csv":
        out.write("w,explored_nodes,path_cost,exposure,length_m,p_detect\n")
        for r in rows:
            w = "" if r.w is None else f"{r.w:g}"
            out.write(f"{w},{r.explored_nodes},{r.path_cost:.6g},{r.exposure:.6g},"
                      f"{r.length_m:.6g},{r.p_detect:.6g}\n")
    else:
        out.write(f"{'w':>14}  {'explored nodes':>14}  {'path cost (m)':>13}  "
                  f"{'exposure (m)':>12}  {'length (m)':>10}  {'P_detect':>9}\n")
        for r in rows:
            w = "w is not used" if r.w is None else f"{r.w:g}"
            out.write(f"{w:>14}  {r.explored_nodes:>14}  {r.path_cost:>13.1f}  "
                      f"{r.exposure:>12.3g}  {r.length_m:>10.1f}  {r.p_detect:>9.3g}\n")
    return 0
