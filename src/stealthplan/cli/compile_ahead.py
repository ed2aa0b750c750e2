"""Compile ahead (a CLI concern): the numba kernels a plan compiles, and a second process that
compiles them ahead.

The first run after an install compiles every kernel it calls (numba, ``cache=True``), one
after another in one process: most of that run's time, while the machine's other cores idle.
:data:`MANIFEST` lists the kernels and signatures a plan of a small grid (below
``objective.PARALLEL_CELLS``, the demo's) compiles, in the order the plan needs them.
:func:`compile_ahead` starts ``python -m stealthplan.cli.compile_ahead`` beside the plan as
soon as it finds the cache cold (:func:`cache_is_cold`, before the plan has loaded its
terrain), or else when the first of our kernels starts compiling (a warm run never starts one).
The helper compiles the search's kernels while the plan compiles the risk's, then the list from
the end (the export's, then the trajectory's), into the same cache. Where the plan reaches a
kernel the helper has cached, numba loads it instead of compiling (it reads the cache's index
at each new signature); where both reach one, it is compiled twice, which costs only time.
numba writes cache files atomically, so neither process sees a half-written one.

The helper stops when the plan is done (:func:`compile_ahead` terminates it), when the grid
turns out large (:meth:`Helper.expect_grid`, which the CLI passes to the core as its
``on_grid`` callback: the core only reports the grid's size), or when the list is.
``STEALTHPLAN_COMPILE_AHEAD=0`` turns it off. A test checks the list against what a demo plan
really compiles, so it cannot go stale unnoticed.
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from numba import types as nt

_F8_1 = nt.float64[::1]
_F8_2 = nt.float64[:, ::1]
_F8_3 = nt.float64[:, :, ::1]
_F4_1 = nt.float32[::1]
_F4_2 = nt.float32[:, ::1]
_I8_1 = nt.int64[::1]
_I8_2 = nt.int64[:, ::1]
_I4_1 = nt.int32[::1]
_U1_1 = nt.uint8[::1]
_U1_2 = nt.uint8[:, ::1]
_B_1 = nt.boolean[::1]
_B_2 = nt.boolean[:, ::1]
_F8, _I8, _B = nt.float64, nt.int64, nt.boolean

#: the modules whose kernels are ours
PACKAGE = "stealthplan."

#: (module, kernel, argument types) in the order a small-grid plan compiles them
MANIFEST: tuple[tuple[str, str, tuple[Any, ...]], ...] = (
    # risk (eqs. 5-9)
    ("stealthplan.terrain.grid", "_bilinear_all", (_F8_2, _F8_1, _F8_1, _F8_1)),
    ("stealthplan.terrain.grid", "_bilinear_all", (_F4_2, _F8_1, _F8_1, _F8_1)),
    ("stealthplan.viewshed", "_sweep",
     (_F4_2, _F4_2, _F8, _F8, _F8, _F8, _F8_2, _F8, _B, _F8, _B_2, _F8, _F8, _I8_1)),
    ("stealthplan.radar", "accumulate_rho",
     (_F4_2, _B_2, _U1_1, _B_2, _F8_2, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _B, _I8_1, _I8,
      _I8)),
    # search (eq. 10)
    ("stealthplan.search.astar", "_first_bad_rho", (_U1_1, _F4_1)),
    ("stealthplan.search.astar", "_astar_kernel",
     (_U1_1, _F4_1, _F8_1, _F4_1, _I8, _I8, _F8, _I8, _I8, _F8, _F8, _F8, _F8, _I8, _F8_2, _U1_2,
      _F8_2, _F8, _F8_2, _F8_1, _F8, _F8_2, nt.none, nt.none)),
    # trajectory (eqs. 11-12)
    ("stealthplan.trajectory.flyability", "_box_kernel",
     (_B_2, _F8, _F8_1, _F8_1, _F8_1, _B_1, _I8_1, _I8_1)),
    ("stealthplan.trajectory.raster", "_blocks_all", (_B_2, _I8, _I8, _B_2)),
    ("stealthplan.trajectory.shortcut", "_shortcut_serial",
     (_F8_2, _B_2, _B_2, _I8, _F4_2, _F8, _F8)),
    ("stealthplan.trajectory.raster", "segment_clear",
     (_B_2, _F8, _F8, _F8, _F8, _F8, nt.Omitted(0.0))),
    ("stealthplan.trajectory.raster", "segment_cost", (_F4_2, _F8, _F8, _F8, _F8, _F8, _F8)),
    ("stealthplan.trajectory.bspline", "_spline_eval",
     (_F8_2, _F8_1, _B_1, _F8_1, _I8, _F8_2, _F8_2)),
    ("stealthplan.trajectory.clearance", "_signed", (_B_2, _F8_2, _F8_2, _F8)),
    ("stealthplan.trajectory.bspline", "_basis_all", (_F8_1, _I8_1, _F8_1, _I8, _F8_3)),
    ("stealthplan.trajectory.objective", "_fair_forward",
     (_I4_1, _I4_1, _F8_1, _F8_1, _F8_1, _F8_2, _F8_2, _F8_2, _F8_2, _F8_1)),
    ("stealthplan.trajectory.objective", "_fair_terms",
     (_F8_2, _F8_2, _F8_2, _F8_1, _F8_1, _F8_1, _F8_1, _F4_1, _I8_1, _F8_1, _F8_1, _I8_2,
      _F8_2, _I8_1, _F8_1, _F8_2, _F8_2, _F8_2, _F8_2)),
    ("stealthplan.trajectory.objective", "_fair_backward",
     (_I8_1, _I8_1, _F8_2, _F8_2, _F8_2, _F8_2, _F8_2)),
    ("stealthplan.radar", "_rho_points",
     (_F8_1, _F8_1, _F8_1, _I8_1, _I8_1, _F8_2, _U1_1, _I8_1, _I8_2, _B, _F8_2)),
    # export (SPEC section 6)
    ("stealthplan.mission.sampling", "_min_hop_dp",
     (_F8_2, _F8, _F8, _I8_1, _B_2, _F8, _F8, _B_2, _I8)),
)


def dispatcher(module: str, name: str) -> Any:
    """The numba dispatcher ``module.name``."""
    return getattr(importlib.import_module(module), name)


def helper_order() -> list[tuple[str, str, tuple[Any, ...]]]:
    """The helper's order: the search's kernels first (the plan meanwhile compiles the
    risk's, which take about as long, and then finds the search's cached), then the rest
    from the end (the export's, then the trajectory's from its last), where the two meet."""
    first = [k for k in MANIFEST if k[0] == "stealthplan.search.astar"]
    return first + [k for k in reversed(MANIFEST) if k not in first]


def compile_all(*, ahead: bool = False) -> int:
    """Compile (or load from the cache) every kernel of :data:`MANIFEST`, in the helper's
    order (:func:`helper_order`) with ``ahead``; returns how many."""
    n = 0
    for module, name, args in (helper_order() if ahead else MANIFEST):
        dispatcher(module, name).compile(args)
        n += 1
    return n


def _enabled() -> bool:
    if os.environ.get("STEALTHPLAN_COMPILE_AHEAD", "1").strip() in ("0", "no", "false"):
        return False
    from numba.core import config

    return not getattr(config, "DISABLE_JIT", False)


class Helper:
    """The helper process of one :func:`compile_ahead` block (``process`` None until our
    first kernel starts compiling, and where it could not start)."""

    def __init__(self) -> None:
        self.process: subprocess.Popen[bytes] | None = None
        self.tried = False
        self.grid_cells: int | None = None  # the plan's grid, once its terrain is loaded

    def expect_grid(self, cells: int) -> None:
        """The plan's grid has ``cells`` cells (the core's ``on_grid`` callback): from
        ``objective.PARALLEL_CELLS`` on, a plan runs the parallel kernels, which the manifest
        does not hold, so no helper is started for it, and one started early (a cold cache,
        before the grid was known) is stopped."""
        self.grid_cells = int(cells)
        if not self.small_grid():
            self.stop()

    def small_grid(self) -> bool:
        from ..trajectory.objective import PARALLEL_CELLS

        return self.grid_cells is None or self.grid_cells < PARALLEL_CELLS

    def start(self) -> None:
        self.tried = True
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "stealthplan.cli.compile_ahead"], stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except OSError:
            self.process = None  # no second process: the run compiles alone

    def stop(self) -> None:
        p = self.process
        if p is not None and p.poll() is None:
            p.terminate()  # it stops between two writes (see main)
            try:
                p.wait(timeout=0.2)
            except subprocess.TimeoutExpired:
                pass  # in LLVM still: it exits when that returns


def cache_is_cold() -> bool:
    """Is the manifest's last kernel (the helper's first) missing from numba's cache, as
    numba looks it up (its index, this machine's CPU, the code's hash)? One cache read of one
    kernel; False where it cannot tell (the first compile event then decides)."""
    module, name, args = MANIFEST[-1]
    try:
        disp = dispatcher(module, name)
        return disp._cache.load_overload(args, disp.targetctx) is None
    except Exception:  # numba's internals moved: fall back, never fail a plan
        return False


@contextmanager
def on_our_compiles(act: Callable[[], bool]) -> Iterator[None]:
    """Within the block, call ``act()`` as each stealthplan kernel starts compiling (numba's
    compile events, so never on a warm cache) until it returns True."""
    from numba.core import event

    done = False

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            nonlocal done
            if done:
                return
            disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
            if module.startswith(PACKAGE):
                done = act()

        def on_end(self, ev: Any) -> None:
            pass

    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)


@contextmanager
def compile_ahead(*, early: bool = True) -> Iterator[Helper]:
    """Within the block, run the helper process (``python -m stealthplan.cli.compile_ahead``) beside
    the plan: at once where ``early`` and :func:`cache_is_cold` (so it compiles while the
    plan still imports and loads its terrain), else when the first stealthplan kernel starts
    compiling; never for a large grid (:meth:`Helper.expect_grid`). It is stopped at the end of the
    block."""
    helper = Helper()

    def start() -> bool:
        if helper.tried:
            return True
        if not _enabled() or not helper.small_grid():
            return False
        helper.start()
        return True

    try:
        if early and _enabled() and cache_is_cold():
            helper.start()
        with on_our_compiles(start):
            yield helper
    finally:
        helper.stop()


def main() -> int:
    """``python -m stealthplan.cli.compile_ahead``: compile the manifest in the helper's order (the
    helper of :func:`compile_ahead`); SIGTERM ends it cleanly (numba removes a half-written
    file)."""

    def _stop(_sig: int, _frame: Any) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _stop)
    try:
        compile_all(ahead=True)
    except SystemExit:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
