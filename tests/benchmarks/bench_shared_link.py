"""Issue 30: what a second autopilot's flood costs a transfer.

73 items uploaded (with read-back) to the fake vehicle (system 1) through the hostile relay
(tests/harness/hostile_relay.py) while system 77 floods HEARTBEAT and GLOBAL_POSITION_INT at
each rate; the reference is the same upload through the same relay without a flood, in the
same process. Prints, per rate, the median wall time, the CPU time of the ground station's
thread (time.thread_time: the relay and the vehicle run in other threads) and the ratios;
the last row is the highest rate again with every datagram parsed (no
stealthplan.link.datagrams prefilter).

    PYTHONPATH=src:tests python3 tests/benchmarks/bench_shared_link.py [--rates 0,200,1000,5000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from conftest import free_port
from harness.hostile_relay import Flood, HostileRelay, HostileScript
from stealthplan import link
from stealthplan.link.datagrams import ForeignFilter
from stealthplan.mavlink import mavutil
from stealthplan.mission import Mission
from stealthplan.vehicle import FakeVehicle
from test_link import make_items


def one(rate: float, items: int, seed: int) -> tuple[float, float, int, bool]:
    vport, rport = free_port(), free_port()
    flood = Flood(rate_hz=rate) if rate > 0 else None
    mission = Mission(items=tuple(make_items(items)))
    with FakeVehicle(f"udpin:127.0.0.1:{vport}") as vehicle, \
            HostileRelay(rport, ("127.0.0.1", vport), HostileScript(seed=seed, flood=flood)) \
            as relay:
        t0, c0 = time.monotonic(), time.thread_time()
        link.upload_mission(f"udpout:127.0.0.1:{rport}", mission, target_system=1)
        wall, cpu = time.monotonic() - t0, time.thread_time() - c0
        exact = link.compare_items(list(mission.items), vehicle.mission()) is None
    return wall, cpu, relay.stats.flood, exact


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rates", default="0,200,1000,5000")
    ap.add_argument("--items", type=int, default=73)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    rows = []
    cases = [(rate, True) for rate in rates] + [(max(rates), False)]
    for rate, prefilter in cases:
        # the last row parses every datagram (stealthplan.link.datagrams switched off)
        ForeignFilter.applies = staticmethod(  # type: ignore[method-assign]
            (lambda conn: isinstance(conn, mavutil.mavudp)) if prefilter
            else (lambda conn: False))
        runs = [one(rate, args.items, seed) for seed in range(args.repeat)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        sent = sum(r[2] for r in runs) / sum(r[0] for r in runs)
        rows.append((rate, prefilter, wall, cpu, sent, all(r[3] for r in runs)))
    ref_wall, ref_cpu = rows[0][2], rows[0][3]
    print(f"{args.items} items, upload + read-back, median of {args.repeat}; reference: "
          f"flood {rows[0][0]:g}/s")
    print("flood/s  prefilter  sent/s  wall_s  cpu_s  wall_ratio  cpu_ratio  exact")
    for rate, prefilter, wall, cpu, sent, exact in rows:
        print(f"{rate:7g}  {'on' if prefilter else 'off':>9} {sent:7.0f} {wall:7.2f} "
              f"{cpu:6.2f} {wall / ref_wall:10.2f} {cpu / max(ref_cpu, 1e-6):10.2f}  {exact}")

if __name__ == "__main__":
    main()
