"""``fly``: fly a mission file in a flight model and check the track with the planner's grids."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..errors import InputError, NoPathError
from .args import Subcommands, add_command, non_negative_float, positive_float
from .console import Console

FDMS = ("pointmass", "jsbsim")


def register(sub: Subcommands) -> None:
    """Add ``fly`` to the main parser's subcommands."""
    p = add_command(sub, "fly", cmd_fly, help="fly a mission in a flight model and check it",
                    description="Fly MISSION (.plan or .waypoints) with ArduPlane-style L1 "
                    "guidance, in the paper's point-mass model (eq. 1) or JSBSim's 6-DOF "
                    "airframe, in the scenario's wind or the one given, then check the flown "
                    "track as the planner checks a route: over flyable terrain, out of radar "
                    "coverage, within the bank limit, at the goal. Exit 3 if it fails.")
    p.add_argument("mission", type=Path, metavar="MISSION",
                   help="mission file (.plan or .waypoints), e.g. out/demo/mission.plan")
    p.add_argument("--scenario", type=Path, required=True, metavar="TOML",
                   help="the scenario the mission was planned for (terrain, radars, limits)")
    p.add_argument("--fdm", choices=FDMS, default="pointmass",
                   help="flight model (default pointmass)")
    p.add_argument("--aircraft", default="J3Cub", metavar="NAME",
                   help="JSBSim aircraft (default J3Cub, which fits 20-30 m/s)")
    p.add_argument("--wind-mps", type=non_negative_float, metavar="MPS",
                   help="steady wind speed (default: the scenario's flight.wind_mps)")
    p.add_argument("--wind-from-deg", type=float, metavar="DEG",
                   help="direction the wind blows from, compass degrees")
    p.add_argument("--gust-mps", type=non_negative_float, metavar="MPS",
                   help="gusts (JSBSim: Dryden turbulence of this 20 ft wind speed)")
    p.add_argument("--out", type=Path, metavar="STEM",
                   help="write STEM.csv, STEM.geojson (the track) and STEM.json (the check)")
    p.add_argument("--time-limit", type=positive_float, default=7200.0, metavar="S",
                   help="simulated seconds before giving up (default 7200)")


def cmd_fly(args: argparse.Namespace, con: Console) -> int:
    from ..flight_check import check_track
    from ..formats import read_mission
    from ..pipeline import prepare
    from ..scenario import load_scenario
    from ..vehicle import Flight, FlightParams, write_track_csv, write_track_geojson
    from ..wind import Wind, ground_turn_radius_m

    if args.fdm == "jsbsim":
        from .extras import require_extra

        require_extra("jsbsim", "--fdm jsbsim")
    scenario = load_scenario(args.scenario)
    mission = read_mission(args.mission)
    f = scenario.flight
    wind = Wind(f.wind_mps if args.wind_mps is None else args.wind_mps,
                f.wind_from_deg if args.wind_from_deg is None else args.wind_from_deg % 360.0,
                f.gust_mps if args.gust_mps is None else args.gust_mps)
    if wind.worst_mps >= f.speed_mps:
        raise InputError(f"wind plus gust must be below the airspeed {f.speed_mps:g} m/s, got "
                         f"{wind.worst_mps:g}", key="--wind-mps")
    params = FlightParams(speed_mps=f.speed_mps, max_bank_deg=f.max_bank_deg)
    flight: Flight
    if args.fdm == "jsbsim":
        from ..vehicle.jsbsim_flight import JSBSimFlight

        flight = JSBSimFlight(list(mission.items), params, aircraft=args.aircraft, wind=wind)
    else:
        flight = Flight(list(mission.items), params, wind=wind)
    world = prepare(scenario, on_stage=con.stage)
    con.stage(f"flying ({args.fdm})")
    while not flight.done and flight.t_s < args.time_limit:
        flight.step(1.0)
    con.close()
    nav = mission.nav_waypoints
    if not nav:
        raise InputError("the mission has no NAV_WAYPOINT to check against",
                         file=str(args.mission))
    xs, ys = world.terrain.frame.from_wgs84([w.lat_deg for w in nav], [w.lon_deg for w in nav])
    planned = np.column_stack([np.r_[world.start_xy_m[0], xs], np.r_[world.start_xy_m[1], ys]])
    check = check_track(
        flight.track, world, planned, last_seq=nav[-1].seq, bank_limit_deg=f.max_bank_deg,
        goal_radius_m=1.5 * ground_turn_radius_m(f.speed_mps, f.max_bank_deg, wind),
        corridor_half_width_m=scenario.mission.track_margin_m)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_track_csv(flight.track, args.out.with_suffix(".csv"))
        write_track_geojson(flight.track, args.out.with_suffix(".geojson"),
                            max_bank_deg=f.max_bank_deg)
        summary = {"fdm": args.fdm, "aircraft": args.aircraft if args.fdm == "jsbsim" else None,
                   "wind": {"wind_mps": wind.speed_mps, "wind_from_deg": wind.from_deg,
                            "gust_mps": wind.gust_mps},
                   "flight_time_s": round(flight.t_s, 1), "finished": flight.done,
                   "check": check.as_dict()}
        args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    con.info(f"{args.mission.name} flown ({args.fdm}, wind {wind.speed_mps:g} m/s from "
             f"{wind.from_deg:g} deg) in {flight.t_s:.0f} s: cross-track mean "
             f"{check.cross_track_mean_m:.1f} m, 95 % {check.cross_track_p95_m:.1f} m, max "
             f"{check.cross_track_max_m:.1f} m; {len(check.corridor_exits)} exits from the "
             f"{check.corridor_half_width_m:g} m corridor; bank max {check.max_bank_deg:.1f} deg "
             f"(limit {f.max_bank_deg:g} deg); goal missed by {check.goal_miss_m:.0f} m "
             f"({'within' if check.goal_miss_m <= check.goal_radius_m else 'OUTSIDE'} the "
             f"pass radius {check.goal_radius_m:.0f} m, 1.5 x the ground turn radius)")
    for e in check.corridor_exits[:5]:
        con.debug(f"left the corridor at t {e.t_start_s:.0f}-{e.t_end_s:.0f} s, up to "
                  f"{e.max_cross_track_m:.0f} m off near x {e.x_m:.0f} m, y {e.y_m:.0f} m")
    if not flight.done:
        raise NoPathError(f"the flight did not finish within {args.time_limit:g} s")
    if not check.ok:
        what = []
        if check.unflyable_points:
            what.append(f"{check.unflyable_points} samples over unflyable terrain")
        if check.coverage_points:
            what.append(f"{check.coverage_points} samples in radar coverage")
        if check.max_bank_deg > check.bank_limit_deg + 1e-9:
            what.append(f"bank {check.max_bank_deg:.1f} deg over the limit")
        if check.goal_miss_m > check.goal_radius_m:
            what.append(f"the goal missed by {check.goal_miss_m:.0f} m (pass radius "
                        f"{check.goal_radius_m:.0f} m)")
        where = ("" if check.first_fault_xy_m is None else
                 f" (first at x {check.first_fault_xy_m[0]:.0f} m, "
                 f"y {check.first_fault_xy_m[1]:.0f} m)")
        raise NoPathError(f"the flown track fails the plan's checks: {', '.join(what)}{where}")
    return 0
