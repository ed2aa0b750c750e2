"""Terrain grids: the elevation model the planner flies over (paper section 4).

A :class:`Terrain` holds elevations (m AMSL) on a square-celled grid in a :class:`LocalFrame`.
Rows run north to south (as GeoTIFFs do); cell (row, col) has its centre at
``x = (col + 0.5) * cell``, ``y = (rows - row - 0.5) * cell`` in local metres, so the grid's
south-west corner is the local origin. NODATA cells are NaN and never flyable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import BoolArray, FloatArray
from ..geodesy import LocalFrame

#: Largest grid side (m): a local metric frame stops making sense beyond half the Earth.
MAX_EXTENT_M = 2.0e7
#: Planning grids above this many cells (long range: the levelled search's and the reach
#: windows' threshold, ``search.levels.LEVELS_MIN_CELLS`` = ``radar.WINDOW_MIN_CELLS``) hold
#: their elevation in float32 (4 B a cell: 0.1 mm steps at 1 km, far below a DEM's accuracy)
#: and a constant flight altitude as one broadcast value; smaller grids are float64 as they
#: always were, so their plans do not change.
COMPACT_MIN_CELLS = 16_000_000


def is_compact(rows: int, cols: int) -> bool:
    """Whether a rows x cols planning grid takes the compact dtypes (COMPACT_MIN_CELLS)."""
    return rows * cols > COMPACT_MIN_CELLS


@dataclass(frozen=True, eq=False)
class Terrain:
    """Elevation grid (m AMSL, NaN = NODATA), square cells of ``cell_size_m``, in ``frame``.
    ``elevation_m`` is float64, or float32 on grids above COMPACT_MIN_CELLS (as loaded)."""

    elevation_m: FloatArray
    cell_size_m: float
    frame: LocalFrame

    @property
    def shape(self) -> tuple[int, int]:
        r, c = self.elevation_m.shape
        return int(r), int(c)

    @property
    def width_m(self) -> float:
        return self.shape[1] * self.cell_size_m

    @property
    def height_m(self) -> float:
        return self.shape[0] * self.cell_size_m

    @property
    def transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform of the grid in local metres: (x0, dx, 0, y0, 0, -dy)."""
        c = self.cell_size_m
        return (0.0, c, 0.0, self.height_m, 0.0, -c)

    @property
    def crs_transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform of the grid in its frame's CRS coordinates (what GDAL, rasterio
        and QGIS read with ``frame.crs_wkt``): the local one shifted by the frame's origin."""
        c = self.cell_size_m
        return (self.frame.x0_m, c, 0.0, self.frame.y0_m + self.height_m, 0.0, -c)

    def cell_centre(self, row: npt.ArrayLike, col: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Local (x_m, y_m) of cell centres."""
        c = self.cell_size_m
        r = np.asarray(row, dtype=np.float64)
        k = np.asarray(col, dtype=np.float64)
        return (k + 0.5) * c, (self.shape[0] - r - 0.5) * c

    def fractional_index(
        self, x_m: npt.ArrayLike, y_m: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Fractional (row, col) of local points; integer values are cell centres."""
        c = self.cell_size_m
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        return self.shape[0] - 0.5 - y / c, x / c - 0.5

    def cell_of(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[npt.NDArray[np.intp],
                                                                       npt.NDArray[np.intp]]:
        """(row, col) of the cell containing each point (may lie outside the grid)."""
        c = self.cell_size_m
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        row = np.floor(self.shape[0] - y / c).astype(np.intp)
        col = np.floor(x / c).astype(np.intp)
        return row, col

    def contains(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> BoolArray:
        """True where the point lies inside the grid's extent."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        return np.asarray((x >= 0) & (y >= 0) & (x <= self.width_m) & (y <= self.height_m))

    def sample(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Elevation (m) at local points, bilinear between cell centres, clamped at the edges.

        NaN where any contributing cell is NODATA.
        """
        return bilinear(self.elevation_m, *self.fractional_index(x_m, y_m))

    def ground_m(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Elevation (m) under points for a mission's ground figures: :meth:`sample`, or
        where a NODATA cell takes part in it (a point within half a cell of a void or of the
        grid's nodata border), the elevation of the cell holding the point; NaN only where
        that cell is NODATA too or the point is off the grid."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        out = np.array(self.sample(x, y), dtype=np.float64)
        bad = ~np.isfinite(out)
        if bad.any():
            xb, yb = np.broadcast_to(x, out.shape)[bad], np.broadcast_to(y, out.shape)[bad]
            r, c = self.cell_of(xb, yb)
            rows, cols = self.shape
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            held = np.full(r.shape, np.nan)
            held[inside] = self.elevation_m[r[inside], c[inside]]
            out[bad] = held
        return out

    def sample_max(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Highest of the (up to four) cell centres around each point: a conservative
        terrain height for clearance checks. NaN where any is NODATA."""
        fr, fc = self.fractional_index(x_m, y_m)
        rows, cols = self.shape
        r0 = np.clip(np.floor(fr), 0, rows - 1).astype(np.intp)
        c0 = np.clip(np.floor(fc), 0, cols - 1).astype(np.intp)
        r1 = np.clip(r0 + 1, 0, rows - 1)
        c1 = np.clip(c0 + 1, 0, cols - 1)
        e = self.elevation_m
        stacked = np.stack([e[r0, c0], e[r0, c1], e[r1, c0], e[r1, c1]])
        out: FloatArray = np.max(stacked, axis=0)  # NaN propagates
        return out

    def flyable(self, *, threshold_altitude_m: float, clearance_m: float) -> BoolArray:
        """Section 4's node extraction: cells with terrain <= threshold - clearance."""
        with np.errstate(invalid="ignore"):
            mask: BoolArray = np.asarray(self.elevation_m <= threshold_altitude_m - clearance_m)
        return mask


def bilinear(grid: npt.NDArray[np.floating], fr: npt.ArrayLike, fc: npt.ArrayLike) -> FloatArray:
    """Bilinear interpolation of ``grid`` at fractional (row, col), clamped to the grid
    (:func:`bilinear_at` at every point; ``fr`` and ``fc`` broadcast). A float32 grid is read
    exactly (as its float64 copy would be). NaN coordinates raise ValueError."""
    r, c = np.broadcast_arrays(np.asarray(fr, dtype=np.float64),
                               np.asarray(fc, dtype=np.float64))
    if np.isnan(r).any() or np.isnan(c).any():
        raise ValueError("bilinear: NaN fractional index")
    out = np.empty(r.shape)
    _bilinear_all(grid, np.ascontiguousarray(r).reshape(-1), np.ascontiguousarray(c).reshape(-1),
                  out.reshape(-1))
    return out


@njit(cache=True)
def bilinear_at(grid: np.ndarray, fr: float, fc: float) -> float:
    """``grid`` bilinear at fractional (row, col) ``(fr, fc)`` (integers are cell centres),
    clamped to the grid: the one bilinear rule of the grids, compiled (:func:`bilinear` and
    the trajectory's segment costs run it). Terms in float64 whatever the grid's dtype.
    (The fairing reads its fields through a variant with a gradient:
    :func:`stealthplan.trajectory.fields.bilinear_grad`.)"""
    rows, cols = grid.shape
    fr = min(max(fr, 0.0), rows - 1.0)
    fc = min(max(fc, 0.0), cols - 1.0)
    r0 = min(int(math.floor(fr)), max(rows - 2, 0))
    c0 = min(int(math.floor(fc)), max(cols - 2, 0))
    r1 = min(r0 + 1, rows - 1)
    c1 = min(c0 + 1, cols - 1)
    tr = fr - r0
    tc = fc - c0
    top = grid[r0, c0] * (1.0 - tc) + grid[r0, c1] * tc
    bot = grid[r1, c0] * (1.0 - tc) + grid[r1, c1] * tc
    return float(top * (1.0 - tr) + bot * tr)


@njit(cache=True, nogil=True)
def _bilinear_all(grid: np.ndarray, fr: FloatArray, fc: FloatArray, out: FloatArray) -> None:
    """:func:`bilinear_at` at each (fr[i], fc[i]), into ``out``."""
    for i in range(fr.shape[0]):
        out[i] = bilinear_at(grid, fr[i], fc[i])
