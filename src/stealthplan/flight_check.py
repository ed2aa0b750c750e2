"""The planner's own checks run on a flown track: did the aircraft really fly the plan?

A track (from the fake vehicle's point mass or from JSBSim) passes when every sample up to the
last planned waypoint lies over flyable terrain and outside every radar's high-risk coverage,
the bank never exceeds the limit, and the goal is reached. The cross-track error against the
planned polyline (home + waypoints) is reported, with the stretches where it exceeded the
corridor the planner kept clear (``mission.track_margin_m``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .arrays import FloatArray
from .pipeline import World
from .vehicle.flight import TrackPoint


@dataclass(frozen=True)
class CorridorExit:
    """One stretch of the track further from the plan than the corridor's half-width."""

    t_start_s: float
    t_end_s: float
    x_m: float
    y_m: float
    max_cross_track_m: float


@dataclass(frozen=True)
class TrackCheck:
    """What a flown track did against the plan (metres, degrees, seconds)."""

    points: int
    unflyable_points: int
    coverage_points: int
    max_bank_deg: float
    bank_limit_deg: float
    goal_miss_m: float
    goal_radius_m: float
    cross_track_mean_m: float
    cross_track_p95_m: float
    cross_track_max_m: float
    corridor_half_width_m: float
    corridor_exits: tuple[CorridorExit, ...]
    first_fault_xy_m: tuple[float, float] | None

    @property
    def ok(self) -> bool:
        """Over flyable terrain, out of coverage, within the bank limit, at the goal."""
        return (self.unflyable_points == 0 and self.coverage_points == 0
                and self.max_bank_deg <= self.bank_limit_deg + 1e-9
                and self.goal_miss_m <= self.goal_radius_m)

    def as_dict(self) -> dict[str, object]:
        return {
            "ok": self.ok, "points": self.points,
            "unflyable_points": self.unflyable_points, "coverage_points": self.coverage_points,
            "max_bank_deg": round(self.max_bank_deg, 3), "bank_limit_deg": self.bank_limit_deg,
            "goal_miss_m": round(self.goal_miss_m, 2),
            "goal_radius_m": round(self.goal_radius_m, 2),
            "cross_track_m": {"mean": round(self.cross_track_mean_m, 2),
                              "p95": round(self.cross_track_p95_m, 2),
                              "max": round(self.cross_track_max_m, 2)},
            "corridor_half_width_m": self.corridor_half_width_m,
            "corridor_exits": [
                {"t_start_s": round(e.t_start_s, 1), "t_end_s": round(e.t_end_s, 1),
                 "x_m": round(e.x_m, 1), "y_m": round(e.y_m, 1),
                 "max_cross_track_m": round(e.max_cross_track_m, 1)}
                for e in self.corridor_exits],
        }


def distance_to_polyline(p: FloatArray, poly: FloatArray) -> FloatArray:
    """Distance (m) of each point in ``p`` (n x 2) to the polyline ``poly`` (k x 2)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    l2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / l2, 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.asarray(np.hypot(*(p[:, None, :] - proj).transpose(2, 0, 1)).min(axis=1))


def check_track(track: Sequence[TrackPoint], world: World, planned_xy_m: FloatArray, *,
                last_seq: int, bank_limit_deg: float, goal_radius_m: float,
                corridor_half_width_m: float) -> TrackCheck:
    """Check the samples of ``track`` flown up to mission item ``last_seq`` (the last planned
    waypoint; what follows, e.g. RTL, is not planned) against ``world``'s grids."""
    pts = [p for p in track if p.seq <= last_seq]
    if not pts:
        raise ValueError("the track holds no sample of the planned part of the mission")
    terrain = world.terrain
    x, y = terrain.frame.from_wgs84([p.lat_deg for p in pts], [p.lon_deg for p in pts])
    xy = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    rows, cols = terrain.shape
    cell = terrain.cell_size_m
    r = np.floor(rows - xy[:, 1] / cell).astype(int).clip(0, rows - 1)
    c = np.floor(xy[:, 0] / cell).astype(int).clip(0, cols - 1)
    unflyable = ~world.flyable[r, c]
    covered = world.risk.high_risk[r, c]
    fault = unflyable | covered
    xte = distance_to_polyline(xy, np.asarray(planned_xy_m, float))
    exits: list[CorridorExit] = []
    out = xte > corridor_half_width_m
    k = 0
    while k < len(pts):
        if not out[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(pts) and out[j + 1]:
            j += 1
        m = k + int(np.argmax(xte[k:j + 1]))
        exits.append(CorridorExit(t_start_s=pts[k].t_s, t_end_s=pts[j].t_s,
                                  x_m=float(xy[m, 0]), y_m=float(xy[m, 1]),
                                  max_cross_track_m=float(xte[m])))
        k = j + 1
    goal = np.asarray(world.goal_xy_m, float)
    first = int(np.argmax(fault)) if fault.any() else None
    return TrackCheck(
        points=len(pts), unflyable_points=int(unflyable.sum()),
        coverage_points=int(covered.sum()),
        max_bank_deg=max(abs(p.bank_deg) for p in track), bank_limit_deg=bank_limit_deg,
        goal_miss_m=float(np.hypot(*(xy - goal).T).min()), goal_radius_m=goal_radius_m,
        cross_track_mean_m=float(xte.mean()), cross_track_p95_m=float(np.percentile(xte, 95)),
        cross_track_max_m=float(xte.max()), corridor_half_width_m=corridor_half_width_m,
        corridor_exits=tuple(exits),
        first_fault_xy_m=None if first is None else (float(xy[first, 0]), float(xy[first, 1])),
    )
