"""Flown against planned (issue 17): each shipped mission planned for still air and for a
10 m/s wind, flown by the point mass (eq. 1) and by JSBSim's J3Cub in that wind, checked with
the planner's grids. Prints a table of cross-track figures and writes the README picture.

    python3 tests/benchmarks/bench_flown.py [--missions table1,demo]
        [--png docs/flown_vs_planned.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from stealthplan.flight_check import check_track, distance_to_polyline
from stealthplan.pipeline import plan_mission
from stealthplan.plot import plot_flown
from stealthplan.scenario import load_scenario
from stealthplan.vehicle import FlightParams
from stealthplan.vehicle.fdm import FlightModel
from stealthplan.wind import Wind, ground_turn_radius_m

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--missions", default="table1,demo")
    ap.add_argument("--png", type=Path, default=None)
    a = ap.parse_args()
    print("| mission | planned for | flown in | model | ok | cross-track mean / p95 / max (m) "
          "| corridor exits | max bank (deg) | wall (s) |")
    print("|---|---|---|---|---|---|---:|---:|---:|")
    picture = None
    for name in a.missions.split(","):
        base = load_scenario(MISSIONS / f"{name}.toml")
        # a tailwind along the start-goal line: the worst case for the turns
        res0 = plan_mission(base)
        (sx, sy), (gx, gy) = res0.world.start_xy_m, res0.world.goal_xy_m
        bearing = float(np.degrees(np.arctan2(gx - sx, gy - sy))) % 360.0
        tail = Wind(10.0, (bearing + 180.0) % 360.0)
        for planned_for in (Wind(), tail):
            sc = dataclasses.replace(base, flight=dataclasses.replace(
                base.flight, wind_mps=planned_for.speed_mps,
                wind_from_deg=planned_for.from_deg))
            res = res0 if planned_for.calm else plan_mission(sc)
            f = sc.flight
            params = FlightParams(speed_mps=f.speed_mps, max_bank_deg=f.max_bank_deg)
            poly = np.array([res.world.start_xy_m, *res.waypoints_xy_m[1:]])
            last = res.mission.nav_waypoints[-1].seq
            for flown_in in (Wind(), tail):
                if planned_for.calm is False and flown_in.calm:
                    continue
                for fdm in ("pointmass", "jsbsim"):
                    t0 = time.perf_counter()
                    flight = FlightModel(fdm=fdm, wind=flown_in).fly(list(res.mission.items),  # type: ignore[arg-type]
                                                                      params)
                    while not flight.done and flight.t_s < 7200.0:
                        flight.step(1.0)
                    wall = time.perf_counter() - t0
                    chk = check_track(flight.track, res.world, poly, last_seq=last,
                                      bank_limit_deg=f.max_bank_deg,
                                      goal_radius_m=1.5 * ground_turn_radius_m(
                                          f.speed_mps, f.max_bank_deg, flown_in),
                                      corridor_half_width_m=sc.mission.track_margin_m)
                    pf = "still air" if planned_for.calm else "10 m/s tailwind"
                    fi = "still air" if flown_in.calm else "10 m/s tailwind"
                    print(f"| {name} | {pf} | {fi} | {fdm} | {'yes' if chk.ok else 'NO'} | "
                          f"{chk.cross_track_mean_m:.1f} / {chk.cross_track_p95_m:.1f} / "
                          f"{chk.cross_track_max_m:.1f} | {len(chk.corridor_exits)} | "
                          f"{chk.max_bank_deg:.1f} | {wall:.1f} |")
                    if name == a.missions.split(",")[0] and fdm == "jsbsim" and not flown_in.calm:
                        pts = [p for p in flight.track if p.seq <= last]
                        x, y = res.world.terrain.frame.from_wgs84([p.lat_deg for p in pts],
                                                                  [p.lon_deg for p in pts])
                        xy = np.column_stack([x, y])
                        picture = picture or (res.world, [])
                        picture[1].append((f"JSBSim J3Cub in a tailwind, planned for {pf}",
                                           xy, distance_to_polyline(xy, poly), poly))
    if a.png is not None and picture is not None:
        world, runs = picture
        plot_flown(a.png, world=world,
                   planned=[(lab.replace("JSBSim J3Cub in a tailwind, planned", "route planned"),
                             poly) for lab, _, _, poly in runs],
                   flown=[(lab, xy, xte) for lab, xy, xte, _ in runs],
                   title=f"{world.scenario.name}: routes planned for still air and for a "
                   "10 m/s tailwind, each flown by JSBSim's J3Cub in that tailwind")
        print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
