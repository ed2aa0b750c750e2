"""The risk field of a large grid (long range, issue 24), each radar within its reach.

On grids above ``radar.WINDOW_MIN_CELLS`` cells :func:`stealthplan.radar.risk_field` comes
here. Each radar's V_i and rho_i (eq. 8) are computed only within its reach window
(``radar.reach_window``: REACH_RANGES * R_max of its site; beyond, rho_i < 0.16 % of its
level at R_max and is left 0), and its viewshed runs on the window's own sub-grid
(:func:`window_viewshed`: the fan of rays spaced for the window, not for the whole grid, so
about half the rays of a whole-grid sweep clipped to it; V_i differs from the whole grid's
only where two neighbouring rays interpolate a horizon differently). What the field holds:

- rho as one float32 grid, summed in radar order by one thread while the next radar's
  viewshed runs (its cones in two threads): the field is the same whatever the timing;
- the high-risk mask, one bool grid;
- V_i bit-packed per window (:mod:`stealthplan.los`): <= 0.14 GiB for 100 radars of R_max
  3-15 km at 28 m cells, against 1.5 GiB over the 1.2e8-cell grid;
- no float32 copy of the elevation where it is float32 already (a large grid's is), no
  transposed copy of the whole grid: each viewshed crops its window (two float32 copies of
  the window while it runs, one radar at a time, and the V_i of the one being added).

Smaller grids keep the whole-grid layers of ``radar._radar_layers``: their fields, and so
the shipped missions' plans, do not change. :func:`extend_risk_field` (the re-plan's
pop-up radars) adds radars to a field of either layout.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import numpy.typing as npt
from numba import njit

from . import los
from .arrays import BoolArray, FloatArray
from .corridor_rho import lattice_add, lattice_shape, mark_high, touch_pages
from .radar import (
    Radar,
    RiskField,
    accumulate_rho,
    antenna_altitudes,
    flight_target,
    reach_window,
    risk_field,
)
from .terrain import Terrain
from .viewshed import viewshed

Window = tuple[int, int, int, int]


def radar_window(terrain: Terrain, r: Radar) -> Window:
    """Radar ``r``'s reach window (the whole grid where its reach covers it)."""
    rows, cols = terrain.shape
    return reach_window(terrain, r) or (0, rows - 1, 0, cols - 1)


class WindowScratch:
    """Two float32 buffers, reused from radar to radar, that :func:`window_viewshed` crops
    a window and its transpose into (the transpose written by the viewshed's east/west thread,
    ``viewshed(transpose_into=)``): a fresh ~0.1 GiB array per window and numpy's strided
    transposed copy took 7-10 s of the 3 x 3 mosaic's 100 radars."""

    def __init__(self) -> None:
        self._a = np.zeros(0, dtype=np.float32)
        self._b = np.zeros(0, dtype=np.float32)

    def pair(self, rows: int, cols: int) -> tuple[npt.NDArray[np.float32],
                                                  npt.NDArray[np.float32]]:
        """A (rows, cols) and a (cols, rows) C-contiguous view, contents undefined."""
        n = rows * cols
        if self._a.size < n:
            self._a = np.empty(n, dtype=np.float32)
            self._b = np.empty(n, dtype=np.float32)
        return self._a[:n].reshape(rows, cols), self._b[:n].reshape(cols, rows)


#: V_i at full resolution within this many R_max of the site (the high-risk cells, rho_i >=
#: 1, lie within R_max); beyond it, out to the reach, on OUTER_BLOCK x OUTER_BLOCK blocks.
INNER_RANGES = 1.5
#: Block side (cells) of the outer ring's viewshed: its terrain the block mean (NaN-aware).
OUTER_BLOCK = 4
#: The outer ring is coarsened only where the inner radius spans at least this many blocks.
OUTER_MIN_BLOCKS = 8


def inner_window(terrain: Terrain, r: Radar, win: Window) -> Window | None:
    """The cells of ``win`` within INNER_RANGES * R_max of ``r``'s site that
    :func:`window_viewshed` sweeps at full resolution, or None where it sweeps the whole
    window so (a reach of few blocks, or a window no larger)."""
    cell = terrain.cell_size_m
    half = math.ceil(INNER_RANGES * r.range_m / cell)
    if INNER_RANGES * r.range_m < OUTER_MIN_BLOCKS * OUTER_BLOCK * cell:
        return None
    fr, fc = terrain.fractional_index(r.x_m, r.y_m)
    own_r = int(math.floor(float(fr) + 0.5))
    own_c = int(math.floor(float(fc) + 0.5))
    r0, r1, c0, c1 = win
    inner = (max(own_r - half, r0), min(own_r + half, r1),
             max(own_c - half, c0), min(own_c + half, c1))
    return None if inner == win else inner


