"""Plan the seeded random scenarios of tests/test_trajectory.py and print one JSON line per
case: the trajectory report, a digest of the control points, or the NoPathError text.

Run it with two trees and compare the outputs byte for byte, e.g. before and after a
refactoring that must not change behaviour::

    PYTHONPATH=/path/to/old/src python3 tests/benchmarks/compare_seeds.py > old.jsonl
    PYTHONPATH=src python3 tests/benchmarks/compare_seeds.py > new.jsonl
    cmp old.jsonl new.jsonl

Works with the API before and after the flight-envelope rename (``FlightLimits`` with
``threshold_m`` / ``FlightEnvelope`` with ``threshold_altitude_m``).
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import json
import sys
from pathlib import Path

import numpy as np

from stealthplan import trajectory as traj
from stealthplan.errors import NoPathError
from stealthplan.radar import Radar, risk_field
from stealthplan.terrain import Terrain


def _helpers() -> tuple[object, object, object]:
    """hills, grid_path and corners of the tests' builders (tests/harness/worlds.py; before
    the harness, tests/test_trajectory.py), taken from their source so that both trees of a
    comparison run the same builders."""
    tests = Path(__file__).resolve().parents[1]
    src = (tests / "harness" / "worlds.py").read_text()
    if "def hills(" not in src:
        src = (tests / "test_trajectory.py").read_text()
    # only the pure helpers (no imports of private names that may have moved)
    ns: dict[str, object] = {}
    start = src.index("def hills(")
    stop = src.index("def independent_check(")
    import math

    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from stealthplan.geodesy import LocalFrame
    ns.update(np=np, math=math, coo_matrix=coo_matrix, dijkstra=dijkstra, Terrain=Terrain,
              FRAME=LocalFrame.centred(36.5, -84.4))
    exec(compile("from __future__ import annotations\n" + src[start:stop], "helpers", "exec"),
         ns)
    c0 = src.index("def corners(")
    c1 = src.find("\n\n\n", c0)
    c1 = len(src) if c1 < 0 else c1
    exec(compile("from __future__ import annotations\n" + src[c0:c1], "corners", "exec"), ns)
    return ns["hills"], ns["grid_path"], ns["corners"]


def limits(speed: float, bank: float, thr: float, clearance: float) -> object:
    try:
        from stealthplan.envelope import FlightEnvelope
    except ImportError:  # before the envelope merge
        pass
    else:
        return FlightEnvelope(speed_mps=speed, max_bank_deg=bank, threshold_altitude_m=thr,
                              clearance_m=clearance)
    return traj.FlightLimits(speed_mps=speed, max_bank_deg=bank,  # type: ignore[attr-defined]
                             threshold_m=thr,
                             clearance_m=clearance)


def flyable(t: Terrain, thr: float, clearance: float) -> np.ndarray:
    if "threshold_altitude_m" in inspect.signature(t.flyable).parameters:
        return t.flyable(threshold_altitude_m=thr, clearance_m=clearance)
    return t.flyable(threshold_m=thr, clearance_m=clearance)  # type: ignore[call-arg]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=0)
    args = ap.parse_args()
    hills, grid_path, corners = _helpers()
    cells = (30.0, 60.0, 90.0)
    for seed in range(args.first, args.first + args.seeds):
        cell = cells[seed % 3]
        n = int(3600 / cell)
        n_radars = seed % 5
        masking = bool(seed % 2)
        margin = 25.0 if seed % 4 == 0 else 0.0
        # as the test module's scenario()
        rng = np.random.default_rng(seed + 1000)
        t = hills(seed, n, cell)  # type: ignore[operator]
        thr = float(np.quantile(t.elevation_m, 0.7)) + 20.0
        lim = limits(float(rng.uniform(18, 30)), float(rng.uniform(25, 45)), thr, 20.0)
        w = n * cell
        radars = [Radar(x_m=float(rng.uniform(0.1, 0.9) * w),
                        y_m=float(rng.uniform(0.1, 0.9) * w),
                        range_m=float(rng.uniform(0.1, 0.25) * w), height_agl_m=10.0,
                        masking=masking) for _ in range(n_radars)]
        risk = risk_field(t, radars, np.full(t.shape, thr))
        passable = flyable(t, thr, 20.0) & ~risk.high_risk
        out: dict[str, object] = {"seed": seed, "cell": cell, "margin": margin}
        se = corners(passable)  # type: ignore[operator]
        xy = None if se is None else grid_path(passable, risk.rho.astype(float), cell, *se)
        if xy is None or len(xy) < 2:
            out["skip"] = True
        else:
            try:
                tr, rep = traj.plan_trajectory(xy, terrain=t, risk=risk, passable=passable,
                                               limits=lim, track_margin_m=margin)
                d = rep.as_dict()
                out["report"] = {k: (v.hex() if isinstance(v, float) else v)
                                 for k, v in d.items()}
                out["cost"] = (rep.length_m + 50.0 * rep.exposure).hex()
                out["ctrl"] = hashlib.sha256(tr.control_points_xy_m.tobytes()).hexdigest()
            except NoPathError as exc:
                out["no_path"] = str(exc)
        print(json.dumps(out, sort_keys=True), flush=True)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
