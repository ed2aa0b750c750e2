"""Moments a run reports to a test harness, so tests act at events, not at wall-clock delays.

``STEALTHPLAN_TEST_EVENTS=W`` (the write end of a pipe the parent passed down) makes each
:func:`emit` write one line, ``NAME\\n``, to that descriptor: ``ready`` once the signal
handlers are in place, ``stage NAME`` as each stage starts, ``file NAME`` as each output file
is written into the temporary directory, ``committed`` once the output directory is in place.
``STEALTHPLAN_TEST_EVENTS=W,R`` runs in lockstep: after each line the process waits for one
byte on ``R``, so a signal the harness sends before that byte lands exactly at the event.
Without the variable nothing happens. A closed pipe ends the reporting: the harness may stop
listening.
"""

from __future__ import annotations

import os

ENV = "STEALTHPLAN_TEST_EVENTS"

_closed = False


def _fds() -> tuple[int, int | None] | None:
    parts = os.environ.get(ENV, "").split(",")
    if not all(p.isdigit() for p in parts) or len(parts) > 2:
        return None
    return int(parts[0]), (int(parts[1]) if len(parts) == 2 else None)


def emit(name: str) -> None:
    """Report ``name`` to the harness listening on $STEALTHPLAN_TEST_EVENTS, if any."""
    global _closed
    fds = None if _closed else _fds()
    if fds is None:
        return
    w, r = fds
    try:
        os.write(w, name.encode() + b"\n")
        if r is not None and not os.read(r, 1):
            _closed = True
    except OSError:
        _closed = True
