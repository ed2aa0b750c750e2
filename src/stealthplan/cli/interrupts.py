"""Ctrl-C and SIGTERM as a clean unwind: both raise KeyboardInterrupt in the main thread, so
the atomic outputs are cleaned up, except where numba is compiling or loading a kernel (Python
called back from its C dispatcher, which does not survive an exception there: a SystemError or
a segfault). There the signal is sent again 50 ms later, until it lands outside; a re-send
still pending when the command returns counts as an interrupt (:meth:`Interrupts.check`).
"""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType, TracebackType
from typing import Any

#: Frames of these packages are numba compiling or loading a kernel.
UNINTERRUPTIBLE = (f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")
SIGNALS = (signal.SIGINT, signal.SIGTERM)
RETRY_S = 0.05


def in_numba(frame: FrameType | None) -> bool:
    """Whether ``frame`` or a caller of it runs numba's or llvmlite's Python code."""
    f = frame
    while f is not None:
        if any(part in f.f_code.co_filename for part in UNINTERRUPTIBLE):
            return True
        f = f.f_back
    return False


class Interrupts:
    """The SIGINT/SIGTERM handlers of one CLI run, as a context manager (main thread only;
    elsewhere it changes nothing). On exit the previous handlers come back, or with
    ``leave_default`` the signals' default action (the process entry point: a Ctrl-C while the
    interpreter shuts down then ends the process by the signal, never with a traceback)."""

    def __init__(self, *, leave_default: bool = False) -> None:
        self.leave_default = leave_default
        self._previous: dict[int, Any] = {}
        self._lock = threading.Lock()
        self._pending: list[threading.Timer] = []
        self._closed = False

    def handle(self, signum: int, frame: FrameType | None) -> None:
        """The signal handler: raise KeyboardInterrupt, or defer out of numba's internals."""
        if not in_numba(frame):
            raise KeyboardInterrupt
        with self._lock:
            if self._closed:
                return
            retry = threading.Timer(RETRY_S, self._resend, (signum,))
            retry.daemon = True
            self._pending.append(retry)
            retry.start()

    def _resend(self, signum: int) -> None:
        with self._lock:
            if self._closed:
                return
            self._pending = [t for t in self._pending if t is not threading.current_thread()]
            os.kill(os.getpid(), signum)

    def check(self) -> None:
        """Raise KeyboardInterrupt if a deferred signal has not been re-sent yet; after this
        no re-send happens."""
        with self._lock:
            self._closed = True
            pending = [t for t in self._pending if t.is_alive()]
            for t in pending:
                t.cancel()
        if pending:
            raise KeyboardInterrupt

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self.handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        with self._lock:
            self._closed = True
            for t in self._pending:
                t.cancel()
        for sig, before in self._previous.items():
            signal.signal(sig, signal.SIG_DFL if self.leave_default else before)


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among ``exc``'s causes or contexts (numba's dispatcher
    turns one raised inside it into "returned a result with an exception set")."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False
