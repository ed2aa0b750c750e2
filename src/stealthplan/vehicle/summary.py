"""What the fake vehicle did, in one line for its operator (printed when it stops)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .server import FakeVehicle


def flight_summary(v: FakeVehicle, track_out: Path | None) -> str:
    """``fake vehicle stopped: flew 1187 s simulated, 29.1 km, at item 72 of 72 (done); track
    written to STEM.csv and STEM.geojson``, or why nothing was flown."""
    f = v.flight
    if f is None:
        stored = len(v.mission())
        why = ("no mission was uploaded" if stored == 0 else
               f"a {stored}-item mission is stored but was never started (give --autostart, "
               "or send MISSION_START)" if v.fly else
               f"a {stored}-item mission is stored; the vehicle only flies with --autostart "
               "or --fly")
        return f"fake vehicle stopped: nothing flown ({why}); no track written"
    pts = f.track
    dist = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in zip(pts, pts[1:], strict=False))
    last = len(f.items) - 1
    state = "done" if f.done else f"still flying, mode {pts[-1].mode if pts else 'AUTO'}"
    text = (f"fake vehicle stopped: flew {f.t_s:.0f} s simulated, {dist / 1000:.1f} km, "
            f"at item {min(f.seq, last)} of {last} ({state})")
    if track_out is not None:
        text += (f"; track written to {track_out.with_suffix('.csv')} and "
                 f"{track_out.with_suffix('.geojson')}")
    return text
