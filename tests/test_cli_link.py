"""The link commands through the real CLI: `stealthplan fake-vehicle` in a subprocess,
`upload` / `download` in-process, over loopback UDP."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import free_port
from stealthplan.formats import read_mission

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "data" / "golden"




def start_vehicle(port: int, *extra: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "stealthplan.cli", "fake-vehicle", "--connect",
         f"udpin:127.0.0.1:{port}", "--duration", "60", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # its first line says it is up; a ground station's connect then waits for its heartbeat
    assert proc.stderr is not None
    line = proc.stderr.readline()
    assert "fake vehicle listening on" in line, (line, proc.communicate())
    return proc


@pytest.fixture
def vehicle() -> Iterator[int]:
    port = free_port()
    proc = start_vehicle(port)
    yield port
    proc.terminate()
    proc.communicate(timeout=10)


def test_upload_then_download_round_trips(vehicle: int, run_cli, tmp_path: Path) -> None:
    url = f"udpout:127.0.0.1:{vehicle}"
    code, _, err = run_cli("upload", GOLDEN / "ardupilot.plan", "--connect", url)
    assert code == 0, err
    assert "verified by read-back" in err
    out = tmp_path / "onboard.waypoints"
    code, _, err = run_cli("download", "--connect", url, "--out", out)
    assert code == 0, err
    sent = read_mission(GOLDEN / "ardupilot.plan")
    got = read_mission(out)
    assert len(got.items) == len(sent.items)
    for a, b in zip(sent.items, got.items, strict=True):
        assert (a.command, a.lat_e7, a.lon_e7) == (b.command, b.lat_e7, b.lon_e7)
        assert abs(a.alt_m - b.alt_m) < 0.01


def test_nack_is_exit_4_with_the_code_and_item(run_cli) -> None:
    port = free_port()
    proc = start_vehicle(port, "--script", str(ROOT / "sitl_fixtures" / "nack_param1.toml"))
    try:
        code, _, err = run_cli("upload", GOLDEN / "ardupilot.waypoints", "--connect",
                               f"udpout:127.0.0.1:{port}", "--timeout", "20")
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
    assert code == 4
    line = err.strip().splitlines()[-1]
    assert line.startswith("stealthplan: error: ")
    assert "MAV_MISSION_INVALID_PARAM1" in line and "7" in line and "Traceback" not in err


def test_no_vehicle_is_exit_4(run_cli) -> None:
    code, _, err = run_cli("upload", GOLDEN / "ardupilot.waypoints", "--connect",
                           f"udpout:127.0.0.1:{free_port()}", "--timeout", "3")
    assert code == 4, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(
        "stealthplan: error: ")


def test_bad_file_is_exit_2_before_connecting(run_cli, tmp_path: Path) -> None:
    bad = tmp_path / "x.waypoints"
    bad.write_text("QGC WPL 110\n0\t0\t0\t16\n")
    code, _, err = run_cli("upload", bad, "--connect", "udpout:127.0.0.1:9")
    assert code == 2 and str(bad) in err and "connecting" not in err


def test_download_of_an_empty_vehicle(vehicle: int, run_cli, tmp_path: Path) -> None:
    # nothing on board: .waypoints takes the empty list (QGC WPL 110 and nothing else), a
    # .plan cannot (it needs the home item): exit 4 in one line, and no file left behind
    url = f"udpout:127.0.0.1:{vehicle}"
    out = tmp_path / "empty.waypoints"
    code, _, err = run_cli("download", "--connect", url, "--out", out)
    assert code == 0, err
    assert out.read_text().splitlines() == ["QGC WPL 110"]
    plan = tmp_path / "empty.plan"
    code, _, err = run_cli("download", "--connect", url, "--out", plan)
    assert code == 4, err
    assert "Traceback" not in err
    assert "no mission items" in err and str(plan) in err
    assert not plan.exists()
