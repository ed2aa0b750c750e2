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

import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import numpy.typing as npt

from . import los
from .arrays import BoolArray, FloatArray, lazy_zeros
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


def window_viewshed(terrain: Terrain, elev32: npt.NDArray[np.float32], r: Radar,
                    antenna_alt_m: float, target: FloatArray | float, win: Window, *,
                    curvature: bool = True, threads: int = 1) -> BoolArray:
    """Radar ``r``'s V_i on the cells of ``win`` (row0, row1, col0, col1, inclusive; a
    window-shaped bool array): the viewshed of the window's sub-grid of ``elev32`` (the
    terrain's elevation as float32; ``target`` a scalar or the whole grid's z per cell).
    The local and the cluster's viewsheds both run this (``threads``: ``viewshed``'s, the
    same result)."""
    r0, r1, c0, c1 = win
    sub = np.ascontiguousarray(elev32[r0:r1 + 1, c0:c1 + 1], dtype=np.float32)
    sub_t = np.ascontiguousarray(sub.T)
    tgt: FloatArray | float = (target if isinstance(target, float)
                               else np.ascontiguousarray(target[r0:r1 + 1, c0:c1 + 1]))
    fr, fc = terrain.fractional_index(r.x_m, r.y_m)
    return viewshed(sub, terrain.cell_size_m, float(fr) - r0, float(fc) - c0, antenna_alt_m,
                    tgt, curvature=curvature, elevation_t_m=sub_t, threads=threads)


def windowed_layers(
    terrain: Terrain, radars: tuple[Radar, ...], alt: FloatArray, *, high_risk_ratio: float,
    curvature: bool, workers: int | None, on_radar: Callable[[int, int], None] | None = None,
    visibility: Callable[[int], BoolArray] | None = None,
) -> tuple[npt.NDArray[np.float32], BoolArray, npt.NDArray[np.uint8], npt.NDArray[np.int64],
           list[float]]:
    """sum_i rho_i, the high-risk mask, the windowed V_i bits, the windows (radars x 4) and
    the antenna altitudes of ``radars`` (module docstring); ``on_radar(k, n)`` after each
    radar; ``visibility(i)`` a masked radar's V_i on the grid where computed elsewhere."""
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

    def part(i: int, threads: int) -> BoolArray | None:
        r, (r0, r1, c0, c1) = radars[i], wins[i]
        if not r.masking:
            return None
        if visibility is not None:
            return np.ascontiguousarray(visibility(i)[r0:r1 + 1, c0:c1 + 1])
        return window_viewshed(terrain, elev32, r, ant[i], target, wins[i],
                               curvature=curvature, threads=threads)

    def add(i: int, vis: BoolArray | None) -> None:
        r, (r0, r1, c0, c1) = radars[i], wins[i]
        if vis is None:
            grid_vis = np.ones((1, 1), dtype=np.bool_)
            vis = np.ones((r1 - r0 + 1, c1 - c0 + 1), dtype=bool)
        else:  # lazily resident: only the window's cells' pages
            grid_vis = lazy_zeros((rows, cols), dtype=np.bool_)
            grid_vis[r0:r1 + 1, c0:c1 + 1] = vis
        accumulate_rho(rho, high, no_bits, grid_vis, alt_grid, alt_scalar, cell, r.x_m,
                       r.y_m, ant[i], r.range_m, r.weight, high_risk_ratio, r.masking,
                       np.array(wins[i], dtype=np.int64))
        packed = np.packbits(vis)
        bits[offsets[i]:offsets[i] + packed.size] = packed
        if on_radar is not None:
            on_radar(i + 1, len(radars))

    # one radar's viewshed at a time on both cores (its cones in two threads), while one
    # thread adds the previous radar's rho_i: one window's terrain in memory at a time
    threads = max(1, min(workers or os.cpu_count() or 1, 2))
    with ThreadPoolExecutor(max_workers=1) as adder:
        last: Future[None] | None = None
        for i in range(len(radars)):
            vis = part(i, threads)
            if last is not None:
                last.result()
            last = adder.submit(add, i, vis)
        if last is not None:
            last.result()
    return rho, high, bits, windows, ant


def extend_risk_field(
    risk: RiskField, radars: tuple[Radar, ...] | list[Radar], *, curvature: bool = True,
    workers: int | None = None,
) -> RiskField:
    """``risk`` plus ``radars`` (eqs. 5-9): only the new radars' viewsheds and rho_i are
    computed, and added to a copy of the field (the re-plan's pop-up radars). Equal to
    ``risk_field`` over all the radars up to float32 rounding of the sum's order."""
    radars = tuple(radars)
    if not radars:
        return risk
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
