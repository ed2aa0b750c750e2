"""Small things a newcomer stalls on (issue 29 items 8, 9, 11): --timeout covers the wait for
the heartbeat, a refused tcp: connection is one line (no pymavlink chatter), and the fake
vehicle says what it flew when it stops. Over real loopback sockets."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

from conftest import free_port


def _a_mission(tmp_path: Path) -> Path:
    p = tmp_path / "m.waypoints"
    p.write_text("QGC WPL 110\n"
                 "0\t1\t0\t16\t0\t0\t0\t0\t36.50000000\t-84.40000000\t300.000000\t1\n"
                 "1\t0\t3\t16\t0\t0\t0\t0\t36.51000000\t-84.39000000\t100.000000\t1\n"
                 "2\t0\t3\t16\t0\t0\t0\t0\t36.52000000\t-84.38000000\t100.000000\t1\n")
    return p


def test_upload_timeout_bounds_the_heartbeat_wait(tmp_path: Path, run_cli) -> None:
    # nobody listens on the port: the heartbeat never comes; --timeout 1 is the whole budget
    port = free_port()
    code, out, err = run_cli("upload", _a_mission(tmp_path), "--connect",
                             f"udpout:127.0.0.1:{port}", "--timeout", "1")
    assert code == 4, err
    assert "within 1 s" in err and "within 10 s" not in err, err


def test_refused_tcp_is_one_line_without_pymavlink_noise(tmp_path: Path, run_cli) -> None:
    port = free_port(socket.SOCK_STREAM)  # nothing listens there: connection refused
    code, out, err = run_cli("upload", _a_mission(tmp_path), "--connect",
                             f"tcp:127.0.0.1:{port}")
    assert code == 4, err
    assert "sleeping" not in out + err  # pymavlink print()s to sys.stdout, captured here
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("stealthplan: error")]
    assert len(lines) == 1 and "Connection refused" in lines[0] and "tried 3 times" in lines[0]


def test_fake_vehicle_says_what_it_flew(tmp_path: Path, run_cli) -> None:
    port = free_port()
    track = tmp_path / "track"
    result: dict[str, object] = {}

    def vehicle() -> None:
        result["run"] = run_cli("fake-vehicle", "--connect", f"udpin:127.0.0.1:{port}",
                                "--autostart", "--time-scale", "50", "--track-out", track,
                                "--exit-after-flight", "--duration", "120")

    t = threading.Thread(target=vehicle)
    t.start()
    time.sleep(0.5)
    from stealthplan.formats import read_mission
    from stealthplan.link import connect, upload_mission

    link = connect(f"udpout:127.0.0.1:{port}", timeout_s=20)
    try:
        upload_mission(link, read_mission(_a_mission(tmp_path)))
    finally:
        link.close()
    t.join(timeout=150)
    assert not t.is_alive()
    code, _, err = result["run"]  # type: ignore[misc]
    assert code == 0, err
    assert "fake vehicle stopped: flew" in err and "(done)" in err, err
    assert f"track written to {track}.csv and {track}.geojson" in err
    assert track.with_suffix(".csv").is_file() and track.with_suffix(".geojson").is_file()


def test_fake_vehicle_says_when_nothing_flew(run_cli) -> None:
    code, _, err = run_cli("fake-vehicle", "--connect", f"udpin:127.0.0.1:{free_port()}",
                           "--fly", "--duration", "0.5")
    assert code == 0, err
    assert "nothing flown (no mission was uploaded); no track written" in err, err
