"""Shared test helpers: scenario files written to tmp dirs and the CLI run in-process."""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# A ground station listens 1.2 s after the first autopilot heartbeat for others on the link
# (link/target.py). Tests whose link carries one vehicle listen 0.3 s (a few hundred connects
# otherwise cost minutes); tests/test_link_shared.py, where links are shared, restores the
# default, so what users get is what those tests check.
os.environ.setdefault("STEALTHPLAN_SURVEY_S", "0.3")

BASE_SCENARIO = """\
name = "t"
[terrain]
synthetic = "hills"
seed = 3
size = [60, 60]
cell_size_m = 50.0
origin = { lat = 36.5, lon = -84.4 }
[flight]
threshold_altitude_m = 560.0
clearance_m = 20.0
speed_mps = 20.0
max_bank_deg = 35.0
[start]
x_m = 300.0
y_m = 300.0
[goal]
x_m = 2700.0
y_m = 2700.0
"""

#: Two radars on BASE_SCENARIO's grid, one either side of its start-goal diagonal.
RADARS = """
[[radar]]
name = "west"
x_m = 900.0
y_m = 2100.0
height_agl_m = 15.0
detection_range_m = 500.0

[[radar]]
name = "south"
x_m = 2000.0
y_m = 1000.0
height_agl_m = 15.0
detection_range_m = 450.0
"""


@pytest.fixture(autouse=True)
def _signing_state(tmp_path_factory: pytest.TempPathFactory,
                   monkeypatch: pytest.MonkeyPatch) -> Path:
    """Signing timestamps go to a fresh directory, never ~/.local/state; a developer's
    $STEALTHPLAN_SIGNING_KEY_FILE does not sign the tests' links."""
    d = tmp_path_factory.mktemp("signing-state")
    monkeypatch.setenv("STEALTHPLAN_SIGNING_STATE_DIR", str(d))
    monkeypatch.delenv("STEALTHPLAN_SIGNING_KEY_FILE", raising=False)
    return d


@pytest.fixture
def base_scenario() -> str:
    """A small valid synthetic scenario (TOML text) to derive cases from."""
    return BASE_SCENARIO


@pytest.fixture
def write_scenario(tmp_path: Path) -> Callable[[str], Path]:
    """Write TOML text to tmp_path/scenario.toml and return its path."""

    def _write(text: str, name: str = "scenario.toml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    return _write


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple[int, str, str]]:
    """Run ``stealthplan ARGS`` in-process; returns (exit code, stdout, stderr)."""
    from stealthplan.cli import main

    def _run(*args: str) -> tuple[int, str, str]:
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return code, out, err

    return _run


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port free right now (UDP by default; socket.SOCK_STREAM for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked slow first (in pytest-randomly's order within each group). Under
    pytest-xdist's worksteal, which gives each of N workers a contiguous 1/N of the list, the
    slow ones are dealt round first, so that each worker starts on its share of the long
    end-to-end flights and they overlap instead of queueing on one worker."""
    slow = [it for it in items if it.get_closest_marker("slow") is not None]
    quick = [it for it in items if it.get_closest_marker("slow") is None]
    n = config.getoption("numprocesses", default=None)
    n = n if isinstance(n, int) and n > 1 else 1
    order: list[pytest.Item] = []
    for k in range(n):
        order += slow[k::n] + quick[k * len(quick) // n:(k + 1) * len(quick) // n]
    items[:] = order
