"""An independent radar line-of-sight test on the DEM, for judging flown tracks without the
planner's own risk grids (its viewshed, its rho). Written from SPEC section 3 alone:

- terrain heights by bilinear interpolation between cell centres (written out here; rows run
  north to south, integer indices are cell centres, clamped at the edges);
- the ray from the antenna (``height_agl_m`` above the terrain at the radar) to the aircraft,
  sampled every quarter cell, blocked where the terrain rises above it;
- heights "apparent" on the 4/3 effective-earth-radius model: ``h - d^2 / (2 k R)`` at
  horizontal distance d from the antenna, for terrain and aircraft alike;
- rho_i = alpha_i V_i (R_max_i / R_i)^4 with R_i the 3-D range (eq. 5): a point is in a
  radar's coverage where rho_i >= the high-risk ratio.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from stealthplan.radar import Radar

FloatArray = npt.NDArray[np.float64]

EARTH_RADIUS_M = 6371000.0
K_FACTOR = 4.0 / 3.0


def bilinear(z: npt.NDArray[np.floating], fr: FloatArray, fc: FloatArray) -> FloatArray:
    """``z`` at fractional (row, col), bilinear between the four surrounding cell centres,
    clamped to the grid."""
    rows, cols = z.shape
    fr = np.clip(np.asarray(fr, dtype=np.float64), 0.0, rows - 1.0)
    fc = np.clip(np.asarray(fc, dtype=np.float64), 0.0, cols - 1.0)
    r0 = np.minimum(np.floor(fr).astype(int), max(rows - 2, 0))
    c0 = np.minimum(np.floor(fc).astype(int), max(cols - 2, 0))
    r1, c1 = np.minimum(r0 + 1, rows - 1), np.minimum(c0 + 1, cols - 1)
    tr, tc = fr - r0, fc - c0
    zz = np.asarray(z, dtype=np.float64)
    top = zz[r0, c0] * (1 - tc) + zz[r0, c1] * tc
    bottom = zz[r1, c0] * (1 - tc) + zz[r1, c1] * tc
    return np.asarray(top * (1 - tr) + bottom * tr)


def ground_m(z: npt.NDArray[np.floating], cell_m: float, x_m: FloatArray,
             y_m: FloatArray) -> FloatArray:
    """Terrain height (m) under local (x east, y north) metres; (0, 0) is the grid's
    south-west corner."""
    rows = z.shape[0]
    return bilinear(z, rows - np.asarray(y_m) / cell_m - 0.5, np.asarray(x_m) / cell_m - 0.5)


def ray_clearance_m(z: npt.NDArray[np.floating], cell_m: float, ant: tuple[float, float, float],
                    tgt: tuple[float, float, float]) -> float:
    """The least height (m) of the ray antenna -> target above the terrain between them, both
    apparent (4/3 earth); negative where the terrain blocks it. The end samples are left out
    (the antenna stands on the terrain, the aircraft flies above it)."""
    ax, ay, ah = ant
    tx, ty, th = tgt
    d = math.hypot(tx - ax, ty - ay)
    n = int(math.ceil(4.0 * d / cell_m))
    if n < 2:
        return math.inf
    s = np.arange(1, n) / n
    x, y = ax + s * (tx - ax), ay + s * (ty - ay)
    drop = 1.0 / (2.0 * K_FACTOR * EARTH_RADIUS_M)
    ground = ground_m(z, cell_m, x, y) - (s * d) ** 2 * drop
    ray = ah + s * ((th - d * d * drop) - ah)
    gap = ray - ground
    gap = gap[np.isfinite(gap)]  # no terrain never blocks
    return float(gap.min()) if gap.size else math.inf


@dataclass(frozen=True)
class Sighting:
    """A track point a radar sees within its coverage."""

    index: int
    radar: str
    range_m: float
    rho: float
    clearance_m: float


def sightings(z: npt.NDArray[np.floating], cell_m: float, radars: Sequence[Radar],
              xyz_m: FloatArray, *, high_risk_ratio: float = 1.0, range_margin: float = 0.0,
              clear_margin_m: float = 0.0) -> list[Sighting]:
    """The points of ``xyz_m`` (rows of x, y, altitude AMSL) inside a radar's coverage by
    this module's own line of sight: rho_i >= ``high_risk_ratio`` at a range shorter by the
    factor ``1 - range_margin``, and (for a masking radar) a ray clearing the terrain by more
    than ``clear_margin_m``. The margins give the grid's discretisation the benefit of the
    doubt on grazing rays and at the edge of range; a point seen past them is seen."""
    pts = np.asarray(xyz_m, dtype=np.float64)
    out: list[Sighting] = []
    for r in radars:
        g = float(ground_m(z, cell_m, np.array([r.x_m]), np.array([r.y_m]))[0])
        ant_h = (g if math.isfinite(g) else 0.0) + r.height_agl_m
        rng = np.sqrt((pts[:, 0] - r.x_m) ** 2 + (pts[:, 1] - r.y_m) ** 2
                      + (pts[:, 2] - ant_h) ** 2)
        rho = r.weight * (r.range_m / np.maximum(rng, 1e-9)) ** 4
        near = r.weight * (r.range_m / np.maximum(rng / (1.0 - range_margin), 1e-9)) ** 4
        for k in np.flatnonzero(near >= high_risk_ratio):
            clear = math.inf
            if r.masking:
                clear = ray_clearance_m(z, cell_m, (r.x_m, r.y_m, ant_h),
                                        (float(pts[k, 0]), float(pts[k, 1]), float(pts[k, 2])))
            if clear > clear_margin_m:
                out.append(Sighting(int(k), r.name, float(rng[k]), float(rho[k]), clear))
    return out
