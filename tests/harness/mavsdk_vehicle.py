"""An independent vehicle: MAVSDK's MissionRawServer (the vehicle side of the MAVLink mission
protocol in the MAVSDK team's C++ library, ``pip install mavsdk`` >= 4, which ships it as
``libcmavsdk.so``) on a UDP loopback port, and a tap that records its traffic as a tlog.

MAVSDK runs as an autopilot component (system 1, component 1, heartbeating MAV_TYPE_GENERIC /
MAV_AUTOPILOT_GENERIC) on ``udpin://host:port``; a ground station reaches it with
``udpout:host:port``. What MAVSDK reports it received is collected in ``incoming``.

Test harness (it needs the test extra's ``mavsdk``): it lives in tests/, not in the wheel.
"""

from __future__ import annotations

import argparse
import importlib
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))

from stealthplan.mavlink import mavutil
from stealthplan.mission import Autopilot, Mission, MissionItem
from stealthplan.vehicle.relay import UdpForwarder
from stealthplan.vehicle.server import TlogWriter


def mavsdk_version() -> str:
    """The installed mavsdk package's version (ImportError if it is not installed)."""
    return str(importlib.import_module("mavsdk").__version__)


@dataclass(frozen=True)
class Incoming:
    """One upload as MAVSDK's server reported it: result name and the items it holds."""

    result: str
    items: tuple[MissionItem, ...]


def _item(it: Any) -> MissionItem:
    return MissionItem(
        seq=int(it.seq), command=int(it.command), frame=int(it.frame),
        param1=float(it.param1), param2=float(it.param2),
        param3=float(it.param3), param4=float(it.param4),
        lat_e7=int(it.x), lon_e7=int(it.y), alt_m=float(it.z),
        current=int(it.current), autocontinue=int(it.autocontinue),
        mission_type=int(it.mission_type),
    )


class _Log:
    """MAVSDK's log lines, kept instead of printed (its logger is process-wide)."""

    lines: list[str] = []
    lock = threading.Lock()
    installed = False

    @classmethod
    def install(cls) -> None:
        if cls.installed:
            return
        mlog = importlib.import_module("mavsdk.logging")

        def keep(level: Any, message: str, file: str | None, line: int) -> bool:
            with cls.lock:
                cls.lines.append(f"{level.name} {message}")
                del cls.lines[:-2000]
            return True  # not printed

        mlog.log_subscribe(keep)
        cls.installed = True


