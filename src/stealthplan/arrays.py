"""The array types of the typed public surface, named once (issue 23), and lazily resident
zeros for large sparsely written arrays."""

from typing import Any

import numpy as np
import numpy.typing as npt

#: float64 arrays: metres, risk, elevations
FloatArray = npt.NDArray[np.float64]
#: boolean masks
BoolArray = npt.NDArray[np.bool_]
#: index arrays (numpy's intp)
IntArray = npt.NDArray[np.intp]


#: Arrays of more elements than this are :func:`lazy_zeros`'s mmap; smaller ones numpy's.
LAZY_MIN_ELEMENTS = 16_000_000


def lazy_zeros(shape: int | tuple[int, ...], dtype: npt.DTypeLike = np.float64
               ) -> npt.NDArray[Any]:
    """Zeros whose memory becomes resident only where written, page by page (4 KiB): above
    LAZY_MIN_ELEMENTS an anonymous private mmap, not numpy's allocation, which asks Linux
    for transparent huge pages (2 MiB) on large arrays, so that a band of cells in every
    row of a grid (a corridor, a radar's window) makes the whole grid resident. Smaller
    arrays (every grid up to one SRTM tile, written densely) are ``np.zeros`` as before."""
    import math
    import mmap

    dt = np.dtype(dtype)
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    if math.prod(dims) <= LAZY_MIN_ELEMENTS:
        return np.zeros(dims, dtype=dt)
    nbytes = math.prod(dims) * dt.itemsize
    buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        buf.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buf, dtype=dt, count=math.prod(dims)).reshape(dims)
