"""Coarse to fine: the eq. 10 search on a large grid in two levels (long range, SPEC section 5
``search.levels``).

Below :data:`LEVELS_MIN_CELLS` the grid is searched in one level, exactly as
:func:`.astar.search` does. Above it:

1. a coarse grid of ``k x k`` blocks over the whole area, its rho the mean of rho over each
   block's passable cells (given ``rho_levels``, as the pipeline's plans are: that mean
   estimated on a lattice, and rho full resolution only where refined,
   :mod:`stealthplan.corridor_rho`); :func:`.astar.search` runs on it at cell size ``k *
   cell_size_m`` between the blocks holding start and goal twice: with a block passable where
   at least half its cells are (few false shortcuts) and where any is (no way lost);
2. the full-resolution search runs inside a corridor: both coarse routes' blocks dilated by
   ``corridor_blocks`` blocks, cropped to the corridor's bounding box (without an RCS table);
   where it finds no path (the corridor pinches off the way) the corridor is doubled, up to
   the whole grid (which is then the one-level search).

What is kept: the path is a path of the full-resolution graph (same passable cells, same eq.
11 edge costs), so its cost is an upper bound of the optimum; how close, measured over
seeded scenarios, is in docs/longrange.md. The search itself lives in astar.py; this module
only restricts the passable mask it is given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from ..arrays import BoolArray, lazy_zeros
from ..errors import NoPathError
from .astar import AspectField, GridPath, cell_centres_m, search

if TYPE_CHECKING:
    from ..corridor_rho import CorridorRho

#: Grids up to this many cells are searched in one level (every shipped mission; one 3601^2
#: SRTM tile, 1.3e7 cells, too).
LEVELS_MIN_CELLS = 16_000_000
#: The coarse level aims at about this many blocks.
COARSE_TARGET_CELLS = 1_000_000
#: A coarse block is passable where at least this share of its cells is: tried in turn.
COARSE_MIN_FRACTIONS = (0.5, 0.0)
#: Corridor half-width around the coarse route, in coarse blocks (doubled on failure).
CORRIDOR_BLOCKS = 3

#: progress callback: (what, done, total)
ProgressCallback = Callable[[str, int, int], None]


@dataclass(frozen=True)
class SearchLevel:
    """One level of the search: its cell size, the cells it searched over, the nodes it
    closed (report.json ``search.levels``)."""

    cell_size_m: float
    cells: int
    explored_nodes: int

    def as_dict(self) -> dict[str, float | int]:
        return {"cell_size_m": self.cell_size_m, "cells": self.cells,
                "explored_nodes": self.explored_nodes}


@dataclass(frozen=True, eq=False)
class LevelledPath(GridPath):
    """A :class:`GridPath` of the full-resolution grid with the levels that found it;
    ``explored_nodes`` is their sum. Searched coarse to fine: ``corridor`` the blocks of
    ``block`` x ``block`` cells the full-resolution search ran in (None: the whole grid)."""

    levels: tuple[SearchLevel, ...] = ()
    block: int = 1
    corridor: BoolArray | None = None


def coarse_factor(cells: int, target_cells: int | None = None) -> int:
    """Block side k (>= 2) for a coarse level of about ``target_cells`` blocks (None:
    COARSE_TARGET_CELLS)."""
    target = COARSE_TARGET_CELLS if target_cells is None else target_cells
    return max(2, math.ceil(math.sqrt(cells / max(1, target))))


def coarsen(passable: BoolArray, rho: npt.NDArray[np.floating], k: int, *,
            min_fraction: float = 0.0) -> tuple[BoolArray, npt.NDArray[np.float32]]:
    """The ``k x k`` block grid: passable where more than ``min_fraction`` of its cells
    (of those on the grid) are (0: any; :func:`coarse_passable`), rho the mean of rho over
    the passable cells (0 where none). Computed a strip of k rows at a time (float64
    sums)."""
    rows, cols = passable.shape
    br, bc = -(-rows // k), -(-cols // k)
    crho = np.zeros((br, bc), dtype=np.float32)
    starts = np.arange(0, cols, k)
    for i in range(br):
        p = passable[i * k:(i + 1) * k]
        r = np.where(p, rho[i * k:(i + 1) * k], 0.0).astype(np.float64)
        cnt = np.add.reduceat(p.sum(axis=0), starts)
        tot = np.add.reduceat(r.sum(axis=0), starts)
        crho[i] = np.where(cnt > 0, tot / np.maximum(cnt, 1), 0.0)
    return coarse_passable(passable, k, min_fraction=min_fraction), crho


def coarse_passable(passable: BoolArray, k: int, *, min_fraction: float = 0.0) -> BoolArray:
    """:func:`coarsen`'s passable blocks alone (no rho), a strip of k rows at a time."""
    rows, cols = passable.shape
    br, bc = -(-rows // k), -(-cols // k)
    cp = np.zeros((br, bc), dtype=np.bool_)
    starts = np.arange(0, cols, k)
    size = np.add.reduceat(np.ones(cols, dtype=np.int64), starts)
    for i in range(br):
        p = passable[i * k:(i + 1) * k]
        cnt = np.add.reduceat(p.sum(axis=0), starts)
        cp[i] = (cnt > 0) & (cnt >= min_fraction * size * p.shape[0])
    return cp


def search_levels(
    passable: BoolArray,
    rho: npt.NDArray[np.floating],
    cell_size_m: float,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    w: float,
    risk_weight: float,
    node_risk_weight: float,
    plain_astar: bool = False,
    aspect: AspectField | None = None,
    min_cells: int | None = None,
    coarse_target_cells: int | None = None,
    corridor_blocks: int = CORRIDOR_BLOCKS,
    on_progress: ProgressCallback | None = None,
    rho_levels: CorridorRho | None = None,
) -> LevelledPath:
    """The eq. 10 search of :func:`.astar.search` (same arguments), in one level up to
    ``min_cells`` cells (None: LEVELS_MIN_CELLS) and coarse to fine above (module
    docstring). ``rho_levels``: ``rho``
    is full resolution only where that refines it (:mod:`stealthplan.corridor_rho`); the
    coarse level's rho is its ``coarse``, and each corridor (with its margin), or the whole
    grid, is refined before it is searched."""
    kw: dict[str, float | bool] = dict(w=w, risk_weight=risk_weight,
                                       node_risk_weight=node_risk_weight,
                                       plain_astar=plain_astar)

    def run(p: BoolArray, r: npt.NDArray[np.floating], cell: float, s: tuple[int, int],
            g: tuple[int, int], a: AspectField | None) -> GridPath:
        return search(p, r, cell, s, g, aspect=a, w=w, risk_weight=risk_weight,
                      node_risk_weight=node_risk_weight, plain_astar=plain_astar)

    rows, cols = passable.shape
    cells = rows * cols
    if cells <= (LEVELS_MIN_CELLS if min_cells is None else min_cells):
        if rho_levels is not None:
            rho_levels.refine_all()
        p = run(passable, rho, cell_size_m, start, goal, aspect)
        return _levelled(p, (SearchLevel(float(cell_size_m), cells, p.explored_nodes),))
    k = coarse_factor(cells, coarse_target_cells) if rho_levels is None else rho_levels.k
    cs = (int(start[0]) // k, int(start[1]) // k)
    cg = (int(goal[0]) // k, int(goal[1]) // k)
    if not (0 <= start[0] < rows and 0 <= start[1] < cols and passable[start]
            and 0 <= goal[0] < rows and 0 <= goal[1] < cols and passable[goal]):
        run(passable, rho, cell_size_m, start, goal, aspect)  # raises its error (rho unread)
    levels: list[SearchLevel] = []
    on_route: BoolArray | None = None
    # two coarse routes, on blocks at least half passable (few false shortcuts) and on blocks
    # with any passable cell (no way lost); the corridor holds both, the fine search picks
    for frac in COARSE_MIN_FRACTIONS:
        if rho_levels is None:
            cp, crho = coarsen(passable, np.asarray(rho), k, min_fraction=frac)
        else:
            cp, crho = coarse_passable(passable, k, min_fraction=frac), rho_levels.coarse.copy()
        cp[cs] = cp[cg] = True  # the end blocks hold passable end cells
        try:
            coarse = run(cp, crho, cell_size_m * k, cs, cg, None)
        except NoPathError:
            continue
        levels.append(SearchLevel(float(cell_size_m * k), int(cp.size), coarse.explored_nodes))
        if on_route is None:
            on_route = np.zeros(cp.shape, dtype=np.bool_)
        on_route[coarse.cells[:, 0], coarse.cells[:, 1]] = True
    if on_progress is not None:
        on_progress("search levels", 1, 2)
    if on_route is not None:
        radius = corridor_blocks
        while radius < max(cp.shape):
            band = ndimage.binary_dilation(on_route, structure=np.ones((3, 3), bool),
                                           iterations=radius)
            if rho_levels is not None:
                rho_levels.refine_corridor(band)
            try:
                fine = _corridor_search(passable, rho, cell_size_m, start, goal, band, k,
                                        aspect=aspect, kw=kw)
            except NoPathError:
                radius *= 2
                continue
            corridor_cells = int(band.sum()) * k * k
            levels.append(SearchLevel(float(cell_size_m), min(corridor_cells, cells),
                                      fine.explored_nodes))
            if on_progress is not None:
                on_progress("search levels", 2, 2)
            return _levelled(fine, tuple(levels), block=k, corridor=band)
    # no coarse route, or every corridor failed: the whole grid decides (its error is exact)
    if rho_levels is not None:
        rho_levels.refine_all()
    p = run(passable, rho, cell_size_m, start, goal, aspect)
    levels.append(SearchLevel(float(cell_size_m), cells, p.explored_nodes))
    if on_progress is not None:
        on_progress("search levels", 2, 2)
    return _levelled(p, tuple(levels))


def _levelled(p: GridPath, levels: tuple[SearchLevel, ...], *, block: int = 1,
              corridor: BoolArray | None = None) -> LevelledPath:
    return LevelledPath(cells=p.cells, xy_m=p.xy_m,
                        explored_nodes=sum(lv.explored_nodes for lv in levels),
                        path_cost=p.path_cost, length_m=p.length_m, levels=levels,
                        block=block, corridor=corridor)


def _corridor_search(passable: BoolArray, rho: npt.NDArray[np.floating], cell_size_m: float,
                     start: tuple[int, int], goal: tuple[int, int], band: BoolArray, k: int,
                     *, aspect: AspectField | None, kw: dict[str, float | bool]) -> GridPath:
    """:func:`.astar.search` on the passable cells inside the block mask ``band``: on the
    band's rows, the grid's whole width (the whole grid with an RCS table, whose fields are
    not cropped). Whole rows make rho's rows a view the search reads as it is: it reads rho
    at the mask's cells only, so no masked copy is made (0.1 GB of pages on the 3 x 3
    mosaic); the box's other cells cost nothing (the mask is lazily resident)."""
    rows, cols = passable.shape
    br, _ = np.nonzero(band)
    if aspect is None:
        r0, r1 = int(br.min()) * k, min(rows, (int(br.max()) + 1) * k)
    else:
        r0, r1 = 0, rows
    c0, c1 = 0, cols
    mask = _band_cells(passable, band, k, (r0, r1, c0, c1))
    sub_rho = np.asarray(rho)[r0:r1]
    s = (int(start[0]) - r0, int(start[1]) - c0)
    g = (int(goal[0]) - r0, int(goal[1]) - c0)
    p = search(mask, sub_rho, cell_size_m, s, g, aspect=aspect,
               w=float(kw["w"]), risk_weight=float(kw["risk_weight"]),
               node_risk_weight=float(kw["node_risk_weight"]),
               plain_astar=bool(kw["plain_astar"]), goal_region=False)
    cells_ = p.cells + np.array([r0, c0], dtype=np.intp)
    return GridPath(cells=cells_, xy_m=cell_centres_m(cells_, rows, cell_size_m),
                    explored_nodes=p.explored_nodes, path_cost=p.path_cost, length_m=p.length_m)


def _band_cells(passable: BoolArray, band: BoolArray, k: int, box: tuple[int, int, int, int]
                ) -> BoolArray:
    """The passable mask of the cells of ``box`` (row0, row1, col0, col1: exclusive ends, on
    block edges) inside the band's blocks, False elsewhere. Filled run of blocks by run of
    blocks into :func:`~stealthplan.arrays.lazy_zeros`: on the bounding box of a diagonal
    corridor (the whole grid) only the pages of the corridor's cells become resident, and
    the search's own arrays (astar: lazy zeros too) likewise."""
    r0, r1, c0, c1 = box
    mask = lazy_zeros((r1 - r0, c1 - c0), dtype=np.bool_)
    sub = band[r0 // k:-(-r1 // k), c0 // k:-(-c1 // k)]
    for i in range(sub.shape[0]):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], sub[i].view(np.int8), [0]])))
        a, b = i * k, min((i + 1) * k, r1 - r0)
        for j0, j1 in zip(edges[0::2], edges[1::2], strict=True):
            c_a, c_b = j0 * k, min(j1 * k, c1 - c0)
            mask[a:b, c_a:c_b] = passable[r0 + a:r0 + b, c0 + c_a:c0 + c_b]
    return mask
