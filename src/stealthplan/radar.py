"""Radar sites and the terrain-masked risk field (paper section 2.2, eqs. 5-9).

Risk of radar i at a point p where the UAV flies at altitude z(p) (SPEC section 3)::

    rho_i(p) = alpha_i * V_i(p) * (R_max_i / R_i(p))**4

with R_i the 3-D range (eq. 5) and V_i the terrain line of sight. By eqs. 6-7 the ratio
``(R_max / R)**4`` is the received energy S over the radar's minimum detectable energy S_min,
so ``rho_i >= 1`` means "detectable". ``rho = sum_i rho_i`` is the integrand of eq. 9.
"""

from __future__ import annotations

import math
import os
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt
from numba import njit

from . import los
from .arrays import BoolArray, FloatArray
from .terrain import Terrain, bilinear
from .viewshed import viewshed

if TYPE_CHECKING:
    from .corridor_rho import CorridorRho
    from .uncertainty.draws import GridContext

#: Ranges below this (m) are clamped: a radar exactly on a node must not divide by zero.
MIN_RANGE_M = 1.0
#: On grids above this many cells (long range: a mosaic of tiles) each radar's viewshed and
#: rho_i are computed only within REACH_RANGES * R_max of its site (beyond, rho_i < 1/5^4 =
#: 0.16 % of its level at R_max and is left 0); smaller grids are computed whole, as before.
WINDOW_MIN_CELLS = 16_000_000
REACH_RANGES = 5.0


def detection_range_m(
    *, power_w: float, gain: float, aperture_m2: float, dwell_s: float, min_signal_j: float,
    rcs_m2: float
) -> float:
    """Maximum detection range R_max (m) from the radar range equation, eq. 7.

    ``R_max = (P_avg G sigma A_e t_ot / ((4 pi)^2 S_min))^(1/4)``; the paper prints
    ``(4 pi^2)``, a typo for the ``(4 pi)^2`` of the standard range equation [21].
    """
    num = power_w * gain * rcs_m2 * aperture_m2 * dwell_s
    return float((num / ((4.0 * math.pi) ** 2 * min_signal_j)) ** 0.25)


@dataclass(frozen=True)
class Radar:
    """A radar site in the local frame, with its detection range R_max (eq. 7)."""

    x_m: float
    y_m: float
    range_m: float
    height_agl_m: float = 10.0
    weight: float = 1.0
    masking: bool = True
    name: str = "radar"


