"""The optimiser of the fairing: limited-memory BFGS with Armijo backtracking.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..arrays import FloatArray


def minimize_lbfgs(
    fun: Callable[[FloatArray], tuple[float, FloatArray]], x: FloatArray, *, maxiter: int,
    first_step: float, memory: int = 12, ftol: float = 1e-9,
) -> FloatArray:
    """Limited-memory BFGS with Armijo backtracking (Nocedal & Wright, algorithm 7.4).

    Own loop rather than scipy's L-BFGS-B, whose per-iteration BLAS calls are slowed ~25x by
    thread oversubscription on small problems (measured: 11 ms vs 0.4 ms per step at n=1000).
    """
    f, g = fun(x)
    hist: list[tuple[FloatArray, FloatArray, float]] = []
    for it in range(maxiter):
        q = g.copy()
        alphas = []
        for s_, y_, r_ in reversed(hist):
            a_ = r_ * float(s_ @ q)
            q -= a_ * y_
            alphas.append(a_)
        if hist:
            s_, y_, _ = hist[-1]
            q *= float(s_ @ y_) / float(y_ @ y_)
            t = 1.0
        else:
            t = first_step / max(float(np.max(np.abs(g))), 1e-300)
        for (s_, y_, r_), a_ in zip(hist, reversed(alphas), strict=True):
            q += s_ * (a_ - r_ * float(y_ @ q))
        d = -q
        gd = float(g @ d)
        if gd >= 0.0:  # not a descent direction: restart from steepest descent
            hist.clear()
            d = -g
            gd = -float(g @ g)
            t = first_step / max(float(np.max(np.abs(g))), 1e-300)
        while True:
            xn = x + t * d
            fn, gn = fun(xn)
            if fn <= f + 1e-4 * t * gd or t < 1e-14:
                break
            t *= 0.5
        if t < 1e-14:
            return x
        s_ = xn - x
        y_ = gn - g
        sy = float(s_ @ y_)
        if sy > 1e-12 * float(y_ @ y_):
            hist.append((s_, y_, 1.0 / sy))
            if len(hist) > memory:
                hist.pop(0)
        done = abs(f - fn) <= ftol * max(1.0, abs(fn)) and it > 0
        x, f, g = xn, fn, gn
        if done:
            break
    return x
