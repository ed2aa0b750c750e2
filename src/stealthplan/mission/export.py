"""The export stage: a planned trajectory -> the :class:`Mission` the vehicle gets.

Dense samples of the curve (the sagitta step), the fewest waypoints that keep the tolerance
(:mod:`.sampling`), acceptance radii, the WGS84 conversion, exclusion fences around the
high-risk cells (PX4's fence budget), the item list (:mod:`.builder`), and what the RTL leg
home, which nobody planned, flies over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..arrays import BoolArray, FloatArray
from ..envelope import FlightEnvelope
from ..radar import RiskField
from ..scenario.spec import FlightSpec, MissionSpec
from ..terrain import Terrain
from ..trajectory import Trajectory, check_flyable, exposure
from .builder import MissionSettings, build_mission
from .fence import fence_polygons
from .items import Mission
from .sampling import acceptance_radii, sample_waypoints

if TYPE_CHECKING:
    from .zone_fence import ZoneFence


#: Fence vertices PX4 stores by default; ArduPilot's FENCE_TOTAL is larger (no budget).
PX4_FENCE_VERTICES = 64


@dataclass(frozen=True)
class RtlLeg:
    """The straight leg from the goal home that an ``end = "rtl"`` item flies: ArduPilot and
    PX4 fly it as a line, unplanned, so it may be seen. ``exposure_m`` per eq. 9."""

    exposure_m: float
    intrudes_high_risk: bool
    over_unflyable_terrain: bool


@dataclass(frozen=True, eq=False)
class MissionExport:
    """The export stage's result: the mission, the waypoints it was built from (local m, the
    start sample first, which has no item: NAV_TAKEOFF is there), the high-risk polygons
    (local m, whether or not ``fence`` uploads them), how many high-risk regions got no
    polygon, and the RTL leg (None unless ``end = "rtl"``)."""

    mission: Mission
    waypoints_xy_m: FloatArray
    fence_polygons_xy_m: list[FloatArray]
    fence_skipped_regions: int
    rtl_leg: RtlLeg | None
    #: the no-fly zones' fences (``zone_fence.ZoneFence``), one per zone, when there are zones
    zone_fences: tuple[ZoneFence, ...] = ()
    #: coverage polygons left off the fence list to make room for the zones' fences
    coverage_fences_dropped: int = 0


def sample_step_m(*, tolerance_m: float, max_spacing_m: float,
                  min_turn_radius_m: float) -> tuple[float, float]:
    """The curve's sample step (m) for waypoint selection and its sagitta (m).

    Samples every 2 x tolerance (1..5 m): between samples the curve leaves their chord by at
    most the sagitta step^2 / (8 R_min) (< 3 cm at R_min = 110 m), which the caller takes off
    the tolerance. The step is capped so that the sagitta stays <= tolerance / 2.
    """
    step = min(max(2.0 * tolerance_m, 1.0), 5.0, max_spacing_m,
               math.sqrt(4.0 * tolerance_m * min_turn_radius_m))
    return step, step**2 / (8.0 * min_turn_radius_m)


def mission_settings(flight: FlightSpec, spec: MissionSpec) -> MissionSettings:
    """The item-building choices of a scenario's ``[flight]`` and ``[mission]`` tables."""
    return MissionSettings(
        altitude_frame=flight.altitude_frame, threshold_altitude_m=flight.threshold_altitude_m,
        terrain_agl_m=flight.terrain_agl_m, speed_mps=flight.speed_mps, end=spec.end,
        autopilot=spec.autopilot, takeoff_alt_m=spec.takeoff_alt_m)


def rtl_leg(*, goal_xy_m: tuple[float, float], home_xy_m: tuple[float, float],
            terrain: Terrain, risk: RiskField, passable: BoolArray,
            limits: FlightEnvelope) -> RtlLeg:
    """What the straight RTL leg from the goal to home crosses (see :class:`RtlLeg`)."""
    leg = np.array([goal_xy_m, home_xy_m])
    kinds = {v.kind for v in check_flyable(leg, terrain=terrain, risk=risk, passable=passable,
                                           limits=limits, check_turn=False)}
    return RtlLeg(exposure_m=exposure(leg, risk), intrudes_high_risk="high_risk" in kinds,
                  over_unflyable_terrain="terrain" in kinds)


