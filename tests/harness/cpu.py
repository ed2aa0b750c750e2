"""How much of a core this test process gets now, and the speed-up a time-scaled flight can
be given on it.

A rolling feed keeps the aircraft minutes of flight ahead of the end of what it stores; at a
speed-up of 150 those minutes are a second of real time, and a machine whose cores are shared
with other work (a CI machine) cannot promise the ground station that second. The flight
tests assert margins in the vehicle's seconds, which do not depend on the speed-up, so on a
busy machine they fly slower instead of failing: ``fitted_time_scale`` scales the speed-up by
the share of a core a short busy loop gets (``cpu_share``), never up, never below a fifth.
"""

from __future__ import annotations

import os
import time

#: the share of a core below which a flight's speed-up is lowered in proportion
FULL_SHARE = 0.6
#: the lowest factor applied to a speed-up
MIN_FACTOR = 0.2


def cpu_share(sample_s: float = 0.25) -> float:
    """CPU time this thread got per second of wall time over a ``sample_s`` busy loop (about
    1 on an idle core, 1/3 with three runnable processes per core)."""
    w0, c0 = time.perf_counter(), time.thread_time()
    while time.perf_counter() - w0 < sample_s:
        sum(range(2000))
    wall = time.perf_counter() - w0
    return (time.thread_time() - c0) / wall if wall > 0 else 1.0


def fitted_time_scale(time_scale: float, share: float | None = None) -> float:
    """``time_scale`` for the CPU this process gets: unchanged at ``FULL_SHARE`` of a core or
    more, lowered in proportion below it (at most to ``MIN_FACTOR`` of it)."""
    s = cpu_share() if share is None else share
    return time_scale * min(1.0, max(MIN_FACTOR, s / FULL_SHARE))


def runnable_tasks() -> int | None:
    """Tasks running or ready to run on the machine now (Linux ``/proc/stat``'s
    ``procs_running``), or None where that is not known."""
    try:
        with open("/proc/stat") as fh:
            for line in fh:
                if line.startswith("procs_running"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def core_share(samples: list[int]) -> float:
    """The share of a core a runnable task gets with ``samples`` tasks runnable on average
    (each sample from :func:`runnable_tasks`) on this machine's cores: 1 while they fit."""
    if not samples:
        return 1.0
    cores = os.cpu_count() or 1
    return min(1.0, cores / max(1e-9, sum(samples) / len(samples)))