@dataclass(frozen=True, eq=False)
class RiskField:
    """The masked risk field on the terrain grid at the flight altitude.

    ``rho`` (float32, rows x cols) is sum_i rho_i at cell centres; ``high_risk`` marks cells
    where any single rho_i >= ``high_risk_ratio``; ``visible_bits`` packs V_i per radar
    (``np.packbits`` along the flattened grid) so 20 radars on an SRTM tile stay small. With
    ``los_windows`` (grids above WINDOW_MIN_CELLS) it packs each radar's V_i over its reach
    window only, flat, radar after radar (:mod:`stealthplan.los`); read V_i through
    :meth:`visible`, :meth:`visible_at` and :meth:`visible_rows`, which take either layout.
    ``altitude_m`` may be a broadcast view (a constant z on a large grid).
    """

    terrain: Terrain
    radars: tuple[Radar, ...]
    altitude_m: FloatArray  # z(p) per cell, m AMSL
    rho: npt.NDArray[np.float32]
    high_risk: BoolArray
    visible_bits: npt.NDArray[np.uint8]
    antenna_alt_m: tuple[float, ...]
    high_risk_ratio: float
    #: each radar's window (row0, row1, col0, col1, inclusive: radars x 4) where
    #: ``visible_bits`` is the windowed layout; None: the whole-grid layout
    los_windows: npt.NDArray[np.int64] | None = None
    #: computed with ``rho_blocks``: ``rho`` is full resolution only where this has refined
    #: it, its blocks' coarse level elsewhere (:mod:`stealthplan.corridor_rho`)
    rho_levels: CorridorRho | None = None
    #: computed with ``rho_blocks``, until the pipeline makes ``rho_levels`` from it: sum_i
    #: rho_i on the coarse level's lattice (``corridor_rho.lattice_shape``)
    rho_lattice: npt.NDArray[np.float64] | None = None

    def los_layout(self) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.int64],
                                  npt.NDArray[np.int64]]:
        """(flat bits, byte offsets, windows) of V_i in either layout (:func:`los.layout`)."""
        return los.layout(self.visible_bits, self.los_windows, self.terrain.shape)

    def visible(self, i: int) -> BoolArray:
        """V_i on the grid (bool, rows x cols)."""
        rows, cols = self.terrain.shape
        if self.los_windows is None:
            bits = np.unpackbits(self.visible_bits[i], count=rows * cols)
            return bits.reshape(rows, cols).astype(bool)
        return self.visible_rows(i, 0, rows)

    def visible_rows(self, i: int, row0: int, row1: int) -> BoolArray:
        """V_i on grid rows row0..row1 - 1 (bool, (row1 - row0) x cols)."""
        return los.rows_of(*self.los_layout(), i, self.terrain.shape, row0, row1)

    def visible_at(self, i: int, flat_index: npt.ArrayLike) -> BoolArray:
        """V_i at flat cell indices (row * cols + col)."""
        return los.bits_at(*self.los_layout(), i, self.terrain.shape[1], flat_index)

    def whole_visible_bits(self) -> npt.NDArray[np.uint8]:
        """``visible_bits`` in the whole-grid layout (made, one bit per radar and cell, from
        the windowed one): for kernels that read V_i anywhere on the grid."""
        if self.los_windows is None:
            return self.visible_bits
        return los.whole_bits(*self.los_layout(), self.terrain.shape)

    def sample(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """rho bilinear between cell centres: the field the search's eq. 11 edge costs use."""
        return bilinear(self.rho, *self.terrain.fractional_index(x_m, y_m))

    def altitude_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Flight altitude z(p) (m AMSL), bilinear."""
        return bilinear(self.altitude_m, *self.terrain.fractional_index(x_m, y_m))

    def is_high_risk(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> BoolArray:
        """True where the point's cell is high-risk (or the point is off the grid)."""
        row, col = self.terrain.cell_of(x_m, y_m)
        rows, cols = self.terrain.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        out = np.ones(np.shape(row), dtype=bool)
        out[inside] = self.high_risk[row[inside], col[inside]]
        return out

    def per_radar_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Exact rho_i at points (radars x points): analytic 3-D range, V_i of the point's cell."""
        return self._at(x_m, y_m, summed=False)

    def rho_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Exact rho = sum_i rho_i at points (eq. 9 integrand), for exposure integrals."""
        return self._at(x_m, y_m, summed=True)[0]

    def _at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike, *, summed: bool) -> FloatArray:
        x = np.atleast_1d(np.asarray(x_m, dtype=np.float64)).ravel()
        y = np.atleast_1d(np.asarray(y_m, dtype=np.float64)).ravel()
        n = len(self.radars)
        out = np.zeros((1 if summed else n, x.size), dtype=np.float64)
        if n == 0:
            return out
        z = self.altitude_at(x, y)
        row, col = self.terrain.cell_of(x, y)
        rows, cols = self.terrain.shape
        row = np.clip(row, 0, rows - 1).astype(np.int64)
        col = np.clip(col, 0, cols - 1).astype(np.int64)
        par = np.array([[r.x_m, r.y_m, self.antenna_alt_m[i], r.range_m, r.weight,
                         float(r.masking)] for i, r in enumerate(self.radars)])
        bits, offsets, windows = self.los_layout()
        _rho_points(x, y, np.ascontiguousarray(z, dtype=np.float64), row, col, par, bits,
                    offsets, windows, summed, out)
        return out


@njit(cache=True, nogil=True, inline="always")
def seen_bit(bits, offset, idx):  # type: ignore[no-untyped-def]
    """V_i of the window cell ``idx`` (row-major in the window) from the flat bits whose
    window starts at byte ``offset`` (:mod:`stealthplan.los`'s layout: ``np.packbits``,
    most significant bit first)."""
    return ((bits[offset + (idx >> 3)] >> (7 - (idx & 7))) & 1) == 1


@njit(cache=True, nogil=True)
def _rho_points(x, y, z, row, col, par, bits, offsets, windows, summed, out):  # type: ignore[no-untyped-def]
    """rho_i = alpha_i V_i (R_max_i / R_i)^4 per radar and point (eq. 8), into ``out`` (radars
    x points), or summed over the radars in their order into ``out[0]``; ``par`` rows are
    (x, y, antenna altitude, R_max, alpha, masking); V_i of the point's cell (``row``,
    ``col``) from the flat bits of either layout (:func:`stealthplan.los.layout`: 0 outside
    radar i's window)."""
    min2 = MIN_RANGE_M * MIN_RANGE_M
    for k in range(x.shape[0]):
        acc = 0.0
        for i in range(par.shape[0]):
            dx = x[k] - par[i, 0]
            dy = y[k] - par[i, 1]
            dz = z[k] - par[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if not d2 >= min2:
                d2 = min2 if d2 == d2 else d2
            q = par[i, 3] * par[i, 3] / d2
            ratio = par[i, 4] * (q * q)
            if par[i, 5] != 0.0:
                r0, r1, c0, c1 = windows[i, 0], windows[i, 1], windows[i, 2], windows[i, 3]
                seen = False
                if r0 <= row[k] <= r1 and c0 <= col[k] <= c1:
                    seen = seen_bit(bits, offsets[i],
                                    (row[k] - r0) * (c1 - c0 + 1) + (col[k] - c0))
                if not seen:
                    ratio = ratio * 0.0
            if summed:
                acc = ratio if i == 0 else acc + ratio
            else:
                out[i, k] = ratio
        if summed:
            out[0, k] = acc


@njit(cache=True, nogil=True)
def rho_ratio(dx, dy2, dz2, rmax2, weight):  # type: ignore[no-untyped-def]
    """rho_i = alpha_i (R_max_i / R_i)^4 (eq. 8) from the offsets to the antenna (dx, and
    dy^2, dz^2), R_i clamped to MIN_RANGE_M: the one expression every grid kernel of eq. 8
    evaluates, so that their values agree bit for bit."""
    d2 = dx * dx + dy2 + dz2
    if d2 < MIN_RANGE_M * MIN_RANGE_M:
        d2 = MIN_RANGE_M * MIN_RANGE_M
    q = rmax2 / d2
    return weight * q * q


@njit(cache=True, nogil=True)
def accumulate_rho(rho, high, bits, vis, alt, alt_scalar, cell, rx, ry, rz, range_m,  # type: ignore[no-untyped-def]
                weight, ratio_threshold, masking, win, vis_r0, vis_c0):
    """Add one radar's rho_i = alpha_i V_i (R_max_i / R_i)^4 (eq. 8) to ``rho`` (in place) on
    the cells of ``win`` (row0, row1, col0, col1, inclusive: the whole grid, or the radar's
    reach), mark high-risk cells, and set the V_i bits where ``bits`` has any (an uncertain
    radar's draw keeps its line of sight apart). The one grid kernel of eq. 8: the risk field,
    its reach windows and the uncertainty draws all add through it.

    ``alt`` is z per cell, or (1, 1) with ``alt_scalar`` the altitude everywhere. ``vis``
    holds V_i of cell (r, c) at ``[r - vis_r0, c - vis_c0]`` (0, 0: a grid; a window's own
    V_i at its corner).
    """
    rows, cols = rho.shape
    rmax2 = range_m * range_m
    per_cell = alt.shape[0] == rows and alt.shape[1] == cols
    set_bits = bits.shape[0] > 0
    dz = alt_scalar - rz
    dz2 = dz * dz
    for r in range(win[0], win[1] + 1):
        y = (rows - r - 0.5) * cell
        dy2 = (y - ry) * (y - ry)
        base = r * cols
        for c in range(win[2], win[3] + 1):
            if masking and not vis[r - vis_r0, c - vis_c0]:
                continue
            x = (c + 0.5) * cell
            if per_cell:
                dz = alt[r, c] - rz
                dz2 = dz * dz
            ratio = rho_ratio(x - rx, dy2, dz2, rmax2, weight)
            if set_bits:
                idx = base + c
                bits[idx >> 3] |= np.uint8(1 << (7 - (idx & 7)))
            rho[r, c] += ratio
            if ratio >= ratio_threshold:
                high[r, c] = True


def whole_grid(shape: tuple[int, int]) -> npt.NDArray[np.int64]:
    """The window of every cell, for :func:`accumulate_rho`."""
    return np.array((0, shape[0] - 1, 0, shape[1] - 1), dtype=np.int64)


def risk_field(
    terrain: Terrain,
    radars: tuple[Radar, ...] | list[Radar],
    altitude_m: FloatArray,
    *,
    high_risk_ratio: float = 1.0,
    curvature: bool = True,
    workers: int | None = None,
    on_radar: Callable[[int, int], None] | None = None,
    visibility: Callable[[int], BoolArray] | None = None,
    rho_blocks: bool = False,
) -> RiskField:
    """Masked risk field of ``radars`` over ``terrain`` for a UAV at ``altitude_m`` (eqs. 5-9).

    ``altitude_m`` is z(p) per cell (m AMSL). Radars are processed in parallel threads (the
    compiled kernels release the GIL), each adding into its own float32 running sum: memory
    stays at a few grids plus one bit per radar and cell, never a radars x cells stack.
    ``visibility(i)``, where given, is masked radar i's V_i computed elsewhere (a cluster's
    :func:`compute_viewshed`, bitwise the viewshed this function would compute); rho_i is
    still added here, in the same order, so the field is bitwise the same either way.
    ``rho_blocks`` (a grid above WINDOW_MIN_CELLS only): V_i and the high-risk mask as
    without it, rho left zero for :class:`~stealthplan.corridor_rho.CorridorRho` to fill.
    """
    radars = tuple(radars)
    alt = altitude_grid(altitude_m)
    windows = lattice = None
    if terrain.shape[0] * terrain.shape[1] > WINDOW_MIN_CELLS:
        from .reach import windowed_layers

        rho, high, bits, windows, ant, lattice = windowed_layers(
            terrain, radars, alt, high_risk_ratio=high_risk_ratio, curvature=curvature,
            workers=workers, on_radar=on_radar, visibility=visibility, rho_blocks=rho_blocks)
    else:
        rho, high, bits, ant = _radar_layers(terrain, radars, alt,
                                             high_risk_ratio=high_risk_ratio,
                                             curvature=curvature, workers=workers,
                                             on_radar=on_radar, visibility=visibility)
    return RiskField(
        terrain=terrain, radars=radars, altitude_m=alt, rho=rho, high_risk=high,
        visible_bits=bits, antenna_alt_m=tuple(ant), high_risk_ratio=high_risk_ratio,
        los_windows=windows, rho_lattice=lattice,
    )


def altitude_grid(altitude_m: npt.ArrayLike) -> FloatArray:
    """z per cell as float64, C-contiguous; a broadcast view (every stride 0: a constant z
    on a large grid, ``pipeline.flight_altitude``) is kept as it is (no grid of copies)."""
    a = np.asarray(altitude_m)
    if a.ndim == 2 and a.dtype == np.float64 and all(st == 0 for st in a.strides):
        return a
    return np.ascontiguousarray(a, dtype=np.float64)


def reach_window(terrain: Terrain, r: Radar) -> tuple[int, int, int, int] | None:
    """The cells (row0, row1, col0, col1, inclusive) within REACH_RANGES * R_max of ``r``'s
    site, or None where that is the whole grid."""
    rows, cols = terrain.shape
    half = math.ceil(REACH_RANGES * r.range_m / terrain.cell_size_m)
    fr, fc = terrain.fractional_index(r.x_m, r.y_m)
    own_r = min(max(int(math.floor(float(fr) + 0.5)), 0), rows - 1)
    own_c = min(max(int(math.floor(float(fc) + 0.5)), 0), cols - 1)
    win = (max(own_r - half, 0), min(own_r + half, rows - 1),
           max(own_c - half, 0), min(own_c + half, cols - 1))
    return None if win == (0, rows - 1, 0, cols - 1) else win


def antenna_altitudes(terrain: Terrain, radars: tuple[Radar, ...]) -> list[float]:
    """Each radar's antenna altitude (m AMSL): the DEM at its site (0 off it or on NODATA)
    plus its height above ground."""
    ant: list[float] = []
    for r in radars:
        ground = float(terrain.sample(r.x_m, r.y_m))
        ant.append((ground if math.isfinite(ground) else 0.0) + r.height_agl_m)
    return ant


def layer_window(terrain: Terrain, r: Radar) -> tuple[int, int, int, int] | None:
    """The cells radar ``r``'s layer is computed on: on grids over WINDOW_MIN_CELLS its reach
    (the whole grid's window where the reach covers it: such a layer is swept as a window,
    its outer ring coarse, reach.window_viewshed), else None (the whole grid)."""
    from .reach import radar_window

    rows, cols = terrain.shape
    return radar_window(terrain, r) if rows * cols > WINDOW_MIN_CELLS else None


def flight_target(alt: FloatArray) -> tuple[FloatArray | float, FloatArray, float]:
    """The viewshed's target altitude (a scalar where z is constant, the usual case) and
    the kernel's (z grid, z scalar) pair for it."""
    broadcast = alt.ndim == 2 and all(st == 0 for st in alt.strides)
    constant = alt.size > 0 and (broadcast or bool(alt.min() == alt.max()))
    target: FloatArray | float = float(alt.flat[0]) if constant else alt
    alt_grid = np.zeros((1, 1)) if constant else alt
    alt_scalar = float(alt.flat[0]) if constant else 0.0
    return target, alt_grid, alt_scalar


@dataclass(frozen=True)
class ViewshedPiece:
    """One masked radar's viewshed to compute where it runs (a Dask worker): the radar,
    its antenna altitude (m AMSL) and window as the risk field computes them."""

    index: int
    radar: Radar
    antenna_alt_m: float
    window: tuple[int, int, int, int] | None
    curvature: bool = True


@dataclass(frozen=True, eq=False)
class ViewshedResult:
    """A piece's V_i: zlib-compressed packbits of its window (the whole grid without one),
    the grid shape it ran on and the worker that ran it (``distributed.where()``)."""

    index: int
    shape: tuple[int, int]
    window: tuple[int, int, int, int] | None
    visible_z: bytes
    worker: str

    def window_visible(self) -> BoolArray:
        """V_i on the window's cells (the whole grid without a window)."""
        rows, cols = self.shape
        r0, r1, c0, c1 = self.window or (0, rows - 1, 0, cols - 1)
        h, w = r1 - r0 + 1, c1 - c0 + 1
        bits = np.frombuffer(zlib.decompress(self.visible_z), dtype=np.uint8)
        part: BoolArray = np.unpackbits(bits, count=h * w).reshape(h, w).astype(bool)
        return part

    def visible(self) -> BoolArray:
        """V_i on the whole grid (False outside the window), as ``viewshed`` returns it."""
        rows, cols = self.shape
        r0, r1, c0, c1 = self.window or (0, rows - 1, 0, cols - 1)
        part = self.window_visible()
        if self.window is None:
            return part
        out = np.zeros((rows, cols), dtype=bool)
        out[r0:r1 + 1, c0:c1 + 1] = part
        return out


def viewshed_pieces(terrain: Terrain, radars: tuple[Radar, ...], *, curvature: bool = True
                    ) -> list[ViewshedPiece]:
    """One piece per masked radar, in radar order, as :func:`risk_field` would compute it."""
    ant = antenna_altitudes(terrain, radars)
    return [ViewshedPiece(index=i, radar=r, antenna_alt_m=ant[i],
                          window=layer_window(terrain, r), curvature=curvature)
            for i, r in enumerate(radars) if r.masking]


def compute_viewshed(grid: GridContext, piece: ViewshedPiece) -> ViewshedResult:
    """A masked radar's viewshed on ``grid`` (terrain and z loaded where it runs), bitwise
    the one :func:`risk_field` computes in this process (the same float32 terrain copies;
    a windowed piece on its window's sub-grid, :func:`stealthplan.reach.window_viewshed`)."""
    from .distributed import where
    from .reach import OUTER_BLOCK, block_means, window_viewshed

    terrain = grid.terrain
    key = "radar.elev32"
    if key not in grid.memo:
        grid.memo[key] = (np.ascontiguousarray(terrain.elevation_m, dtype=np.float32),
                          flight_target(altitude_grid(grid.altitude_m))[0])
    elev32, target = cast(tuple[npt.NDArray[np.float32], FloatArray | float],
                          grid.memo[key])
    r = piece.radar
    if piece.window is not None:
        if "radar.blocks32" not in grid.memo:  # the outer rings' terrain, once a worker
            grid.memo["radar.blocks32"] = block_means(elev32, OUTER_BLOCK)
        vis = window_viewshed(terrain, elev32, r, piece.antenna_alt_m, target, piece.window,
                              curvature=piece.curvature,
                              blocks32=cast(npt.NDArray[np.float32], grid.memo["radar.blocks32"]))
    else:
        if "radar.elev32_t" not in grid.memo:
            grid.memo["radar.elev32_t"] = np.ascontiguousarray(elev32.T)
        fr, fc = terrain.fractional_index(r.x_m, r.y_m)
        vis = viewshed(elev32, terrain.cell_size_m, float(fr), float(fc), piece.antenna_alt_m,
                       target, curvature=piece.curvature,
                       elevation_t_m=cast(npt.NDArray[np.float32], grid.memo["radar.elev32_t"]))
    packed = zlib.compress(np.packbits(np.ascontiguousarray(vis)).tobytes(), 1)
    return ViewshedResult(index=piece.index, shape=terrain.shape, window=piece.window,
                          visible_z=packed, worker=where())


def _radar_layers(
    terrain: Terrain, radars: tuple[Radar, ...], alt: FloatArray, *, high_risk_ratio: float,
    curvature: bool, workers: int | None, on_radar: Callable[[int, int], None] | None = None,
    visibility: Callable[[int], BoolArray] | None = None,
) -> tuple[npt.NDArray[np.float32], BoolArray, npt.NDArray[np.uint8], list[float]]:
    """sum_i rho_i, the high-risk mask, the packed V_i bits and the antenna altitudes of
    ``radars`` (z per cell ``alt``); ``on_radar(k, n)`` after each radar's layer;
    ``visibility(i)`` a masked radar's V_i where computed elsewhere."""
    import threading

    done = [0]
    done_lock = threading.Lock()
    rows, cols = terrain.shape
    c = terrain.cell_size_m
    bits = np.zeros((len(radars), (rows * cols + 7) // 8), dtype=np.uint8)
    ant = antenna_altitudes(terrain, radars)
    no_vis = np.ones((1, 1), dtype=np.bool_)
    # One float32 copy of the terrain shared by all radars halves the sweeps' memory traffic
    # (1 mm steps at 10 km: far below any DEM's accuracy), and its transpose for the sweeps'
    # east/west cones (~20 % faster per viewshed); a constant flight altitude (the
    # threshold, the usual case) is passed as a scalar rather than read from a grid per cell.
    # (viewsheds computed elsewhere need neither copy)
    elev32 = (np.ascontiguousarray(terrain.elevation_m, dtype=np.float32)
              if visibility is None else np.zeros((1, 1), dtype=np.float32))
    elev32_t = (np.ascontiguousarray(elev32.T)
                if visibility is None and any(r.masking for r in radars) else elev32)
    target, alt_grid, alt_scalar = flight_target(alt)
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(radars), 2))

    def run(indices: list[int]) -> tuple[npt.NDArray[np.float32], BoolArray]:
        rho = np.zeros((rows, cols), dtype=np.float32)
        high = np.zeros((rows, cols), dtype=bool)
        for i in indices:
            r = radars[i]
            win = layer_window(terrain, r)
            if r.masking and visibility is not None:
                vis = visibility(i)
            elif r.masking:
                fr, fc = terrain.fractional_index(r.x_m, r.y_m)
                vis = viewshed(elev32, c, float(fr), float(fc), ant[i], target,
                               curvature=curvature, elevation_t_m=elev32_t, window=win)
            else:
                vis = no_vis
            accumulate_rho(rho, high, bits[i], vis, alt_grid, alt_scalar, c, r.x_m, r.y_m,
                        ant[i], r.range_m, r.weight, high_risk_ratio, r.masking,
                        whole_grid((rows, cols)) if win is None
                        else np.array(win, dtype=np.int64), 0, 0)
            if on_radar is not None:
                with done_lock:
                    done[0] += 1
                    on_radar(done[0], len(radars))
        return rho, high

    chunks = [list(range(k, len(radars), n_workers)) for k in range(n_workers)]
    if n_workers == 1:
        parts = [run(chunks[0])]
    else:
        with ThreadPoolExecutor(max_workers=n_workers) as pool:
            parts = list(pool.map(run, chunks))
    rho, high = parts[0]
    for extra_rho, extra_high in parts[1:]:
        rho += extra_rho
        high |= extra_high
    return rho, high, bits, ant
