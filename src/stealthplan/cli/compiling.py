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
from typing import Any

MESSAGE = ("compiling the numerical kernels (first run after install; they are cached for "
           "later runs) ...")
PACKAGE = "stealthplan."


@contextmanager
def announce_compiles(say: Callable[[str], None]) -> Iterator[None]:
    """Within the block, call ``say(MESSAGE)`` when the first stealthplan kernel starts
    compiling (at most once)."""
    from numba.core import event

    said = False

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            nonlocal said
            if said:
                return
            disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
            if module.startswith(PACKAGE):
                said = True
                say(MESSAGE)

        def on_end(self, ev: Any) -> None:
            pass

    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)
