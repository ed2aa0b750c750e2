"""Items sent ahead of a PX4's requests (``link.upload``'s ``ahead``) on a lossy link: time
of one ring upload, against the same upload without it in the same process.

Run: PYTHONPATH=src python3 tests/benchmarks/bench_upload_ahead.py [--items 500]
     [--loss 0.2] [--runs 9]

Each run uploads ``--items`` items (tests/harness/routes.py) to the fake PX4 (``--items``
slots, not flying) through the LossyRelay (``--loss`` drop each way, 5 % duplicates and
reordering, the rolling benchmark's link), ``verify=False`` as the rolling feed does (the
CRC32 in the final MISSION_ACK checks it; the run counts only if it matched or, where that
ACK was lost, the vehicle holds the list). Printed per mode: median and max time, timeouts,
item sends over items; then the ratio of the medians (goal: a 500-item ring within 5 s at
20 % loss, issue 25).
"""

from __future__ import annotations

import argparse
import importlib
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))

from bench_rolling import _vehicle  # noqa: E402

from harness.routes import long_route  # noqa: E402
from stealthplan.link import connect, upload  # noqa: E402
from stealthplan.link.upload import PX4_AHEAD  # noqa: E402
from stealthplan.link.verify import compare_items, mission_crc32  # noqa: E402

_upload_mod = importlib.import_module("stealthplan.link.upload")


def run_mode(ahead: int, items: int, loss: float, runs: int) -> list[tuple[float, int, int]]:
    """(seconds, timeouts, item sends) of ``runs`` uploads, each on a fresh vehicle."""
    counts = {"timeouts": 0, "sends": 0}
    cls = _upload_mod.Upload
    on_timeout, send_item = cls.on_timeout, cls._send_item

    def counted_timeout(self):  # type: ignore[no-untyped-def]
        counts["timeouts"] += 1
        return on_timeout(self)

    def counted_send(self, seq):  # type: ignore[no-untyped-def]
        counts["sends"] += 1
        return send_item(self, seq)

    cls.on_timeout, cls._send_item = counted_timeout, counted_send  # type: ignore[method-assign]
    out = []
    route = long_route(items)
    try:
        for _ in range(runs):
            v, relay, url = _vehicle("px4", items, 20.0, loss, fly=False)
            link = connect(url)
            counts.update(timeouts=0, sends=0)
            try:
                t0 = time.monotonic()
                res = upload(link, route, verify=False, check_home=False, ahead=ahead,
                             read_back_unconfirmed=False)
                took = time.monotonic() - t0
                ok = (res.opaque_id == mission_crc32(route)
                      or compare_items(route, v.mission(), check_home=False) is None)
                if not ok:
                    raise SystemExit(f"ahead {ahead}: the vehicle does not hold the list")
                out.append((took, counts["timeouts"], counts["sends"]))
            finally:
                link.close()
                if relay is not None:
                    relay.stop()
                v.stop()
    finally:
        cls.on_timeout, cls._send_item = on_timeout, send_item  # type: ignore[method-assign]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=500)
    ap.add_argument("--loss", type=float, default=0.2)
    ap.add_argument("--runs", type=int, default=9)
    a = ap.parse_args()
    print(f"{platform.machine()} Python {platform.python_version()}; {a.items} items to a "
          f"fake PX4 at {a.loss:.0%} loss each way, {a.runs} runs per mode")
    medians = {}
    for ahead in (0, PX4_AHEAD):
        rs = run_mode(ahead, a.items, a.loss, a.runs)
        ts = [r[0] for r in rs]
        medians[ahead] = statistics.median(ts)
        print(f"ahead {ahead}: median {medians[ahead]:.2f} s, max {max(ts):.2f} s, "
              f"{sum(t > 5.0 for t in ts)} of {len(ts)} over 5 s; timeouts median "
              f"{statistics.median(r[1] for r in rs):.0f}; item sends "
              f"{statistics.median(r[2] for r in rs) / a.items:.2f}x the items")
    print(f"ratio ahead {PX4_AHEAD} / ahead 0 (medians): "
          f"{medians[PX4_AHEAD] / medians[0]:.2f}")


if __name__ == "__main__":
    main()
