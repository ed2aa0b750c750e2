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

from .arrays import BoolArray, FloatArray

#: Mean earth radius (m) of the effective-earth-radius model.
EARTH_RADIUS_M = 6371000.0

#: Ray density at the far edge of each cone (rays per cell across the ray direction).
RAYS_PER_CELL = 1.0
#: Distance (cells) within which rays also sample terrain half way between grid lines,
#: where the tangent changes fastest; beyond it the difference is negligible.
HALF_REACH = 32.0

#: Distance (cells) within which they sample every 1/8 cell: close to the antenna a small
#: bump makes a large angle.
NEAR_REACH = 6.0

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
    elevation_t_m: npt.NDArray[np.floating] | None = None,
    window: tuple[int, int, int, int] | None = None,
    threads: int = 1,
    transpose_into: npt.NDArray[np.floating] | None = None,
) -> BoolArray:
    """Line of sight from an antenna at fractional (``obs_row``, ``obs_col``), ``obs_alt_m`` m AMSL,
    to a target at ``target_alt_m`` (m AMSL, per cell or scalar) above each cell centre.

    Rows run north to south; integer indices are cell centres. NaN terrain never blocks and a
    NaN target altitude counts as visible (both conservative for a radar threat). The antenna's
    own cell and its 8 neighbours are always visible; its own cell's terrain never blocks.
    ``curvature`` applies ``h - d^2 / (2 k_factor R)`` with R = 6371 km. ``elevation_t_m`` is
    the same grid transposed (C-contiguous, same dtype), if the caller has one to share:
    the east and west cones read it along rows, not down columns. ``transpose_into``, instead,
    is a (cols, rows) C-contiguous buffer of the same dtype to write the transpose into (with
    ``threads = 2`` in the east/west cones' thread, while the other cones run: a caller
    reusing one buffer from viewshed to viewshed pays neither the allocation nor the wait).

    ``window = (row0, row1, col0, col1)`` (inclusive, containing the antenna's cell) computes
    only the cells inside it, bitwise as the whole grid would (same rays, spaced for the whole
    grid; a window cell depends only on the rays within a cell of the window, which never
    leave it on their way in); cells outside it are False.

    ``threads = 2`` sweeps the east/west and the north/south cones in two threads (they fill
    disjoint cells: the same result, bit for bit); one viewshed then uses both cores, so a
    caller can compute radars one after another, one window in memory at a time.

    Why one function of ~100 lines: two thirds of it check the arguments (the grid, the
    antenna, the target, the transpose, the window), each with its own message; the sweep
    itself is the compiled ``_cone``, run on the four cones.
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
    fill_t = transpose_into is not None
    if transpose_into is not None:
        elev_t = transpose_into
        if (elev_t.shape != (cols, rows) or elev_t.dtype != elev.dtype
                or not elev_t.flags.c_contiguous or elevation_t_m is not None):
            raise ValueError(f"transpose_into must be a C-contiguous {cols}x{rows} buffer of "
                             "the grid's dtype, without elevation_t_m")
    elif elevation_t_m is None:
        elev_t = np.ascontiguousarray(elev.T)
    else:
        elev_t = np.asarray(elevation_t_m)
        if elev_t.shape != (cols, rows) or elev_t.dtype != elev.dtype:
            raise ValueError(f"elevation_t_m must be the {cols}x{rows} transpose, same dtype")
        elev_t = np.ascontiguousarray(elev_t)
    if window is None:
        win = np.array([0, rows - 1, 0, cols - 1], dtype=np.int64)
        vis = np.empty((rows, cols), dtype=np.bool_)
    else:
        r0, r1, c0, c1 = (int(v) for v in window)
        own_r, own_c = int(math.floor(obs_row + 0.5)), int(math.floor(obs_col + 0.5))
        if not (0 <= r0 <= own_r <= r1 < rows and 0 <= c0 <= own_c <= c1 < cols):
            raise ValueError(f"window {window} must lie in the {rows}x{cols} grid and contain "
                             f"the antenna's cell ({own_r}, {own_c})")
        win = np.array([r0, r1, c0, c1], dtype=np.int64)
        vis = np.zeros((rows, cols), dtype=np.bool_)
    args = (float(cell_size_m), float(obs_row), float(obs_col), float(obs_alt_m), tz_grid,
            tz_scalar, use_scalar, curv_per_m2, vis)
    if threads <= 1:
        if fill_t:
            transpose(elev, elev_t)
        _sweep(elev, elev_t, *args, RAYS_PER_CELL, HALF_REACH, win)
        return vis
    from concurrent.futures import ThreadPoolExecutor

    def cones(along_rows: bool) -> None:
        if fill_t and not along_rows:
            transpose(elev, elev_t)
        for step in (1, -1):
            _cone(elev, elev if along_rows else elev_t, *args, along_rows, step, RAYS_PER_CELL,
                  HALF_REACH, win)

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(cones, (False, True)))
    _own_cells(vis, float(obs_row), float(obs_col), win)
    return vis


@njit(cache=True, nogil=True)
def transpose(a: npt.NDArray[np.floating], out: npt.NDArray[np.floating]) -> None:
    """``out[:] = a.T`` in 32 x 32 blocks (about 3x numpy's strided copy on a large grid)."""
    nr, nc = a.shape
    for bi in range(0, nr, 32):
        ie = min(bi + 32, nr)
        for bj in range(0, nc, 32):
            je = min(bj + 32, nc)
            for j in range(bj, je):
                for i in range(bi, ie):
                    out[j, i] = a[i, j]


@njit(cache=True, nogil=True)
def _take_line(
    elev: npt.NDArray[np.floating], along_rows: bool, i: int, i2: int, f: float, dm: float,
    on: float, slope_step: float, n_rays: int, j_lo: int, j_hi: int, horizon: FloatArray,
    inv_stretch: FloatArray, stretch2: FloatArray, obs: float, curv_cell2: float,
    own_major: int, own_minor: int,
) -> None:
    """Rays ``j_lo..j_hi`` take in the terrain where they cross major coordinate
    ``i + f (i2 - i)`` (``f`` in [0, 1), lines i and i2 adjacent), at major distance ``dm``.

    Terrain is linear along each line and between the two (bilinear), clamped like
    terrain.bilinear; NaN (NODATA) and the antenna's own cell never raise a horizon.
    """
    n_minor = elev.shape[1] if along_rows else elev.shape[0]
    n_top = max(n_minor - 2, 0)
    pair = f > 0.0
    check_own = int(math.floor(i + f * (i2 - i) + 0.5)) == own_major
    inv_dm = 1.0 / dm
    drop = curv_cell2 * dm * dm  # curvature drop (m) on the axis, times stretch^2 off it
    x_step = slope_step * dm
    g = 1.0 - f
    if check_own:  # rare (the antenna's own line): the general loop, skipping its cell
        for j in range(j_lo, j_hi + 1):
            x = on + (j - n_rays) * x_step  # minor coordinate of the crossing
            if int(math.floor(x + 0.5)) == own_minor:
                continue
            x = min(max(x, 0.0), n_minor - 1.0)
            n0 = min(int(x), n_top)
            n1 = min(n0 + 1, n_minor - 1)
            t = x - n0
            if along_rows:
                z = elev[i, n0] * (1.0 - t) + elev[i, n1] * t
                if pair:
                    z = g * z + f * (elev[i2, n0] * (1.0 - t) + elev[i2, n1] * t)
            else:
                z = elev[n0, i] * (1.0 - t) + elev[n1, i] * t
                if pair:
                    z = g * z + f * (elev[n0, i2] * (1.0 - t) + elev[n1, i2] * t)
            tan = (z - drop * stretch2[j] - obs) * inv_dm * inv_stretch[j]
            if tan > horizon[j]:  # False for NaN: NODATA never blocks
                horizon[j] = tan
        return
    # The same arithmetic with the branches hoisted out of the loops and the max as a
    # select (one loop per case: ~2x faster, the bulk of a viewshed's time).
    hi_x = n_minor - 1.0
    if along_rows and not pair:
        for j in range(j_lo, j_hi + 1):
            x = min(max(on + (j - n_rays) * x_step, 0.0), hi_x)
            n0 = min(int(x), n_top)
            n1 = min(n0 + 1, n_minor - 1)
            t = x - n0
            z = elev[i, n0] * (1.0 - t) + elev[i, n1] * t
            tan = (z - drop * stretch2[j] - obs) * inv_dm * inv_stretch[j]
            h = horizon[j]
            horizon[j] = tan if tan > h else h
    elif along_rows:
        for j in range(j_lo, j_hi + 1):
            x = min(max(on + (j - n_rays) * x_step, 0.0), hi_x)
            n0 = min(int(x), n_top)
            n1 = min(n0 + 1, n_minor - 1)
            t = x - n0
            z = elev[i, n0] * (1.0 - t) + elev[i, n1] * t
            z = g * z + f * (elev[i2, n0] * (1.0 - t) + elev[i2, n1] * t)
            tan = (z - drop * stretch2[j] - obs) * inv_dm * inv_stretch[j]
            h = horizon[j]
            horizon[j] = tan if tan > h else h
    elif not pair:
        for j in range(j_lo, j_hi + 1):
            x = min(max(on + (j - n_rays) * x_step, 0.0), hi_x)
            n0 = min(int(x), n_top)
            n1 = min(n0 + 1, n_minor - 1)
            t = x - n0
            z = elev[n0, i] * (1.0 - t) + elev[n1, i] * t
            tan = (z - drop * stretch2[j] - obs) * inv_dm * inv_stretch[j]
            h = horizon[j]
            horizon[j] = tan if tan > h else h
    else:
        for j in range(j_lo, j_hi + 1):
            x = min(max(on + (j - n_rays) * x_step, 0.0), hi_x)
            n0 = min(int(x), n_top)
            n1 = min(n0 + 1, n_minor - 1)
            t = x - n0
            z = elev[n0, i] * (1.0 - t) + elev[n1, i] * t
            z = g * z + f * (elev[n0, i2] * (1.0 - t) + elev[n1, i2] * t)
            tan = (z - drop * stretch2[j] - obs) * inv_dm * inv_stretch[j]
            h = horizon[j]
            horizon[j] = tan if tan > h else h


@njit(cache=True, nogil=True)
def _cone(
    elev: npt.NDArray[np.floating], lines: npt.NDArray[np.floating], cell_m: float, ro: float,
    co: float, obs: float,
    tz_grid: FloatArray, tz_scalar: float, use_scalar: bool, curv: float, vis: BoolArray,
    along_rows: bool, step: int, rays_per_cell: float, half_reach: float,
    win: npt.NDArray[np.int64],
) -> None:
    """Sweep one cone (E, W, S or N: ``along_rows`` picks the major axis, ``step`` its sign).

    ``lines`` holds the major axis's lines as rows (``elev`` or its transpose). Lines of the
    major axis are visited outward. The state is the running horizon tangent of
    a fan of rays from the antenna, evenly spaced in slope so that neighbours are at most
    ``1 / rays_per_cell`` cells apart at the far edge. A cell takes the horizon of the two
    rays bracketing it at the previous line (linear in slope); then every ray takes in the
    terrain where it crosses this line and, nearer than ``half_reach`` cells, at sub-steps
    back to the previous line. The horizon never depends on the targets, so visibility is
    monotone in target altitude. Only lines and cells inside ``win`` (row0, row1, col0, col1)
    are visited, and only the rays within a cell of it; the rays are those of the whole grid.
    """
    rows, cols = elev.shape
    if along_rows:
        n_major, om, on = rows, ro, co
        major_lo, major_hi, minor_lo, minor_hi = win[0], win[1], win[2], win[3]
    else:
        n_major, om, on = cols, co, ro
        major_lo, major_hi, minor_lo, minor_hi = win[2], win[3], win[0], win[1]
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
    last = min(last, major_hi) if step > 0 else max(last, major_lo)
    if (last - first) * step < 0:
        return
    n_rays = int(math.ceil(reach * rays_per_cell))  # rays each side of the axis
    slope_step = 1.0 / n_rays
    horizon = np.full(2 * n_rays + 1, _NO_HORIZON, dtype=np.float64)
    inv_stretch = np.empty(2 * n_rays + 1, dtype=np.float64)  # major cells per ray cell
    stretch2 = np.empty(2 * n_rays + 1, dtype=np.float64)
    for j in range(2 * n_rays + 1):
        s = (j - n_rays) * slope_step
        stretch2[j] = 1.0 + s * s
        inv_stretch[j] = 1.0 / math.sqrt(stretch2[j])
    curv_cell2 = curv * cell_m * cell_m
    i = first
    while (i - last) * step <= 0:
        dm = abs(i - om)
        # 1) this line's cells in the cone, against the horizon up to the previous line.
        if dm >= 1.0:
            lo = max(int(math.ceil(on - dm)), minor_lo)
            hi = min(int(math.floor(on + dm)), minor_hi)
            scale = n_rays / dm
            for n in range(lo, hi + 1):
                dn = n - on
                if along_rows and abs(dn) >= dm:
                    continue  # the diagonals belong to the east/west cones
                u = dn * scale + n_rays
                j0 = min(int(u), 2 * n_rays - 1)
                w = u - j0
                h = horizon[j0] + w * (horizon[j0 + 1] - horizon[j0])
                if along_rows:
                    r, c = i, n
                else:
                    r, c = n, i
                tz = tz_scalar if use_scalar else tz_grid[r, c]
                dist2 = dm * dm + dn * dn
                # target tangent >= horizon, times the distance; not (<) so NaN is visible
                vis[r, c] = not (tz - curv_cell2 * dist2 - obs < h * math.sqrt(dist2))
        # 2) the rays crossing this line inside the window (or within a cell of it) take it in.
        j_lo = max(int(math.floor((float(minor_lo - 1) - on) / dm * n_rays)) + n_rays + 1, 0)
        j_hi = min(int(math.ceil((float(minor_hi + 1) - on) / dm * n_rays)) + n_rays - 1,
                   2 * n_rays)
        # Sub-steps between this line and the previous one: the tangent z / d changes fastest
        # near the antenna, so there the rays sample every 1/8 cell, then every 1/2 cell.
        sub = 1
        if 0 <= i - step < n_major:
            if dm < NEAR_REACH + 1.0:
                sub = 8
            elif dm < half_reach:
                sub = 2
        for k in range(sub - 1, -1, -1):
            f = k / sub
            if dm - f > 0.0:
                _take_line(lines, True, i, i - step, f, dm - f, on, slope_step, n_rays,
                           j_lo, j_hi, horizon, inv_stretch, stretch2, obs, curv_cell2,
                           own_major, own_minor)
        i += step


@njit(cache=True, nogil=True)
def _sweep(
    elev: npt.NDArray[np.floating], elev_t: npt.NDArray[np.floating], cell_m: float, ro: float,
    co: float, obs: float,
    tz_grid: FloatArray, tz_scalar: float, use_scalar: bool, curv: float, vis: BoolArray,
    rays_per_cell: float, half_reach: float, win: npt.NDArray[np.int64],
) -> None:
    """Fill ``vis`` inside ``win``: four cones, then the antenna's own cell and its 8
    neighbours."""
    rows, cols = elev.shape
    for along_rows in (False, True):
        for step in (1, -1):
            # rays of the east/west cones cross columns: read those as rows of the transpose
            _cone(elev, elev if along_rows else elev_t, cell_m, ro, co, obs, tz_grid,
                  tz_scalar, use_scalar, curv, vis, along_rows, step, rays_per_cell, half_reach,
                  win)
    _own_cells(vis, ro, co, win)


@njit(cache=True, nogil=True)
def _own_cells(vis: BoolArray, ro: float, co: float, win: npt.NDArray[np.int64]) -> None:
    """The antenna's own cell and its 8 neighbours (inside ``win``) are visible."""
    r_own = int(math.floor(ro + 0.5))
    c_own = int(math.floor(co + 0.5))
    for r in range(max(r_own - 1, win[0]), min(r_own + 2, win[1] + 1)):
        for c in range(max(c_own - 1, win[2]), min(c_own + 2, win[3] + 1)):
            vis[r, c] = True
