"""Line-of-sight bits (V_i of eq. 9 / SPEC section 3) of a risk field, in one of two layouts.

- Whole grid (every grid up to ``radar.WINDOW_MIN_CELLS``, as always): ``bits`` is radars x
  ceil(cells / 8) bytes, ``np.packbits`` of each radar's V_i over the flattened grid.
- Windowed (larger grids: long range): ``bits`` is one flat byte array holding, radar after
  radar, ``np.packbits`` of V_i over the cells of that radar's reach window (row-major, from
  byte ``offsets[i]``); V_i is False outside the window. 100 radars of R_max 3-15 km on a
  1.2e8-cell mosaic hold at most 0.14 GiB so, against 1.5 GiB over the whole grid.

Both read through the same arrays (:func:`layout`: flat bits, byte offsets, windows), so the
compiled kernels (``radar._rho_points``) take either.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .arrays import BoolArray

IntArray64 = npt.NDArray[np.int64]
Bits = npt.NDArray[np.uint8]


def window_offsets(windows: IntArray64) -> IntArray64:
    """Byte offset of each window's bits in the flat array, and the total at the end
    (radars + 1 values): ceil(cells / 8) bytes a window."""
    w = np.asarray(windows, dtype=np.int64).reshape(-1, 4)
    cells = (w[:, 1] - w[:, 0] + 1) * (w[:, 3] - w[:, 2] + 1)
    out: IntArray64 = np.concatenate([[0], np.cumsum((cells + 7) // 8)]).astype(np.int64)
    return out


def layout(bits: Bits, windows: IntArray64 | None, shape: tuple[int, int]
           ) -> tuple[Bits, IntArray64, IntArray64]:
    """(flat bits, byte offsets, windows) of either layout; the whole-grid layout's are
    views of ``bits`` with every window the whole grid (the same bits at the same places)."""
    rows, cols = shape
    if windows is not None:
        return bits, window_offsets(windows), windows
    n = bits.shape[0]
    whole = np.tile(np.array([0, rows - 1, 0, cols - 1], dtype=np.int64), (n, 1))
    offsets = (np.arange(n + 1, dtype=np.int64) * (bits.shape[1] if bits.ndim == 2 else 0))
    return bits.reshape(-1), offsets, whole


def bits_at(bits: Bits, offsets: IntArray64, windows: IntArray64, i: int, cols: int,
            flat_index: npt.ArrayLike) -> BoolArray:
    """V_i at flat cell indices of the grid (False outside radar i's window)."""
    idx = np.asarray(flat_index, dtype=np.int64)
    r, c = idx // cols, idx % cols
    r0, r1, c0, c1 = (int(v) for v in windows[i])
    inside = (r >= r0) & (r <= r1) & (c >= c0) & (c <= c1)
    local = np.where(inside, (r - r0) * (c1 - c0 + 1) + (c - c0), 0)
    byte = bits[offsets[i] + (local >> 3)]
    out: BoolArray = inside & (((byte >> (7 - (local & 7)).astype(np.uint8)) & 1) == 1)
    return out


def rows_of(bits: Bits, offsets: IntArray64, windows: IntArray64, i: int,
            shape: tuple[int, int], row0: int, row1: int) -> BoolArray:
    """V_i on the grid rows row0..row1 - 1 (bool, (row1 - row0) x cols)."""
    rows, cols = shape
    out = np.zeros((row1 - row0, cols), dtype=bool)
    r0, r1, c0, c1 = (int(v) for v in windows[i])
    a, b = max(row0, r0), min(row1, r1 + 1)
    if a >= b:
        return out
    out[a - row0:b - row0, c0:c1 + 1] = _window_rows(bits, offsets, windows, i, a, b)
    return out


def _window_rows(bits: Bits, offsets: IntArray64, windows: IntArray64, i: int, a: int,
                 b: int) -> Bits:
    """V_i (0/1, uint8) on grid rows a..b - 1 of radar i's window, all its columns; the
    rows must lie in the window."""
    r0, _, c0, c1 = (int(v) for v in windows[i])
    w = c1 - c0 + 1
    first, stop = (a - r0) * w, (b - r0) * w  # bit range of those rows in the window
    chunk = np.unpackbits(bits[offsets[i] + (first >> 3): offsets[i] + ((stop + 7) >> 3)])
    part: Bits = chunk[first & 7: (first & 7) + stop - first].reshape(b - a, w)
    return part


def cut(bits: Bits, offsets: IntArray64, windows: IntArray64, i: int,
        box: tuple[int, int, int, int]) -> tuple[Bits, tuple[int, int, int, int]] | None:
    """Radar i's V_i on its window cut to ``box`` (rows r0..r1, cols c0..c1, inclusive): the
    packed bits of the cut (row-major, ``np.packbits``: the layout of one window) and the cut
    window; None where the two do not meet. What a corridor tile sent to a worker carries."""
    r0, r1, c0, c1 = (int(v) for v in windows[i])
    a, b = max(r0, box[0]), min(r1, box[1])
    ca, cb = max(c0, box[2]), min(c1, box[3])
    if a > b or ca > cb:
        return None
    part = _window_rows(bits, offsets, windows, i, a, b + 1)
    return np.packbits(part[:, ca - c0: cb + 1 - c0]), (a, b, ca, cb)


def whole_bits(bits: Bits, offsets: IntArray64, windows: IntArray64,
               shape: tuple[int, int]) -> Bits:
    """The whole-grid layout (radars x ceil(cells / 8)) of any layout: what the kernels that
    read V_i over the whole grid (an RCS table's aspect field) take. Memory: one bit per
    radar and cell."""
    rows, cols = shape
    n = windows.shape[0]
    out = np.zeros((n, (rows * cols + 7) // 8), dtype=np.uint8)
    for i in range(n):
        out[i] = np.packbits(rows_of(bits, offsets, windows, i, shape, 0, rows))
    return out
