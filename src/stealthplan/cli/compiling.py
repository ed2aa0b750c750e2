"""The once-only notice that numba is compiling: the first run after an install compiles the
numerical kernels (tens of seconds on a small machine) and caches them next to the installed
modules (``__pycache__``, or ``$NUMBA_CACHE_DIR``); later runs load them.

The notice is tied to numba's own compile events (``numba.core.event``), not to a guess about
the cache: it appears exactly when one of our kernels starts compiling, once per run, and
never on a warm cache.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

MESSAGE = ("compiling the numerical kernels (first run after install; they are cached for "
           "later runs) ...")


@contextmanager
def announce_compiles(say: Callable[[str], None]) -> Iterator[None]:
    """Within the block, call ``say(MESSAGE)`` when the first stealthplan kernel starts
    compiling (at most once)."""
    from .compile_ahead import on_our_compiles

    def once() -> bool:
        say(MESSAGE)
        return True

    with on_our_compiles(once):
        yield
