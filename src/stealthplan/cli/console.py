"""The CLI's messages and progress on stderr: info/debug/error lines, a live line for a stage
that runs longer than ~2 s, and a count bar for transfers."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from . import events

PROG = "stealthplan"


class Console:
    """Messages and progress on stderr; ``--quiet`` silences all but errors."""

    def __init__(self, *, quiet: bool = False, verbose: bool = False,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.perf_counter,
                 live: bool = True) -> None:
        """``clock`` times the stages; ``live=False`` starts no ticker thread (then
        :meth:`tick` draws the live line, as a test does)."""
        self.quiet = quiet
        self._clock = clock
        self._live = live
        self._k = 0
        self.verbose = verbose
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._stage: str | None = None
        self._t0 = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._shown = False
        self._progress = ""
        #: output directories already in place (an interrupt after this says so)
        self.written: list[Path] = []

    def committed(self, out: Path) -> None:
        """Note that ``out`` is written in full (idempotent: see ``outputs.atomic_dir``)."""
        if out not in self.written:
            self.written.append(out)
            events.emit("committed")

    def info(self, msg: str) -> None:
        if not self.quiet:
            self._clear()
            print(msg, file=self.stream, flush=True)

    def debug(self, msg: str) -> None:
        if self.verbose and not self.quiet:
            self._clear()
            print(msg, file=self.stream, flush=True)

    def error(self, msg: str) -> None:
        self._clear()
        print(f"{PROG}: error: {msg}", file=self.stream, flush=True)

    def _clear(self) -> None:
        if self._shown and self.tty:
            self.stream.write("\r\033[K")
            self._shown = False

    # ---- stage progress: a live line once a stage has run for ~2 s
    def stage(self, name: str) -> None:
        events.emit(f"stage {name}")
        self._end_stage()
        with self._lock:
            self._stage = name
            self._t0 = self._clock()
            self._progress = ""
        self.debug(f"{name} ...")
        if not self.quiet and self._live and self._thread is None:
            self._thread = threading.Thread(target=self._ticker, daemon=True)
            self._thread.start()

    def _end_stage(self) -> None:
        with self._lock:
            if self._stage is not None:
                dt = self._clock() - self._t0
                name = self._stage
                self._stage = None
                if self._shown:
                    self._clear()
                    print(f"{name}: done in {dt:.1f} s", file=self.stream, flush=True)
                    self._shown = False
                elif self.verbose and not self.quiet:
                    print(f"{name}: {dt:.2f} s", file=self.stream, flush=True)

    def _ticker(self) -> None:
        while not self._stop.wait(0.25):
            self.tick()

    def tick(self) -> None:
        """Draw the live line of a stage that has run for 2 s or more (the ticker thread calls
        this every 0.25 s): a spinner on a terminal, else one ``NAME ...`` line."""
        spin = "|/-\\"
        with self._lock:
            if self._stage is None or self.quiet:
                return
            dt = self._clock() - self._t0
            if dt < 2.0:
                return
            if self.tty:
                more = f"  {self._progress}" if self._progress else ""
                self.stream.write(f"\r\033[K{spin[self._k % 4]} {self._stage} ... {dt:.0f} s"
                                  f"{more}")
                self.stream.flush()
                self._shown = True
            elif not self._shown and not self.verbose:
                print(f"{self._stage} ...", file=self.stream, flush=True)
                self._shown = True
            self._k += 1

    def bar(self, done: int, total: int, label: str) -> None:
        """A count progress bar (items sent / total)."""
        if self.quiet or not self.tty or total <= 0:
            return
        width = 30
        fill = int(width * done / total)
        self.stream.write(f"\r\033[K{label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
        self.stream.flush()
        self._shown = True
        if done >= total:
            self._clear()

    def progress(self, what: str, done: int, total: int) -> None:
        """Progress of long work inside a stage (tiles read, viewsheds k/N, search levels):
        shown on the stage's live line (a terminal), and without one as a line when ``what``
        is done in a stage that has run for 2 s or more (for work of more than one unit);
        nothing with --quiet."""
        if self.quiet:
            return
        with self._lock:
            self._progress = f"{what} {done}/{total}"
            long = self._stage is not None and self._clock() - self._t0 >= 2.0
        if not self.tty and long and done >= total > 1:
            self.info(f"{what}: {done}/{total}")

    def close(self) -> None:
        self._end_stage()
        self._stop.set()
