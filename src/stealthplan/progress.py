"""Progress of long work (tiles read, viewsheds k/N, search levels), reported through a
callback the caller installs: the core never prints (the CLI draws it, not with --quiet).

``with reporting(fn): ...`` makes :func:`report` call ``fn(what, done, total)`` in this
context; :func:`callback` binds the current reporter for work handed to other threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

#: (what, done, total), e.g. ("viewsheds", 3, 100)
Reporter = Callable[[str, int, int], None]

_current: ContextVar[Reporter | None] = ContextVar("stealthplan_progress", default=None)


@contextmanager
def reporting(fn: Reporter | None) -> Iterator[None]:
    """Report progress to ``fn`` inside the block (None: nowhere)."""
    token = _current.set(fn)
    try:
        yield
    finally:
        _current.reset(token)


def report(what: str, done: int, total: int) -> None:
    """``done`` of ``total`` units of ``what`` are done."""
    fn = _current.get()
    if fn is not None:
        fn(what, done, total)


def callback(what: str) -> Callable[[int, int], None] | None:
    """``(done, total) -> None`` reporting ``what`` to the reporter of this context (usable
    from any thread), or None when nobody listens."""
    fn = _current.get()
    if fn is None:
        return None
    reporter = fn

    def on(done: int, total: int) -> None:
        reporter(what, done, total)

    return on
