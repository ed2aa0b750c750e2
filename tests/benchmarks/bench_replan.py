"""Re-plan latency benchmark (issue 14): from a new radar to the new mission verified on board.

The fake vehicle (``stealthplan fake-vehicle --fly --autostart``, its own process, real time)
flies the scenario's plan; pop-up radars are placed on its route ahead, one at a time, and each
is answered by ``replan.replan_in_flight`` over a real loopback link: vehicle state read,
prediction, plan from the predicted start, upload with read-back. Latency = from the moment the
radar is known to the read-back that matches (``report["replan"]["latency"]["from_threat_s"]``).

- cold: a new session, as ``stealthplan replan`` runs: the Planner's preparation (terrain,
  briefed radars' viewsheds and risk), the link probe and the probe re-plan included;
- warm: the session of ``stealthplan guard``: the Planner and the latency model kept, a new
  radar each time (its viewshed computed then).

    python3 tests/benchmarks/bench_replan.py demo [--warm 3]
    python3 tests/benchmarks/bench_replan.py tile [--workdir /work/wt/benchtile] [--warm 3]

The tile is bench_plan.py's 3601² SRTM1-sized GeoTIFF with 20 masked radars.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def scenario_path(which: str, workdir: Path | None, tmp: Path) -> Path:
    if which == "demo":
        return ROOT / "missions" / "demo.toml"
    import bench_plan

    work = workdir or tmp
    work.mkdir(parents=True, exist_ok=True)
    tif = work / "tile-3601-7.tif"
    if not tif.exists():
        bench_plan.make_tile(tif, 3601, 7)
    sc = work / "bench.toml"
    if not sc.exists():
        bench_plan.make_scenario(sc, tif, 20, 7, 820.0)
    return sc


def main() -> None:
    from stealthplan import link
    from stealthplan.errors import NoPathError
    from stealthplan.link.telemetry import StateTracker, probe_round_trip, read_vehicle_state
    from stealthplan.pipeline import plan_mission
    from stealthplan.radar import Radar
    from stealthplan.replan.inflight import LatencyModel, LinkSettings, replan_in_flight
    from stealthplan.replan.session import Planner, departure_from
    from stealthplan.scenario import load_scenario

    ap = argparse.ArgumentParser()
    ap.add_argument("which", choices=("demo", "tile"))
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("--ahead", type=float, default=0.35,
                    help="where the pop-ups go, as a share of the route")
    ap.add_argument("-v", "--verbose", action="store_true", help="print each stage's time")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        path = scenario_path(a.which, a.workdir, tmp)
        sc = load_scenario(path)
        print(f"{a.which}: {path}, {len(sc.radars)} briefed radars, {os.cpu_count()} cores")
        t = time.perf_counter()
        base = plan_mission(sc)
        print(f"briefed plan (to give the vehicle a mission): {time.perf_counter() - t:.2f} s, "
              f"{len(base.mission.items)} items")
        route = np.asarray(base.waypoints_xy_m)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
        port = free_port()
        env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
        veh = subprocess.Popen(
            [sys.executable, "-m", "stealthplan.cli", "fake-vehicle", "--connect",
             f"udpin:127.0.0.1:{port}", "--fly", "--autostart", "-q",
             "--speed", f"{sc.flight.speed_mps}", "--max-bank", f"{sc.flight.max_bank_deg}"],
            env=env)
        try:
            url = f"udpout:127.0.0.1:{port}"
            time.sleep(1.0)
            link.upload_mission(url, base.mission, item_timeout_s=0.2, count_timeout_s=0.5)
            time.sleep(3.0)  # it takes off and flies

            def popup(k: int, planner: Planner) -> Radar:
                s = a.ahead * cum[-1] + k * 0.08 * cum[-1]
                i = int(np.clip(np.searchsorted(cum, s), 1, len(route) - 1))
                x, y = route[i]
                r_max = 0.03 * cum[-1]
                return Radar(x_m=float(x), y_m=float(y), range_m=float(min(r_max, 4000.0)),
                             height_agl_m=15.0, name=f"pop-up {k}")

            # cold: a new session, everything after the radar is known
            t_event = time.monotonic()
            planner = Planner(sc)
            with link.connect(url, timeout_s=5) as conn:
                rt = probe_round_trip(conn)
                st = read_vehicle_state(conn)
                radar = popup(0, planner)
                t = time.perf_counter()
                planner.replan(departure_from(planner, st.lat_deg, st.lon_deg,
                                              course_rad=st.course_rad,
                                              speed_mps=max(st.ground_speed_mps, 1.0)),
                               radars=[radar])
                model = LatencyModel.from_probe(time.perf_counter() - t, rt,
                                                item_timeout_s=LinkSettings().item_timeout_s)
                out = replan_in_flight(conn, planner, [radar], model=model, t_event=t_event)
                lat = out.report.as_dict()["latency"]
                print(f"cold  latency {lat['from_threat_s']:6.2f} s (new session: prepare, "
                      f"probe, re-plan {lat['plan_s']:.2f} s, upload+verify "
                      f"{lat['upload_s']:.2f} s of {out.report.uploaded_items} items)")
                old = out.items
                radars = [radar]
                warm: list[float] = []
                tracker = StateTracker(conn)

                def listen(seconds: float) -> None:
                    # guard's idle loop: read the link, keep the tracker live
                    end = time.monotonic() + seconds
                    while time.monotonic() < end:
                        msg = conn.recv(0.05)
                        if msg is not None:
                            tracker.update(msg)

                k = 0
                while len(warm) < a.warm and k < 4 * a.warm:
                    k += 1
                    listen(2.0)
                    radar = popup(k, planner)
                    t_event = time.monotonic()

                    def stage(what: str, t0: float = t_event) -> None:
                        if a.verbose:
                            print(f"      {time.monotonic() - t0:6.2f} s  {what}")
                    try:
                        out = replan_in_flight(conn, planner, [*radars, radar], model=model,
                                               old_items=old, t_event=t_event, on_stage=stage,
                                               tracker=tracker)
                    except NoPathError as exc:
                        # the pop-up closes the way to the goal (replan's exit 3, nothing
                        # sent): the bench places the next one elsewhere
                        print(f"      pop-up {k} skipped: {exc}"[:160])
                        continue
                    radars.append(radar)
                    old = out.items
                    lat = out.report.as_dict()["latency"]
                    warm.append(lat["from_threat_s"])
                    if a.verbose:
                        trep = out.replanned.plan.report.as_dict()["trajectory"]
                        print("      plan stages: " + ", ".join(
                            f"{k} {v:.2f} s" for k, v in out.replanned.timings_s.items())
                            + f"; exposure {trep['exposure']:.1f}, track margin "
                            f"{trep['track_margin_m']:g} m")
                    print(f"warm  latency {lat['from_threat_s']:6.2f} s (plan {lat['plan_s']:.2f}"
                          f" s, upload+verify {lat['upload_s']:.2f} s of "
                          f"{out.report.uploaded_items} items; predicted "
                          f"{lat['predicted_s']:.2f} s; start off by "
                          f"{out.report.as_dict()['outcome']['prediction_error_m']:.0f} m)")
                bar = 1.5 if a.which == "demo" else 3.0
                best = min(warm) if warm else math.nan
                print(f"warm best {best:.2f} s, median {float(np.median(warm)):.2f} s; "
                      f"bar {bar:g} s: best / bar = {best / bar:.2f}")
        finally:
            veh.terminate()
            veh.wait(10)


if __name__ == "__main__":
    main()
