"""Rolling upload (issue 25): a long route fed to a vehicle that stores less.

Run: PYTHONPATH=src nice python3 tests/benchmarks/bench_rolling.py [--items 2500]
     [--capacity 500] [--time-scale 20] [--autopilot ardupilot|px4|both] [--loss 0.2]
     [--no-ftp]

Each run: the fake vehicle (``--autopilot`` storage, ``--capacity`` items, flying at
``--time-scale``) behind the LossyRelay (``--loss`` drop each way, 5 % duplicates and
reordering) takes ``rolling_upload`` of ``--items`` items (tests/harness/routes.py: waypoints
150 m apart at 20 m/s, 7.5 s legs) until the last item is on board and verified. Printed:

- gaps: holds entered, mode changes and mixed-mission loads on the vehicle during the run
  (goal 0);
- closest approach to the end of storage: the least flight time (vehicle seconds) from the
  aircraft to the hold while the route was not yet all on board (goal >= 120 s);
- window time: the first window (the whole ring, uploaded before the flight), and each
  later window's writes plus their verification (read-backs; on PX4 the MISSION_ACK's
  ``opaque_id`` against the ring's CRC32 where it matches), median, max and how many took
  over 5 s (goal <= 5 s at 20 % loss); on PX4 also how many ring uploads were verified by
  the CRC and how many read back;
- link bytes: the transfers' bytes both ways (the mission protocol's, and MAVLink FTP's
  where an ArduPilot serves its mission file: ``--no-ftp`` makes it a board without FTP)
  over the route items' own MISSION_ITEM_INT bytes, then those the vehicle sent alone (all
  that was counted until the CRC check came: the taps measured a message before it was
  packed, 0 bytes), and, as the reference measured in the same process, the same ratios
  for one plain verified upload of a ``--capacity``-item mission (goal <= 2x on a clean
  link).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

from conftest import free_port  # noqa: E402
from harness.routes import long_route  # noqa: E402
from stealthplan.link import connect, upload  # noqa: E402
from stealthplan.link.ring import Ring  # noqa: E402
from stealthplan.link.rolling import RollingUpload  # noqa: E402
from stealthplan.mavlink.wire import item_args  # noqa: E402
from stealthplan.vehicle import FakeVehicle, FlightParams, LossyRelay, parse_script  # noqa: E402


def _vehicle(autopilot: str, capacity: int, time_scale: float, loss: float,
             fly: bool = True, ftp: bool = True) -> tuple[FakeVehicle, LossyRelay | None, str]:
    port = free_port()
    fs = parse_script({})
    fs = replace(fs, vehicle=replace(fs.vehicle, rerequest_s=0.3, give_up_s=3.0))
    v = FakeVehicle(f"udpin:127.0.0.1:{port}", script=fs, fly=fly, autostart=fly,
                    time_scale=time_scale, autopilot=autopilot, capacity_items=capacity,
                    flight_params=FlightParams(speed_mps=20.0, max_bank_deg=35.0),
                    ftp=ftp).start()
    relay = None
    if loss:
        lport = free_port()
        faults = parse_script({"seed": 3, "link": {"drop": loss, "duplicate": 0.05,
                                                   "reorder": 0.05}})
        relay = LossyRelay(lport, ("127.0.0.1", port), faults).start()
        port = lport
    return v, relay, f"udpout:127.0.0.1:{port}"


def _reference_ratio(capacity: int) -> tuple[float, float]:
    """Mission bytes over item bytes of one plain verified upload of ``capacity`` items:
    both ways, and those the vehicle sent."""
    v, _, url = _vehicle("ardupilot", capacity, 1.0, 0.0, fly=False)
    link = connect(url)
    counted: dict[str, int] = {"in": 0, "out": 0}
    recv, send_raw = link.recv, link.send_raw

    def tap_recv(t: float):  # type: ignore[no-untyped-def]
        m = recv(t)
        if m is not None and m.get_type().startswith("MISSION_"):
            counted["in"] += len(m.get_msgbuf())
        return m

    def tap_send(m):  # type: ignore[no-untyped-def]
        send_raw(m)  # packed (its bytes known) only once sent
        if m.get_type().startswith("MISSION_"):
            counted["out"] += len(m.get_msgbuf())

    setattr(link, "recv", tap_recv)  # noqa: B010
    setattr(link, "send_raw", tap_send)  # noqa: B010
    items = long_route(capacity)
    try:
        upload(link, items)
    finally:
        link.close()
        v.stop()
    enc = link.conn.mav
    own = sum(len(enc.mission_item_int_encode(1, 1, *item_args(it, i, 0)).pack(enc))
              for i, it in enumerate(items))
    return (counted["in"] + counted["out"]) / own, counted["in"] / own


def run_one(autopilot: str, items: int, capacity: int, time_scale: float, loss: float,
            ftp: bool = True) -> None:
    route = long_route(items)
    v, relay, url = _vehicle(autopilot, capacity, time_scale, loss, ftp=ftp)
    link = connect(url)
    t0 = time.monotonic()
    try:
        rep = RollingUpload(link, route, max_items=capacity if loss else None).run()
    finally:
        link.close()
    wall = time.monotonic() - t0
    f = v.flight
    gaps = ((1 if f is not None and f.holding is not None else 0)
            + (len(f.mode_changes) if f is not None else 0) + v.mixed_loads)
    if relay is not None:
        relay.stop()
    v.stop()
    ws = rep.window_s or (float("nan"),)
    received = rep.mission_bytes - rep.mission_bytes_sent
    how = (("; by the mission file over FTP" if rep.mission_file else
             "; by the mission protocol") if autopilot != "px4" else
           f"; ring uploads verified by the CRC {rep.crc_verified}, read back "
           f"{rep.read_back_verified}, ids that differed {rep.crc_mismatches}; a ring of "
           f"{rep.ring_items} items (the route's last in slot "
           f"{Ring(rep.ring_items).slot(items - 1)})")
    print(f"{autopilot:9s} loss {loss:.0%}: {items} items on {capacity}, x{time_scale:g}: "
          f"{rep.windows} windows in {wall:.0f} s wall; gaps {gaps}; closest to the end of "
          f"storage {rep.min_lead_s or float('nan'):.0f} s of flight; first window (the whole "
          f"ring, before the flight) {rep.verify_s[0]:.2f} s; each later window written and "
          f"verified in median {statistics.median(ws):.2f} s, max {max(ws):.2f} s, "
          f"{sum(w > 5.0 for w in ws)} of {len(ws)} over 5 s{how}; link "
          f"bytes {rep.mission_bytes / rep.item_bytes:.2f}x the items' own both ways, "
          f"{received / rep.item_bytes:.2f}x sent by the vehicle")
    print(f"  later windows in order (s; the last holds the route's last item, read back): "
          f"{' '.join(f'{w:.2f}' for w in rep.window_s)}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--items", type=int, default=2500)
    ap.add_argument("--capacity", type=int, default=500)
    ap.add_argument("--time-scale", type=float, default=20.0)
    ap.add_argument("--autopilot", choices=("ardupilot", "px4", "both"), default="both")
    ap.add_argument("--loss", type=float, default=None,
                    help="only this loss (default: 0 and 0.2)")
    ap.add_argument("--no-ftp", dest="ftp", action="store_false",
                    help="an ArduPilot without MAVLink FTP (windows by the mission protocol)")
    a = ap.parse_args()
    print(f"{platform.node()} {platform.processor() or platform.machine()} "
          f"Python {platform.python_version()}")
    both, received = _reference_ratio(a.capacity)
    print(f"reference: one plain verified upload of {a.capacity} items: link bytes "
          f"{both:.2f}x the items' own both ways, {received:.2f}x sent by the vehicle")
    kinds = ("ardupilot", "px4") if a.autopilot == "both" else (a.autopilot,)
    losses = (0.0, 0.2) if a.loss is None else (a.loss,)
    for kind in kinds:
        for loss in losses:
            run_one(kind, a.items, a.capacity, a.time_scale, loss, a.ftp)


if __name__ == "__main__":
    main()