class MavsdkVehicle:
    """MAVSDK's MissionRawServer as the vehicle on ``udpin://host:port`` (``start()``/``stop()``
    or a ``with`` block). ``incoming``, ``current_seqs`` and ``clears`` are what its callbacks
    reported, in order; ``log`` is MAVSDK's own log from this vehicle's lifetime."""

    def __init__(self, port: int, *, host: str = "127.0.0.1", system_id: int = 1) -> None:
        self.port = port
        self.host = host
        self.system_id = system_id
        self.incoming: list[Incoming] = []
        self.current_seqs: list[int] = []
        self.clears: list[int] = []
        self._cond = threading.Condition()
        self._mavsdk: Any = None
        self._server: Any = None
        self._log_from = 0

    @property
    def url(self) -> str:
        """Where a ground station connects (pymavlink connection string)."""
        return f"udpout:{self.host}:{self.port}"

    def start(self) -> MavsdkVehicle:
        mavsdk = importlib.import_module("mavsdk")
        raw = importlib.import_module("mavsdk.plugins.mission_raw_server")
        _Log.install()
        with _Log.lock:
            self._log_from = len(_Log.lines)
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.AUTOPILOT)
        cfg.system_id = self.system_id
        self._mavsdk = mavsdk.Mavsdk(cfg)
        result = self._mavsdk.add_any_connection(f"udpin://{self.host}:{self.port}")
        if result != mavsdk.ConnectionResult.SUCCESS:
            self._mavsdk.destroy()
            raise OSError(f"MAVSDK could not listen on udpin://{self.host}:{self.port}: "
                          f"{mavsdk.ConnectionResult(result).name}")
        self._server = raw.MissionRawServer(self._mavsdk.server_component())
        self._server.subscribe_incoming_mission(self._on_incoming)
        self._server.subscribe_current_item_changed(self._on_current)
        self._server.subscribe_clear_all(self._on_clear)
        return self

    def stop(self) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
            self._server = None

    def __enter__(self) -> MavsdkVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def log(self) -> list[str]:
        with _Log.lock:
            return _Log.lines[self._log_from:]

    def set_current_item_complete(self) -> None:
        """Tell MAVSDK the current item is done (it sends MISSION_ITEM_REACHED, then
        MISSION_CURRENT for the next)."""
        self._server.set_current_item_complete()

    def wait_incoming(self, count: int, timeout_s: float) -> bool:
        """Wait until MAVSDK has reported ``count`` uploads (True) or ``timeout_s`` passed."""
        return self.wait_for(lambda: len(self.incoming) >= count, timeout_s)

    def wait_for(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``cond()`` (checked whenever a MAVSDK callback reported something)
        holds (True) or ``timeout_s`` passed (False)."""
        with self._cond:
            return self._cond.wait_for(cond, timeout_s)

    def _on_incoming(self, result: Any, plan: Any, _ud: Any) -> None:
        inc = Incoming(result.name, tuple(_item(it) for it in plan.mission_items))
        with self._cond:
            self.incoming.append(inc)
            self._cond.notify_all()

    def _on_current(self, item: Any, _ud: Any) -> None:
        with self._cond:
            self.current_seqs.append(int(item.seq))
            self._cond.notify_all()

    def _on_clear(self, mission_type: Any, _ud: Any) -> None:
        with self._cond:
            self.clears.append(int(mission_type))
            self._cond.notify_all()


class RecordingTap(UdpForwarder):
    """A UDP forwarder that records every MAVLink message both ways into a tlog.

    The ground station talks to ``host:listen_port``; each datagram goes on to
    ``vehicle_addr`` unchanged and the answers come back, each message written to ``path``
    with its arrival time (the format ``stealthplan.vehicle.replay`` reads).
    """

    poll_s = 0.02

    def __init__(self, listen_port: int, vehicle_addr: tuple[str, int], path: str | Path,
                 *, host: str = "127.0.0.1") -> None:
        super().__init__(listen_port, vehicle_addr, host=host)
        self.writer = TlogWriter(path)
        self.messages = 0
        # One parser per direction: a datagram may hold several packets.
        self._parsers = {s: mavutil.mavlink.MAVLink(None) for s in (self.gcs_sock, self.veh_sock)}
        for p in self._parsers.values():
            p.robust_parsing = True

    def stop(self) -> None:
        super().stop()
        self.writer.close()

    def _record(self, sock: socket.socket, data: bytes) -> None:
        for msg in self._parsers[sock].parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.writer.write(msg)
                self.messages += 1

    def _from_gcs(self, data: bytes, now: float) -> None:
        self.to_vehicle(data)
        self._record(self.gcs_sock, data)

    def _from_vehicle(self, data: bytes, now: float) -> None:
        self.to_gcs(data)
        self._record(self.veh_sock, data)


# ---------------------------------------------------------------------- the recording


def sample_mission(autopilot: Autopilot = "ardupilot", *, waypoints: int = 40) -> Mission:
    """A deterministic, realistic mission (``build_mission``: takeoff, speed, ``waypoints``
    NAV_WAYPOINTs on a winding 7 km route, RTL, a 4-vertex exclusion fence) in the
    ArduPilot (home at seq 0) or PX4 (no home item) layout."""
    import numpy as np

    from stealthplan.mission import MissionSettings, build_mission

    t = np.linspace(0.0, 1.0, waypoints)
    wp = np.c_[36.52 + 0.05 * t + 0.004 * np.sin(9 * t), -84.38 + 0.06 * t + 0.003 * np.cos(7 * t)]
    settings = MissionSettings(altitude_frame="relative", threshold_altitude_m=560.0,
                               speed_mps=21.5, takeoff_alt_m=40.0, autopilot=autopilot)
    fence = [np.array([[36.54, -84.37], [36.54, -84.36], [36.55, -84.36], [36.55, -84.37]])]
    return build_mission(wp, home_lat_deg=36.52, home_lon_deg=-84.38, home_ground_m=301.25,
                         waypoint_ground_m=300.0 + 20.0 * np.sin(5 * t),
                         acceptance_radii_m=10.0 + 30.0 * t, settings=settings,
                         fence_polygons_latlon=fence)


def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def record_upload(out: str | Path, mission: Mission) -> list[Incoming]:
    """Upload ``mission`` (verified) to MAVSDK through a RecordingTap writing ``out``;
    returns what MAVSDK reported it received."""
    from stealthplan.link import upload_mission

    vport, tport = free_udp_port(), free_udp_port()
    with MavsdkVehicle(vport) as vehicle, RecordingTap(tport, ("127.0.0.1", vport), out):
        upload_mission(f"udpout:127.0.0.1:{tport}", mission, connect_timeout_s=5.0)
        vehicle.wait_incoming(1 + bool(mission.fence) + bool(mission.rally), 2.0)
        time.sleep(0.2)  # the last messages through the tap
        return list(vehicle.incoming)


def main(argv: Sequence[str] | None = None) -> None:
    """Re-record sitl_fixtures/mavsdk_upload.tlog: python3 tests/harness/mavsdk_vehicle.py
    OUTDIR (only when the uploader's behaviour changes on purpose)."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("outdir", type=Path)
    args = ap.parse_args(argv)
    got = record_upload(args.outdir / "mavsdk_upload.tlog", sample_mission("ardupilot"))
    print(f"MAVSDK {mavsdk_version()}: " + ", ".join(f"{g.result} {len(g.items)}" for g in got))


if __name__ == "__main__":
    main()
