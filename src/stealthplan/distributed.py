"""Independent pieces (radar viewsheds, corridor tiles, uncertainty draws, sweep rows) here or on
a Dask cluster.

The only module that knows Dask. A piece is ``fn(context, piece)``: ``context`` is what every
piece shares and is too large to send (the terrain, a world), built by ``loader(key)`` where
the piece runs, from a small key (a scenario path the machine can read) and kept in a small
per-process cache; ``piece`` is small and sent with the task. A worker therefore loads a
13 M-cell grid once, never receives it pickled. Results come back in the order of the pieces
whatever ran them, so a caller that reduces them in that order gets bitwise the same numbers
locally and on a cluster.

A Dask worker that dies mid-run has its pieces rescheduled by the scheduler onto the others
(its ``allowed-failures``); a piece that keeps killing workers, a lost scheduler, or no worker
for ``no_worker_timeout_s`` raise :class:`ClusterError` (exit 4) naming the address.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, TypeVar

from .errors import ClusterError, StealthplanError

C = TypeVar("C")
P = TypeVar("P")
R = TypeVar("R")

DEFAULT_CONNECT_TIMEOUT_S = 10.0
#: How long a run waits with no worker attached to the scheduler before it gives up.
DEFAULT_NO_WORKER_TIMEOUT_S = 60.0
#: Contexts kept per process (a worker serving plan and sweep of one scenario holds two).
MAX_CACHED = 2
_POLL_S = 1.0

_cache: OrderedDict[tuple[str, str], Any] = OrderedDict()
_cache_lock = threading.Lock()


def where() -> str:
    """The address of the Dask worker running the caller, or "local"."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _name(loader: Callable[[str], Any]) -> str:
    return f"{loader.__module__}.{loader.__qualname__}"


def cached(loader: Callable[[str], C], key: str) -> C:
    """``loader(key)``, loaded once per process (one load at a time, least recent evicted)."""
    k = (_name(loader), key)
    with _cache_lock:
        if k in _cache:
            _cache.move_to_end(k)
            value: C = _cache[k]
            return value
        value = loader(key)
        _cache[k] = value
        while len(_cache) > MAX_CACHED:
            _cache.popitem(last=False)
        return value


def prime(loader: Callable[[str], C], key: str, value: C) -> None:
    """Put an already loaded context in this process's cache (local runs reuse the plan's)."""
    with _cache_lock:
        _cache[(_name(loader), key)] = value
        _cache.move_to_end((_name(loader), key))
        while len(_cache) > MAX_CACHED:
            _cache.popitem(last=False)


def cached_keys() -> list[str]:
    """Keys of the contexts this process holds (what a worker has loaded for itself)."""
    with _cache_lock:
        return [k for _, k in _cache]


def clear_cache() -> None:
    """Forget every cached context in this process."""
    with _cache_lock:
        _cache.clear()


def run_piece(fn: Callable[[C, P], R], loader: Callable[[str], C], key: str, piece: P) -> R:
    """One piece where it runs: the context from the process cache, then ``fn``. A worker
    that cannot load the context (the scenario or terrain unreadable there, say) raises the
    same error, naming the worker."""
    try:
        context = cached(loader, key)
    except StealthplanError as exc:
        here = where()
        if here == "local":
            raise
        try:
            named = type(exc)(f"{exc} (on Dask worker {here})")
        except TypeError:
            named = ClusterError(f"Dask worker {here} cannot load {key}: {exc}")
        raise named from None
    return fn(context, piece)


class Runner(Protocol):
    """Maps ``fn`` over pieces, yielding the results in the pieces' order."""

    def map(self, fn: Callable[[C, P], R], pieces: Sequence[P], *,
            loader: Callable[[str], C], key: str) -> Iterator[R]: ...


class LocalRunner:
    """In this process, one piece after another (the pieces' own kernels use the cores)."""

    def map(self, fn: Callable[[C, P], R], pieces: Sequence[P], *,
            loader: Callable[[str], C], key: str) -> Iterator[R]:
        for p in pieces:
            yield run_piece(fn, loader, key, p)


class DaskRunner:
    """On a ``dask.distributed`` cluster, through a Client connected to ``address``."""

    def __init__(self, address: str, *, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                 no_worker_timeout_s: float = DEFAULT_NO_WORKER_TIMEOUT_S) -> None:
        self.address = address
        self.no_worker_timeout_s = no_worker_timeout_s
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency
            raise ClusterError(f"--scheduler needs dask.distributed: {exc}") from None
        with _quiet():
            try:
                self.client = Client(address, timeout=timeout_s, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ClusterError(
                    f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s: "
                    f"{_one_line(exc)}") from None

    def workers(self) -> list[str]:
        """Addresses of the workers attached now."""
        return sorted(self.client.nthreads())

    def map(self, fn: Callable[[C, P], R], pieces: Sequence[P], *,
            loader: Callable[[str], C], key: str) -> Iterator[R]:
        futures = [self.client.submit(run_piece, fn, loader, key, p, pure=False)
                   for p in pieces]
        try:
            for f in futures:
                yield self._result(f)
                f.release()
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()

    def _result(self, future: Any) -> Any:
        from distributed import TimeoutError as DaskTimeout

        idle_since: float | None = None
        while True:
            try:
                return future.result(timeout=_POLL_S)
            except (DaskTimeout, TimeoutError):
                pass
            except Exception as exc:
                if _is_cluster_failure(exc):
                    raise ClusterError(f"the Dask cluster at {self.address} failed a piece: "
                                       f"{_one_line(exc)}") from None
                raise
            try:
                n = len(self.client.nthreads())
            except Exception as exc:  # the scheduler went away
                raise ClusterError(f"lost the Dask scheduler at {self.address}: "
                                   f"{_one_line(exc)}") from None
            if n:
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > self.no_worker_timeout_s:
                raise ClusterError(f"the Dask scheduler at {self.address} has had no worker "
                                   f"for {self.no_worker_timeout_s:g} s")

    def close(self) -> None:
        with _quiet():
            self.client.close()

    def __enter__(self) -> DaskRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _is_cluster_failure(exc: BaseException) -> bool:
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    return isinstance(exc, KilledWorker | FutureCancelledError | OSError | ConnectionError)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


@contextmanager
def _quiet() -> Iterator[None]:
    """Dask logs connection retries and shutdown chatter; the CLI speaks in one line."""
    loggers = [logging.getLogger(n) for n in ("distributed", "distributed.client",
                                                "distributed.comm", "distributed.core")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, lv in zip(loggers, levels, strict=True):
            lg.setLevel(lv)


def runner_for(address: str | None, *, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
               ) -> LocalRunner | DaskRunner:
    """A DaskRunner for ``--scheduler ADDRESS``, else the local runner."""
    return LocalRunner() if not address else DaskRunner(address, timeout_s=timeout_s)
