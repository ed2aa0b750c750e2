"""The rolling flights' vehicle (issue 25): a fake vehicle with one autopilot's storage,
flying at the speed-up this machine can serve, optionally behind a lossy or hostile relay;
and the item-by-item check of what it flew against a route."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

from conftest import free_port
from harness.cpu import core_share, fitted_time_scale, runnable_tasks
from harness.hostile_relay import HostileRelay, HostileScript
from stealthplan.link.verify import item_difference
from stealthplan.mission import MissionItem
from stealthplan.vehicle import FakeVehicle, FlightParams, LossyRelay, parse_script

NAV = (16, 20, 22)  # WAYPOINT, RTL, TAKEOFF: the commands a flight completes
#: the speed-up of a flight's rest once no ground station feeds it (``Sim.fly_out``)
FLY_OUT_SCALE = 1000.0
#: how often (s) the governor samples the machine's runnable tasks, and over how long (s)
#: it averages them (``Sim._govern``)
GOVERN_S = 0.25
GOVERN_WINDOW_S = 2.0


class Sim:
    """A fake vehicle (storage of ``autopilot``, ``capacity`` items) flying at ``time_scale``,
    optionally behind a lossy relay (``loss`` each way with duplicates and reordering, or the
    ``link`` faults of a script's [link] table); ``url`` is where a ground station connects.
    ``ftp`` False: an ArduPilot without MAVLink FTP (windows by the mission protocol)."""

    def __init__(self, autopilot: str, capacity: int, *, time_scale: float,
                 loss: float = 0.0, link: dict | None = None, script: dict | None = None,
                 signing_key: object = None, hostile: HostileScript | None = None,
                 flight_params: FlightParams | None = None, track_out: object = None,
                 ftp: bool = True) -> None:
        # the speed-up this machine can serve now: margins are asserted in flight seconds
        self._asked_scale = time_scale
        self._start_scale = fitted_time_scale(time_scale)
        port = free_port()
        fs = parse_script(script or {})
        fs = replace(fs, vehicle=replace(fs.vehicle, rerequest_s=0.3, give_up_s=3.0))
        self.vehicle = FakeVehicle(
            f"udpin:127.0.0.1:{port}", script=fs, fly=True, autostart=True,
            time_scale=self._start_scale, autopilot=autopilot, capacity_items=capacity,
            flight_params=flight_params or FlightParams(speed_mps=20.0, max_bank_deg=35.0),
            signing_key=signing_key, track_out=track_out, ftp=ftp).start()
        self.relay: LossyRelay | HostileRelay | None = None
        if hostile is not None:
            hport = free_port()
            self.relay = HostileRelay(hport, ("127.0.0.1", port), hostile).start()
            port = hport
        elif loss or link:
            lport = free_port()
            faults = parse_script({"seed": 7, "link": link or {"drop": loss, "duplicate": 0.05,
                                                               "reorder": 0.05}})
            self.relay = LossyRelay(lport, ("127.0.0.1", port), faults).start()
            port = lport
        self.url = f"udpout:127.0.0.1:{port}"
        self._flying_out = False
        self._stop = threading.Event()
        self._governor = threading.Thread(target=self._govern, name="sim-governor",
                                          daemon=True)
        self._governor.start()

    @property
    def time_scale(self) -> float:
        """The flight's speed-up now (the fake vehicle's clock)."""
        return float(self.vehicle.time_scale)

    def _govern(self) -> None:
        """Follow the machine's load in flight, never faster than fitted at the start: every
        GOVERN_S the speed-up is fitted again (``fitted_time_scale``) to the share of a core
        a runnable task got over the last GOVERN_WINDOW_S (``core_share`` of the machine's
        runnable tasks, sampled without a busy loop: one would take the GIL from the feed it
        measures for): lowered while that share is down, back up (to the start's) when it
        recovers. A suite run found the machine's load rising mid-flight (I11: the ArduPilot
        flight through the hostile link, fitted once at its start, ran out of store at x40);
        slowing only, the loaded suite took 1216 s instead of ~1000 s (L16)."""
        samples: list[int] = []
        n = max(1, round(GOVERN_WINDOW_S / GOVERN_S))
        while not self._stop.wait(GOVERN_S):
            running = runnable_tasks()
            if running is None:
                return
            samples = (samples + [running])[-n:]
            if self._flying_out or len(samples) < n:
                continue
            fit = min(self._start_scale,
                      fitted_time_scale(self._asked_scale, core_share(samples)))
            if fit != self.vehicle.time_scale:
                self.vehicle.time_scale = fit

    def wait_end(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            f = self.vehicle.flight
            if f is not None and (f.done or f.holding is not None or f.mode != "AUTO"):
                return
            time.sleep(0.1)
        raise AssertionError("the flight did not end in time")

    def fly_out(self, timeout_s: float) -> None:
        """``wait_end`` once the feed has finished (or died): nothing more is uploaded, so the
        rest of the flight has no deadline and is flown at ``FLY_OUT_SCALE`` (the fake's
        clock may change speed in flight, as SITL's SIM_SPEEDUP may), then the speed-up is
        put back. It is the same flight, checked item by item, in a fraction of the wall
        time: up to a whole store of items is left to fly after the last window."""
        self._flying_out = True
        scale = self.vehicle.time_scale
        self.vehicle.time_scale = max(scale, FLY_OUT_SCALE)
        try:
            self.wait_end(timeout_s)
        finally:
            self.vehicle.time_scale = scale
            self._flying_out = False

    def close(self) -> None:
        self._stop.set()
        self._governor.join(timeout=2.0)
        if self.relay is not None:
            self.relay.stop()
        self.vehicle.stop()


def flown_as_route(sim: Sim, route: list[MissionItem]) -> int:
    """Assert the vehicle flew the route's NAV items in order with no mode change, no hold
    and no mixed load; return how many it flew."""
    f = sim.vehicle.flight
    assert f is not None
    flown = [it for _, _, it in f.reached_items]
    want = [it for it in route[1:] if it.command in NAV]
    assert len(flown) <= len(want), _first_difference(flown, want)
    for k, (a, b) in enumerate(zip(want, flown, strict=False)):
        assert item_difference(replace(a, current=0), b) is None, f"flown item {k} differs"
    assert f.mode_changes == []
    assert sim.vehicle.mixed_loads == 0
    return len(flown)


def _first_difference(flown: list[MissionItem], want: list[MissionItem]) -> str:
    """Where the flown NAV items first leave the route's (for an assertion's message)."""
    k = next((k for k, (a, b) in enumerate(zip(want, flown, strict=False))
              if item_difference(replace(a, current=0), b) is not None), min(len(want), len(flown)))
    return (f"{len(flown)} NAV items flown, the route has {len(want)}; they differ from flown "
            f"item {k} on: flown {[(it.seq, it.lat_e7, it.lon_e7) for it in flown[k:k + 3]]}, "
            f"route {[(it.seq, it.lat_e7, it.lon_e7) for it in want[k:k + 3]]}")
