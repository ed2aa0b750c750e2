"""Terrain viewshed: which cells a radar antenna sees (the V_i of paper eq. 9 / SPEC section 3).

An incremental-horizon sweep, O(cells): the grid is split into four cones (east, west, south,
north of the antenna, diagonals to east/west) and each cone's lines (columns, or rows) are
visited outward. The horizon state carried from line to line is not one value per cell, as in
XDraw or Wang et al.'s reference planes, but the running max elevation-angle tangent of a fan
of rays spaced at most a cell apart: a cell's horizon is interpolated between the two rays
that bracket it at the previous line, and each ray then takes in this line's terrain (every
half cell, bilinear). Per-cell horizons smear narrow gaps and ridges sideways, cell after
cell; the rays' horizons are exact along each ray, so the only error left is the sub-cell
interpolation between two neighbouring rays. Heights are "apparent", ``h - d^2 / (2 k R)``,
the 4/3-earth radar horizon model, for terrain and targets alike.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Mean earth radius (m) of the effective-earth-radius model.
EARTH_RADIUS_M = 6371000.0

#: Ray density at the far edge of each cone (rays per cell across the ray direction).
RAYS_PER_CELL = 1.0

#: "No horizon yet": a finite stand-in for -inf so interpolation never makes 0 * inf = NaN.
_NO_HORIZON = -1.0e30


def viewshed(
    elevation_m: npt.NDArray[np.floating],
    cell_size_m: float,
    obs_row: float,
    obs_col: float,
    obs_alt_m: float,
    target_alt_m: npt.NDArray[np.floating] | float,
    *,
    curvature: bool = True,
    k_factor: float = 4.0 / 3.0,
) -> BoolArray:
    """Line of sight from an antenna at fractional (``obs_row``, ``obs_col``), ``obs_alt_m`` m AMSL,
    to a target at ``target_alt_m`` (m AMSL, per cell or scalar) above each cell centre.

    Rows run north to south; integer indices are cell centres. NaN terrain never blocks and a
    NaN target altitude counts as visible (both conservative for a radar threat). The antenna's
    own cell and its 8 neighbours are always visible; its own cell's terrain never blocks.
    ``curvature`` applies ``h - d^2 / (2 k_factor R)`` with R = 6371 km.
    """
    elev = np.asarray(elevation_m)
    if elev.ndim != 2 or elev.size == 0:
        raise ValueError(f"elevation_m must be a non-empty 2-D grid, got shape {elev.shape}")
    if elev.dtype not in (np.float32, np.float64):
        elev = elev.astype(np.float64)
    elev = np.ascontiguousarray(elev)
    rows, cols = elev.shape
    if not (cell_size_m > 0.0 and math.isfinite(cell_size_m)):
        raise ValueError(f"cell_size_m must be positive, got {cell_size_m}")
    # The sweep needs the antenna within half a cell of the grid (inside its extent).
    if not (-0.5 <= obs_row <= rows - 0.5 and -0.5 <= obs_col <= cols - 0.5):
        raise ValueError(
            f"observer ({obs_row}, {obs_col}) lies outside the {rows}x{cols} grid"
        )
    if not math.isfinite(obs_alt_m):
        raise ValueError(f"obs_alt_m must be finite, got {obs_alt_m}")
    if curvature:
        if not k_factor > 0.0:
            raise ValueError(f"k_factor must be positive, got {k_factor}")
        curv_per_m2 = 1.0 / (2.0 * k_factor * EARTH_RADIUS_M)
    else:
        curv_per_m2 = 0.0
    target = np.asarray(target_alt_m, dtype=np.float64)
    if target.ndim == 0:
        tz_grid = np.zeros((1, 1), dtype=np.float64)
        tz_scalar = float(target)
        use_scalar = True
    else:
        if target.shape != (rows, cols):
            raise ValueError(
                f"target_alt_m has shape {target.shape}, expected {(rows, cols)} or a scalar"
            )
        tz_grid = np.ascontiguousarray(target)
        tz_scalar = 0.0
        use_scalar = False
    vis = np.empty((rows, cols), dtype=np.bool_)
    _sweep(
        elev, float(cell_size_m), float(obs_row), float(obs_col), float(obs_alt_m),
        tz_grid, tz_scalar, use_scalar, curv_per_m2, vis, RAYS_PER_CELL,
    )
    return vis


@njit(cache=True)
def _line_terrain(
    elev: npt.NDArray[np.floating], along_rows: bool, i: int, x: float, i2: int,
    own_major: int, own_minor: int,
) -> float:
    """Terrain at minor coordinate ``x`` on the major line midway between lines ``i`` and
    ``i2`` (the same line when equal): linear along each line, clamped like terrain.bilinear.

    NaN where NODATA contributes or the point lies in the antenna's own cell (never blocks).
    """
    if i2 == i:
        if i == own_major and int(math.floor(x + 0.5)) == own_minor:
            return math.nan
    elif int(math.floor(0.5 * (i + i2) + 0.5)) == own_major and (
        int(math.floor(x + 0.5)) == own_minor
    ):
        return math.nan
    n_minor = elev.shape[0] if not along_rows else elev.shape[1]
    x = min(max(x, 0.0), n_minor - 1.0)
    n0 = min(int(x), max(n_minor - 2, 0))
    n1 = min(n0 + 1, n_minor - 1)
    t = x - n0
    if along_rows:
        a0, a1, b0, b1 = elev[i, n0], elev[i, n1], elev[i2, n0], elev[i2, n1]
    else:
        a0, a1, b0, b1 = elev[n0, i], elev[n1, i], elev[n0, i2], elev[n1, i2]
    za = a0 + t * (a1 - a0) if t > 0.0 else a0 + 0.0
    if i2 == i:
        return float(za)
    zb = b0 + t * (b1 - b0) if t > 0.0 else b0 + 0.0
    return float(0.5 * (za + zb))


@njit(cache=True)
def _cone(
    elev: npt.NDArray[np.floating], cell_m: float, ro: float, co: float, obs: float,
    tz_grid: FloatArray, tz_scalar: float, use_scalar: bool, curv: float, vis: BoolArray,
    along_rows: bool, step: int, rays_per_cell: float,
) -> None:
    """Sweep one cone (E, W, S or N: ``along_rows`` picks the major axis, ``step`` its sign).

    Lines of the major axis are visited outward. The state is the running horizon tangent of
    a fan of rays from the antenna, evenly spaced in slope so that neighbours are at most
    ``1 / rays_per_cell`` cells apart at the far edge. A cell takes the horizon of the two
    rays bracketing it at the previous line (linear in slope); then every ray adds the
    terrain where it crosses this line (linear between the two cells it passes between).
    """
    rows, cols = elev.shape
    if along_rows:
        n_major, n_minor, om, on = rows, cols, ro, co
    else:
        n_major, n_minor, om, on = cols, rows, co, ro
    own_major = int(math.floor(om + 0.5))
    own_minor = int(math.floor(on + 0.5))
    if step > 0:
        first = int(math.floor(om)) + 1
        last = n_major - 1
    else:
        first = int(math.ceil(om)) - 1
        last = 0
    if (last - first) * step < 0:
        return
    reach = abs(last - om)  # major distance of the far edge, cells
    n_rays = int(math.ceil(reach * rays_per_cell))  # rays each side of the axis
    slope_step = 1.0 / n_rays
    horizon = np.full(2 * n_rays + 1, _NO_HORIZON, dtype=np.float64)
    stretch = np.empty(2 * n_rays + 1, dtype=np.float64)  # ray length per major cell
    for j in range(2 * n_rays + 1):
        s = (j - n_rays) * slope_step
        stretch[j] = math.sqrt(1.0 + s * s)
    i = first
    while (i - last) * step <= 0:
        dm = abs(i - om)
        # 1) this line's cells in the cone, against the horizon up to the previous line.
        if dm >= 1.0:
            lo = max(int(math.ceil(on - dm)), 0)
            hi = min(int(math.floor(on + dm)), n_minor - 1)
            for n in range(lo, hi + 1):
                dn = n - on
                if along_rows and abs(dn) >= dm:
                    continue  # the diagonals belong to the east/west cones
                u = (dn / dm + 1.0) * n_rays
                j0 = min(int(math.floor(u)), 2 * n_rays - 1)
                w = u - j0
                h = horizon[j0] + w * (horizon[j0 + 1] - horizon[j0])
                if along_rows:
                    r, c = i, n
                else:
                    r, c = n, i
                tz = tz_scalar if use_scalar else tz_grid[r, c]
                dist = math.sqrt(dm * dm + dn * dn)
                drop = curv * (dist * cell_m) ** 2  # apparent lowering by earth curvature
                # not (<) so that a NaN target counts as visible
                vis[r, c] = not ((tz - drop - obs) / dist < h)
        # 2) every ray that crosses this line inside the grid takes in its terrain, here and
        # half way back to the previous line (bilinear there), so rays sample every half cell.
        j_lo = max(int(math.floor((-1.0 - on) / dm * n_rays)) + n_rays + 1, 0)
        j_hi = min(int(math.ceil((n_minor - on) / dm * n_rays)) + n_rays - 1, 2 * n_rays)
        half = dm > 0.5 and 0 <= i - step < n_major
        for j in range(j_lo, j_hi + 1):
            s = (j - n_rays) * slope_step
            if half:
                dh = dm - 0.5
                z = _line_terrain(elev, along_rows, i, on + s * dh, i - step, own_major, own_minor)
                if z == z:
                    d = dh * stretch[j]
                    tan = (z - curv * (d * cell_m) ** 2 - obs) / d
                    if tan > horizon[j]:
                        horizon[j] = tan
            z = _line_terrain(elev, along_rows, i, on + s * dm, i, own_major, own_minor)
            if z == z:
                d = dm * stretch[j]
                tan = (z - curv * (d * cell_m) ** 2 - obs) / d
                if tan > horizon[j]:
                    horizon[j] = tan
        i += step


@njit(cache=True)
def _sweep(
    elev: npt.NDArray[np.floating], cell_m: float, ro: float, co: float, obs: float,
    tz_grid: FloatArray, tz_scalar: float, use_scalar: bool, curv: float, vis: BoolArray,
    rays_per_cell: float,
) -> None:
    """Fill ``vis``: four cones, then the antenna's own cell and its 8 neighbours."""
    rows, cols = elev.shape
    for along_rows in (False, True):
        for step in (1, -1):
            _cone(elev, cell_m, ro, co, obs, tz_grid, tz_scalar, use_scalar, curv, vis,
                  along_rows, step, rays_per_cell)
    r_own = int(math.floor(ro + 0.5))
    c_own = int(math.floor(co + 0.5))
    for r in range(max(r_own - 1, 0), min(r_own + 2, rows)):
        for c in range(max(c_own - 1, 0), min(c_own + 2, cols)):
            vis[r, c] = True
