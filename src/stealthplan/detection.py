"""The chance of being seen along a route (SPEC section 3, "Detection probability").

The paper stops at exposure in metres (eq. 9); its references on tracking probability point at
what a crew asks, the probability of detection. Per radar i and look k, a Swerling I target
with single-look SNR ``S`` is detected with probability ``P_d = pfa^(1 / (1 + S))`` (the
closed form for a fluctuating target against a square-law detector with threshold set by the
false-alarm probability pfa). ``S_i(p) = S0 V_i(p) (R_max_i / R_i(p))^4`` (times
sigma / sigma_ref where an RCS table applies), the same received-energy ratio as eq. 8's risk,
and ``S0 = ln(pfa) / ln(0.5) - 1`` puts ``P_d(R_max) = 0.5``. Radar i looks every
``scan_period_s`` T_i (t_k = k T_i, t_k <= the flight time) while the aircraft flies the
waypoint polyline at ``speed_mps`` from its first NAV_WAYPOINT, distances over the ground;
``P_i = 1 - prod_k (1 - P_d,k)`` and ``P_detect = 1 - prod_i (1 - P_i)``: looks and radars
independent. V_i is the risk field's terrain line of sight at the look's cell (the V_i of
eq. 9, viewshed.py), alpha_i (a planning weight) plays no part.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .arrays import BoolArray, FloatArray
from .radar import MIN_RANGE_M, RiskField
from .rcs import aspect_deg, elevation_deg
from .wind import Wind

if TYPE_CHECKING:
    from .rcs import RcsTable


DEFAULT_PFA = 1e-6
DEFAULT_SCAN_PERIOD_S = 10.0
#: Relative slack on the last look time, so a flight time that is a whole number of scan
#: periods (as computed in floating point) keeps its last look.
_LOOK_SLACK = 1e-9


@dataclass(frozen=True)
class Sensor:
    """A radar's detection parameters: false-alarm probability per look and scan period."""

    pfa: float = DEFAULT_PFA
    scan_period_s: float = DEFAULT_SCAN_PERIOD_S

    def __post_init__(self) -> None:
        if not 0.0 < self.pfa < 1.0:
            raise ValueError(f"invalid value for 'pfa'; must be in (0, 1), got {self.pfa}")
        if not (self.scan_period_s > 0.0 and math.isfinite(self.scan_period_s)):
            raise ValueError("invalid value for 'scan_period_s'; must be > 0, got "
                             f"{self.scan_period_s}")


def reference_snr(pfa: float) -> float:
    """S0 = ln(pfa) / ln(0.5) - 1: the single-look SNR at R_max, where P_d = 0.5 (Swerling I)."""
    return math.log(pfa) / math.log(0.5) - 1.0


def swerling1_pd(snr: npt.ArrayLike, pfa: float) -> FloatArray:
    """Swerling I single-look detection probability ``pfa^(1 / (1 + S))`` (S >= 0, linear)."""
    s = np.asarray(snr, dtype=np.float64)
    out: FloatArray = np.exp(math.log(pfa) / (1.0 + s))  # S = inf gives exp(-0) = 1
    return out


def cumulative_probability(p: npt.ArrayLike) -> float:
    """``1 - prod(1 - p)``: at least one success in independent trials, accurate for small p."""
    q = np.asarray(p, dtype=np.float64)
    if q.size == 0:
        return 0.0
    with np.errstate(divide="ignore"):
        log_miss = float(np.sum(np.log1p(-q)))
    return float(-math.expm1(log_miss))


@dataclass(frozen=True, eq=False)
class Looks:
    """Where the aircraft is at each look of one scan period: ``t_s`` = k T (k = 0, 1, ...),
    ``distance_m`` along the polyline over the ground, ``xy_m`` (looks x 2), the leg's
    ``heading_rad`` (atan2 of the leg's north over east component) at each look."""

    t_s: FloatArray
    distance_m: FloatArray
    xy_m: FloatArray
    heading_rad: FloatArray


