"""Benchmark of the first run after an install: ``stealthplan plan missions/demo.toml`` on a
cold numba cache against the warm run right after it, in the same script.

A cold cache is a fresh, empty ``NUMBA_CACHE_DIR`` (numba then writes every kernel there,
exactly as it writes ``__pycache__`` next to the installed modules after ``pip install .``);
``--venv`` measures the real thing once instead: a fresh venv (``--system-site-packages``, so
only stealthplan is new), ``pip install --no-deps`` of this checkout into it, and its
``stealthplan`` script, as the README's first command does. Prints wall and CPU (user + sys
of the child, all threads) of each run, the cold/warm ratio, the stages the CLI reports with
``-v``, and the load average (a shared machine inflates wall times: compare CPU there).

    python3 tests/benchmarks/bench_first_run.py [--warm-repeat 2] [--venv] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "missions" / "demo.toml"


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, stderr) of one command, which must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {p.returncode}:\n{p.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, p.stderr


def stages(err: str) -> str:
    """The ``NAME: T s`` lines of ``-v`` as one line."""
    out = []
    for line in err.splitlines():
        name, _, rest = line.partition(": ")
        if rest.endswith(" s") and rest[:-2].replace(".", "").isdigit():
            out.append(f"{name} {rest[:-2]}")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm-repeat", type=int, default=2, help="warm runs (best is shown)")
    ap.add_argument("--venv", action="store_true",
                    help="a fresh venv and pip install of this checkout, instead of a fresh "
                    "NUMBA_CACHE_DIR")
    ap.add_argument("--keep", type=Path, help="work in DIR and keep it (default: a temp dir)")
    a = ap.parse_args()
    work = a.keep or Path(tempfile.mkdtemp(prefix="bench_first_run."))
    work.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "STEALTHPLAN_TEST_EVENTS"}
    if a.venv:
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                       check=True)
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q",
                        "--no-deps", str(ROOT)], check=True)
        env.pop("PYTHONPATH", None)
        env.pop("NUMBA_CACHE_DIR", None)
        cmd = [str(venv / "bin" / "stealthplan")]
        where = f"fresh venv {venv} (cache in its site-packages __pycache__)"
    else:
        cache = work / "numba_cache"
        cache.mkdir(exist_ok=True)
        env["NUMBA_CACHE_DIR"] = str(cache)
        env["PYTHONPATH"] = str(ROOT / "src")
        cmd = [sys.executable, "-m", "stealthplan.cli"]
        where = f"fresh NUMBA_CACHE_DIR={cache}"
    print(f"{where}; load average before: {os.getloadavg()[0]:.1f}")
    plan = [*cmd, "plan", str(DEMO), "-v", "--out"]
    cold = run([*plan, str(work / "cold")], env)
    compiled = "compiling the numerical kernels" in cold[2]
    print(f"cold: {cold[0]:6.2f} s wall, {cold[1]:6.2f} s CPU  ({stages(cold[2])})"
          f"{'' if compiled else '  [no compile notice!]'}")
    warm = []
    for k in range(a.warm_repeat):
        w = run([*plan, str(work / f"warm{k}")], env)
        warm.append(w)
        print(f"warm: {w[0]:6.2f} s wall, {w[1]:6.2f} s CPU  ({stages(w[2])})"
              f"{'  [compile notice on a warm run!]' if 'compiling the' in w[2] else ''}")
    best = min(warm)
    print(f"cold / warm: {cold[0] / best[0]:.1f}x wall, {cold[1] / best[1]:.1f}x CPU; "
          f"load average after: {os.getloadavg()[0]:.1f}")
    if not a.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
