"""Run ``stealthplan`` in a subprocess that reports its moments (``stealthplan.cli.events``),
in lockstep, so a test signals or kills it at a named event instead of after a delay."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from stealthplan.cli.events import ENV


class EventedRun:
    """``python -m stealthplan.cli ARGS`` paused after each event until :meth:`resume`."""

    def __init__(self, *args: str | Path) -> None:
        ev_r, ev_w = os.pipe()
        ack_r, ack_w = os.pipe()
        env = {**os.environ, ENV: f"{ev_w},{ack_r}", "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "stealthplan.cli",
                                      *(str(a) for a in args)], stderr=subprocess.PIPE,
                                     text=True, env=env, pass_fds=(ev_w, ack_r))
        os.close(ev_w)
        os.close(ack_r)
        self._events = os.fdopen(ev_r, "r")
        self._ack: int | None = ack_w
        self.seen: list[str] = []

    def next_event(self) -> str | None:
        """The next event (the process is then paused at it), or None once it has ended."""
        line = self._events.readline()
        if not line:
            return None
        self.seen.append(line.rstrip("\n"))
        return self.seen[-1]

    def resume(self) -> None:
        """Let the process go on from the event it is paused at."""
        if self._ack is not None:
            try:
                os.write(self._ack, b".")
            except BrokenPipeError:  # it has ended
                pass

    def run_to(self, event: str) -> None:
        """Resume past every event until ``event`` (the process is then paused there)."""
        while (got := self.next_event()) != event:
            if got is None:
                _, err = self.finish()
                raise AssertionError(f"the run ended before {event!r}; saw {self.seen}: {err}")
            self.resume()

    def signal(self, sig: signal.Signals) -> None:
        self.proc.send_signal(sig)

    def finish(self, timeout_s: float = 180.0) -> tuple[int, str]:
        """Let it run free to the end: (exit code, stderr)."""
        if self._ack is not None:
            os.close(self._ack)  # the process stops waiting at its events
            self._ack = None
        _, err = self.proc.communicate(timeout=timeout_s)
        self._events.close()
        return self.proc.returncode, err
