"""The clearance field's exact Euclidean distance transform against scipy's.

``_edt`` (Felzenszwalb & Huttenlocher, compiled) stays only if it earns its place: this
prints, per grid size, the time of the two transforms a clearance field needs (distance to
the impassable cells and to the passable ones) by ``_edt`` (as the field runs them: both at
once on two threads, the kernel releases the GIL; and on one thread) and by
scipy.ndimage.distance_transform_edt (one after the other), the ratios, and whether the
results are bitwise equal.

Masks are what the planner refines: passable terrain with blobs of impassable cells, split
k x k into sub-cells; sizes up to the field's cap of 3,000,000 sub-cells.

    python3 tests/benchmarks/bench_edt.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter

from stealthplan.trajectory.clearance import _edt


def mask(rows: int, cols: int, k: int, seed: int) -> np.ndarray:
    """A cell mask of smooth blobs (about 30 % impassable), refined k x k."""
    rng = np.random.default_rng(seed)
    z = gaussian_filter(rng.normal(size=(rows, cols)), 6.0)
    cells = z < np.quantile(z, 0.7)
    return np.repeat(np.repeat(cells, k, axis=0), k, axis=1)


def best(f, repeat: int) -> float:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    _edt(mask(8, 8, 1, 0), False)  # compile (or load) the kernel
    pool = ThreadPoolExecutor(max_workers=2)

    def ours(fine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = pool.submit(_edt, fine, False)
        d_obst = _edt(fine, True)
        return f.result(), d_obst

    def serial(fine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _edt(fine, False), _edt(fine, True)

    def theirs(fine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return distance_transform_edt(fine), distance_transform_edt(~fine)

    print(f"{'sub-cells':>12} {'shape':>12} {'_edt s':>8} {'1 thread':>8} {'scipy s':>8} "
          f"{'scipy/_edt':>10} {'(1 thread)':>10} {'equal':>6}")
    for rows, cols, k in ((100, 100, 4), (250, 250, 4), (400, 300, 4), (433, 433, 4),
                          (1000, 1000, 1), (1732, 1732, 1)):
        fine = mask(rows, cols, k, rows)
        a = ours(fine)
        b = theirs(fine)
        equal = all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        t_ours = best(lambda fine=fine: ours(fine), args.repeat)
        t_serial = best(lambda fine=fine: serial(fine), args.repeat)
        t_scipy = best(lambda fine=fine: theirs(fine), args.repeat)
        print(f"{fine.size:>12,} {str(fine.shape):>12} {t_ours:>8.3f} {t_serial:>8.3f} "
              f"{t_scipy:>8.3f} {t_scipy / t_ours:>10.1f} {t_scipy / t_serial:>10.1f} "
              f"{str(equal):>6}")
    pool.shutdown()


if __name__ == "__main__":
    main()
