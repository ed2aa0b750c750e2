"""The first run after an install compiles the numba kernels and says so, once; a warm run
does not (issue 16). A fresh NUMBA_CACHE_DIR is the cold cache: numba writes every kernel
there, as it writes ``__pycache__`` next to the installed modules after ``pip install .``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from conftest import BASE_SCENARIO, RADARS
from stealthplan.cli.compiling import MESSAGE, announce_compiles

DEMO = Path(__file__).resolve().parents[1] / "missions" / "demo.toml"


def _plan(sc: Path, out: Path, cache: Path, *extra: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "STEALTHPLAN_TEST_EVENTS"}
    env["NUMBA_CACHE_DIR"] = str(cache)
    p = subprocess.run([sys.executable, "-m", "stealthplan.cli", "plan", str(sc), "--out",
                        str(out), "--no-plot", *extra], env=env, capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    return p.stderr


@pytest.mark.slow
def test_compile_notice_on_a_cold_cache_only(tmp_path: Path) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text(BASE_SCENARIO + RADARS)
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    cold = _plan(sc, tmp_path / "cold", cache)
    assert cold.count(MESSAGE) == 1, cold
    assert any(cache.rglob("*.nbi")), "numba wrote no cache index: the run was not cold"
    warm = _plan(sc, tmp_path / "warm", cache)
    assert MESSAGE not in warm, warm
    assert warm.strip().splitlines()[-1] == f"wrote {tmp_path / 'warm'}/"
    # the same figures either way: cold and warm give one report (minus the timings)
    import json

    reports = [json.loads((tmp_path / d / "report.json").read_text()) for d in ("cold", "warm")]
    for r in reports:
        r.pop("timings_s")
    assert reports[0] == reports[1]


def test_notice_fires_once_and_only_for_our_kernels() -> None:
    said: list[str] = []

    def probe(a):  # type: ignore[no-untyped-def]
        return a.sum()

    def foreign(a):  # type: ignore[no-untyped-def]
        return a.max()

    probe.__module__ = "stealthplan.probe"
    foreign.__module__ = "elsewhere"
    ours, theirs = njit(probe), njit(foreign)
    with announce_compiles(said.append):
        theirs(np.zeros(3))
        assert said == []  # someone else's kernel compiling is not ours to announce
        ours(np.zeros(3))
        ours(np.zeros(3, dtype=np.int64))  # a second compile: still one notice
    assert said == [MESSAGE]
    ours(np.zeros(3, dtype=np.float32))  # outside the block: the listener is gone
    assert said == [MESSAGE]


def _compiled_by_demo(env: dict[str, str]) -> set[tuple[str, str, str]]:
    # every stealthplan kernel signature a demo plan has in memory afterwards (compiled or
    # loaded from the cache), from a fresh interpreter
    code = (
        "import gc\n"
        "from numba.core.registry import CPUDispatcher\n"
        "from stealthplan.scenario import load_scenario\n"
        "from stealthplan.pipeline import plan_mission\n"
        f"plan_mission(load_scenario({str(DEMO)!r}))\n"
        "for o in gc.get_objects():\n"
        "    if isinstance(o, CPUDispatcher) and o.py_func.__module__.startswith('stealthplan'):\n"
        "        for s in o.signatures:\n"
        "            print(o.py_func.__module__, o.py_func.__name__, tuple(map(str, s)), sep='|')\n"
    )
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, p.stderr
    return {tuple(line.split("|")) for line in p.stdout.splitlines()}  # type: ignore[misc]


def test_the_manifest_is_what_the_demo_compiles() -> None:
    from stealthplan.cli.compile_ahead import MANIFEST

    env = {**os.environ, "STEALTHPLAN_COMPILE_AHEAD": "0"}
    # Warm the cache first: a kernel the plan compiles itself (a cold cache, e.g. this test
    # drawn first on a fresh clone, or before another worker's plan has cached it) also gives
    # its callees a signature (bspline._spline_eval -> _bisect_right, _basis_point), one
    # loaded from the cache does not. The manifest lists the kernels a plan calls.
    _compiled_by_demo(env)
    got = _compiled_by_demo(env)
    want = {(m, n, str(tuple(map(str, args)))) for m, n, args in MANIFEST}
    assert {(m, n, s) for m, n, s in got} == want
    assert len(MANIFEST) == len(want)  # no entry twice


def test_compile_ahead_starts_on_our_first_compile_and_stops() -> None:
    from stealthplan.cli.compile_ahead import compile_ahead

    def probe(a):  # type: ignore[no-untyped-def]
        return a.sum() + 1

    def foreign(a):  # type: ignore[no-untyped-def]
        return a.max() + 1

    probe.__module__ = "stealthplan.probe_ahead"
    foreign.__module__ = "elsewhere"
    ours, theirs = njit(probe), njit(foreign)
    with compile_ahead(early=False) as helper:  # the trigger alone (not the cache's probe)
        theirs(np.zeros(3))
        assert helper.process is None  # someone else's kernel: not a cold stealthplan cache
        ours(np.zeros(3))
        p = helper.process
        assert p is not None and p.poll() is None  # compiling the manifest beside us
        assert p.args[1:] == ["-m", "stealthplan.cli.compile_ahead"]
    # stopped with the block: exit 0 from its SIGTERM handler, or killed by the signal while
    # still importing (before the handler, when nothing is being written)
    p.wait(timeout=30)
    assert p.returncode in (0, -signal.SIGTERM)
    with compile_ahead(early=False) as again:  # a warm block: nothing compiles, no helper
        ours(np.zeros(3))
    assert again.process is None


def test_compile_ahead_can_be_turned_off(monkeypatch: pytest.MonkeyPatch) -> None:
    from stealthplan.cli.compile_ahead import compile_ahead

    def probe(a):  # type: ignore[no-untyped-def]
        return a.sum() + 2

    probe.__module__ = "stealthplan.probe_off"
    monkeypatch.setenv("STEALTHPLAN_COMPILE_AHEAD", "0")
    with compile_ahead() as helper:  # neither the probe nor the trigger starts one
        njit(probe)(np.zeros(3))
    assert helper.process is None


@pytest.mark.slow
def test_the_helper_leaves_nothing_for_the_demo_to_compile(tmp_path: Path) -> None:
    # python -m stealthplan.cli.compile_ahead on a cold cache, then the demo on that cache: no
    # kernel of ours compiles (the notice is tied to numba's compile events), and the plan is right
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "STEALTHPLAN_TEST_EVENTS"}
    env["NUMBA_CACHE_DIR"] = str(cache)
    assert _cold(env)
    subprocess.run([sys.executable, "-m", "stealthplan.cli.compile_ahead"], env=env, check=True,
                   timeout=900)
    assert any(cache.rglob("*.nbi"))
    assert not _cold(env)  # the probe finds the helper's first kernel: no helper at once
    env["STEALTHPLAN_COMPILE_AHEAD"] = "0"
    p = subprocess.run([sys.executable, "-m", "stealthplan.cli", "plan", str(DEMO), "--out",
                        str(tmp_path / "out"), "--no-plot"], env=env, capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert MESSAGE not in p.stderr
    assert (tmp_path / "out" / "mission.plan").is_file()


def test_no_helper_for_a_large_grid() -> None:
    # a grid of PARALLEL_CELLS or more runs the parallel kernels, which the manifest (the
    # small-grid signatures) does not hold: compiling it ahead would only take the second core
    from stealthplan.cli.compile_ahead import compile_ahead
    from stealthplan.trajectory.objective import PARALLEL_CELLS

    def probe(a):  # type: ignore[no-untyped-def]
        return a.sum() + 3

    probe.__module__ = "stealthplan.probe_large"
    with compile_ahead(early=False) as helper:
        helper.expect_grid(PARALLEL_CELLS)
        njit(probe)(np.zeros(3))
    assert helper.process is None and not helper.tried


def _cold(env: dict[str, str]) -> bool:
    code = "from stealthplan.cli.compile_ahead import cache_is_cold; print(cache_is_cold())"
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    return {"True": True, "False": False}[p.stdout.strip()]


def test_on_a_cold_cache_the_helper_starts_at_once(tmp_path: Path) -> None:
    # a fresh cache: the probe finds it cold and the helper starts as the block opens,
    # before any kernel compiles; a large grid, known later, stops it
    env = {k: v for k, v in os.environ.items() if k != "STEALTHPLAN_TEST_EVENTS"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    code = """
from numba.core import event
from stealthplan.cli.compile_ahead import compile_ahead
from stealthplan.trajectory.objective import PARALLEL_CELLS
compiles = []
class L(event.Listener):
    def on_start(self, ev): compiles.append(ev)
    def on_end(self, ev): pass
event.register("numba:compile", L())
with compile_ahead() as h:
    p = h.process
    assert p is not None and p.poll() is None and not compiles, (p, compiles)
    h.expect_grid(PARALLEL_CELLS - 1)  # small: it goes on
    assert p.poll() is None
    h.expect_grid(PARALLEL_CELLS)
    p.wait(timeout=30)
print("stopped", p.returncode)
"""
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() in (["stopped", "0"], ["stopped", str(-signal.SIGTERM)])
