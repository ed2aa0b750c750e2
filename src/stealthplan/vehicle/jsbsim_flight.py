"""A mission flown by JSBSim's 6-DOF flight model, as an independent check of flyability.

The guidance is the fake vehicle's (``Flight``: ArduPlane-style L1 over the ground, waypoint
turn distance); what differs is the aircraft. Instead of the paper's point mass (eq. 1), a
JSBSim airframe (J3Cub by default, whose ~25 m/s slow cruise fits the shipped missions) is
flown by three loops that stand in for ArduPlane's:

- lateral: the L1 acceleration becomes a bank command ``atan(u / g)`` (eq. 3, clipped to the
  bank limit), held by a PID on roll with roll-rate damping; a yaw damper on the rudder keeps
  the turn coordinated;
- longitudinal, TECS-like: throttle closes the total specific energy error (height and speed),
  pitch the energy balance, and an elevator loop holds the pitch.

JSBSim's own atmosphere carries the wind (steady, plus Dryden turbulence for gusts). The
flight starts airborne over home at the first altitude the mission asks for, lined up with
the first leg: JSBSim's ground handling and the takeoff roll are not flown, since the plan's
checks concern the route, not the runway.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence

from ..envelope import G_MPS2
from ..errors import ScenarioError
from ..mission import MissionItem
from ..wind import Wind
from .flight import Flight, FlightParams

FT_M = 0.3048
KT_MPS = 0.514444
DEFAULT_AIRCRAFT = "J3Cub"


def jsbsim_root() -> str:
    """JSBSim's data directory as the wheel ships it (aircraft/, engine/, systems/)."""
    import jsbsim

    return str(jsbsim.get_default_root_dir())


def available_aircraft(root: str | None = None) -> list[str]:
    """The aircraft models JSBSim can load from ``root`` (its shipped set by default)."""
    d = os.path.join(root or jsbsim_root(), "aircraft")
    return sorted(n for n in os.listdir(d)
                  if os.path.isfile(os.path.join(d, n, f"{n}.xml")))


