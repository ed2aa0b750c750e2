"""How much memory a plan takes, and how large a grid it may load (``plan --max-memory``):
the measured bytes per cell at peak of a plan in one level; for one searched coarse to fine
(``search/levels.py``) what its arrays hold a cell plus a fixed base; and one
line-of-sight bit per radar and cell.
"""

from __future__ import annotations

import os

#: Bytes of working memory per grid cell at peak (elevation, altitude, risk, masks, viewshed
#: and search state), measured on the risk and search stages; plus one bit per radar per cell.
BYTES_PER_CELL = 120
DEFAULT_MEMORY_SHARE = 0.6


def available_memory_bytes() -> int:
    """MemAvailable from /proc/meminfo (Linux), else total physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


#: Bytes per cell of a plan searched coarse to fine (search/levels.py, above
#: LEVELS_MIN_CELLS, where ``terrain.grid.COMPACT_MIN_CELLS`` and ``radar.WINDOW_MIN_CELLS``
#: hold too): the float32 elevation and rho (8), the flyable, passable and high-risk masks
#: (3) and one for the transients (a constant flight altitude is a broadcast value; the
#: corridor's search state and the viewsheds' windows are counted in the base below).
BYTES_PER_CELL_LEVELLED = 12
#: And whatever the grid's size: the interpreter and its libraries (~0.3 GiB), one radar's
#: viewshed window at a time (~10 B a window cell: 0.3 GiB for R_max 15 km on 28 m cells),
#: the corridor's search and the fairing's fields. Measured: 1.89-1.94 GiB peak RSS (in
#: the search) on the 3 x 3 mosaic of 3601^2 tiles of bench_longrange.py (1.2e8 cells, 100
#: radars), where this estimates 1 GiB + 1.2e8 x 12 B = 2.34 GiB besides the bits.
LEVELLED_BASE_BYTES = 2**30


def estimate_memory_bytes(rows: int, cols: int, n_radars: int) -> int:
    """Peak working memory (bytes) of planning a rows x cols grid with ``n_radars``: one
    level (BYTES_PER_CELL a cell), or coarse to fine (LEVELLED_BASE_BYTES plus
    BYTES_PER_CELL_LEVELLED a cell), plus one line-of-sight bit per radar and cell (an upper
    bound on a large grid, whose bits cover each radar's reach window only: <= 0.14 GiB for
    the 100 radars above, against the 1.4 GiB counted)."""
    from .search.levels import LEVELS_MIN_CELLS

    cells = rows * cols
    bits = cells * n_radars // 8
    if cells > LEVELS_MIN_CELLS:
        return LEVELLED_BASE_BYTES + cells * BYTES_PER_CELL_LEVELLED + bits
    return cells * BYTES_PER_CELL + bits


def memory_limit_cells(max_memory_bytes: int | None, n_radars: int) -> int:
    """Largest grid (cells) allowed under ``max_memory_bytes`` (default: a safe share of RAM)."""
    from .search.levels import LEVELS_MIN_CELLS

    limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
    one_level = max(4, int(limit / (BYTES_PER_CELL + n_radars / 8)))
    levelled = int((limit - LEVELLED_BASE_BYTES) / (BYTES_PER_CELL_LEVELLED + n_radars / 8))
    # grids past LEVELS_MIN_CELLS hold less a cell: the allowed sizes run on to `levelled`
    # where every one-level grid fits (else the one-level bound, conservatively)
    return levelled if one_level >= LEVELS_MIN_CELLS else one_level


def release_freed_memory() -> None:
    """Give the C heap's freed pages back to the system (glibc's ``malloc_trim``): GDAL's
    reads and the viewsheds' threads leave freed memory mapped in the heap's arenas, where
    a long-range plan's later stages, in other threads or sizes, would not reuse it. A
    no-op without glibc."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return
    trim(0)