@njit(cache=True, nogil=True)
def _block_mean(grid, br0, bc0, m, out):  # type: ignore[no-untyped-def]
    """``out[i, j]`` = the mean of the finite cells of block (br0 + i, bc0 + j) of ``grid``
    in m x m blocks from its corner (NaN where none is: NODATA never blocks)."""
    rows, cols = grid.shape
    br, bc = out.shape
    tot = np.zeros(bc)
    cnt = np.zeros(bc)
    for bi in range(br):
        tot[:] = 0.0
        cnt[:] = 0.0
        for r in range((br0 + bi) * m, min((br0 + bi + 1) * m, rows)):
            for bj in range(bc):
                s = 0.0
                k = 0
                for c in range((bc0 + bj) * m, min((bc0 + bj + 1) * m, cols)):
                    v = grid[r, c]
                    if v == v:  # not NaN
                        s += v
                        k += 1
                tot[bj] += s
                cnt[bj] += k
        for bj in range(bc):
            out[bi, bj] = tot[bj] / cnt[bj] if cnt[bj] > 0 else np.nan


def block_means(grid: npt.NDArray[np.floating], m: int,
                blocks: Window | None = None) -> npt.NDArray[np.floating]:
    """The m x m block means of ``grid`` (blocks from its corner; NaN-aware), of every block
    or of ``blocks`` (block row0, row1, col0, col1, inclusive): the same values either way."""
    rows, cols = grid.shape
    b0, b1, d0, d1 = blocks or (0, -(-rows // m) - 1, 0, -(-cols // m) - 1)
    out = np.empty((b1 - b0 + 1, d1 - d0 + 1), dtype=grid.dtype)
    _block_mean(grid, b0, d0, m, out)
    return out


@njit(cache=True, nogil=True)
def _spread(coarse, m, off_r, off_c, out):  # type: ignore[no-untyped-def]
    """``out[i, j] = coarse[(off_r + i) // m, (off_c + j) // m]``: each block row expanded
    once, then copied to its cells' rows."""
    nr, nc = out.shape
    line = np.empty(nc, dtype=out.dtype)
    last = -1
    for i in range(nr):
        bi = (off_r + i) // m
        if bi != last:
            for j in range(nc):
                line[j] = coarse[bi, (off_c + j) // m]
            last = bi
        out[i, :] = line


def window_viewshed(terrain: Terrain, elev32: npt.NDArray[np.float32], r: Radar,
                    antenna_alt_m: float, target: FloatArray | float, win: Window, *,
                    curvature: bool = True, threads: int = 1,
                    scratch: WindowScratch | None = None,
                    blocks32: npt.NDArray[np.float32] | None = None) -> BoolArray:
    """Radar ``r``'s V_i on the cells of ``win`` (row0, row1, col0, col1, inclusive; a
    window-shaped bool array) from ``elev32`` (the terrain's elevation as float32;
    ``target`` a scalar or the whole grid's z per cell), in two resolutions: within
    :func:`inner_window` (INNER_RANGES * R_max) the viewshed of that sub-grid; beyond it the
    viewshed of the blocks of OUTER_BLOCK x OUTER_BLOCK cells that cover the window (block
    means of terrain and z, blocks counted from the grid's corner: ``blocks32``, where
    given, is :func:`block_means` of the whole ``elev32``, the same values), each block's
    value on its cells. There rho_i < (1 / INNER_RANGES)^4 = 0.2 of its
    level at R_max, and the block-mean terrain sees a little more than the cells do (on the
    3 x 3 mosaic, 0.26 % of the ring's cells disagree with the full-resolution sweep, most of
    them seen by the blocks only); the sweep costs a sixteenth. The local and the cluster's
    viewsheds both run this (``threads``: ``viewshed``'s, the same result; ``scratch``:
    buffers to crop into, the same result)."""
    inner = inner_window(terrain, r, win)
    r0, r1, c0, c1 = win
    fri, fci = terrain.fractional_index(r.x_m, r.y_m)
    fr, fc = float(fri), float(fci)
    cell = terrain.cell_size_m
    vis: BoolArray
    if inner is not None:
        m = OUTER_BLOCK
        blk = (r0 // m, r1 // m, c0 // m, c1 // m)
        b0, b1, d0, d1 = blk
        zc = np.ascontiguousarray(block_means(elev32, m, blk) if blocks32 is None
                                  else blocks32[b0:b1 + 1, d0:d1 + 1])
        tc = target if isinstance(target, float) else block_means(target, m, blk)
        half = (m - 1) / 2.0
        vc = viewshed(zc, cell * m, (fr - half) / m - b0, (fc - half) / m - d0,
                      antenna_alt_m, tc, curvature=curvature, threads=threads)
        vis = np.empty((r1 - r0 + 1, c1 - c0 + 1), dtype=np.bool_)
        _spread(vc, m, r0 - b0 * m, c0 - d0 * m, vis)
        i0, i1, j0, j1 = inner
        vis[i0 - r0:i1 - r0 + 1, j0 - c0:j1 - c0 + 1] = _fine_viewshed(
            terrain, elev32, fr, fc, antenna_alt_m, target, inner, curvature=curvature,
            threads=threads, scratch=scratch)
        return vis
    return _fine_viewshed(terrain, elev32, fr, fc, antenna_alt_m, target, win,
                          curvature=curvature, threads=threads, scratch=scratch)


def _fine_viewshed(terrain: Terrain, elev32: npt.NDArray[np.float32], fr: float, fc: float,
                   antenna_alt_m: float, target: FloatArray | float, win: Window, *,
                   curvature: bool, threads: int, scratch: WindowScratch | None) -> BoolArray:
    """The viewshed of ``win``'s sub-grid at full resolution (the antenna at fractional
    grid index ``fr``, ``fc``)."""
    r0, r1, c0, c1 = win
    sub, sub_t = (scratch or WindowScratch()).pair(r1 - r0 + 1, c1 - c0 + 1)
    np.copyto(sub, elev32[r0:r1 + 1, c0:c1 + 1])
    tgt: FloatArray | float = (target if isinstance(target, float)
                               else np.ascontiguousarray(target[r0:r1 + 1, c0:c1 + 1]))
    return viewshed(sub, terrain.cell_size_m, float(fr) - r0, float(fc) - c0, antenna_alt_m,
                    tgt, curvature=curvature, transpose_into=sub_t, threads=threads)


def windowed_layers(
    terrain: Terrain, radars: tuple[Radar, ...], alt: FloatArray, *, high_risk_ratio: float,
    curvature: bool, workers: int | None, on_radar: Callable[[int, int], None] | None = None,
    visibility: Callable[[int], BoolArray] | None = None, rho_blocks: bool = False,
) -> tuple[npt.NDArray[np.float32], BoolArray, npt.NDArray[np.uint8], npt.NDArray[np.int64],
           list[float], npt.NDArray[np.float64] | None]:
    """sum_i rho_i, the high-risk mask, the windowed V_i bits, the windows (radars x 4),
    the antenna altitudes of ``radars`` (module docstring) and the lattice (None without
    ``rho_blocks``); ``on_radar(k, n)`` after each radar; ``visibility(i)`` a masked radar's
    V_i on the grid where computed elsewhere. ``rho_blocks``: rho is left zero, each radar's
    high-risk cells are found within ``corridor_rho.high_box`` only, and the lattice holds
    sum_i rho_i on the coarse level's lattice (``corridor_rho.lattice_add``), from which
    :class:`~stealthplan.corridor_rho.CorridorRho` makes rho's two levels."""
    rows, cols = terrain.shape
    cell = terrain.cell_size_m
    ant = antenna_altitudes(terrain, radars)
    wins = [radar_window(terrain, r) for r in radars]
    windows = np.array(wins, dtype=np.int64).reshape(-1, 4)
    offsets = los.window_offsets(windows)
    bits = np.zeros(int(offsets[-1]), dtype=np.uint8)
    rho = np.zeros((rows, cols), dtype=np.float32)
    high = np.zeros((rows, cols), dtype=bool)
    elev32 = (np.ascontiguousarray(terrain.elevation_m, dtype=np.float32)
              if visibility is None and any(r.masking for r in radars)
              else np.zeros((1, 1), dtype=np.float32))
    target, alt_grid, alt_scalar = flight_target(alt)
    no_bits = np.zeros(0, dtype=np.uint8)
    lattice = (np.zeros(lattice_shape(terrain.shape), dtype=np.float64) if rho_blocks
               else None)
    scratch = WindowScratch()
    blocks32 = (block_means(elev32, OUTER_BLOCK) if visibility is None and any(
        r.masking and inner_window(terrain, r, w) is not None for r, w in zip(radars, wins,
                                                                              strict=True))
        else None)

    def part(i: int, threads: int) -> BoolArray | None:
        r, (r0, r1, c0, c1) = radars[i], wins[i]
        if not r.masking:
            return None
        if visibility is not None:
            return np.ascontiguousarray(visibility(i)[r0:r1 + 1, c0:c1 + 1])
        return window_viewshed(terrain, elev32, r, ant[i], target, wins[i],
                               curvature=curvature, threads=threads, scratch=scratch,
                               blocks32=blocks32)

    def add(i: int, vis: BoolArray | None) -> None:
        r, (r0, r1, c0, c1) = radars[i], wins[i]
        if vis is None:
            vis = np.ones((r1 - r0 + 1, c1 - c0 + 1), dtype=bool)
        if lattice is not None:
            fr, fc = terrain.fractional_index(r.x_m, r.y_m)
            mark_high(high, vis, wins[i], fr=float(fr), fc=float(fc), cell_m=cell,
                      alt=alt_grid, alt_scalar=alt_scalar, site=(r.x_m, r.y_m, ant[i]),
                      range_m=r.range_m, weight=r.weight, ratio_threshold=high_risk_ratio,
                      masking=r.masking)
            lattice_add(lattice, vis, wins[i], terrain, alt_grid, alt_scalar,
                        (r.x_m, r.y_m, ant[i]), r)
        else:
            accumulate_rho(rho, high, no_bits, vis, alt_grid, alt_scalar, cell, r.x_m,
                           r.y_m, ant[i], r.range_m, r.weight, high_risk_ratio, r.masking,
                           np.array(wins[i], dtype=np.int64), r0, c0)
        packed = np.packbits(vis)
        bits[offsets[i]:offsets[i] + packed.size] = packed
        if on_radar is not None:
            on_radar(i + 1, len(radars))

    # one radar's viewshed at a time on both cores (its cones in two threads), while one
    # thread adds the previous radar's rho_i: one window's terrain in memory at a time
    threads = max(1, min(workers or os.cpu_count() or 1, 2))
    with ThreadPoolExecutor(max_workers=1) as adder:
        last: Future[None] | None = None
        if rho_blocks:  # rho's pages become resident beside the first viewshed, not later
            last = adder.submit(touch_pages, rho)
        for i in range(len(radars)):
            vis = part(i, threads)
            if last is not None:
                last.result()
            last = adder.submit(add, i, vis)
        if last is not None:
            last.result()
    return rho, high, bits, windows, ant, lattice


def extend_risk_field(
    risk: RiskField, radars: tuple[Radar, ...] | list[Radar], *, curvature: bool = True,
    workers: int | None = None,
) -> RiskField:
    """``risk`` plus ``radars`` (eqs. 5-9): only the new radars' viewsheds and rho_i are
    computed, and added to a copy of the field (the re-plan's pop-up radars). Equal to
    ``risk_field`` over all the radars up to float32 rounding of the sum's order. A field
    in two levels (``rho_levels``) is refined everywhere first."""
    radars = tuple(radars)
    if not radars:
        return risk
    if risk.rho_levels is not None:  # the sum below is of full-resolution fields
        risk.rho_levels.refine_all()
    new = risk_field(risk.terrain, radars, risk.altitude_m,
                     high_risk_ratio=risk.high_risk_ratio, curvature=curvature,
                     workers=workers)
    rho, high = new.rho, new.high_risk
    rho += risk.rho
    high |= risk.high_risk
    windows = (None if risk.los_windows is None or new.los_windows is None
               else np.concatenate([risk.los_windows, new.los_windows]))
    return RiskField(
        terrain=risk.terrain, radars=risk.radars + radars, altitude_m=risk.altitude_m, rho=rho,
        high_risk=high, visible_bits=np.concatenate([risk.visible_bits, new.visible_bits]),
        antenna_alt_m=risk.antenna_alt_m + new.antenna_alt_m,
        high_risk_ratio=risk.high_risk_ratio, los_windows=windows,
    )
