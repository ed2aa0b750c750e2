"""rho at full resolution only where the route can go (long range, issue 24).

A plan searched coarse to fine (``search/levels.py``) reads rho in two places: the coarse
search reads one value per block of ``k x k`` cells over the whole grid, and the corridor's
search, the fairing and the export read it cell by cell near the route. So on such a grid
the risk stage (``radar.risk_field(rho_blocks=True)``) computes each radar's line of sight
V_i and its high-risk cells at full resolution as before (the link to the vehicle, P_detect
and the exposure integrals read V_i exactly: ``RiskField.rho_at``), but not rho_i's sum over
the grid: :class:`CorridorRho` holds

- the coarse level: per block, the mean of rho = sum_i alpha_i V_i (R_max_i / R_i)^4 (eq. 8)
  over the block's passable cells, **estimated on the cells of a lattice** of one cell in
  SAMPLE_STEP x SAMPLE_STEP (counted from the grid's corner; every passable cell of a block
  that no lattice cell of passes); :func:`.levels.coarsen` took the mean over every passable
  cell of the full field;
- the full-resolution rho, filled block by block where asked (:meth:`CorridorRho.refine`:
  the corridor and a margin of REFINE_MARGIN_BLOCKS, the re-plan's window, everything), each
  cell summed over the radars in their order exactly as the one-pass field sums it: a refined
  cell is bitwise the value ``risk_field`` without ``rho_blocks`` gives it.

The field's ``rho`` grid holds a refined block's cells and, elsewhere, its block's coarse
value on every cell (what the map, the fields' export and the fairing's coarse levels read
there). On the 3 x 3 mosaic this replaces the sum over 1.1e9 window cells (2.6 s of a thread
beside the viewsheds) and the coarse level's mean over the 1.2e8-cell grid.

With a cluster (``--scheduler``) the refinement runs there too: one task per tile of
blocks (:class:`TilePiece`), which carries the V_i of the radars reaching it, cut to the
tile from the client's bits (the client computed or gathered them for the risk stage), while
the worker reads the DEM files itself for the flight altitude (the draws' ``load_grid``). The
tile's cells are the same kernel's, so they are bitwise the local refinement's.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy import ndimage

from . import los
from .arrays import BoolArray
from .radar import Radar, RiskField, altitude_grid, flight_target, rho_ratio, seen_bit
from .terrain import Terrain

if TYPE_CHECKING:
    from .distributed import Runner
    from .uncertainty.draws import GridContext

#: The coarse level's lattice: one cell in SAMPLE_STEP x SAMPLE_STEP.
SAMPLE_STEP = 4
#: The full-resolution rho is filled this many blocks beyond the corridor. The fairing's
#: curve on the 3 x 3 mosaic left the corridor by up to 4 blocks (1.2 km) where the grid path
#: runs along its edge; one that leaves this margin is refined around and faired again
#: (``pipeline.trajectory_stage``).
REFINE_MARGIN_BLOCKS = 4
#: On a cluster (``--scheduler``) the blocks to refine go out as one task per tile of
#: TILE_BLOCKS x TILE_BLOCKS blocks (:func:`fill_tile`; 704 x 704 cells on the 3 x 3 mosaic).
TILE_BLOCKS = 64


def lattice_shape(shape: tuple[int, int], step: int = 0) -> tuple[int, int]:
    """The lattice's shape on a grid of ``shape``: lattice cell (a, b) is grid cell
    (h + step a, h + step b), h = step // 2 (``step`` 0: SAMPLE_STEP)."""
    s = step or SAMPLE_STEP
    h = s // 2
    rows, cols = shape
    return max(0, -(-(rows - h) // s)), max(0, -(-(cols - h) // s))


@njit(cache=True, nogil=True)
def _lattice_add(lat, vis, win, s, alt, alt_scalar, cell, rx, ry, rz, range_m, weight,  # type: ignore[no-untyped-def]
                 masking, rows, cols):
    """Add rho_i (eq. 8, the arithmetic of ``radar.accumulate_rho``) at the lattice cells
    inside radar i's window ``win`` into ``lat`` (float64) from its window-shaped V_i."""
    r0, r1, c0, c1 = win[0], win[1], win[2], win[3]
    h = s // 2
    rmax2 = range_m * range_m
    per_cell = alt.shape[0] == rows and alt.shape[1] == cols
    dz = alt_scalar - rz
    dz2 = dz * dz
    a0 = max(0, -(-(r0 - h) // s))
    b0 = max(0, -(-(c0 - h) // s))
    for a in range(a0, lat.shape[0]):
        r = h + s * a
        if r > r1:
            break
        y = (rows - r - 0.5) * cell
        dy2 = (y - ry) * (y - ry)
        for b in range(b0, lat.shape[1]):
            c = h + s * b
            if c > c1:
                break
            if masking and not vis[r - r0, c - c0]:
                continue
            x = (c + 0.5) * cell
            if per_cell:
                dz = alt[r, c] - rz
                dz2 = dz * dz
            lat[a, b] += rho_ratio(x - rx, dy2, dz2, rmax2, weight)


@njit(cache=True, nogil=True)
def _block_sums(lat, lat_pass, k, s, total, n):  # type: ignore[no-untyped-def]
    """Per block of ``k`` x ``k`` grid cells: the sum of ``lat`` over its passable lattice
    cells, and how many."""
    h = s // 2
    for a in range(lat.shape[0]):
        bi = (h + s * a) // k
        for b in range(lat.shape[1]):
            if lat_pass[a, b]:
                bj = (h + s * b) // k
                total[bi, bj] += lat[a, b]
                n[bi, bj] += 1


@njit(cache=True, nogil=True)
def _fill_blocks(rho, todo, bits, offsets, windows, par, alt, alt_scalar, cell, k,  # type: ignore[no-untyped-def]
                 r_off, c_off, rows, cols):
    """rho at full resolution on the cells of the blocks ``todo`` (block row, block col:
    n x 2), each cell zeroed and then summed over the radars in their order exactly as
    ``radar.accumulate_rho`` adds them (``par`` rows: x, y, antenna altitude, R_max, alpha,
    masking). ``rho[0, 0]`` is grid cell (``r_off``, ``c_off``) of a ``rows`` x ``cols``
    grid: the whole grid, or a tile's box (:func:`fill_tile`)."""
    per_cell = alt.shape[0] == rows and alt.shape[1] == cols
    for t in range(todo.shape[0]):
        a = todo[t, 0] * k
        b = min(a + k, rows)
        ca = todo[t, 1] * k
        cb = min(ca + k, cols)
        for r in range(a, b):
            for c in range(ca, cb):
                rho[r - r_off, c - c_off] = 0.0
    for i in range(par.shape[0]):
        r0, r1, c0, c1 = windows[i, 0], windows[i, 1], windows[i, 2], windows[i, 3]
        wc = c1 - c0 + 1
        rx, ry, rz = par[i, 0], par[i, 1], par[i, 2]
        rmax2 = par[i, 3] * par[i, 3]
        weight = par[i, 4]
        masking = par[i, 5] != 0.0
        dz = alt_scalar - rz
        dz2 = dz * dz
        for t in range(todo.shape[0]):
            a = max(todo[t, 0] * k, r0)
            b = min(todo[t, 0] * k + k - 1, r1, rows - 1)
            ca = max(todo[t, 1] * k, c0)
            cb = min(todo[t, 1] * k + k - 1, c1, cols - 1)
            for r in range(a, b + 1):
                y = (rows - r - 0.5) * cell
                dy2 = (y - ry) * (y - ry)
                for c in range(ca, cb + 1):
                    if masking and not seen_bit(bits, offsets[i], (r - r0) * wc + (c - c0)):
                        continue
                    x = (c + 0.5) * cell
                    if per_cell:
                        dz = alt[r, c] - rz
                        dz2 = dz * dz
                    rho[r - r_off, c - c_off] += rho_ratio(x - rx, dy2, dz2, rmax2, weight)


@njit(cache=True, nogil=True)
def _spread_blocks(rho, coarse, k):  # type: ignore[no-untyped-def]
    """rho[r, c] = coarse[r // k, c // k] on every cell."""
    rows, cols = rho.shape
    for r in range(rows):
        bi = r // k
        for c in range(cols):
            rho[r, c] = coarse[bi, c // k]


@njit(cache=True, nogil=True)
def _zero_pages(flat):  # type: ignore[no-untyped-def]
    for i in range(0, flat.shape[0], 1024):
        flat[i] = 0.0


def touch_pages(rho: npt.NDArray[np.float32]) -> None:
    """Write a zero into every 4 KiB page of a fresh zero grid: its pages become resident
    now (1.7 s for the 3 x 3 mosaic's 0.45 GiB rho in this VM), in a thread beside the
    viewsheds, rather than when :class:`CorridorRho` spreads the coarse level."""
    _zero_pages(rho.reshape(-1))


def lattice_add(lat: npt.NDArray[np.float64], vis: BoolArray, win: tuple[int, int, int, int],
                terrain: Terrain, alt: npt.NDArray[np.float64], alt_scalar: float,
                site: tuple[float, float, float], r: Radar) -> None:
    """Add radar ``r``'s rho_i on the lattice (:func:`lattice_shape`) inside its window
    ``win`` (inclusive) from its window-shaped V_i ``vis``; ``site``: x, y and antenna
    altitude."""
    rows, cols = terrain.shape
    _lattice_add(lat, vis, np.array(win, dtype=np.int64), SAMPLE_STEP, alt, alt_scalar,
                 terrain.cell_size_m, site[0], site[1], site[2], r.range_m, r.weight,
                 r.masking, rows, cols)


@dataclass(frozen=True, eq=False)
class TilePiece:
    """One tile's blocks to refine where it runs (a Dask worker): the blocks (block row,
    block col: n x 2) and the box of their cells (rows r0..r1, cols c0..c1, inclusive) on a
    grid of ``shape``; for each radar whose window meets the box, in radar order, its row of
    ``par`` (x, y, antenna altitude, R_max, alpha, masking), its window cut to the box and
    the packed V_i of the cut (:func:`stealthplan.los.cut`; empty for an unmasked radar)."""

    index: int
    shape: tuple[int, int]
    k: int
    todo: npt.NDArray[np.int64]
    box: tuple[int, int, int, int]
    par: npt.NDArray[np.float64]
    windows: npt.NDArray[np.int64]
    bits: npt.NDArray[np.uint8]
    offsets: npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class TileRho:
    """A tile's rho (float32, the box's shape; its blocks' cells filled) and who filled it
    (``distributed.where()``)."""

    index: int
    rho: npt.NDArray[np.float32]
    worker: str


def fill_tile(grid: GridContext, piece: TilePiece) -> TileRho:
    """rho on a tile's blocks (:class:`TilePiece`) where it runs: the flight altitude from
    ``grid`` (the terrain the worker loaded itself), V_i from the piece. Bitwise the
    refinement :meth:`CorridorRho.refine` makes in the client."""
    from .distributed import where

    rows, cols = grid.terrain.shape
    if (rows, cols) != piece.shape:
        raise ValueError(f"a corridor tile ran on a {(rows, cols)} grid, expected "
                         f"{piece.shape} (is the scenario the same file where it ran?)")
    key = "corridor_rho.alt"
    if key not in grid.memo:
        grid.memo[key] = flight_target(altitude_grid(grid.altitude_m))[1:]
    alt, alt_scalar = cast(tuple[npt.NDArray[np.float64], float], grid.memo[key])
    r0, r1, c0, c1 = piece.box
    rho = np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.float32)
    _fill_blocks(rho, piece.todo, piece.bits, piece.offsets, piece.windows, piece.par, alt,
                 alt_scalar, float(grid.terrain.cell_size_m), piece.k, r0, c0, rows, cols)
    return TileRho(index=piece.index, rho=rho, worker=where())


@njit(cache=True, nogil=True)
def _paste_blocks(rho, tile, todo, k, r_off, c_off):  # type: ignore[no-untyped-def]
    """Copy the cells of the blocks ``todo`` from ``tile`` (grid cell (r_off, c_off) at its
    [0, 0]) into the grid ``rho``."""
    rows, cols = rho.shape
    for t in range(todo.shape[0]):
        a = todo[t, 0] * k
        ca = todo[t, 1] * k
        for r in range(a, min(a + k, rows)):
            for c in range(ca, min(ca + k, cols)):
                rho[r, c] = tile[r - r_off, c - c_off]


class CorridorRho:
    """The two levels of rho of a risk field computed with ``rho_blocks`` (module
    docstring): ``coarse`` (float32, blocks of ``k`` x ``k`` cells) and the field's ``rho``
    grid, refined in place where asked. A cache: what a refined cell holds does not depend
    on which request refined it, or when, or where it was computed."""

    def __init__(self, risk: RiskField, passable: BoolArray, k: int,
                 lattice: npt.NDArray[np.float64] | None = None, *,
                 runner: Runner | None = None, grid_key: str = "") -> None:
        """``lattice``: sum_i rho_i on the lattice (:func:`lattice_add`, as the risk stage
        adds it radar by radar); None: computed here from the field's V_i. ``runner``: the
        corridors' refinements (every :meth:`refine` after this one) through it, one
        :class:`TilePiece` per tile, each worker loading its grid by ``grid_key`` (the
        scenario's path: ``uncertainty.stage.load_grid``), until :meth:`detach`; None: in
        this process."""
        rows, cols = risk.terrain.shape
        self.k = int(k)
        self._shape = (rows, cols)
        self._runner: Runner | None = None  # the coarse level's own blocks: here (below)
        self._grid_key = grid_key
        #: corridor tiles filled, by who filled them ("local" or a Dask worker's address)
        self.tile_workers: Counter[str] = Counter()
        self._rho = risk.rho  # refined in place; the field itself is not kept
        self._cell_m = float(risk.terrain.cell_size_m)
        self._par = np.array([[r.x_m, r.y_m, risk.antenna_alt_m[i], r.range_m, r.weight,
                               float(r.masking)] for i, r in enumerate(risk.radars)],
                             dtype=np.float64).reshape(-1, 6)
        self._bits, self._offsets, self._windows = risk.los_layout()
        _, self._alt, self._alt_scalar = flight_target(risk.altitude_m)
        br, bc = -(-rows // k), -(-cols // k)
        self.refined = np.zeros((br, bc), dtype=np.bool_)
        lat = lattice if lattice is not None else self._lattice(risk)
        s = SAMPLE_STEP
        total = np.zeros((br, bc), dtype=np.float64)
        n = np.zeros((br, bc), dtype=np.int64)
        _block_sums(lat, np.ascontiguousarray(passable[s // 2::s, s // 2::s]), self.k, s,
                    total, n)
        self.coarse: npt.NDArray[np.float32] = np.where(
            n > 0, total / np.maximum(n, 1), 0.0).astype(np.float32)
        _spread_blocks(risk.rho, self.coarse, self.k)
        # a block with passable cells but none on the lattice: its exact mean, from its
        # cells refined (coarsen's mean over the passable cells of the full field)
        from .search.levels import coarse_passable  # blocks with any passable cell

        lone = coarse_passable(passable, self.k) & (n == 0)
        if lone.any():
            self.refine(lone)
            for bi, bj in np.argwhere(lone):
                box = (slice(bi * k, (bi + 1) * k), slice(bj * k, (bj + 1) * k))
                self.coarse[bi, bj] = np.float32(
                    risk.rho[box][passable[box]].astype(np.float64).mean())
        # from here on through the runner: the corridors. Not the blocks above, scattered
        # over the whole grid (6,919 on the 3 x 3 mosaic, 256 tiles): 0.07 s here, 1.4 s as
        # tasks beside two workers on this 2-core machine
        self._runner = runner

    def _lattice(self, risk: RiskField) -> npt.NDArray[np.float64]:
        lat = np.zeros(lattice_shape(risk.terrain.shape), dtype=np.float64)
        for i, r in enumerate(risk.radars):
            r0, r1, c0, c1 = (int(v) for v in self._windows[i])
            vis = np.ones((r1 - r0 + 1, c1 - c0 + 1), dtype=bool)
            if r.masking:
                vis = risk.visible_rows(i, r0, r1 + 1)[:, c0:c1 + 1]
            lattice_add(lat, vis, (r0, r1, c0, c1), risk.terrain, self._alt,
                        self._alt_scalar, (r.x_m, r.y_m, risk.antenna_alt_m[i]), r)
        return lat

    def refine(self, blocks: BoolArray) -> int:
        """Full-resolution rho on the blocks of the mask ``blocks`` (the coarse grid's
        shape) not refined yet; returns how many blocks that was."""
        todo = np.argwhere(blocks & ~self.refined).astype(np.int64)
        if len(todo) and self._runner is not None:
            self._fill_on(self._runner, todo)
        elif len(todo):
            rows, cols = self._shape
            _fill_blocks(self._rho, todo, self._bits, self._offsets, self._windows,
                         self._par, self._alt, self._alt_scalar, self._cell_m, self.k,
                         0, 0, rows, cols)
        if len(todo):
            self.refined[todo[:, 0], todo[:, 1]] = True
        return len(todo)

    def detach(self) -> None:
        """Refine in this process from now on (the command's cluster is closing)."""
        self._runner = None

    def tile_pieces(self, todo: npt.NDArray[np.int64]) -> list[TilePiece]:
        """The blocks ``todo`` (n x 2) as one :class:`TilePiece` per tile of TILE_BLOCKS x
        TILE_BLOCKS blocks, in tile order."""
        rows, cols = self._shape
        k = self.k
        _, inverse = np.unique(todo // TILE_BLOCKS, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        order = np.argsort(inverse, kind="stable")
        splits = np.flatnonzero(np.diff(inverse[order])) + 1
        pieces: list[TilePiece] = []
        for j, sel in enumerate(np.split(order, splits)):
            blocks = np.ascontiguousarray(todo[sel])
            box = (int(blocks[:, 0].min()) * k, min(int(blocks[:, 0].max() + 1) * k, rows) - 1,
                   int(blocks[:, 1].min()) * k, min(int(blocks[:, 1].max() + 1) * k, cols) - 1)
            which: list[int] = []
            windows: list[tuple[int, int, int, int]] = []
            chunks: list[npt.NDArray[np.uint8]] = []
            for i in range(self._par.shape[0]):
                got = los.cut(self._bits, self._offsets, self._windows, i, box)
                if got is None:
                    continue
                which.append(i)
                windows.append(got[1])
                chunks.append(got[0] if self._par[i, 5] != 0.0 else np.zeros(0, np.uint8))
            sizes = [len(c) for c in chunks]
            pieces.append(TilePiece(
                index=j, shape=(rows, cols), k=k, todo=blocks, box=box,
                par=np.ascontiguousarray(self._par[which]).reshape(-1, 6),
                windows=np.array(windows, dtype=np.int64).reshape(-1, 4),
                bits=np.concatenate([np.zeros(0, np.uint8), *chunks]),
                offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)))
        return pieces

    def _fill_on(self, runner: Runner, todo: npt.NDArray[np.int64]) -> None:
        from .progress import callback
        from .uncertainty.stage import load_grid

        pieces: Sequence[TilePiece] = self.tile_pieces(todo)
        on_tile = callback("corridor tiles")
        for n, res in enumerate(runner.map(fill_tile, pieces, loader=load_grid,
                                           key=self._grid_key), 1):
            piece = pieces[res.index]
            if res.rho.shape != (piece.box[1] - piece.box[0] + 1,
                                 piece.box[3] - piece.box[2] + 1):
                raise ValueError(f"corridor tile {res.index} came back {res.rho.shape}")
            _paste_blocks(self._rho, res.rho, piece.todo, self.k, piece.box[0], piece.box[2])
            self.tile_workers[res.worker] += 1
            if on_tile is not None:
                on_tile(n, len(pieces))

    def refine_corridor(self, band: BoolArray) -> int:
        """:meth:`refine` on the corridor's blocks and REFINE_MARGIN_BLOCKS beyond."""
        grown = ndimage.binary_dilation(band, structure=np.ones((3, 3), bool),
                                        iterations=REFINE_MARGIN_BLOCKS)
        return self.refine(grown)

    def refine_along(self, terrain: Terrain, xy_m: npt.NDArray[np.float64]) -> int:
        """:meth:`refine` on the blocks within REFINE_MARGIN_BLOCKS of the points ``xy_m``
        (N x 2, local metres) where any of them lies in a block not refined yet; 0 (nothing
        done) where every point's block is."""
        row, col = terrain.cell_of(xy_m[:, 0], xy_m[:, 1])
        br, bc = self.refined.shape
        bi = np.clip(row // self.k, 0, br - 1)
        bj = np.clip(col // self.k, 0, bc - 1)
        if self.refined[bi, bj].all():
            return 0
        hit = np.zeros_like(self.refined)
        hit[bi, bj] = True
        return self.refine_corridor(hit)

    def refine_box(self, row0: int, row1: int, col0: int, col1: int) -> int:
        """:meth:`refine` on the blocks holding cells row0..row1 - 1, col0..col1 - 1."""
        k = self.k
        mask = np.zeros_like(self.refined)
        mask[row0 // k:-(-row1 // k), col0 // k:-(-col1 // k)] = True
        return self.refine(mask)

    def refine_all(self) -> int:
        """:meth:`refine` everywhere: ``rho`` is then the one-pass field, bit for bit."""
        return self.refine(np.ones_like(self.refined))


@njit(cache=True, nogil=True)
def _mark_high(high, vis, vis_r0, vis_c0, box, alt, alt_scalar, cell, rx, ry, rz, range_m,  # type: ignore[no-untyped-def]
               weight, ratio_threshold, masking):
    """Mark the cells of ``box`` (inclusive) where rho_i >= ``ratio_threshold``: the
    high-risk test of ``radar.accumulate_rho``, the same arithmetic, without adding rho_i."""
    rows, cols = high.shape
    rmax2 = range_m * range_m
    per_cell = alt.shape[0] == rows and alt.shape[1] == cols
    dz = alt_scalar - rz
    dz2 = dz * dz
    for r in range(box[0], box[1] + 1):
        y = (rows - r - 0.5) * cell
        dy2 = (y - ry) * (y - ry)
        for c in range(box[2], box[3] + 1):
            if masking and not vis[r - vis_r0, c - vis_c0]:
                continue
            x = (c + 0.5) * cell
            if per_cell:
                dz = alt[r, c] - rz
                dz2 = dz * dz
            if rho_ratio(x - rx, dy2, dz2, rmax2, weight) >= ratio_threshold:
                high[r, c] = True


def high_box(win: tuple[int, int, int, int], fr: float, fc: float, cell_m: float,
             range_m: float, weight: float, ratio_threshold: float
             ) -> tuple[int, int, int, int] | None:
    """The cells of ``win`` (inclusive) where radar i's rho_i can reach ``ratio_threshold``:
    within R_max (alpha / threshold)^(1/4) of the site (fractional grid index ``fr``,
    ``fc``) horizontally, since the 3-D range is no shorter. None: no cell can."""
    if weight <= 0.0:
        return None
    if ratio_threshold <= 0.0:
        return win
    reach = range_m * (weight / ratio_threshold) ** 0.25 / cell_m + 1.0
    r0, r1, c0, c1 = win
    box = (max(r0, int(np.floor(fr - reach))), min(r1, int(np.ceil(fr + reach))),
           max(c0, int(np.floor(fc - reach))), min(c1, int(np.ceil(fc + reach))))
    if box[0] > box[1] or box[2] > box[3]:
        return None
    return box


def mark_high(high: BoolArray, vis: BoolArray, win: tuple[int, int, int, int], *,
              fr: float, fc: float, cell_m: float, alt: npt.NDArray[np.float64],
              alt_scalar: float, site: tuple[float, float, float], range_m: float,
              weight: float, ratio_threshold: float, masking: bool) -> None:
    """Radar i's high-risk cells into ``high`` from its window-shaped V_i ``vis`` (window
    ``win``), on :func:`high_box` only."""
    box = high_box(win, fr, fc, cell_m, range_m, weight, ratio_threshold)
    if box is None:
        return
    _mark_high(high, vis, win[0], win[2], np.array(box, dtype=np.int64), alt, alt_scalar,
               cell_m, site[0], site[1], site[2], range_m, weight, ratio_threshold, masking)
