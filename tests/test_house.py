"""The house rules that CI enforces (issue 23): ruff and mypy clean, a lean core install, and
the extras' options refused in one line when their extra is missing."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "demo.toml"


def _run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def test_ruff_is_clean() -> None:
    p = _run("-m", "ruff", "check", "--no-cache", "src", "tests")
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.slow
def test_mypy_is_clean() -> None:
    p = _run("-m", "mypy")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Success" in p.stdout


def test_core_install_pulls_neither_dask_nor_jsbsim() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(project["dependencies"]).lower()
    assert "dask" not in core and "distributed" not in core and "jsbsim" not in core
    extras = project["optional-dependencies"]
    assert any(r.startswith("dask[distributed]") for r in extras["cluster"])
    assert any(r.startswith("jsbsim") for r in extras["jsbsim"])
    # the README's test command installs [test]: it must bring both extras
    assert "stealthplan[cluster,jsbsim]" in extras["test"]


def _without(modules: tuple[str, ...], argv: list[str]) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a fresh interpreter where ``modules`` cannot be imported (as on a core
    install: ``sys.modules[name] = None`` makes every import of it raise ImportError)."""
    code = ("import sys\n"
            f"for m in {modules!r}: sys.modules[m] = None\n"
            "from stealthplan.cli.main import main\n"
            f"sys.exit(main({argv!r}))\n")
    return _run("-c", code, timeout=300)


def test_scheduler_without_the_cluster_extra_is_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "out"
    p = _without(("distributed", "dask"),
                 ["plan", str(DEMO), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"])
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "--scheduler" in lines[0] and "pip install 'stealthplan[cluster]'" in lines[0]
    assert "Traceback" not in p.stderr
    assert not out.exists()


@pytest.mark.parametrize("command", ["fly", "fake-vehicle"])
def test_jsbsim_without_its_extra_is_exit_2(tmp_path: Path, command: str) -> None:
    if command == "fly":
        argv = ["fly", str(tmp_path / "m.waypoints"), "--scenario", str(DEMO), "--fdm", "jsbsim"]
        (tmp_path / "m.waypoints").write_text("QGC WPL 110\n")
    else:
        argv = ["fake-vehicle", "--connect", "udpin:127.0.0.1:9", "--fdm", "jsbsim"]
    p = _without(("jsbsim",), argv)
    assert p.returncode == 2, p.stderr
    assert "pip install 'stealthplan[jsbsim]'" in p.stderr
    assert "Traceback" not in p.stderr
