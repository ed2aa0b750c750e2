"""Command line: a thin layer turning library calls into files, messages and exit codes.

Exit codes (SPEC section 4): 0 ok, 2 bad input, 3 no feasible path, 4 vehicle/link failure,
1 a bug, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

from . import __version__
from .errors import InputError, StealthplanError

PROG = "stealthplan"


class Console:
    """Messages and progress on stderr; ``--quiet`` silences all but errors."""

    def __init__(self, *, quiet: bool = False, verbose: bool = False,
                 stream: TextIO | None = None) -> None:
        self.quiet = quiet
        self.verbose = verbose
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._stage: str | None = None
        self._t0 = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._shown = False

    def info(self, msg: str) -> None:
        if not self.quiet:
            self._clear()
            print(msg, file=self.stream, flush=True)

    def debug(self, msg: str) -> None:
        if self.verbose and not self.quiet:
            self._clear()
            print(msg, file=self.stream, flush=True)

    def error(self, msg: str) -> None:
        self._clear()
        print(f"{PROG}: error: {msg}", file=self.stream, flush=True)

    def _clear(self) -> None:
        if self._shown and self.tty:
            self.stream.write("\r\033[K")
            self._shown = False

    # ---- stage progress: a live line once a stage has run for ~2 s
    def stage(self, name: str) -> None:
        self._end_stage()
        with self._lock:
            self._stage = name
            self._t0 = time.perf_counter()
        self.debug(f"{name} ...")
        if not self.quiet and self._thread is None:
            self._thread = threading.Thread(target=self._ticker, daemon=True)
            self._thread.start()

    def _end_stage(self) -> None:
        with self._lock:
            if self._stage is not None:
                dt = time.perf_counter() - self._t0
                name = self._stage
                self._stage = None
                if self._shown:
                    self._clear()
                    print(f"{name}: done in {dt:.1f} s", file=self.stream, flush=True)
                    self._shown = False
                elif self.verbose and not self.quiet:
                    print(f"{name}: {dt:.2f} s", file=self.stream, flush=True)

    def _ticker(self) -> None:
        spin = "|/-\\"
        k = 0
        while not self._stop.wait(0.25):
            with self._lock:
                if self._stage is None:
                    continue
                dt = time.perf_counter() - self._t0
                if dt < 2.0:
                    continue
                if self.tty:
                    self.stream.write(f"\r\033[K{spin[k % 4]} {self._stage} ... {dt:.0f} s")
                    self.stream.flush()
                    self._shown = True
                elif not self._shown and not self.verbose:
                    print(f"{self._stage} ...", file=self.stream, flush=True)
                    self._shown = True
                k += 1

    def bar(self, done: int, total: int, label: str) -> None:
        """A count progress bar (items sent / total)."""
        if self.quiet or not self.tty or total <= 0:
            return
        width = 30
        fill = int(width * done / total)
        self.stream.write(f"\r\033[K{label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
        self.stream.flush()
        self._shown = True
        if done >= total:
            self._clear()

    def close(self) -> None:
        self._end_stage()
        self._stop.set()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep_stale(parent: Path, name: str) -> None:
    """Remove temporary directories that a killed run (SIGKILL, power loss) left beside
    ``name``; their names carry the writer's pid, so a live concurrent run's are kept."""
    for d in parent.glob(f".{name}.tmp-*-*"):
        pid_text = d.name[len(f".{name}.tmp-"):].split("-", 1)[0]
        if d.is_dir() and pid_text.isdigit() and not _pid_alive(int(pid_text)):
            shutil.rmtree(d, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(out: Path) -> Iterator[Path]:
    """Yield a temporary directory beside ``out``; on success it replaces ``out``, otherwise
    (an error or Ctrl-C) it is removed and ``out`` is left exactly as it was."""
    out = out.absolute()
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        _sweep_stale(parent, out.name)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror}",
                         file=str(out)) from None
    try:
        yield tmp
        if out.exists() and not out.is_dir():
            raise InputError("exists and is not a directory", file=str(out))
        backup = None
        if out.exists():
            backup = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            backup.rmdir()
            os.replace(out, backup)
        os.replace(tmp, out)
        if backup is not None:
            shutil.rmtree(backup, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _parse_size(text: str) -> int:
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


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _parse_ws(text: str) -> list[float]:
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


def _common(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_true", help="print stage timings and details")


def build_parser() -> argparse.ArgumentParser:
    """The ``stealthplan`` argument parser."""
    p = argparse.ArgumentParser(prog=PROG, description="Stealthy, flyable MAVLink missions over "
                                "terrain with known radar sites.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    pl = sub.add_parser("plan", help="plan a mission and write its files",
                        description="Plan a scenario and write mission.waypoints, mission.plan, "
                        "path.geojson, report.json and plot.png to --out, atomically.")
    pl.add_argument("scenario", type=Path, help="scenario TOML file")
    pl.add_argument("--out", type=Path, required=True, help="output directory")
    pl.add_argument("--save-fields", action="store_true", help="also write fields.npz")
    pl.add_argument("--kml", action="store_true", help="also write mission.kml (Google Earth)")
    pl.add_argument("--no-plot", action="store_true", help="skip plot.png")
    pl.add_argument("--upload", metavar="URL",
                    help="then upload the mission to this vehicle and verify it (exit 4 if not)")
    pl.add_argument("--timeout", type=positive_float, metavar="S",
                    help="with --upload: overall timeout")
    pl.add_argument("--max-memory", type=_parse_size, metavar="SIZE",
                    help="refuse grids needing more than this (default: 60%% of free RAM)")
    _common(pl)

    sw = sub.add_parser("sweep", help="the paper's Table 1 over w for a scenario")
    sw.add_argument("scenario", type=Path)
    sw.add_argument("--w", type=_parse_ws, default=[i / 10 for i in range(11)],
                    help="comma-separated w values (default 0,0.1,...,1)")
    sw.add_argument("--beta", type=float, metavar="B",
                    help="override search.node_risk_weight (0: w = 0.5 explores as plain A*)")
    sw.add_argument("--format", choices=("table", "csv", "json"), default="table")
    sw.add_argument("--max-memory", type=_parse_size, metavar="SIZE")
    _common(sw)

    _add_link_commands(sub)
    return p


def _add_link_commands(sub: Any) -> None:
    from . import cli_link, cli_replan

    cli_link.add_commands(sub, _common)
    cli_replan.add_commands(sub, _common)


# ------------------------------------------------------------------------------ commands

def cmd_plan(args: argparse.Namespace, con: Console) -> int:
    from .outputs import write_plan_outputs
    from .pipeline import plan_mission
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    result = plan_mission(scenario, max_memory_bytes=args.max_memory, on_stage=con.stage)
    con.stage("writing files")
    with atomic_dir(args.out) as tmp:
        write_plan_outputs(result, tmp, save_fields=args.save_fields, plot=not args.no_plot,
                           kml=args.kml)
    con.close()
    r = result.report
    s = r["search"]
    t = r.get("trajectory", {})
    m = r.get("mission", {})
    con.info(f"{scenario.name}: {s['explored_nodes']} nodes explored, path "
             f"{s['path_length_m'] / 1000:.2f} km (cost {s['path_cost']:.1f})"
             + (f", trajectory {t['length_m'] / 1000:.2f} km, exposure {t['exposure']:.3g}"
                if t else "")
             + (f", {m['items']} mission items" if m else ""))
    crossed = [what for key, what in (("rtl_leg_intrudes_high_risk", "radar coverage"),
                                      ("rtl_leg_over_unflyable_terrain", "terrain above the "
                                       "threshold")) if m.get(key)]
    if crossed:
        con.info(f"warning: end = \"rtl\" flies straight home from the goal, across "
                 f"{' and '.join(crossed)} (report.json mission.rtl_leg_*); consider end = "
                 "\"loiter\" and plan the way back as its own mission")
    con.info(f"wrote {args.out}/")
    if args.upload:
        from .cli_link import upload_result

        return upload_result(result.mission, args.upload, con, timeout_s=args.timeout)
    return 0


def cmd_sweep(args: argparse.Namespace, con: Console) -> int:
    from .pipeline import sweep
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.beta is not None and not (args.beta >= 0 and args.beta < float("inf")):
        raise InputError(f"must be a finite number >= 0, got {args.beta}", key="--beta")
    rows = sweep(scenario, args.w, beta=args.beta, max_memory_bytes=args.max_memory,
                 on_stage=con.stage)
    con.close()
    out = sys.stdout
    if args.format == "json":
        json.dump([r.__dict__ for r in rows], out, indent=1)
        out.write("\n")
    elif args.format == "csv":
        out.write("w,explored_nodes,path_cost,exposure,length_m\n")
        for r in rows:
            w = "" if r.w is None else f"{r.w:g}"
            out.write(f"{w},{r.explored_nodes},{r.path_cost:.6g},{r.exposure:.6g},"
                      f"{r.length_m:.6g}\n")
    else:
        out.write(f"{'w':>14}  {'explored nodes':>14}  {'path cost':>10}  {'exposure':>10}  "
                  f"{'length (m)':>10}\n")
        for r in rows:
            w = "w is not used" if r.w is None else f"{r.w:g}"
            out.write(f"{w:>14}  {r.explored_nodes:>14}  {r.path_cost:>10.1f}  "
                      f"{r.exposure:>10.3g}  {r.length_m:>10.1f}\n")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace, Console], int]] = {
    "plan": cmd_plan,
    "sweep": cmd_sweep,
}


#: Frames of these packages are numba compiling or loading a kernel, called back from its
#: C dispatcher, which does not survive an exception there (a SystemError, or a segfault).
_UNINTERRUPTIBLE = (f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    """Ctrl-C and SIGTERM unwind as KeyboardInterrupt, except inside numba's compiler or
    cache loader: there the signal is sent again 50 ms later, until it lands outside."""
    f = frame
    while f is not None:
        if any(part in f.f_code.co_filename for part in _UNINTERRUPTIBLE):
            retry = threading.Timer(0.05, os.kill, (os.getpid(), signum))
            retry.daemon = True
            retry.start()
            return
        f = f.f_back
    raise KeyboardInterrupt


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``stealthplan`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (a killed job) unwinds like Ctrl-C, so atomic outputs are cleaned up
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _raise_interrupt)
    con = Console(quiet=args.quiet, verbose=args.verbose)
    handler = COMMANDS.get(args.command) or getattr(args, "handler", None)
    assert handler is not None
    try:
        return handler(args, con)
    except StealthplanError as exc:
        con.close()
        con.error(str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        con.close()
        con.error("interrupted; nothing was written")
        return 130
    except SystemError as exc:
        # Ctrl-C inside numba's C dispatcher surfaces as "returned a result with an
        # exception set", caused by the KeyboardInterrupt (kept should _raise_interrupt's
        # frame test ever miss one)
        if not _caused_by_interrupt(exc):
            raise
        con.close()
        con.error("interrupted; nothing was written")
        return 130
    finally:
        con.close()
        for sig, handler_before in previous.items():
            signal.signal(sig, handler_before)


if __name__ == "__main__":
    sys.exit(main())
