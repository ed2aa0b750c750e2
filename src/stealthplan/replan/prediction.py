"""Where the vehicle will be (issue 14): dead reckoning along the route it flies, the kept
head of its mission and the splice of the new route after it, and the first new waypoint
ahead of it at the switch. Pure geometry in the planner's local frame: no link, no clock."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..arrays import FloatArray
from ..errors import LinkError, NoPathError
from ..link.telemetry import VehicleState
from ..mission import MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_WAYPOINT, MissionItem
from .session import Departure, Planner


def positions(planner: Planner, items: Sequence[MissionItem]) -> list[tuple[int, FloatArray]]:
    """(seq, local xy) of the items that fly to a position (home and DO items left out)."""
    frame = planner.world.terrain.frame
    out = []
    for it in items:
        if it.seq == 0 or it.command not in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM,
                                             MAV_CMD_NAV_LAND):
            continue
        if it.lat_e7 == 0 and it.lon_e7 == 0:
            continue
        x, y = frame.point_from_wgs84(it.lat_deg, it.lon_deg)
        out.append((it.seq, np.array([x, y], dtype=np.float64)))
    return out


@dataclass(frozen=True)
class Prediction:
    """Where the vehicle is predicted to be when the new mission is on board: local metres,
    course, the vehicle seconds ahead, and j, the first old item that may be replaced."""

    departure: Departure
    ahead_s: float
    keep_items: int
    leg_seq: int  # the old item the vehicle flies toward at the departure


def predict(planner: Planner, state: VehicleState, old: Sequence[MissionItem], *,
            latency_s: float, margin_s: float) -> Prediction:
    """Dead-reckon ``latency_s`` (our seconds, times the vehicle's clock rate) along the
    route the vehicle flies (its position, then its mission's waypoints from the current
    item); without a mission ahead, straight along the velocity. ``keep_items`` covers what
    it can reach in ``latency_s + margin_s`` plus a turn radius."""
    frame = planner.world.terrain.frame
    x, y = frame.point_from_wgs84(state.lat_deg, state.lon_deg)
    here = np.array([x, y], dtype=np.float64)
    speed = max(state.ground_speed_mps, 1.0)
    ahead_s = latency_s * state.clock_rate
    dist = speed * ahead_s
    reach = speed * (latency_s + margin_s) * state.clock_rate + 2.0 * planner.min_turn_radius_m
    pts = [(state.mission_seq, here)] + [(s, p) for s, p in positions(planner, old)
                                         if s >= state.mission_seq]
    last_wp = max((it.seq for it in old if it.command == MAV_CMD_NAV_WAYPOINT and it.seq > 0),
                  default=0)
    keep = min(state.mission_seq + 1, last_wp + 1)
    pos, course = here, state.course_rad
    walked = 0.0
    placed = False
    leg_seq = state.mission_seq
    for (_, a), (seq_b, b) in zip(pts[:-1], pts[1:], strict=False):
        leg = float(np.hypot(*(b - a)))
        if leg < 1e-6:
            continue
        if not placed and walked + leg >= dist:
            pos = a + (b - a) * (dist - walked) / leg
            course = math.atan2(b[1] - a[1], b[0] - a[0])
            placed = True
            leg_seq = seq_b
        if walked < reach and seq_b <= last_wp:
            keep = max(keep, seq_b + 1)
        walked += leg
    if not placed and len(pts) > 1:
        raise NoPathError(
            f"with the measured latency ({latency_s:.1f} s, {ahead_s:.0f} s of the vehicle's "
            f"time) the vehicle would be past its last waypoint ({walked:.0f} m ahead) before "
            "a new mission could be on board")
    if not placed:  # no mission ahead: straight along the velocity
        pos = here + dist * np.array([math.cos(state.course_rad), math.sin(state.course_rad)])
        course = state.course_rad
    dep = Departure(x_m=float(pos[0]), y_m=float(pos[1]), course_rad=course, speed_mps=speed)
    keep = max(keep, leg_seq + 1)
    return Prediction(departure=dep, ahead_s=ahead_s, keep_items=keep, leg_seq=leg_seq)


def route_distance(planner: Planner, state: VehicleState, old: Sequence[MissionItem],
                   departure: Departure) -> float:
    """Distance (m) along the route the vehicle flies (its position, then its mission's
    waypoints from the current item) to the departure; -inf if it is not ahead on it."""
    frame = planner.world.terrain.frame
    x, y = frame.point_from_wgs84(state.lat_deg, state.lon_deg)
    pts = [np.array([x, y], dtype=np.float64)] + [p for s, p in positions(planner, old)
                                                   if s >= state.mission_seq]
    target = np.array([departure.x_m, departure.y_m])
    walked = 0.0
    tol = max(5.0, 0.1 * planner.min_turn_radius_m)
    for a, b in zip(pts[:-1], pts[1:], strict=False):
        leg = float(np.hypot(*(b - a)))
        if leg < 1e-6:
            continue
        t = float(np.dot(target - a, b - a) / leg**2)
        off = float(np.hypot(*(target - (a + np.clip(t, 0.0, 1.0) * (b - a)))))
        if off <= tol and -1e-9 <= t <= 1.0 + 1e-9:
            return walked + t * leg
        walked += leg
    return -math.inf


def splice(old: Sequence[MissionItem], keep: int, route: Sequence[MissionItem], *,
           departure_latlon: tuple[float, float]) -> tuple[MissionItem, ...]:
    """The old items 0..keep-1 unchanged, then the new route, resequenced, with a waypoint
    at the departure before its first one (where the lead-in starts)."""
    from ..mission import deg_to_e7

    head = [replace(it, current=0) for it in old[:keep]]
    route = list(route)
    k = next((i for i, it in enumerate(route) if it.command == MAV_CMD_NAV_WAYPOINT), None)
    if k is not None:
        lat, lon = departure_latlon
        route.insert(k, replace(route[k], lat_e7=deg_to_e7(lat), lon_e7=deg_to_e7(lon),
                                param2=10.0))
    tail = [replace(it, seq=keep + i, current=0) for i, it in enumerate(route)]
    return tuple(head + tail)


def first_waypoint_ahead(planner: Planner, items: Sequence[MissionItem], keep: int,
                         departure: Departure, where_xy: FloatArray) -> int:
    """The seq of the first new NAV_WAYPOINT at least half a turn radius ahead of the
    vehicle along the new route (its lead-in starts at the predicted departure)."""
    new = [(s, p) for s, p in positions(planner, items) if s >= keep]
    if not new:
        raise LinkError("the new route has no waypoint", result="protocol", stage="set_current")
    poly = np.vstack([[departure.x_m, departure.y_m]] + [p for _, p in new])
    seg = np.diff(poly, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    # the vehicle's along-route position: its projection on the legs of the first few km
    best, s_v = math.inf, 0.0
    for k in range(len(seg)):
        if cum[k] > 5000.0 + float(np.hypot(*(where_xy - poly[0]))):
            break
        ln = max(seg_len[k], 1e-9)
        t = float(np.clip(np.dot(where_xy - poly[k], seg[k]) / ln**2, 0.0, 1.0))
        d = float(np.hypot(*(where_xy - (poly[k] + t * seg[k]))))
        if d < best:
            best, s_v = d, float(cum[k] + t * ln)
    need = s_v + 0.5 * planner.min_turn_radius_m
    for (seq, _), s_wp in zip(new, cum[1:], strict=True):
        if s_wp > need:
            return seq
    return new[-1][0]


def distance_to_item(planner: Planner, state: VehicleState, old: Sequence[MissionItem],
                     seq: int) -> float:
    """Distance (m) along the route the vehicle flies (its position, then its mission's
    waypoints from the current item) to item ``seq``'s position; 0 if it is past it or the
    item has none (home, DO items)."""
    frame = planner.world.terrain.frame
    x, y = frame.point_from_wgs84(state.lat_deg, state.lon_deg)
    pts = [np.array([x, y], dtype=np.float64)] + [p for s, p in positions(planner, old)
                                                   if state.mission_seq <= s <= seq]
    if state.mission_seq > seq or len(pts) < 2:
        return 0.0
    return float(sum(np.hypot(*(b - a)) for a, b in zip(pts[:-1], pts[1:], strict=False)))
