"""A large raster resampled bilinearly onto the local metric planning grid (a compiled kernel).

GDAL's warper (``rasterio.warp.reproject``) takes 6.6 s of the 3 x 3 mosaic's 10 s terrain
stage (1.17e8 cells, exact per-pixel transforms). Here the destination-to-source transform is
computed exactly (pyproj) on a lattice every ``LATTICE_PX`` cells and interpolated bilinearly
between its nodes: the transform is smooth on a grid a few hundred km across, and
:func:`lattice_error_px` measures what the interpolation departs from the exact transform
(``warp_bilinear`` halves the lattice's spacing until that is at most ``MAX_ERROR_PX``, and
declines below 2 cells). The resampling
itself is GDAL's bilinear rule at the destination cell centres: the four source posts around
the point, weighted by area; a nodata post drops out and the others' weights are
renormalised; a point with no valid post, or outside the source, is NaN.
Used above ``terrain.grid.COMPACT_MIN_CELLS`` only; smaller grids keep GDAL's warper.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit, prange

#: the exact transform's lattice spacing (destination cells)
LATTICE_PX = 32

#: the largest departure (source pixels) of the interpolated transform from the exact one
MAX_ERROR_PX = 1e-3


def _lattice(n: int, step: int) -> npt.NDArray[np.int64]:
    idx = np.arange(0, n, step, dtype=np.int64)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def source_index_lattice(
    dst_shape: tuple[int, int], dst_transform: Any, dst_crs: Any, src_transform: Any,
    src_crs: Any, step: int = LATTICE_PX,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64],
           npt.NDArray[np.float64]]:
    """Lattice rows, cols and the exact fractional source (row, col) of the destination cell
    centres at their nodes (pixel-centre convention: the source post k sits at index k)."""
    from pyproj import Transformer

    rows, cols = dst_shape
    lr, lc = _lattice(rows, step), _lattice(cols, step)
    x = dst_transform.c + (lc[None, :] + 0.5) * dst_transform.a
    y = dst_transform.f + (lr[:, None] + 0.5) * dst_transform.e
    xx, yy = np.broadcast_arrays(x, y)
    tr = Transformer.from_crs(dst_crs, src_crs, always_xy=True)
    sx, sy = tr.transform(xx.ravel(), yy.ravel())
    sx = np.asarray(sx).reshape(xx.shape)
    sy = np.asarray(sy).reshape(xx.shape)
    fc = (sx - src_transform.c) / src_transform.a - 0.5
    fr = (sy - src_transform.f) / src_transform.e - 0.5
    return lr, lc, np.ascontiguousarray(fr), np.ascontiguousarray(fc)


def lattice_error_px(
    dst_shape: tuple[int, int], dst_transform: Any, dst_crs: Any, src_transform: Any,
    src_crs: Any, step: int = LATTICE_PX, *,
    lattice: tuple[Any, Any, Any, Any] | None = None, probes: int = 4096, seed: int = 0,
) -> float:
    """The largest distance (source pixels) between the lattice-interpolated and the exact
    source position: at the centres of the lattice's cells along its four edges and its
    diagonals (where the transform bends most) and at ``probes`` random cells."""
    from pyproj import Transformer

    lr, lc, fr, fc = lattice or source_index_lattice(dst_shape, dst_transform, dst_crs,
                                                     src_transform, src_crs, step)
    rng = np.random.default_rng(seed)
    mr, mc = (lr[:-1] + lr[1:]) // 2, (lc[:-1] + lc[1:]) // 2
    diag = np.linspace(0.0, 1.0, 257)
    r = np.concatenate([mr, mr, np.full(mc.size, mr[0]), np.full(mc.size, mr[-1]),
                        mr[np.round(diag * (mr.size - 1)).astype(np.int64)],
                        mr[np.round(diag * (mr.size - 1)).astype(np.int64)],
                        rng.integers(0, dst_shape[0], probes)])
    c = np.concatenate([np.full(mr.size, mc[0]), np.full(mr.size, mc[-1]), mc, mc,
                        mc[np.round(diag * (mc.size - 1)).astype(np.int64)],
                        mc[np.round((1.0 - diag) * (mc.size - 1)).astype(np.int64)],
                        rng.integers(0, dst_shape[1], probes)])
    got_r = np.empty(r.size)
    got_c = np.empty(r.size)
    _interp_points(lr, lc, fr, fc, r.astype(np.int64), c.astype(np.int64), got_r, got_c)
    x = dst_transform.c + (c + 0.5) * dst_transform.a
    y = dst_transform.f + (r + 0.5) * dst_transform.e
    sx, sy = Transformer.from_crs(dst_crs, src_crs, always_xy=True).transform(x, y)
    ex_c = (np.asarray(sx) - src_transform.c) / src_transform.a - 0.5
    ex_r = (np.asarray(sy) - src_transform.f) / src_transform.e - 0.5
    return float(np.max(np.hypot(got_r - ex_r, got_c - ex_c)))


@njit(cache=True, nogil=True, inline="always")
def _lerp_index(lat: npt.NDArray[np.int64], k: int) -> tuple[int, float]:
    """The lattice interval holding index k and the fraction along it."""
    lo, hi = 0, lat.shape[0] - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if lat[mid] <= k:
            lo = mid
        else:
            hi = mid
    return lo, (k - lat[lo]) / (lat[hi] - lat[lo])


@njit(cache=True, nogil=True)
def _interp_points(lr: npt.NDArray[np.int64], lc: npt.NDArray[np.int64],
                   fr: npt.NDArray[np.float64], fc: npt.NDArray[np.float64],
                   r: npt.NDArray[np.int64], c: npt.NDArray[np.int64],
                   out_r: npt.NDArray[np.float64], out_c: npt.NDArray[np.float64]) -> None:
    for i in range(r.shape[0]):
        a, ta = _lerp_index(lr, r[i])
        b, tb = _lerp_index(lc, c[i])
        out_r[i] = ((fr[a, b] * (1 - tb) + fr[a, b + 1] * tb) * (1 - ta)
                    + (fr[a + 1, b] * (1 - tb) + fr[a + 1, b + 1] * tb) * ta)
        out_c[i] = ((fc[a, b] * (1 - tb) + fc[a, b + 1] * tb) * (1 - ta)
                    + (fc[a + 1, b] * (1 - tb) + fc[a + 1, b + 1] * tb) * ta)


@njit(cache=True, nogil=True, parallel=True)
def _warp_rows(src: np.ndarray, nodata: float, has_nodata: bool, lr: npt.NDArray[np.int64],
               lc: npt.NDArray[np.int64], fr: npt.NDArray[np.float64],
               fc: npt.NDArray[np.float64], out: npt.NDArray[np.float32]) -> None:
    """GDAL's bilinear rule (module docstring) at every destination cell."""
    rows, cols = out.shape
    sr, sc = src.shape
    for r in prange(rows):
        a, ta = _lerp_index(lr, r)
        b = 0
        for c in range(cols):
            while b < lc.shape[0] - 2 and lc[b + 1] <= c:
                b += 1
            tb = (c - lc[b]) / (lc[b + 1] - lc[b])
            y = ((fr[a, b] * (1 - tb) + fr[a, b + 1] * tb) * (1 - ta)
                 + (fr[a + 1, b] * (1 - tb) + fr[a + 1, b + 1] * tb) * ta)
            x = ((fc[a, b] * (1 - tb) + fc[a, b + 1] * tb) * (1 - ta)
                 + (fc[a + 1, b] * (1 - tb) + fc[a + 1, b + 1] * tb) * ta)
            # outside the source's extent (its posts' cells): no data
            if not (y >= -0.5 and y <= sr - 0.5 and x >= -0.5 and x <= sc - 0.5):
                out[r, c] = np.nan
                continue
            r0 = int(math.floor(y))
            c0 = int(math.floor(x))
            wy = y - r0
            wx = x - c0
            acc = 0.0
            wsum = 0.0
            for dr in range(2):
                rr = r0 + dr
                if rr < 0 or rr >= sr:
                    continue
                w_r = wy if dr else 1.0 - wy
                for dc in range(2):
                    cc = c0 + dc
                    if cc < 0 or cc >= sc:
                        continue
                    v = np.float64(src[rr, cc])
                    if v != v or (has_nodata and v == nodata):  # NaN or nodata
                        continue
                    w = w_r * (wx if dc else 1.0 - wx)
                    acc += w * v
                    wsum += w
            out[r, c] = acc / wsum if wsum > 1e-5 else np.nan


def warp_bilinear(
    src: np.ndarray, nodata: float | None, src_transform: Any, src_crs: Any,
    dst_shape: tuple[int, int], dst_transform: Any, dst_crs: Any,
) -> npt.NDArray[np.float32] | None:
    """``src`` (a north-up band; ``nodata`` its no-data value, NaN always is) resampled onto
    the destination grid as float32 with NaN for no data (module docstring); None where the
    lattice would depart more than MAX_ERROR_PX from the exact transform (the caller warps
    with GDAL then)."""
    step = LATTICE_PX
    while True:  # a finer lattice where the cells are large (the parallels' curvature)
        lattice = source_index_lattice(dst_shape, dst_transform, dst_crs, src_transform,
                                       src_crs, step)
        err = lattice_error_px(dst_shape, dst_transform, dst_crs, src_transform, src_crs,
                               lattice=lattice)
        if err <= MAX_ERROR_PX:
            break
        if step <= 2 or not np.isfinite(err):
            return None
        step //= 2
    out = np.empty(dst_shape, dtype=np.float32)
    nd = 0.0 if nodata is None else float(nodata)
    _warp_rows(np.ascontiguousarray(src), nd, nodata is not None and math.isfinite(nd),
               *lattice, out)
    return out
