"""An independent bilinear resampling for the warp tests: pyproj's exact transform at every
destination cell and a plain numpy bilinear (nothing here calls stealthplan's warp)."""

from __future__ import annotations

import numpy as np
from pyproj import Transformer

NODATA = -32768.0


def independent(src: np.ndarray, src_t: object, dst_shape: tuple[int, int], dst_t: object,
                dst_crs: object, nodata: float = NODATA
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear at each destination cell centre from pyproj's exact transform: the posts'
    weights renormalised over the valid ones, NaN outside the posts' cells. Also the
    fractional source row and column, and the valid posts' weight."""
    rows, cols = dst_shape
    r, c = np.mgrid[0:rows, 0:cols]
    x = dst_t.c + (c + 0.5) * dst_t.a  # type: ignore[attr-defined]
    y = dst_t.f + (r + 0.5) * dst_t.e  # type: ignore[attr-defined]
    tr = Transformer.from_crs(dst_crs, "EPSG:4326", always_xy=True)  # type: ignore[arg-type]
    lon, lat = tr.transform(x, y)
    fc = (np.asarray(lon) - src_t.c) / src_t.a - 0.5  # type: ignore[attr-defined]
    fr = (np.asarray(lat) - src_t.f) / src_t.e - 0.5  # type: ignore[attr-defined]
    sr, sc = src.shape
    out = np.full(dst_shape, np.nan)
    weight = np.zeros(dst_shape)
    for i in range(rows):
        for j in range(cols):
            yy, xx = fr[i, j], fc[i, j]
            if not (-0.5 <= yy <= sr - 0.5 and -0.5 <= xx <= sc - 0.5):
                continue
            r0, c0 = int(np.floor(yy)), int(np.floor(xx))
            acc = wsum = 0.0
            for dr, wr in ((0, 1 - (yy - r0)), (1, yy - r0)):
                for dc, wc in ((0, 1 - (xx - c0)), (1, xx - c0)):
                    rr, cc = r0 + dr, c0 + dc
                    if 0 <= rr < sr and 0 <= cc < sc and src[rr, cc] != nodata:
                        acc += wr * wc * float(src[rr, cc])
                        wsum += wr * wc
            weight[i, j] = wsum
            if wsum > 1e-5:
                out[i, j] = acc / wsum
    return out, fr, fc, weight