def look_schedule(polyline_xy_m: npt.ArrayLike, *, speed_mps: float,
                  scan_period_s: float, wind: Wind | None = None) -> Looks:
    """Positions at t_k = k T along ``polyline_xy_m`` flown at ``speed_mps`` from its first
    vertex, for every t_k <= its flight time (length over the ground / speed). In a steady
    ``wind`` each leg is flown at its own ground speed (``speed_mps`` is then the airspeed,
    the aircraft crabbing to hold the leg's course; issue 17)."""
    xy = np.asarray(polyline_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        raise ValueError("the polyline has no vertices")
    if not speed_mps > 0.0:
        raise ValueError(f"invalid value for 'speed_mps'; must be > 0, got {speed_mps}")
    if not scan_period_s > 0.0:
        raise ValueError(f"invalid value for 'scan_period_s'; must be > 0, got {scan_period_s}")
    if len(xy) > 1:  # repeated vertices make zero-length legs with no heading
        keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])
        xy = xy[keep]
    legs = np.diff(xy, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(legs[:, 0], legs[:, 1]))])
    if wind is None or wind.speed_mps == 0.0 or len(legs) == 0:
        flight_s = float(cum[-1]) / speed_mps
        n = int(math.floor(flight_s / scan_period_s * (1.0 + _LOOK_SLACK) + _LOOK_SLACK)) + 1
        t = np.arange(n, dtype=np.float64) * scan_period_s
        s = np.minimum(t * speed_mps, cum[-1])
    else:
        course = np.degrees(np.arctan2(legs[:, 0], legs[:, 1]))  # compass, from north
        vg = np.array([wind.ground_speed_mps(speed_mps, float(c)) for c in course])
        cum_t = np.concatenate([[0.0], np.cumsum(np.diff(cum) / vg)])
        flight_s = float(cum_t[-1])
        n = int(math.floor(flight_s / scan_period_s * (1.0 + _LOOK_SLACK) + _LOOK_SLACK)) + 1
        t = np.arange(n, dtype=np.float64) * scan_period_s
        s = np.interp(np.minimum(t, flight_s), cum_t, cum)
    pts = np.column_stack([np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1])])
    if len(legs) == 0:
        heading = np.zeros(n)
    else:
        leg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(legs) - 1)
        heading = np.arctan2(legs[leg, 1], legs[leg, 0])
    return Looks(t_s=t, distance_m=s, xy_m=pts, heading_rad=heading)


def look_snr(looks: Looks, z_m: npt.ArrayLike, visible: npt.ArrayLike, *, radar_xy_m:
             tuple[float, float], antenna_alt_m: float, range_m: float, pfa: float,
             rcs: RcsTable | None = None) -> FloatArray:
    """Single-look SNR ``S0 V (R_max / R)^4`` (x sigma / sigma_ref) at each look, R the 3-D range
    from the antenna to the aircraft at altitude ``z_m`` (clamped at MIN_RANGE_M, as the risk)."""
    x, y = looks.xy_m[:, 0], looks.xy_m[:, 1]
    dx = x - radar_xy_m[0]
    dy = y - radar_xy_m[1]
    dz = np.asarray(z_m, dtype=np.float64) - antenna_alt_m
    r2 = np.maximum(dx * dx + dy * dy + dz * dz, MIN_RANGE_M * MIN_RANGE_M)
    q = range_m * range_m / r2
    snr = reference_snr(pfa) * q * q
    if rcs is not None:
        # eq. 2 as the exposure has it (rcs.radar_sigma_ratio): aspect theta - psi + pi, theta
        # the radar-to-aircraft azimuth; elevation the line of sight from the antenna to the
        # aircraft (not the pitch: not zero in level flight); a polyline leg is straight, so
        # the bank is zero
        aspect = aspect_deg(np.arctan2(dy, dx), looks.heading_rad)
        phi = elevation_deg(np.hypot(dx, dy), dz)
        snr = snr * rcs.ratio(aspect, 0.0, elevation_deg=phi)
    out: FloatArray = np.where(np.asarray(visible, dtype=bool), snr, 0.0)
    return out


def look_pd(looks: Looks, z_m: npt.ArrayLike, visible: npt.ArrayLike, *,
            radar_xy_m: tuple[float, float], antenna_alt_m: float, range_m: float, pfa: float,
            rcs: RcsTable | None = None) -> FloatArray:
    """P_d per look: ``pfa^(1 / (1 + S))`` where the radar sees the aircraft, else 0."""
    snr = look_snr(looks, z_m, visible, radar_xy_m=radar_xy_m, antenna_alt_m=antenna_alt_m,
                   range_m=range_m, pfa=pfa, rcs=rcs)
    out: FloatArray = np.where(np.asarray(visible, dtype=bool), swerling1_pd(snr, pfa), 0.0)
    return out


