"""Bank-to-turn flight of an accepted mission (paper eq. 1) under L1 guidance.

``x' = v cos(phi)``, ``y' = v sin(phi)``, ``phi' = u / v`` with ``|u| <= g tan(max_bank)``
(eqs. 1 and 3; phi the heading from east, counter-clockwise). The lateral acceleration
command is the L1 law ``u = 2 v^2 sin(eta) / L1`` (eta: angle from the velocity to the
point L1 ahead on the current leg), clipped to the bank limit. No sockets, no clock: the
caller steps it.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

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

_NAV_TO_POINT = {MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LAND}
_ENDS_MISSION = {MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH}


@dataclass(frozen=True, kw_only=True)
class FlightParams(FlightEnvelope):
    """The flight envelope (speed, m/s, and bank limit, deg; no threshold: the vehicle flies
    its mission's altitudes) and guidance settings: L1 distance (m, default twice the minimum
    turn radius), acceptance radius (m, default the minimum turn radius), climb rate (m/s),
    integration step (s)."""

    l1_m: float | None = None
    acceptance_m: float | None = None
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


class Flight:
    """State of one flight through ``items`` (ArduPilot layout: seq 0 is home)."""

    def __init__(self, items: Sequence[MissionItem], params: FlightParams, *,
                 start_seq: int | None = None) -> None:
        if not items:
            raise ValueError("cannot fly an empty mission")
        self.items = list(items)
        self.params = params
        home = self.items[0]
        self.home_lat_deg, self.home_lon_deg = home.lat_deg, home.lon_deg
        self.home_alt_m = home.alt_m
        self.frame = LocalFrame.centred(self.home_lat_deg, self.home_lon_deg)
        self.xy = [self._local(it) for it in self.items]
        self.x_m, self.y_m = 0.0, 0.0
        self.alt_m = self.home_alt_m
        self.v_mps = params.speed_mps
        self.bank_rad = 0.0
        self.t_s = 0.0
        self.seq = start_seq if start_seq is not None else (1 if len(items) > 1 else 0)
        self.leg_start = (0.0, 0.0)
        self.done = False
        self.reached: list[int] = []
        self.max_bank_deg_seen = 0.0
        # launch heading: toward the first item away from home (a takeoff item placed at
        # home itself gives no direction; the launch is lined up with the first leg)
        first = next((q for q in self.xy[self.seq:]
                      if q is not None and math.hypot(q[0], q[1]) > 1.0), None)
        self.phi_rad = 0.0 if first is None else math.atan2(first[1], first[0])
        self.track: list[TrackPoint] = []
        self._sample()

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
        ))

    def _advance_seq(self) -> None:
        self.reached.append(self.seq)
        self.seq += 1
        if self.seq >= len(self.items):
            self.done = True

    def _target(self) -> tuple[float, float] | None:
        """The current leg's end point, skipping DO items and executing them."""
        while not self.done:
            item = self.items[self.seq]
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.v_mps = float(item.param2)
                self._advance_seq()
                continue
            if item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                return (0.0, 0.0)
            if item.command == MAV_CMD_NAV_TAKEOFF:
                return self.xy[self.seq]  # None: climb straight ahead
            if item.command in _NAV_TO_POINT and self.xy[self.seq] is not None:
                return self.xy[self.seq]
            self._advance_seq()  # nothing to fly to
        return None

    def step(self, dt_s: float) -> list[int]:
        """Advance ``dt_s`` seconds (in params.dt_s steps); return the seqs reached."""
        before = len(self.reached)
        t_end = self.t_s + dt_s
        while not self.done and self.t_s < t_end - 1e-9:
            self._step_once(min(self.params.dt_s, t_end - self.t_s))
        return self.reached[before:]

    def _step_once(self, dt: float) -> None:
        p = self.params
        target = self._target()
        if self.done:
            return
        item = self.items[self.seq]
        want_alt = self._target_alt(item)
        climb = max(-p.climb_mps * dt, min(p.climb_mps * dt, want_alt - self.alt_m))
        self.alt_m += climb
        v = self.v_mps
        r_min = p.turn_radius_m(v)
        l1 = p.l1_m if p.l1_m is not None else 2.0 * r_min
        accept = p.acceptance_m if p.acceptance_m is not None else r_min
        u = 0.0
        if target is None:  # takeoff without a position: climb on the current heading
            if abs(want_alt - self.alt_m) < 0.5:
                self.leg_start = (self.x_m, self.y_m)
                self._advance_seq()
        else:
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
            if dist <= accept or passed:
                self.leg_start = target
                self._advance_seq()
                if item.command in _ENDS_MISSION:
                    self.done = True
            else:
                if dist < l1 or leg <= 1e-6:
                    sx, sy = bx, by
                else:
                    ahead = math.sqrt(max(l1 * l1 - xtrack * xtrack, 0.0))
                    s_along = min(max(along, 0.0) + ahead, leg)
                    sx, sy = ax + tx * s_along, ay + ty * s_along
                los = math.atan2(sy - py, sx - px)
                eta = (los - self.phi_rad + math.pi) % (2 * math.pi) - math.pi
                s = math.copysign(1.0, eta) if abs(eta) > math.pi / 2 else math.sin(eta)
                u = 2.0 * v * v * s / l1
        umax = p.max_lateral_accel_mps2
        u = max(-umax, min(umax, u))
        self.bank_rad = math.atan(u / G_MPS2)  # eq. 3
        self.max_bank_deg_seen = max(self.max_bank_deg_seen, abs(math.degrees(self.bank_rad)))
        # eq. 1, integrated exactly over the step for constant u (an arc of a circle).
        dphi = u / v * dt
        if abs(dphi) > 1e-12:
            r = v / (u / v)
            self.x_m += r * (math.sin(self.phi_rad + dphi) - math.sin(self.phi_rad))
            self.y_m += -r * (math.cos(self.phi_rad + dphi) - math.cos(self.phi_rad))
        else:
            self.x_m += v * math.cos(self.phi_rad) * dt
            self.y_m += v * math.sin(self.phi_rad) * dt
        self.phi_rad = (self.phi_rad + dphi) % (2 * math.pi)
        self.t_s += dt
        if not self.track or self.t_s - self.track[-1].t_s >= 1.0 - 1e-9 or self.done:
            self._sample()


