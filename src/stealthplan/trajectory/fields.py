"""Grid fields in local metres read bilinearly with their gradient, as the fairing's objective
reads the risk field and the clearance fields: one field (:class:`Grid`) or several packed
into one array (:class:`Grids`), and the compiled kernel both use (:func:`bilinear_grad`).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import FloatArray


class Grid:
    """A grid field in local metres with bilinear value and gradient; ``x0_m``/``ytop_m`` are
    the west and north edges of the grid, ``h_m`` its cell size; clamped beyond the edge.
    With ``pad`` > 0 the field is ``values`` padded by ``pad`` cells of its edge values (and
    x0_m/ytop_m are the padded grid's edges), without the padded copy."""

    def __init__(self, values: npt.NDArray[np.floating], h_m: float, x0_m: float,
                 ytop_m: float, pad: int = 0) -> None:
        self.v = values
        self.h = h_m
        self.x0 = x0_m
        self.ytop = ytop_m
        self.pad = pad

    def __call__(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        v = np.ascontiguousarray(self.v)
        val = np.empty(x.shape)
        dx = np.empty(x.shape)
        dy = np.empty(x.shape)
        _grid_eval(v.ravel(), v.shape[0] + 2 * self.pad, v.shape[1] + 2 * self.pad, self.pad,
                   self.h, self.x0, self.ytop, np.ascontiguousarray(x, dtype=np.float64),
                   np.ascontiguousarray(y, dtype=np.float64), val, dx, dy)
        return val, dx, dy


@njit(cache=True, nogil=True)
def _grid_eval(flat: np.ndarray, gr: int, gc: int, pad: int, h: float, x0: float,
               ytop: float, x: FloatArray, y: FloatArray, val: FloatArray, dx: FloatArray,
               dy: FloatArray) -> None:
    """:func:`bilinear_grad` of one field at every point."""
    for i in range(x.shape[0]):
        val[i], dx[i], dy[i] = bilinear_grad(flat, 0, gr, gc, pad, h, x0, ytop, x[i], y[i])


class Grids:
    """Several Grid fields, each read by one run of sample rows, evaluated in one pass."""

    def __init__(self, runs: list[tuple[int, int, Grid]]) -> None:
        # a field shared by several runs is stored once
        offset: dict[int, int] = {}
        parts: list[FloatArray] = []
        size = 0
        for _, _, g in runs:
            assert g.pad == 0, "packed fields are stored as they are read"
            if id(g) not in offset:
                offset[id(g)] = size
                parts.append(np.asarray(g.v, dtype=np.float64).ravel())
                size += g.v.size
        self.flat = np.concatenate(parts) if parts else np.zeros(0)
        self.meta_i = np.array([[offset[id(g)], g.v.shape[0], g.v.shape[1], r0, r1]
                                for r0, r1, g in runs], dtype=np.int64).reshape(-1, 5)
        self.meta_f = np.array([[g.h, g.x0, g.ytop] for _, _, g in runs],
                               dtype=np.float64).reshape(-1, 3)

    def __call__(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        val = np.empty(x.shape)
        dx = np.empty(x.shape)
        dy = np.empty(x.shape)
        _grids_eval(self.flat, self.meta_i, self.meta_f, np.ascontiguousarray(x),
                    np.ascontiguousarray(y), val, dx, dy)
        return val, dx, dy


@njit(cache=True, nogil=True, inline="always")
def bilinear_grad(flat: np.ndarray, off: int, gr: int, gc: int, pad: int, h: float,
                  x0: float, ytop: float, x: float, y: float) -> tuple[float, float, float]:
    """Bilinear value and gradient at (x, y) of the (gr, gc) field at ``flat[off:]`` whose
    west and north edges are x0 and ytop, cell h; clamped beyond the edge. With ``pad`` > 0
    the field is the stored (gr - 2 pad, gc - 2 pad) grid padded by ``pad`` cells of its edge
    values (numpy's "edge" mode), read without making the padded copy.

    A variant of :func:`stealthplan.terrain.bilinear_at`, kept apart because its results
    differ: the index is clamped to ``gr - 1.000001`` (not ``gr - 1``), so the last row and
    column interpolate from the cells before them and the gradient stays defined there."""
    fr = min(max((ytop - y) / h - 0.5, 0.0), gr - 1.000001)
    fc = min(max((x - x0) / h - 0.5, 0.0), gc - 1.000001)
    r0 = int(math.floor(fr))
    c0 = int(math.floor(fc))
    tr = fr - r0
    tc = fc - c0
    nr, nc = gr - 2 * pad, gc - 2 * pad
    ra = off + min(max(r0 - pad, 0), nr - 1) * nc
    rb = off + min(max(r0 + 1 - pad, 0), nr - 1) * nc
    ca = min(max(c0 - pad, 0), nc - 1)
    cb = min(max(c0 + 1 - pad, 0), nc - 1)
    # float64 before any arithmetic: a float32 grid (rho) then gives what its float64
    # copy would, without the copy
    v00 = np.float64(flat[ra + ca])
    v01 = np.float64(flat[ra + cb])
    v10 = np.float64(flat[rb + ca])
    v11 = np.float64(flat[rb + cb])
    top = v00 * (1 - tc) + v01 * tc
    bot = v10 * (1 - tc) + v11 * tc
    d_fc = (v01 - v00) * (1 - tr) + (v11 - v10) * tr
    d_fr = bot - top
    return top * (1 - tr) + bot * tr, d_fc / h, -d_fr / h


@njit(cache=True, nogil=True)
def _grids_eval(flat: FloatArray, meta_i: npt.NDArray[np.int64], meta_f: FloatArray,
                x: FloatArray, y: FloatArray, val: FloatArray, dx: FloatArray,
                dy: FloatArray) -> None:
    """Bilinear value and gradient of each (offset, rows, cols, first, stop) field of
    ``flat`` at the points first..stop-1, point by point (a vectorised gather over a large
    grid is cache-bound: ~20x slower on 10^4 points)."""
    for g in range(meta_i.shape[0]):
        off, gr, gc, i0, i1 = meta_i[g, 0], meta_i[g, 1], meta_i[g, 2], meta_i[g, 3], meta_i[g, 4]
        h, x0, ytop = meta_f[g, 0], meta_f[g, 1], meta_f[g, 2]
        for i in range(i0, i1):
            val[i], dx[i], dy[i] = bilinear_grad(flat, off, gr, gc, 0, h, x0, ytop, x[i],
                                                 y[i])
