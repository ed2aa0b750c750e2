"""How much memory a plan takes, and how large a grid it may load (``plan --max-memory``):
the measured bytes per cell at peak of a plan in one level; for one searched coarse to fine
(``search/levels.py``) what its arrays hold a cell plus a fixed base; and the line-of-sight
bits: one per radar and cell, or on a large grid one per cell of each radar's reach window.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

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
#: And whatever the grid's size: the interpreter and its libraries (~0.15 GiB), one radar's
#: viewshed window at a time, the corridor's search (0.29 GiB above its input on the mosaic
#: below) and the fairing's fields. Measured: 1.83 GiB peak RSS (in the search) on the 3 x 3
#: mosaic of 3601^2 tiles of bench_longrange.py (1.2e8 cells at 27.8 m, 100 radars of R_max
#: 3-15 km), where this estimates 0.5 + 1.34 (cells) + 0.13 (the windows' bits) = 1.97 GiB.
LEVELLED_BASE_BYTES = 2**29
#: And a warm re-plan session (``replan``, ``guard``: ``replan.session.Planner``) holds one
#: more field a cell on top: the pop-up radar set's rho (float32), its high-risk and passable
#: masks, and the re-plan's search and fairing over them. Measured on the same mosaic: 3.19
#: GiB peak RSS after two re-plans with a pop-up radar, against 1.97 GiB estimated for the
#: plan: 11.2 B a cell more.
WARM_BYTES_PER_CELL = 12


def los_bits_bytes(cells: int, ranges_m: Sequence[float], cell_size_m: float | None) -> int:
    """The line-of-sight bits' bytes: one bit per radar and cell, or on a grid above
    ``radar.WINDOW_MIN_CELLS`` with a known cell size, per radar its reach window's cells
    (``radar.reach_window``: REACH_RANGES * R_max each side), at most the grid's."""
    from .radar import REACH_RANGES, WINDOW_MIN_CELLS

    if cell_size_m is None or not cell_size_m > 0 or cells <= WINDOW_MIN_CELLS:
        return cells * len(ranges_m) // 8
    return sum(min(cells, (2 * math.ceil(REACH_RANGES * r / cell_size_m) + 1) ** 2)
               for r in ranges_m) // 8


def estimate_memory_bytes(rows: int, cols: int, n_radars: int, *,
                          ranges_m: Sequence[float] | None = None,
                          cell_size_m: float | None = None, warm: bool = False) -> int:
    """Peak working memory (bytes) of planning a rows x cols grid with ``n_radars``: one
    level (BYTES_PER_CELL a cell), or coarse to fine (LEVELLED_BASE_BYTES plus
    BYTES_PER_CELL_LEVELLED a cell), plus the line-of-sight bits (:func:`los_bits_bytes`
    with the radars' R_max ``ranges_m`` and the planning cell where known; else one bit per
    radar and cell, an upper bound); ``warm``: a re-plan session's, WARM_BYTES_PER_CELL a
    cell more."""
    from .search.levels import LEVELS_MIN_CELLS

    cells = rows * cols
    ranges = [math.inf] * n_radars if ranges_m is None else list(ranges_m)
    bits = los_bits_bytes(cells, ranges, None if ranges_m is None else cell_size_m)
    extra = cells * WARM_BYTES_PER_CELL if warm else 0
    if cells > LEVELS_MIN_CELLS:
        return LEVELLED_BASE_BYTES + cells * BYTES_PER_CELL_LEVELLED + bits + extra
    return cells * BYTES_PER_CELL + bits + extra


def memory_limit_cells(max_memory_bytes: int | None, n_radars: int, *,
                       ranges_m: Sequence[float] | None = None,
                       cell_size_m: float | None = None, warm: bool = False) -> int:
    """Largest grid (cells) allowed under ``max_memory_bytes`` (default: a safe share of RAM);
    with the radars' R_max and the planning cell, a large grid's bits are its windows';
    ``warm``: for a re-plan session (:func:`estimate_memory_bytes`)."""
    from .search.levels import LEVELS_MIN_CELLS

    limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
    extra = WARM_BYTES_PER_CELL if warm else 0
    one_level = max(4, int(limit / (BYTES_PER_CELL + extra + n_radars / 8)))
    if ranges_m is not None and cell_size_m is not None and cell_size_m > 0:
        # the windows' bits, each at most its window (whatever the grid's size)
        windows = los_bits_bytes(2**62, ranges_m, cell_size_m)
        levelled = int((limit - LEVELLED_BASE_BYTES - windows)
                       / (BYTES_PER_CELL_LEVELLED + extra))
    else:
        levelled = int((limit - LEVELLED_BASE_BYTES)
                       / (BYTES_PER_CELL_LEVELLED + extra + n_radars / 8))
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
