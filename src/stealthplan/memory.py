"""How much memory a plan takes, and how large a grid it may load (``plan --max-memory``):
the measured bytes per cell at peak of a plan in one level and of one searched coarse to
fine (``search/levels.py``), plus one line-of-sight bit per radar and cell.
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


#: Bytes per cell at peak of a plan searched coarse to fine (search/levels.py, above
#: LEVELS_MIN_CELLS): the full-resolution search only in a corridor, each viewshed only within
#: its radar's reach; measured 62 B/cell besides the line-of-sight bits (1.26 GiB on a
#: 4671 x 3878 mosaic with 100 radars, bench_longrange.py --tile 1401), rounded up.
BYTES_PER_CELL_LEVELLED = 64


def _bytes_per_cell(cells: int) -> int:
    from .search.levels import LEVELS_MIN_CELLS

    return BYTES_PER_CELL_LEVELLED if cells > LEVELS_MIN_CELLS else BYTES_PER_CELL


def estimate_memory_bytes(rows: int, cols: int, n_radars: int) -> int:
    """Peak working memory (bytes) of planning a rows x cols grid with ``n_radars``: one
    level (BYTES_PER_CELL) or coarse to fine (BYTES_PER_CELL_LEVELLED), plus one bit per
    radar and cell."""
    cells = rows * cols
    return cells * _bytes_per_cell(cells) + cells * n_radars // 8


def memory_limit_cells(max_memory_bytes: int | None, n_radars: int) -> int:
    """Largest grid (cells) allowed under ``max_memory_bytes`` (default: a safe share of RAM)."""
    from .search.levels import LEVELS_MIN_CELLS

    limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
    one_level = max(4, int(limit / (BYTES_PER_CELL + n_radars / 8)))
    levelled = int(limit / (BYTES_PER_CELL_LEVELLED + n_radars / 8))
    # grids past LEVELS_MIN_CELLS hold less a cell: the allowed sizes run on to `levelled`
    # where every one-level grid fits (else the one-level bound, conservatively)
    return levelled if one_level >= LEVELS_MIN_CELLS else one_level

