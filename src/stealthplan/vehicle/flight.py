"""Bank-to-turn flight of an accepted mission (paper eq. 1) under L1 guidance.

``x' = v cos(phi)``, ``y' = v sin(phi)``, ``phi' = u / v`` with ``|u| <= g tan(max_bank)``
(eqs. 1 and 3; phi the heading from east, counter-clockwise), in an air mass that moves with
the wind. The lateral acceleration command is ArduPlane's L1 law ``u = 4 zeta^2 v_g^2
sin(eta) / L1`` with ``L1 = zeta * period * v_g / pi`` (eta: angle from the ground track to
the point L1 ahead on the current leg; v_g the ground speed), clipped to the bank limit.
No sockets, no clock: the caller steps it.

As ArduPilot's AP_Mission does, the flight keeps the active navigation command in RAM and reads
the next one from the stored mission only when that one completes (``items`` may be replaced or
rewritten in place under it: a new upload changes what comes next, not what is flown now), and
``set_current`` starts the given item at once from where the aircraft is. Besides AUTO it flies
LOITER (a circle of ``loiter_radius_m`` around the point where it was commanded) and RTL (to
home, then LOITER there), ArduPlane's modes 12 and 11.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..envelope import G_MPS2, FlightEnvelope
from ..geodesy import LocalFrame
from ..mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MissionItem,
)
from ..wind import Wind

_NAV_TO_POINT = {MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LAND}
_ENDS_MISSION = {MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH}
#: MAV_CMD_DO_JUMP: param1 the item to jump to, param2 the repeat count (-1 forever)
MAV_CMD_DO_JUMP = 177
#: AP_Mission gives up after this many jumps without a NAV command between them
_MAX_JUMPS_IN_A_ROW = 64


@dataclass(frozen=True, kw_only=True)
class FlightParams(FlightEnvelope):
    """The flight envelope (speed, m/s, and bank limit, deg; no threshold: the vehicle flies
    its mission's altitudes) and guidance settings. The L1 distance (m):
    fixed by ``l1_m``, else ArduPlane's ``NAVL1_PERIOD``/``NAVL1_DAMPING`` rule
    ``L1 = damping * period * v_g / pi`` (defaults 17 s, 0.75, with its gain 4 damping^2),
    else (``l1_period_s=None``) twice the minimum turn radius with Park's gain 2; WP_RADIUS
    (m, default the minimum turn radius over the ground); climb rate (m/s), step (s)."""

    l1_m: float | None = None
    acceptance_m: float | None = None
    l1_period_s: float | None = 17.0  # ArduPlane NAVL1_PERIOD default; None: 2 R_min
    l1_damping: float = 0.75
    climb_mps: float = 5.0
    dt_s: float = 0.05


@dataclass(frozen=True)
class TrackPoint:
    """One sample of the flown track."""

    t_s: float
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    bank_deg: float
    speed_mps: float
    seq: int
    mode: str = "AUTO"


#: ArduPlane custom modes (HEARTBEAT custom_mode) of the modes the fake flies.
PLANE_MODES = {"MANUAL": 0, "AUTO": 10, "RTL": 11, "LOITER": 12}


class Flight:
    """State of one flight through ``items`` (ArduPilot layout: seq 0 is home)."""

    def __init__(self, items: Sequence[MissionItem], params: FlightParams, *,
                 start_seq: int | None = None, wind: Wind | None = None,
                 on_load: Callable[[int], None] | None = None) -> None:
        if not items:
            raise ValueError("cannot fly an empty mission")
        self.items: Sequence[MissionItem] = items  # the stored mission, read as it is flown
        self.params = params
        self.wind = wind if wind is not None else Wind()
        self.on_load = on_load
        home = items[0]
        self.home_lat_deg, self.home_lon_deg = home.lat_deg, home.lon_deg
        self.home_alt_m = home.alt_m
        self.frame = LocalFrame.centred(self.home_lat_deg, self.home_lon_deg)
        self.x_m, self.y_m = 0.0, 0.0
        self.alt_m = self.home_alt_m
        self.v_mps = params.speed_mps
        self.bank_rad = 0.0
        self.t_s = 0.0
        self.seq = start_seq if start_seq is not None else (1 if len(items) > 1 else 0)
        self.leg_start = (0.0, 0.0)
        self.done = False
        self.mode = "AUTO"
        self.reached: list[int] = []
        #: (t_s, seq, item) of each NAV command completed, the item as it was flown
        self.reached_items: list[tuple[float, int, MissionItem]] = []
        #: (t_s, mode) at each mode change
        self.mode_changes: list[tuple[float, str]] = []
        #: past the last item: "done" (stop the flight), "rtl" (ArduPlane), "loiter" (PX4)
        self.mission_end = "done"
        #: whether a LOITER_UNLIM is flown as a hold (circle forever, in AUTO) rather than
        #: ending the flight; the seq of the hold being circled
        self.hold_loiter = False
        self.holding: int | None = None
        self._jump_runs: dict[int, int] = {}  # DO_JUMP seq -> times run (RAM, as AP_Mission)
        self.max_bank_deg_seen = 0.0
        # the active navigation command, held in RAM as AP_Mission's _nav_cmd is
        self._active: tuple[int, MissionItem, tuple[float, float] | None] | None = None
        self._loiter_centre = (0.0, 0.0)
        self._loiter_alt_m = self.home_alt_m
        # launch heading: toward the first item away from home (a takeoff item placed at
        # home itself gives no direction; the launch is lined up with the first leg)
        first = next((q for q in (self._local(it) for it in list(items)[self.seq:])
                      if q is not None and math.hypot(q[0], q[1]) > 1.0), None)
        self.phi_rad = 0.0 if first is None else math.atan2(first[1], first[0])
        self.track: list[TrackPoint] = []
        self._sample()

    @property
    def xy(self) -> list[tuple[float, float] | None]:
        """Local metres (from home) of the stored items (None: no position)."""
        return [self._local(it) for it in self.items]

    @property
    def min_turn_radius_m(self) -> float:
        return self.params.turn_radius_m(self.v_mps)

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT in flight (AP_Mission::set_current_cmd while running): drop the
        active command and start item ``seq`` now, its leg starting where the aircraft is."""
        if self.done:
            return
        self.seq = seq
        self._active = None
        self.holding = None
        self.leg_start = (self.x_m, self.y_m)

    def reload(self) -> None:
        """Forget the in-RAM command (a reboot): the current item is read again from storage."""
        self._active = None
        self.holding = None

    def _set_mode(self, mode: str) -> None:
        if mode != self.mode:
            self.mode_changes.append((self.t_s, mode))
        self.mode = mode

    def _mission_ended(self) -> None:
        """Past the last stored item: ArduPlane's exit_mission_callback flies RTL, PX4 loiters
        where it is; the legacy fake ends the flight."""
        if self.mission_end == "rtl":
            self._set_mode("RTL")
        elif self.mission_end == "loiter":
            self._start_loiter(self.x_m, self.y_m, self.alt_m)
        else:
            self.done = True

    def set_mode(self, mode: str) -> None:
        """Switch to ``mode`` ("AUTO", "LOITER", "RTL"); LOITER circles the current point."""
        if mode not in ("AUTO", "LOITER", "RTL"):
            raise ValueError(f"mode {mode!r} is not flown by the fake vehicle")
        if mode == "LOITER":
            self._start_loiter(self.x_m, self.y_m, self.alt_m)
        elif mode == "AUTO" and self.mode != "AUTO":
            self._active = None
            self.holding = None
            self.leg_start = (self.x_m, self.y_m)
        self._set_mode(mode)

    def _start_loiter(self, x: float, y: float, alt: float) -> None:
        self._set_mode("LOITER")
        self._loiter_centre = (x, y)
        self._loiter_alt_m = alt

    def _local(self, item: MissionItem) -> tuple[float, float] | None:
        if item.lat_e7 == 0 and item.lon_e7 == 0:
            return None
        x, y = self.frame.from_wgs84(item.lat_deg, item.lon_deg)
        return float(x), float(y)

    def _target_alt(self, item: MissionItem) -> float:
        if item.frame in (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return self.home_alt_m + item.alt_m
        return item.alt_m

    def latlon(self) -> tuple[float, float]:
        lat, lon = self.frame.to_wgs84(self.x_m, self.y_m)
        return float(lat), float(lon)

    @property
    def heading_deg(self) -> float:
        """Compass heading (deg clockwise from north) of the eq. 1 angle phi."""
        return (90.0 - math.degrees(self.phi_rad)) % 360.0

    def _sample(self) -> None:
        lat, lon = self.latlon()
        self.track.append(TrackPoint(
            t_s=self.t_s, x_m=self.x_m, y_m=self.y_m, lat_deg=lat, lon_deg=lon,
            alt_m=self.alt_m, heading_deg=self.heading_deg,
            bank_deg=math.degrees(self.bank_rad), speed_mps=self.v_mps, seq=self.seq,
            mode=self.mode,
        ))

    def _advance_seq(self) -> None:
        self.reached.append(self.seq)
        if self._active is not None and self._active[0] == self.seq:
            self.reached_items.append((self.t_s, self.seq, self._active[1]))
        self.seq += 1
        self._active = None
        if self.seq >= len(self.items):
            self._mission_ended()

    def _target(self) -> tuple[float, float] | None:
        """The active leg's end point. A new one is read from storage (DO items on the way
        executed) only when the previous one completed or set_current dropped it."""
        jumps = 0
        while not self.done and self.mode == "AUTO":
            if self._active is not None and self._active[0] == self.seq:
                item, xy = self._active[1], self._active[2]
                if item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                    return (0.0, 0.0)
                return xy  # None only for a takeoff: climb straight ahead
            if self.seq >= len(self.items):
                self._mission_ended()
                break
            item = self.items[self.seq]
            if self.on_load is not None:
                self.on_load(self.seq)
            if item.command == MAV_CMD_DO_JUMP:
                runs = self._jump_runs.get(self.seq, 0)
                target = int(item.param1)
                jumps += 1
                if jumps > _MAX_JUMPS_IN_A_ROW or not 0 <= target < len(self.items):
                    self._mission_ended()
                    break
                if item.param2 < 0 or runs < int(item.param2):
                    self._jump_runs[self.seq] = runs + 1
                    self.seq = target
                else:
                    self.seq += 1
                continue
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.v_mps = float(item.param2)
                self._advance_seq()
                continue
            xy = self._local(item)
            if (item.command in (MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF)
                    or (item.command in _NAV_TO_POINT and xy is not None)):
                self._active = (self.seq, item, xy)
                continue
            self._advance_seq()  # nothing to fly to
        return None

    def step(self, dt_s: float) -> list[int]:
        """Advance ``dt_s`` seconds (in params.dt_s steps); return the seqs reached."""
        before = len(self.reached)
        t_end = self.t_s + dt_s
        while not self.done and self.t_s < t_end - 1e-9:
            self._step_once(min(self.params.dt_s, t_end - self.t_s))
        return self.reached[before:]

    def ground_velocity(self) -> tuple[float, float]:
        """Velocity over the ground (east, north), m/s: airspeed along the heading plus wind."""
        we, wn = self.wind.east_north_mps
        return (self.v_mps * math.cos(self.phi_rad) + we,
                self.v_mps * math.sin(self.phi_rad) + wn)

    def _ground(self) -> tuple[float, float]:
        """Ground speed (m/s) and course (rad from east, counter-clockwise)."""
        if self.wind.calm:
            return self.v_mps, self.phi_rad
        gx, gy = self.ground_velocity()
        return math.hypot(gx, gy), math.atan2(gy, gx)

    def _l1(self, vg: float) -> tuple[float, float]:
        """The L1 distance (m) and gain at ground speed ``vg`` (FlightParams' rule)."""
        p = self.params
        if p.l1_m is not None:
            return p.l1_m, 2.0
        if p.l1_period_s is not None:  # AP_L1_Control: 0.3183099 * damping * period * v_g
            return max(p.l1_damping * p.l1_period_s * vg / math.pi, 1.0), 4.0 * p.l1_damping**2
        return 2.0 * self.params.turn_radius_m(vg), 2.0

    def _toward(self, sx: float, sy: float, vg: float, course: float) -> float:
        """The L1 lateral acceleration (m/s^2) toward the point (sx, sy) (eq. 3's u)."""
        l1, k = self._l1(vg)
        los = math.atan2(sy - self.y_m, sx - self.x_m)
        eta = (los - course + math.pi) % (2 * math.pi) - math.pi
        s = math.copysign(1.0, eta) if abs(eta) > math.pi / 2 else math.sin(eta)
        return k * vg * vg * s / l1

    def _next_turn_deg(self, target: tuple[float, float]) -> float:
        """Turn at ``target`` onto the leg after it (deg, 0..180); 90 where none follows."""
        ax, ay = self.leg_start
        bx, by = target
        order = list(range(self.seq + 1, len(self.items)))
        for i, k in enumerate(order):
            if self.items[k].command == MAV_CMD_DO_JUMP and 0 < int(self.items[k].param1) <= k:
                order = order[:i] + list(range(int(self.items[k].param1), k))
                break
        for k in order:
            item = self.items[k]
            nxt: tuple[float, float] | None
            if item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                nxt = (0.0, 0.0)
            elif item.command in _NAV_TO_POINT:
                nxt = self._local(item)
            else:
                continue
            if nxt is None:
                continue
            h1 = math.atan2(by - ay, bx - ax)
            h2 = math.atan2(nxt[1] - by, nxt[0] - bx)
            return abs(math.degrees((h2 - h1 + math.pi) % (2 * math.pi) - math.pi))
        return 90.0

    def _step_once(self, dt: float) -> None:
        if self.mode != "AUTO":
            self._step_mode(dt)
            return
        if self.holding is not None:
            self._step_hold(dt)
            return
        cmd = self._guidance()
        if cmd is None:
            return
        u, want_alt = cmd
        self._fly(u, want_alt, dt)

    def _guidance(self) -> tuple[float, float] | None:
        """ArduPlane-style L1 guidance in AUTO: the lateral acceleration (m/s^2) and the
        altitude (m) to hold now, or None when there is nothing to fly.

        ``u = K v_g^2 sin(eta) / L1`` over the ground (eta from the ground track to the point
        L1 ahead on the leg); a waypoint counts as reached at the finish line, or within
        ArduPlane's ``turn_distance``: min(WP_RADIUS, L1), scaled by turn angle / 90 below 90
        degrees (AP_L1_Control::turn_distance).
        """
        p = self.params
        target = self._target()
        if self.done or self._active is None:
            return None
        item = self._active[1]
        want_alt = self._target_alt(item)
        vg, course = self._ground()
        r_min = p.turn_radius_m(vg)
        l1, _ = self._l1(vg)
        wp_radius = p.acceptance_m if p.acceptance_m is not None else r_min
        if target is None:  # takeoff without a position: climb on the current heading
            if abs(want_alt - self.alt_m) < 0.5:
                self.leg_start = (self.x_m, self.y_m)
                self._advance_seq()
            return 0.0, want_alt
        ax, ay = self.leg_start
        bx, by = target
        dx, dy = bx - ax, by - ay
        leg = math.hypot(dx, dy)
        px, py = self.x_m, self.y_m
        dist = math.hypot(bx - px, by - py)
        if leg > 1e-6:
            tx, ty = dx / leg, dy / leg
            along = (px - ax) * tx + (py - ay) * ty
            xtrack = -(px - ax) * ty + (py - ay) * tx
            passed = along >= leg
        else:
            tx, ty, along, xtrack, passed = 0.0, 0.0, 0.0, 0.0, False
        accept = min(wp_radius, l1) * min(self._next_turn_deg(target), 90.0) / 90.0
        if (dist <= accept or passed) and self.hold_loiter \
                and item.command == MAV_CMD_NAV_LOITER_UNLIM:
            # a hold: circle it in AUTO until told otherwise (it never completes)
            self.holding = self.seq
            self._loiter_centre = target
            self._loiter_alt_m = want_alt
            return 0.0, want_alt
        if dist <= accept or passed:
            self.leg_start = target
            self._advance_seq()
            if item.command in _ENDS_MISSION:
                self.done = True
            return 0.0, want_alt
        if dist < l1 or leg <= 1e-6:
            sx, sy = bx, by
        else:
            ahead = math.sqrt(max(l1 * l1 - xtrack * xtrack, 0.0))
            s_along = min(max(along, 0.0) + ahead, leg)
            sx, sy = ax + tx * s_along, ay + ty * s_along
        return self._toward(sx, sy, vg, course), want_alt

    def _step_hold(self, dt: float) -> None:
        """LOITER_UNLIM in AUTO: the circle of its param3 radius (1.5 R_min if 0)."""
        assert self._active is not None
        item = self._active[1]
        vg, course = self._ground()
        r_min = self.params.turn_radius_m(vg)
        l1, _ = self._l1(vg)
        radius = max(abs(item.param3), r_min) if item.param3 else 1.5 * r_min
        cx, cy = self._loiter_centre
        ang = math.atan2(self.y_m - cy, self.x_m - cx)
        ahead = ang + min(l1 / radius, math.pi / 2)
        tx, ty = cx + radius * math.cos(ahead), cy + radius * math.sin(ahead)
        self._fly(self._toward(tx, ty, vg, course), self._loiter_alt_m, dt)

    def _step_mode(self, dt: float) -> None:
        """LOITER: L1 on a circle around the loiter point; RTL: to home, then LOITER."""
        vg, course = self._ground()
        r_min = self.params.turn_radius_m(vg)
        l1, _ = self._l1(vg)
        if self.mode == "RTL":
            want_alt = self.home_alt_m + max(self.alt_m - self.home_alt_m, 0.0)
            tx, ty = 0.0, 0.0
            if math.hypot(self.x_m, self.y_m) <= 2.0 * r_min:
                self._start_loiter(0.0, 0.0, self.alt_m)
        else:
            want_alt = self._loiter_alt_m
        if self.mode == "LOITER":
            # the point L1 ahead on a circle of radius 1.5 R_min, counter-clockwise
            cx, cy = self._loiter_centre
            radius = 1.5 * r_min
            ang = math.atan2(self.y_m - cy, self.x_m - cx)
            ahead = ang + min(l1 / radius, math.pi / 2)
            tx, ty = cx + radius * math.cos(ahead), cy + radius * math.sin(ahead)
        self._fly(self._toward(tx, ty, vg, course), want_alt, dt)

    def _fly(self, u: float, want_alt: float, dt: float) -> None:
        """One step under the command ``u`` (clipped to the bank limit) toward ``want_alt``."""
        umax = self.params.max_lateral_accel_mps2
        self._integrate(max(-umax, min(umax, u)), want_alt, dt)
        self.max_bank_deg_seen = max(self.max_bank_deg_seen, abs(math.degrees(self.bank_rad)))
        self.t_s += dt
        if not self.track or self.t_s - self.track[-1].t_s >= 1.0 - 1e-9 or self.done:
            self._sample()

    def integrate(self, lateral_accel_mps2: float, alt_m: float, dt_s: float) -> None:
        """Paper eq. 1 alone over ``dt_s`` under a fixed lateral command (no guidance, no
        mission): the model as tests and studies drive it."""
        self._integrate(lateral_accel_mps2, alt_m, dt_s)

    def _integrate(self, u: float, want_alt: float, dt: float) -> None:
        """Paper eq. 1 over one step in the moving air mass: bank ``atan(u / g)`` (eq. 3),
        the heading turning at ``u / v`` relative to the air, the air mass drifting with the
        wind. Exact for a constant command: an arc in the air plus the wind's drift."""
        p = self.params
        climb = max(-p.climb_mps * dt, min(p.climb_mps * dt, want_alt - self.alt_m))
        self.alt_m += climb
        v = self.v_mps
        self.bank_rad = math.atan(u / G_MPS2)  # eq. 3
        dphi = u / v * dt
        if abs(dphi) > 1e-12:
            r = v / (u / v)
            self.x_m += r * (math.sin(self.phi_rad + dphi) - math.sin(self.phi_rad))
            self.y_m += -r * (math.cos(self.phi_rad + dphi) - math.cos(self.phi_rad))
        else:
            self.x_m += v * math.cos(self.phi_rad) * dt
            self.y_m += v * math.sin(self.phi_rad) * dt
        if not self.wind.calm:
            we, wn = self.wind.east_north_mps
            self.x_m += we * dt
            self.y_m += wn * dt
        self.phi_rad = (self.phi_rad + dphi) % (2 * math.pi)
