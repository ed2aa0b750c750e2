"""``fake-vehicle``: the scripted ArduPilot-like vehicle of :mod:`stealthplan.vehicle`."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from .args import Subcommands, add_command, add_connect, non_negative_float, positive_float
from .console import Console
from .signing import add_signing_key, signing_key


def register(sub: Subcommands) -> None:
    """Add ``fake-vehicle`` to the main parser's subcommands."""
    fv = add_command(sub, "fake-vehicle", cmd_fake_vehicle,
                     help="run the scripted fake ArduPilot-like vehicle",
                     description="The vehicle side of the mission protocol over a real "
                     "pymavlink connection, with scripted faults; --fly flies the accepted "
                     "mission with the paper's bank-to-turn model (eq. 1).")
    add_connect(fv, "where to listen, e.g. udpin:127.0.0.1:14550 (pairs with an uploader's "
                    "udpout:127.0.0.1:14550) or tcpin:127.0.0.1:5760")
    fv.add_argument("--script", type=Path, metavar="TOML", help="fault script (sitl_fixtures/)")
    fv.add_argument("--fly", action="store_true",
                    help="fly the mission when a ground station sends MISSION_START (as a "
                    "real vehicle in AUTO; upload does not send it: see --autostart)")
    fv.add_argument("--autostart", action="store_true",
                    help="start flying as soon as a mission is accepted (implies --fly)")
    fv.add_argument("--time-scale", type=positive_float, default=1.0, metavar="X",
                    help="simulated seconds per real second (default 1)")
    fv.add_argument("--speed", type=positive_float, default=25.0, metavar="MPS",
                    help="airspeed, m/s (default 25)")
    fv.add_argument("--max-bank", type=positive_float, default=30.0, metavar="DEG",
                    help="bank limit, degrees (default 30)")
    fv.add_argument("--fdm", choices=("pointmass", "jsbsim"), default="pointmass",
                    help="flight model: the paper's point mass (eq. 1) or JSBSim's 6-DOF")
    fv.add_argument("--aircraft", default="J3Cub", metavar="NAME",
                    help="JSBSim aircraft with --fdm jsbsim (default J3Cub)")
    fv.add_argument("--wind-mps", type=non_negative_float, default=0.0, metavar="MPS",
                    help="steady wind the vehicle flies in (default 0)")
    fv.add_argument("--wind-from-deg", type=float, default=0.0, metavar="DEG",
                    help="where the wind blows from, compass degrees")
    fv.add_argument("--gust-mps", type=non_negative_float, default=0.0, metavar="MPS",
                    help="gusts on top of the wind, m/s (default 0)")
    fv.add_argument("--track-out", type=Path, metavar="STEM",
                    help="write the flown track to STEM.geojson and STEM.csv")
    fv.add_argument("--record", type=Path, metavar="TLOG", help="record the exchange as a tlog")
    fv.add_argument("--duration", type=positive_float, metavar="S",
                    help="stop after S real seconds")
    fv.add_argument("--exit-after-flight", action="store_true",
                    help="stop when the flight ends (the track is written then)")
    fv.add_argument("--system-id", type=int, default=1, metavar="N",
                    help="its MAVLink system id, 1-254 (default 1; run two with different ids "
                    "on one link to share it)")
    fv.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                    help="store the mission by this autopilot's rules: ardupilot (in place, "
                    "partial writes, DO_JUMP, mission end -> RTL) or px4 (double buffer "
                    "switched by a complete upload, mission end -> loiter); default: the "
                    "fault script's legacy storage")
    fv.add_argument("--no-ftp", dest="ftp", action="store_false",
                    help="with --autopilot ardupilot: serve no MAVLink FTP (and so no "
                    "@MISSION/mission.dat), as a board with FTP disabled; rolling windows "
                    "then go by the mission protocol")
    fv.add_argument("--capacity", type=int, default=None, metavar="N",
                    help="mission items the vehicle stores (with --autopilot; default the "
                    "script's max_items, 1000)")
    add_signing_key(fv, "enforce MAVLink 2 signing with this key file as ArduPilot does once "
                    "it has a key: unsigned or wrongly signed mission messages and commands, "
                    "and replayed ones, are ignored (default: $STEALTHPLAN_SIGNING_KEY_FILE)")


def cmd_fake_vehicle(args: argparse.Namespace, con: Console) -> int:
    from ..mavlink.signing import TimestampStore
    from ..vehicle import FlightParams, VehicleOptions, load_script, run_vehicle
    from ..vehicle.fdm import FlightModel
    from ..wind import Wind

    script = load_script(args.script) if args.script is not None else None
    if not 0 < args.max_bank < 90:
        raise InputError(f"must be in (0, 90), got {args.max_bank:g}", key="--max-bank")
    wind = Wind(args.wind_mps, args.wind_from_deg % 360.0, args.gust_mps)
    if wind.worst_mps >= args.speed:
        raise InputError(f"wind plus gust must be below the airspeed {args.speed:g} m/s, got "
                         f"{wind.worst_mps:g}", key="--wind-mps")
    if args.fdm == "jsbsim":
        from .extras import require_extra

        require_extra("jsbsim", "--fdm jsbsim")
        from ..vehicle.jsbsim_flight import available_aircraft

        if args.aircraft not in (names := available_aircraft()):
            raise InputError(f"no JSBSim aircraft {args.aircraft!r}; available: "
                             f"{', '.join(names)}", key="--aircraft")
    if not 1 <= args.system_id <= 254:
        raise InputError(f"must be in [1, 254], got {args.system_id}", key="--system-id")
    if args.capacity is not None and args.capacity < 2:
        raise InputError(f"must be >= 2, got {args.capacity}", key="--capacity")
    if args.capacity is not None and args.autopilot is None:
        raise InputError("needs --autopilot ardupilot|px4", key="--capacity")
    key = signing_key(args)
    store = TimestampStore.for_key(key, role="vehicle") if key is not None else None
    listening = (f"fake vehicle listening on {args.connect}"
                 + (f", enforcing signing with key {key.fingerprint}" if key is not None else "")
                 + " (Ctrl-C to stop)")
    options = VehicleOptions(
        script=script, fly=args.fly or args.autostart, autostart=args.autostart,
        time_scale=args.time_scale,
        flight_params=FlightParams(speed_mps=args.speed, max_bank_deg=args.max_bank),
        flight_model=FlightModel(fdm=args.fdm, aircraft=args.aircraft, wind=wind),
        track_out=args.track_out, record=args.record, on_event=con.debug,
        signing_key=key, signing_store=store, autopilot=args.autopilot,
        capacity_items=args.capacity, system_id=args.system_id, ftp=args.ftp)
    v = run_vehicle(args.connect, options, duration_s=args.duration,
                    exit_after_flight=args.exit_after_flight,
                    on_ready=lambda _: con.info(listening))  # once its socket is bound
    if v.signing is not None:
        con.debug(v.signing.stats.summary())
    from ..vehicle.summary import flight_summary

    con.info(flight_summary(v, args.track_out))
    return 0
