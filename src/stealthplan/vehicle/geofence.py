"""The fake vehicle's geofence: the stored MAV_MISSION_TYPE_FENCE list as the autopilot
reads it, and which track samples breach it.

ArduPilot's ``AC_PolyFence_loader::breached`` (libraries/AC_Fence/AC_PolyFence_loader.cpp):
a point breaches when it lies inside any exclusion polygon or circle, or outside the
inclusion polygons and circles. Polygons are tested in a local north-east plane about each
polygon's first vertex (as ArduPilot offsets them from its EKF origin), by the even-odd rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray, FloatArray
from ..mission.items import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MissionItem,
)

EARTH_RADIUS_M = 6378137.0


@dataclass(frozen=True)
class FenceShape:
    """One stored fence: a polygon ((K, 2) lat/lon deg) or a circle (centre, radius_m)."""

    inclusion: bool
    polygon_latlon_deg: FloatArray | None = None
    centre_latlon_deg: tuple[float, float] | None = None
    radius_m: float = 0.0


def fence_shapes(items: Sequence[MissionItem]) -> list[FenceShape]:
    """The fence list's shapes (a polygon's vertices share param1 = their count)."""
    out: list[FenceShape] = []
    k = 0
    polys = (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    while k < len(items):
        it = items[k]
        if it.command in polys:
            n = max(int(it.param1), 1)
            group = items[k:k + n]
            ll = np.array([[g.lat_e7 / 1e7, g.lon_e7 / 1e7] for g in group], dtype=np.float64)
            out.append(FenceShape(
                inclusion=it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                polygon_latlon_deg=ll))
            k += n
        elif it.command in (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            out.append(FenceShape(inclusion=it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                                  centre_latlon_deg=(it.lat_e7 / 1e7, it.lon_e7 / 1e7),
                                  radius_m=float(it.param1)))
            k += 1
        else:
            k += 1  # a return point or an unknown item: no area
    return out


def _ne(lat: FloatArray, lon: FloatArray, lat0: float, lon0: float) -> FloatArray:
    n = np.radians(lat - lat0) * EARTH_RADIUS_M
    e = np.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.column_stack([n, e])


def _inside_polygon(p: FloatArray, poly: FloatArray) -> BoolArray:
    """Even-odd rule for (N, 2) points in a (K, 2) ring."""
    inside = np.zeros(len(p), dtype=bool)
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        crosses = (a[1] > p[:, 1]) != (b[1] > p[:, 1])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x = a[0] + (p[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (p[:, 0] < x)
    return inside


def breaches(shapes: Sequence[FenceShape], lat_deg: npt.ArrayLike,
             lon_deg: npt.ArrayLike) -> BoolArray:
    """Per point: True where it breaches the fence (see the module docstring)."""
    lat = np.asarray(lat_deg, dtype=np.float64).ravel()
    lon = np.asarray(lon_deg, dtype=np.float64).ravel()
    out = np.zeros(lat.shape, dtype=bool)
    incl = [s for s in shapes if s.inclusion]
    inside_any_incl = np.zeros(lat.shape, dtype=bool)
    for s in shapes:
        if s.polygon_latlon_deg is not None:
            lat0, lon0 = s.polygon_latlon_deg[0]
            ring = _ne(s.polygon_latlon_deg[:, 0], s.polygon_latlon_deg[:, 1], lat0, lon0)
            inside = _inside_polygon(_ne(lat, lon, lat0, lon0), ring)
        else:
            assert s.centre_latlon_deg is not None
            c = _ne(lat, lon, *s.centre_latlon_deg)
            inside = np.hypot(c[:, 0], c[:, 1]) < s.radius_m
        if s.inclusion:
            inside_any_incl |= inside
        else:
            out |= inside
    if incl:
        out |= ~inside_any_incl
    return out
