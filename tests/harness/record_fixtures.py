"""Regenerate sitl_fixtures/*.tlog (test harness, not shipped): each session is a real
exchange between our uploader and the fake vehicle over UDP loopback, recorded both ways.

Run (only when the uploader's behaviour changes on purpose):
``PYTHONPATH=src python3 tests/harness/record_fixtures.py sitl_fixtures``
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))

from stealthplan.errors import LinkError
from stealthplan.link import connect, upload_mission
from stealthplan.mavlink.signing import SigningKey
from stealthplan.mission import Mission, MissionItem, deg_to_e7
from stealthplan.vehicle import FakeVehicle, FaultScript, parse_script


def fixture_mission(n: int = 20) -> list[MissionItem]:
    """The mission the shipped recordings upload (deterministic, ArduPilot layout)."""
    lat0, lon0 = 36.52, -84.38
    out = [MissionItem(seq=0, command=16, frame=0, lat_e7=deg_to_e7(lat0),
                       lon_e7=deg_to_e7(lon0), alt_m=312.5),
           MissionItem(seq=1, command=22, frame=6, param1=12.0, alt_m=80.0),
           MissionItem(seq=2, command=178, frame=2, param2=25.0, param3=-1.0)]
    for i in range(3, n - 1):
        out.append(MissionItem(seq=i, command=16, frame=6, lat_e7=deg_to_e7(lat0 + 0.001 * i),
                               lon_e7=deg_to_e7(lon0 + 0.0007 * i), alt_m=80.0 + 0.25 * i))
    out.append(MissionItem(seq=n - 1, command=20, frame=6))
    return out


def fixture_fence() -> list[MissionItem]:
    pts = [(36.50, -84.40), (36.50, -84.30), (36.60, -84.30), (36.60, -84.40)]
    return [MissionItem(seq=i, command=5001, frame=5, param1=4.0, lat_e7=deg_to_e7(a),
                        lon_e7=deg_to_e7(b), mission_type=1) for i, (a, b) in enumerate(pts)]


# name -> (fault script, the plan uploaded, whether the upload is expected to fail)
SESSIONS: dict[str, tuple[dict[str, Any], Callable[[], Mission], bool]] = {
    "upload_verify": ({}, lambda: Mission(items=tuple(fixture_mission(20))), False),
    "legacy_requests": ({"vehicle": {"legacy_requests": True}},
                        lambda: Mission(items=tuple(fixture_mission(12))), False),
    "duplicated_requests": ({"seed": 4, "from_vehicle": {"duplicate": 0.3}},
                            lambda: Mission(items=tuple(fixture_mission(15))), False),
    "mission_and_fence": ({}, lambda: Mission(items=tuple(fixture_mission(8)),
                                              fence=tuple(fixture_fence())), False),
    "nack_item7": ({"vehicle": {"nack_at": 7, "nack_code": "MAV_MISSION_INVALID_PARAM1"}},
                   lambda: Mission(items=tuple(fixture_mission(12))), True),
}


#: The key of the signed recordings: public (it is in this file), for tests only; never fly
#: with it.
FIXTURE_SIGNING_KEY = SigningKey(hashlib.sha256(
    b"stealthplan sitl_fixtures signing key: public, for tests only").digest())

#: Sessions recorded on a signed link (FIXTURE_SIGNING_KEY at both ends): the upload of
#: ``upload_verify``, every message signed.
SIGNED_SESSIONS: dict[str, tuple[dict[str, Any], Callable[[], Mission], bool]] = {
    "signed_upload": ({}, lambda: Mission(items=tuple(fixture_mission(20))), False),
}


def record_session(name: str, out: str | Path, *, port: int) -> None:
    """Record session ``name`` between our uploader and the fake vehicle into ``out``."""
    key = FIXTURE_SIGNING_KEY if name in SIGNED_SESSIONS else None
    script_table, make, fails = {**SESSIONS, **SIGNED_SESSIONS}[name]
    script: FaultScript = parse_script(script_table, path=f"<session {name}>")
    with FakeVehicle(f"udpin:127.0.0.1:{port}", script=script, record=out,
                     signing_key=key), \
            connect(f"udpout:127.0.0.1:{port}", timeout_s=5.0, signing_key=key) as conn:
        try:
            upload_mission(conn, make())
        except LinkError:
            if not fails:
                raise
        else:
            if fails:
                raise RuntimeError(f"session {name} was expected to fail")


def main(argv: Sequence[str] | None = None) -> None:
    """Regenerate sitl_fixtures/*.tlog into OUTDIR."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--port", type=int, default=14600)
    args = ap.parse_args(argv)
    for i, name in enumerate({**SESSIONS, **SIGNED_SESSIONS}):
        record_session(name, args.outdir / f"{name}.tlog", port=args.port + i)


if __name__ == "__main__":
    main()
