"""The first run after an install compiles the numba kernels and says so, once; a warm run
does not (issue 16). A fresh NUMBA_CACHE_DIR is the cold cache: numba writes every kernel
there, as it writes ``__pycache__`` next to the installed modules after ``pip install .``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from conftest import BASE_SCENARIO, RADARS
from stealthplan.cli.compiling import MESSAGE, announce_compiles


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
