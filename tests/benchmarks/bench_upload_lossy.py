"""Uploads on a lossy link (issue 16 section 3): time, success and exactness over seeds.

Run: PYTHONPATH=src python3 tests/benchmarks/bench_upload_lossy.py [--seeds 10] [--only mavsdk|fake]

- ``mavsdk``: 73 mission items (``sample_mission("ardupilot", waypoints=69)``, no fence) to
  MAVSDK's MissionRawServer through the LossyRelay with sitl_fixtures/lossy_20.toml (20 %
  drop and 5 % duplicates each way, a little delay and reordering), seeds 1..N. Timed:
  ``upload_mission`` over an open link, upload plus verifying read-back. Afterwards the
  vehicle is read back over a lossless link: ``ok`` means success and exactly the file on
  board, ``WRONG`` a success with anything else (must never happen), ``fail`` a LinkError.
- ``fake``: 700 items to the ArduPilot-like fake vehicle (re-request after 1 s, give up
  after 8 s) with the same faults inside the vehicle, upload plus read-back.

Goals: 73 items median <= 12 s, max <= 25 s, 10/10 ok, 0 WRONG; 700 items <= 60 s.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))  # the harness

from harness.mavsdk_vehicle import MavsdkVehicle, free_udp_port, sample_mission  # noqa: E402
from harness.record_fixtures import fixture_mission  # noqa: E402
from stealthplan import link  # noqa: E402
from stealthplan.errors import LinkError  # noqa: E402
from stealthplan.vehicle import FakeVehicle, LossyRelay, load_script  # noqa: E402

LOSSY = ROOT / "sitl_fixtures" / "lossy_20.toml"


def settle(conn: link.Link, quiet_s: float = 1.2, limit_s: float = 20.0) -> None:
    """Read until the vehicle has sent no mission message for ``quiet_s``."""
    end = time.monotonic() + limit_s
    quiet_until = time.monotonic() + quiet_s
    while time.monotonic() < min(quiet_until, end):
        msg = conn.recv(0.05)
        if msg is not None and msg.get_type().startswith("MISSION_"):
            quiet_until = time.monotonic() + quiet_s


def run_mavsdk(seed: int, n_waypoints: int = 69) -> dict[str, object]:
    mission = replace(sample_mission("ardupilot", waypoints=n_waypoints), fence=())
    script = replace(load_script(LOSSY), seed=seed)
    vport, rport = free_udp_port(), free_udp_port()
    with MavsdkVehicle(vport) as v, link.connect(v.url, timeout_s=5.0) as direct:
        with LossyRelay(rport, ("127.0.0.1", vport), script) as relay, \
                link.connect(f"udpout:127.0.0.1:{rport}", timeout_s=20.0) as lossy:
            t0 = time.perf_counter()
            err = ""
            try:
                r = link.upload_mission(lossy, mission, verify=True)
                resends = sum(x.resends for x in r.results)
            except LinkError as exc:
                err, resends = str(exc), -1
            dt = time.perf_counter() - t0
            dropped = relay.up.dropped + relay.down.dropped
        settle(direct)
        got = link.download(direct)
        exact = link.compare_items(list(mission.items), got) is None
    status = ("ok" if exact else "WRONG") if not err else "fail"
    return {"status": status, "s": dt, "resends": resends, "dropped": dropped, "error": err,
            "items": len(mission.items)}


def run_fake(seed: int, n: int = 700) -> dict[str, object]:
    script = replace(load_script(LOSSY), seed=seed)
    items = fixture_mission(n)
    port = free_udp_port()
    with FakeVehicle(f"udpin:127.0.0.1:{port}", script=script) as vehicle, \
            link.connect(f"udpout:127.0.0.1:{port}", timeout_s=20.0) as conn:
        t0 = time.perf_counter()
        err = ""
        try:
            r = link.upload(conn, items, verify=True)
            resends = r.resends
        except LinkError as exc:
            err, resends = str(exc), -1
        dt = time.perf_counter() - t0
        exact = link.compare_items(items, vehicle.mission()) is None
    status = ("ok" if exact else "WRONG") if not err else "fail"
    return {"status": status, "s": dt, "resends": resends, "error": err, "items": n}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--fake-seeds", type=int, default=1)
    ap.add_argument("--only", choices=["mavsdk", "fake"])
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    if args.only != "fake":
        times, counts = [], {"ok": 0, "fail": 0, "WRONG": 0}
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = run_mavsdk(seed)
            counts[str(r["status"])] += 1
            times.append(float(r["s"]))  # type: ignore[arg-type]
            print(f"mavsdk {r['items']} items seed {seed:>2}: {r['status']:>5} "
                  f"{float(r['s']):6.2f} s  resends {r['resends']:>3}  "  # type: ignore[arg-type]
                  f"dropped {r['dropped']}", flush=True)
            if r["error"]:
                print(f"    error: {r['error']}")
        print(f"mavsdk: median {statistics.median(times):.2f} s, max {max(times):.2f} s, "
              f"ok {counts['ok']}/{args.seeds}, fail {counts['fail']}, WRONG {counts['WRONG']}")
    if args.only != "mavsdk":
        for seed in range(1, args.fake_seeds + 1):
            r = run_fake(seed)
            print(f"fake {r['items']} items seed {seed}: {r['status']} {float(r['s']):.2f} s "  # type: ignore[arg-type]
                  f"resends {r['resends']}", flush=True)
            if r["error"]:
                print(f"    error: {r['error']}")


if __name__ == "__main__":
    main()
