"""Compiled line tests and line integrals on the cell grid, shared by the string pulling
here and the waypoint DP of :mod:`stealthplan.mission`.

Cell (row, col) covers ``x in [col, col + 1) * cell``, ``y in (rows - row - 1, rows - row] *
cell`` (local metres, y = 0 at the south edge, as :class:`~stealthplan.terrain.Terrain`);
cells beyond the grid are never passable. The functions decorated ``@njit`` are numba
kernels: call them from Python or from other compiled code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..arrays import BoolArray
from ..terrain import bilinear_at


@njit(cache=True)
def cell_ok(passable: np.ndarray, x: float, y: float, cell: float) -> bool:
    """The cell holding local point (x, y) (m) is on the grid and passable."""
    rows, cols = passable.shape
    r = int(math.floor(rows - y / cell))
    c = int(math.floor(x / cell))
    if r < 0 or r >= rows or c < 0 or c >= cols:
        return False
    return bool(passable[r, c])


@njit(cache=True)
def segment_clear(passable: np.ndarray, x0: float, y0: float, x1: float, y1: float,
                  cell: float, margin: float = 0.0) -> bool:
    """Every cell within 1/16 cell (or ``margin`` m, if larger) of the segment (x0, y0) -
    (x1, y1) (local m, cells of ``cell`` m) is passable (box test at 1/8-cell steps)."""
    # np.int64(1), not a literal 1: one specialisation of segment_clear_fast for every caller
    return segment_clear_fast(passable, np.zeros((0, 0), dtype=np.bool_), np.int64(1), x0,
                              y0, x1, y1, cell, margin)


def all_in_blocks(passable: BoolArray, b: int, *, from_south: bool) -> BoolArray:
    """Per block of b x b cells: all its cells passable (cells beyond the grid are not).

    Blocks start at the north-west corner, or with ``from_south`` at the south-west one, so
    that the block grid keeps the cell grid's origin (y = 0 at the south edge)."""
    rows, cols = passable.shape
    nr, nc = -(-rows // b), -(-cols // b)
    out = np.ones((nr, nc), dtype=bool)
    pad_r = nr * b - rows
    _blocks_all(np.ascontiguousarray(passable, dtype=np.bool_), b, pad_r if from_south else 0,
                out)
    if pad_r:  # the blocks holding the rows beyond the grid
        out[0 if from_south else nr - 1] = False
    if nc * b > cols:
        out[:, nc - 1] = False
    return out


@njit(cache=True, nogil=True)
def _blocks_all(passable: BoolArray, b: int, row_offset: int, out: BoolArray) -> None:
    """Clear the block (row + row_offset) // b, col // b of every impassable cell."""
    rows, cols = passable.shape
    for r in range(rows):
        br = (r + row_offset) // b
        for c in range(cols):
            if not passable[r, c]:
                out[br, c // b] = False


def clear_blocks(passable: BoolArray, cell_m: float, margin_m: float = 0.0
                 ) -> tuple[BoolArray, int]:
    """Blocks of B x B cells that :func:`segment_clear_fast` may cross in one step: the
    block and its eight neighbours are passable and on the grid, and B cells are more than
    the widest box the segment test looks at (1/16 cell or ``margin_m``)."""
    b = max(8, int(math.ceil(max(margin_m, cell_m / 16.0) / cell_m)) + 1)
    free = all_in_blocks(passable, b, from_south=False)
    nr, nc = free.shape
    ext = np.zeros((nr + 2, nc + 2), dtype=bool)
    ext[1:-1, 1:-1] = free
    safe = np.ones((nr, nc), dtype=bool)
    for dr in range(3):
        for dc in range(3):
            safe &= ext[dr: dr + nr, dc: dc + nc]
    return np.ascontiguousarray(safe), b


@njit(cache=True)
def segment_clear_fast(passable: np.ndarray, safe: np.ndarray, b: int | np.int64, x0: float,
                       y0: float, x1: float, y1: float, cell: float,
                       margin: float = 0.0) -> bool:
    """:func:`segment_clear` with the blocks of :func:`clear_blocks` (``safe``, B = ``b``):
    the probes inside a safe block are skipped (each would pass: its box lies within the
    block's passable neighbours), so the answer is the same, in far fewer steps. An empty
    ``safe`` (shape (0, 0)) skips nothing. ``margin`` must not exceed the one ``clear_blocks``
    was given."""
    rows, cols = passable.shape
    length = math.hypot(x1 - x0, y1 - y0)
    h = cell / 8.0
    n = max(1, int(math.ceil(length / h)))
    hw = max(0.5 * length / n, margin) + 1e-6
    # box corners suffice while the box is at most a cell wide; wider boxes need the cells
    # between its corners too, at most a cell apart
    k = max(1, int(math.ceil(2.0 * hw / cell)))
    use = safe.shape[0] > 0
    bs = b * cell
    dx = x1 - x0
    dy = y1 - y0
    i = 0
    while i <= n:
        t = i / n
        x = x0 + t * dx
        y = y0 + t * dy
        if use:
            r = int(math.floor(rows - y / cell))
            c = int(math.floor(x / cell))
            if 0 <= r < rows and 0 <= c < cols and safe[r // b, c // b]:
                # where the segment leaves this block's square (x east, y north)
                bx0 = (c // b) * bs
                ytop = (rows - (r // b) * b) * cell
                te = 1.0
                if dx > 0.0:
                    te = min(te, (bx0 + bs - x0) / dx)
                elif dx < 0.0:
                    te = min(te, (bx0 - x0) / dx)
                if dy > 0.0:
                    te = min(te, (ytop - y0) / dy)
                elif dy < 0.0:
                    te = min(te, (ytop - bs - y0) / dy)
                j = int(math.floor(te * n))
                i = j if j > i else i + 1
                continue
        for a in range(k + 1):
            ox = -hw + 2.0 * hw * a / k
            for bb in range(k + 1):
                oy = -hw + 2.0 * hw * bb / k
                if not cell_ok(passable, x + ox, y + oy, cell):
                    return False
        i += 1
    return True


@njit(cache=True)
def segment_cost(rho: np.ndarray, x0: float, y0: float, x1: float, y1: float,
                 cell: float, lam: float) -> float:
    """length + lam * integral of bilinear rho ds (trapezoid at 1/4-cell steps) along the
    segment (x0, y0) - (x1, y1) (m): the search's path cost (SPEC section 3) of one edge."""
    rows = rho.shape[0]
    length = math.hypot(x1 - x0, y1 - y0)
    n = max(1, int(math.ceil(length / (cell / 4.0))))
    acc = 0.0
    for i in range(n + 1):
        t = i / n
        x = x0 + t * (x1 - x0)
        y = y0 + t * (y1 - y0)
        v = bilinear_at(rho, rows - 0.5 - y / cell, x / cell - 0.5)
        acc += v * (0.5 if (i == 0 or i == n) else 1.0)
    return length * (1.0 + lam * acc / n)