def write_track_csv(track: Sequence[TrackPoint], path: str | Path) -> None:
    """Flown track as CSV, one row per sample (SI units, degrees)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["t_s", "lat_deg", "lon_deg", "alt_m", "x_m", "y_m", "heading_deg",
                    "bank_deg", "speed_mps", "seq"])
        for p in track:
            w.writerow([f"{p.t_s:.2f}", f"{p.lat_deg:.8f}", f"{p.lon_deg:.8f}",
                        f"{p.alt_m:.2f}", f"{p.x_m:.2f}", f"{p.y_m:.2f}",
                        f"{p.heading_deg:.2f}", f"{p.bank_deg:.3f}", f"{p.speed_mps:.2f}",
                        p.seq])


def write_track_geojson(track: Sequence[TrackPoint], path: str | Path, *,
                        max_bank_deg: float | None = None) -> None:
    """Flown track as a GeoJSON Feature with a LineString [lon, lat, alt]."""
    coords = [[round(p.lon_deg, 8), round(p.lat_deg, 8), round(p.alt_m, 2)] for p in track]
    props: dict[str, object] = {
        "name": "flown track",
        "duration_s": track[-1].t_s if track else 0.0,
        "max_bank_deg": max((abs(p.bank_deg) for p in track), default=0.0),
    }
    if max_bank_deg is not None:
        props["bank_limit_deg"] = max_bank_deg
    feature = {"type": "Feature", "properties": props,
               "geometry": {"type": "LineString", "coordinates": coords}}
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