def packed_bits_at(bits: npt.NDArray[np.uint8], flat_index: npt.ArrayLike) -> BoolArray:
    """Bits of an ``np.packbits`` row (big-endian bit order) at flat cell indices."""
    idx = np.asarray(flat_index, dtype=np.int64)
    out: BoolArray = ((bits[idx >> 3] >> (7 - (idx & 7)).astype(np.uint8)) & 1).astype(bool)
    return out


def flat_cells(risk: RiskField, xy_m: FloatArray) -> npt.NDArray[np.int64]:
    """Flat index of each point's cell on the risk grid (clamped to the grid, as the risk)."""
    rows, cols = risk.terrain.shape
    r, c = risk.terrain.cell_of(xy_m[:, 0], xy_m[:, 1])
    out: npt.NDArray[np.int64] = (np.clip(r, 0, rows - 1) * cols
                                  + np.clip(c, 0, cols - 1)).astype(np.int64)
    return out


@dataclass(frozen=True, eq=False)
class RadarLooks:
    """One radar's looks at the route: distance along it (m) and P_d of each look."""

    distance_m: FloatArray
    pd: FloatArray

    @property
    def p_detect(self) -> float:
        """P_i = 1 - prod_k (1 - P_d,k)."""
        return cumulative_probability(self.pd)


@dataclass(frozen=True, eq=False)
class RouteDetection:
    """Detection probability of a route: in total, per radar, and the looks behind them."""

    p_detect: float
    per_radar: tuple[float, ...]
    looks: tuple[RadarLooks, ...]

    def profile(self, distance_m: npt.ArrayLike) -> FloatArray:
        """Cumulative P_detect after the looks up to each distance along the route (m)."""
        d = np.asarray(distance_m, dtype=np.float64)
        log_miss = np.zeros(d.shape)
        with np.errstate(divide="ignore"):
            for lk in self.looks:
                if lk.pd.size == 0:
                    continue
                cum = np.cumsum(np.log1p(-lk.pd))
                k = np.searchsorted(lk.distance_m, d, side="right")
                log_miss = log_miss + np.where(k > 0, cum[np.maximum(k - 1, 0)], 0.0)
        out: FloatArray = -np.expm1(log_miss)
        return out


def combine(per_radar: Sequence[float]) -> float:
    """P_detect = 1 - prod_i (1 - P_i)."""
    return cumulative_probability(np.asarray(per_radar, dtype=np.float64))


def route_detection(polyline_xy_m: npt.ArrayLike, risk: RiskField, *, speed_mps: float,
                    sensors: Sequence[Sensor] | None = None,
                    rcs: RcsTable | None = None, wind: Wind | None = None) -> RouteDetection:
    """P_detect of the waypoint polyline flown at ``speed_mps`` against ``risk``'s radars, V_i
    from its line of sight, the altitude z(p) from its flight-altitude grid (SPEC section 3).
    ``sensors`` gives each radar's pfa and scan period (default: 1e-6 and 10 s)."""
    radars = risk.radars
    sens = tuple(sensors) if sensors is not None else tuple(Sensor() for _ in radars)
    if len(sens) != len(radars):
        raise ValueError(f"{len(sens)} sensors for {len(radars)} radars")
    schedules: dict[float, tuple[Looks, FloatArray, npt.NDArray[np.int64]]] = {}
    out: list[RadarLooks] = []
    for i, (r, s) in enumerate(zip(radars, sens, strict=True)):
        if s.scan_period_s not in schedules:
            lk = look_schedule(polyline_xy_m, speed_mps=speed_mps, scan_period_s=s.scan_period_s,
                               wind=wind)
            schedules[s.scan_period_s] = (lk, risk.altitude_at(lk.xy_m[:, 0], lk.xy_m[:, 1]),
                                          flat_cells(risk, lk.xy_m))
        lk, z, flat = schedules[s.scan_period_s]
        vis = risk.visible_at(i, flat) if r.masking else np.ones(len(flat), bool)
        pd = look_pd(lk, z, vis, radar_xy_m=(r.x_m, r.y_m), antenna_alt_m=risk.antenna_alt_m[i],
                     range_m=r.range_m, pfa=s.pfa, rcs=rcs)
        out.append(RadarLooks(distance_m=lk.distance_m, pd=pd))
    per = tuple(lk.p_detect for lk in out)
    return RouteDetection(p_detect=combine(per), per_radar=per, looks=tuple(out))
