"""No-fly zone rasterisation (zones.zones_mask) against matplotlib's point-in-path test on
the same cells, and the outward simplification of a large zone for each fence budget.

The reference is the plain rasterisation (cell centres in the polygon, no margin) by
``matplotlib.path.Path.contains_points`` over the whole grid; ours adds the track margin
(a buffered polygon, the zone's bounding window only). Printed as ratios, in this process.

Run: ``nice python3 tests/benchmarks/bench_zones.py [cells]`` (default 2000 x 2000).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from matplotlib.path import Path as MplPath

from stealthplan.mission.zone_fence import FENCE_BUDGET, outward_simplify
from stealthplan.scenario.spec import ZoneSpec
from stealthplan.zones import Zone, zones_mask


def blob(n: int, centre: tuple[float, float], r: float, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    rr = r * (0.7 + 0.3 * rng.uniform(size=n))
    return np.column_stack([centre[0] + rr * np.cos(a), centre[1] + rr * np.sin(a)])


def best(fn, repeat: int = 3) -> float:
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    cs = 30.0
    side = n * cs
    ring = blob(500, (side * 0.5, side * 0.5), side * 0.2)
    zone = Zone(spec=ZoneSpec(name="z"), ring_xy_m=ring)
    alt = np.zeros((n, n))

    def ours() -> None:
        zones_mask((zone,), shape=(n, n), cell_size_m=cs, altitude_m=alt, margin_m=25.0)

    def reference() -> None:
        x = (np.arange(n) + 0.5) * cs
        gx, gy = np.meshgrid(x, x[::-1])
        MplPath(ring).contains_points(np.column_stack([gx.ravel(), gy.ravel()]))

    t_ours, t_ref = best(ours), best(reference)
    print(f"grid {n} x {n}, zone of 500 vertices covering {math.pi * 0.04:.0%} of it")
    print(f"zones_mask {t_ours * 1e3:.0f} ms, matplotlib contains_points {t_ref * 1e3:.0f} ms:"
          f" ratio {t_ours / t_ref:.2f}")
    a = np.linspace(0.0, 2.0 * math.pi, 500, endpoint=False)
    r = side * 0.2 * (1.0 + 0.15 * np.sin(5 * a) + 0.05 * np.sin(13 * a))
    smooth = np.column_stack([side * 0.5 + r * np.cos(a), side * 0.5 + r * np.sin(a)])
    for kind, z in (("jagged", ring), ("smooth", smooth)):
        for ap, budget in FENCE_BUDGET.items():
            t0 = time.perf_counter()
            fence, grown = outward_simplify(z, budget)
            dt = time.perf_counter() - t0
            print(f"{kind} zone, {ap}: 500 vertices -> {len(fence)} (budget {budget}), reaches "
                  f"{grown:.0f} m beyond the zone (radius {side * 0.2:.0f} m), "
                  f"{dt * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