def export_mission(
    trajectory: Trajectory,
    *,
    flight: FlightSpec,
    spec: MissionSpec,
    terrain: Terrain,
    risk: RiskField,
    passable: BoolArray,
    limits: FlightEnvelope,
    start_xy_m: tuple[float, float],
    goal_xy_m: tuple[float, float],
    margin_m: float,
    home_xy_m: tuple[float, float] | None = None,
) -> MissionExport:
    """The mission for a flyable ``trajectory`` from start to goal (SPEC section 6); home
    (item 0, and where RTL flies) at ``home_xy_m``, by default the start (a re-plan in
    flight starts where the aircraft is, its home stays where it took off).

    Every leg between waypoints passes the same terrain/high-risk check as the curve, with
    the lateral ``margin_m`` the trajectory was planned with.
    """

    def path_ok(poly: FloatArray) -> bool:
        # a polyline's check samples are its legs' (trajectory.densify): it passes iff every
        # leg does
        return not check_flyable(poly, terrain=terrain, risk=risk, passable=passable,
                                 limits=limits, check_turn=False, margin_m=margin_m)

    def segment_ok(a: FloatArray, b: FloatArray) -> bool:
        return path_ok(np.vstack([a, b]))

    step, sagitta = sample_step_m(tolerance_m=spec.tolerance_m, max_spacing_m=spec.max_spacing_m,
                                  min_turn_radius_m=limits.min_turn_radius_m)
    dense = trajectory.sample(step)
    wps = sample_waypoints(dense, tolerance_m=spec.tolerance_m - sagitta,
                           max_spacing_m=spec.max_spacing_m, segment_ok=segment_ok,
                           passable=passable, cell_size_m=terrain.cell_size_m,
                           margin_m=margin_m, path_ok=path_ok)
    # centimetres (radii: decimetres): MAVLink carries float32, and round values read back
    # from the vehicle the same as they were written
    radii = np.round(acceptance_radii(wps, min_turn_radius_m=limits.min_turn_radius_m), 1)
    frame = terrain.frame
    # The first sample is the start itself, where NAV_TAKEOFF already is: a waypoint there
    # would make the aircraft turn back over home after the climb-out.
    nav = wps[1:]
    radii = radii[1:]
    lat, lon = frame.to_wgs84(nav[:, 0], nav[:, 1])
    home_xy = start_xy_m if home_xy_m is None else home_xy_m
    home_lat, home_lon = frame.point_to_wgs84(*home_xy)
    home_ground = round(float(terrain.ground_m(*home_xy)), 2)
    fences_xy: list[FloatArray] = []
    skipped = 0
    if risk.high_risk.any():
        fr = fence_polygons(risk.high_risk, cell_size_m=terrain.cell_size_m,
                            tolerance_m=terrain.cell_size_m,
                            max_total_vertices=PX4_FENCE_VERTICES if spec.autopilot == "px4"
                            else None, keep_clear_xy=wps)
        fences_xy = [np.asarray(q) for q in fr.polygons_xy_m]
        skipped = fr.skipped_regions
    fences_ll: list[FloatArray] = []
    if spec.fence:
        for poly in fences_xy:
            pl, po = frame.to_wgs84(poly[:, 0], poly[:, 1])
            fences_ll.append(np.column_stack([pl, po]))
    mission = build_mission(
        np.column_stack([lat, lon]), home_lat_deg=home_lat, home_lon_deg=home_lon,
        home_ground_m=home_ground,
        # a curve that keeps no track margin may pass within half a cell of a void, where
        # the bilinear sample is NaN: the ground is then the cell's own
        waypoint_ground_m=np.round(terrain.ground_m(nav[:, 0], nav[:, 1]), 2),
        acceptance_radii_m=radii, settings=mission_settings(flight, spec),
        fence_polygons_latlon=fences_ll)
    leg = None
    if spec.end == "rtl":
        leg = rtl_leg(goal_xy_m=goal_xy_m, home_xy_m=home_xy, terrain=terrain, risk=risk,
                      passable=passable, limits=limits)
    return MissionExport(mission=mission, waypoints_xy_m=wps, fence_polygons_xy_m=fences_xy,
                         fence_skipped_regions=skipped, rtl_leg=leg)
