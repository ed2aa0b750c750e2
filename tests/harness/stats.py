"""Order statistics written out by hand, as SPEC section 3 defines them, for tests to check
the library's figures against (no numpy percentile here)."""

from __future__ import annotations

import math
from collections.abc import Iterable


def linear_percentile(values: Iterable[float], q: float) -> float:
    """The ``q`` percentile (0-100) by linear interpolation between order statistics
    (Hyndman and Fan's type 7, the definition numpy's default follows): with the values
    sorted as x_0 <= ... <= x_{n-1} and h = (n - 1) q / 100, x_floor(h) plus the fraction
    of h past floor(h) times the step to the next one."""
    xs = sorted(float(v) for v in values)
    if not xs:
        raise ValueError("no values")
    h = (len(xs) - 1) * q / 100.0
    lo = math.floor(h)
    if lo + 1 >= len(xs):
        return xs[-1]
    return xs[lo] + (h - lo) * (xs[lo + 1] - xs[lo])


def mean(values: Iterable[float]) -> float:
    """The arithmetic mean, summed exactly (math.fsum)."""
    xs = [float(v) for v in values]
    return math.fsum(xs) / len(xs)
