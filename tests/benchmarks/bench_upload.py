"""Upload (and read-back) time for 100 and 700 items at 0 % and 20 % loss each way.

Run: PYTHONPATH=src python3 tests/benchmarks/bench_upload.py [--seeds 2]
Devguide timeouts (1.5 s count, 0.25 s items, 5 retries) on the ground station; the fake
vehicle re-requests after 1 s and gives up after 8 s, as ArduPilot does. Times are printed
with their ratio to the 100-item lossless upload measured in the same process.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the harness

from harness.record_fixtures import fixture_mission
from stealthplan import link
from stealthplan.errors import LinkError
from stealthplan.vehicle import FakeVehicle, parse_script


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(n: int, loss: float, seed: int) -> dict[str, object]:
    table = {"seed": seed, "link": {"drop": loss, "duplicate": 0.05 if loss else 0.0}}
    port = free_port()
    items = fixture_mission(n)
    with FakeVehicle(f"udpin:127.0.0.1:{port}", script=parse_script(table),
                     ) as vehicle, link.connect(f"udpout:127.0.0.1:{port}", timeout_s=10) as c:
        t0 = time.perf_counter()
        try:
            r = link.upload(c, items, verify=False)
            t_up = time.perf_counter() - t0
            got = link.download(c)
            t_down = time.perf_counter() - t0 - t_up
            ok = link.compare_items(items, got) is None and \
                link.compare_items(items, vehicle.mission()) is None
            return {"ok": ok, "upload_s": t_up, "readback_s": t_down, "resends": r.resends}
        except LinkError as exc:
            return {"ok": False, "upload_s": time.perf_counter() - t0, "readback_s": 0.0,
                    "resends": -1, "error": str(exc)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=1)
    args = ap.parse_args()
    ref = run(100, 0.0, 1)["upload_s"]
    assert isinstance(ref, float)
    print(f"{'items':>5} {'loss':>5} {'seed':>4} {'ok':>3} {'upload_s':>9} {'ratio':>6} "
          f"{'readback_s':>10} {'resends':>7}")
    for n in (100, 700):
        for loss in (0.0, 0.2):
            for seed in range(1, args.seeds + 1):
                r = run(n, loss, seed)
                up = float(r["upload_s"])  # type: ignore[arg-type]
                print(f"{n:>5} {loss:>5.0%} {seed:>4} {'yes' if r['ok'] else 'NO':>3} "
                      f"{up:>9.2f} {up / ref:>6.1f} {float(r['readback_s']):>10.2f} "  # type: ignore[arg-type]
                      f"{r['resends']:>7}", flush=True)
                if "error" in r:
                    print(f"      error: {r['error']}")


if __name__ == "__main__":
    main()
