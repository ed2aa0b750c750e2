"""Terrain grids: the elevation model the planner flies over (paper section 4).

A :class:`Terrain` holds elevations (m AMSL) on a square-celled grid in a :class:`LocalFrame`.
Rows run north to south (as GeoTIFFs do); cell (row, col) has its centre at
``x = (col + 0.5) * cell``, ``y = (rows - row - 0.5) * cell`` in local metres, so the grid's
south-west corner is the local origin. NODATA cells are NaN and never flyable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .geodesy import LocalFrame

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Terrain:
    """Elevation grid (m AMSL, NaN = NODATA), square cells of ``cell_size_m``, in ``frame``."""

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

    def flyable(self, *, threshold_m: float, clearance_m: float) -> BoolArray:
        """Section 4's node extraction: cells with terrain <= threshold - clearance."""
        with np.errstate(invalid="ignore"):
            mask: BoolArray = np.asarray(self.elevation_m <= threshold_m - clearance_m)
        return mask


def bilinear(grid: npt.NDArray[np.floating], fr: FloatArray, fc: FloatArray) -> FloatArray:
    """Bilinear interpolation of ``grid`` at fractional (row, col), clamped to the grid."""
    rows, cols = grid.shape
    fr = np.clip(np.asarray(fr, dtype=np.float64), 0.0, rows - 1.0)
    fc = np.clip(np.asarray(fc, dtype=np.float64), 0.0, cols - 1.0)
    r0 = np.minimum(np.floor(fr).astype(np.intp), max(rows - 2, 0))
    c0 = np.minimum(np.floor(fc).astype(np.intp), max(cols - 2, 0))
    r1 = np.minimum(r0 + 1, rows - 1)
    c1 = np.minimum(c0 + 1, cols - 1)
    tr = fr - r0
    tc = fc - c0
    g = grid
    top = g[r0, c0] * (1.0 - tc) + g[r0, c1] * tc
    bot = g[r1, c0] * (1.0 - tc) + g[r1, c1] * tc
    out: FloatArray = np.asarray(top * (1.0 - tr) + bot * tr, dtype=np.float64)
    return out