class JSBSimFlight(Flight):
    """``Flight`` with JSBSim's 6-DOF dynamics in place of eq. 1's point mass."""

    def __init__(self, items: Sequence[MissionItem], params: FlightParams, *,
                 aircraft: str = DEFAULT_AIRCRAFT, wind: Wind | None = None,
                 start_seq: int | None = None,
                 on_load: Callable[[int], None] | None = None) -> None:
        import jsbsim

        super().__init__(items, params, start_seq=start_seq, wind=wind, on_load=on_load)
        names = available_aircraft()
        if aircraft not in names:
            raise ScenarioError(f"no JSBSim aircraft {aircraft!r}; available: "
                                f"{', '.join(names)}", file=None, key="--aircraft")
        jsbsim.FGJSBBase().debug_lvl = 0  # no banner on stdout (a class-wide setting)
        fdm = jsbsim.FGFDMExec(jsbsim_root())
        fdm.set_debug_level(0)
        if not fdm.load_model(aircraft):
            raise ScenarioError(f"JSBSim could not load {aircraft!r}", file=None,
                                key="--aircraft")
        self.aircraft = aircraft
        self.fdm = fdm
        self.fdm_dt_s = float(fdm.get_delta_t())
        # airborne over home at the first altitude the mission asks for, on the first leg
        self.alt_m = self._first_altitude()
        lat, lon = self.latlon()
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = self.alt_m / FT_M
        fdm["ic/psi-true-deg"] = self.heading_deg
        fdm["ic/vc-kts"] = self.v_mps / KT_MPS
        fdm["ic/gamma-deg"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm.do_trim(1)  # straight and level at the initial speed
        self._trim_throttle = float(fdm["fcs/throttle-cmd-norm"])
        self._trim_pitch_rad = float(fdm["attitude/theta-rad"])
        # the air mass moves from here on (set after the initial conditions, which reset it)
        we, wn = self.wind.east_north_mps
        fdm["atmosphere/wind-north-fps"] = wn / FT_M
        fdm["atmosphere/wind-east-fps"] = we / FT_M
        if self.wind.gust_mps > 0.0:
            fdm["atmosphere/turb-type"] = 3  # Milspec Dryden
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
                self.wind.gust_mps / FT_M)
            fdm["atmosphere/turbulence/milspec/severity"] = 3
        self._i_roll = 0.0
        self._i_energy = 0.0
        self._i_balance = 0.0
        self._read_state()
        self.track.clear()
        self._sample()

    def _first_altitude(self) -> float:
        for item in self.items[self.seq:]:
            if item.command != 178:  # MAV_CMD_DO_CHANGE_SPEED carries no altitude
                return self._target_alt(item)
        return self.home_alt_m

    def _read_state(self) -> None:
        f = self.fdm
        x, y = self.frame.from_wgs84(f["position/lat-geod-deg"], f["position/long-gc-deg"])
        self.x_m, self.y_m = float(x), float(y)
        self.alt_m = float(f["position/h-sl-ft"]) * FT_M
        psi = math.radians(float(f["attitude/psi-deg"]))  # true heading, from north
        self.phi_rad = (math.pi / 2 - psi) % (2 * math.pi)
        # JSBSim's roll is positive right wing down (a turn clockwise); Flight's bank follows
        # eq. 1's angle, positive counter-clockwise
        self.bank_rad = -float(f["attitude/phi-rad"])

    def ground_velocity(self) -> tuple[float, float]:
        f = self.fdm
        return (float(f["velocities/v-east-fps"]) * FT_M,
                float(f["velocities/v-north-fps"]) * FT_M)

    @property
    def airspeed_mps(self) -> float:
        return float(self.fdm["velocities/vt-fps"]) * FT_M

    def _integrate(self, u: float, want_alt: float, dt: float) -> None:
        """Fly ``dt`` seconds of JSBSim under the bank and energy loops (module docstring)."""
        f = self.fdm
        lim = math.radians(self.params.max_bank_deg)
        # the loops' small overshoot must stay inside the bank limit: aim 2.5 deg short of it
        bank_cmd = -max(-lim, min(lim, math.atan(u / G_MPS2)))  # in JSBSim's roll sense
        bank_cmd = max(-(lim - math.radians(2.5)), min(lim - math.radians(2.5), bank_cmd))
        climb_limit = self.params.climb_mps
        h_dt = self.fdm_dt_s
        for _ in range(max(1, round(dt / h_dt))):
            phi = float(f["attitude/phi-rad"])
            p = float(f["velocities/p-rad_sec"])
            r = float(f["velocities/r-rad_sec"])
            theta = float(f["attitude/theta-rad"])
            q = float(f["velocities/q-rad_sec"])
            h = float(f["position/h-sl-ft"]) * FT_M
            vt = float(f["velocities/vt-fps"]) * FT_M
            # roll: PID with rate damping
            e_roll = bank_cmd - phi
            if abs(e_roll) < 0.05:  # integrate near the command only (no wind-up in roll-in)
                self._i_roll = max(-0.2, min(0.2, self._i_roll + e_roll * h_dt))
            ail = 2.0 * e_roll + 0.8 * self._i_roll - 0.3 * p
            # yaw damper around the coordinated turn rate
            r_ref = G_MPS2 * math.tan(phi) / max(vt, 1.0) * math.cos(phi)
            rud = 1.0 * (r - r_ref)
            # TECS-like: a bounded height error (so the climb rate stays sane)
            dh = max(-climb_limit * 4.0, min(climb_limit * 4.0, want_alt - h))
            dv = self.v_mps - vt
            e_total = dh * G_MPS2 + self.v_mps * dv
            e_bal = dh * G_MPS2 - self.v_mps * dv
            self._i_energy = max(-200.0, min(200.0, self._i_energy + e_total * h_dt))
            self._i_balance = max(-500.0, min(500.0, self._i_balance + e_bal * h_dt))
            thr = self._trim_throttle + 0.004 * e_total + 0.0004 * self._i_energy
            theta_cmd = self._trim_pitch_rad + 0.002 * e_bal + 0.0001 * self._i_balance
            theta_cmd = max(-0.25, min(0.3, theta_cmd))
            ele = -(4.0 * (theta_cmd - theta) - 1.0 * q)
            f["fcs/aileron-cmd-norm"] = max(-1.0, min(1.0, ail))
            f["fcs/rudder-cmd-norm"] = max(-1.0, min(1.0, rud))
            f["fcs/elevator-cmd-norm"] = max(-1.0, min(1.0, ele))
            f["fcs/throttle-cmd-norm"] = max(0.0, min(1.0, thr))
            f.run()
        self._read_state()
