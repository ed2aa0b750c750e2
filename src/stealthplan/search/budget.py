"""The budget search over mu: the smallest detection weight whose route keeps P_detect within
a budget (a Lagrangian relaxation of "shortest route with P_detect <= budget").

With the detection objective the edge cost is ``L (1 + mu mean h)``; the route of weight mu
minimises ``length + mu * integral h ds``, so its length grows and its hazard falls with mu
(the lower convex hull of the length / hazard front). The smallest mu whose route meets the
budget is then the shortest route of that hull within it. Routes are discrete, so the
P_detect of mu is a step function that is monotone only on the hull: the search keeps the
best route seen and bisects in log(mu) between a weight that misses and one that meets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

#: First weight tried after mu = 0 (m per unit of -ln(1 - P)), and the growth factor.
MU_FIRST_M = 1.0e3
MU_GROWTH = 10.0
#: The largest weight tried: beyond it every visible cell costs more than any detour on
#: grids up to 10^4 cells across.
MU_MAX_M = 1.0e13
#: Bisection steps in log(mu) between the last weight that misses and the first that meets
#: (each halves the log of the ratio: 8 steps from a factor of 10 leave 1.009; routes change
#: in steps far coarser than that).
BISECT_STEPS = 8


@dataclass(frozen=True)
class BudgetSearch:
    """The outcome: ``mu`` the smallest weight found to meet the budget (None: none does)
    with its ``p_detect``, the best (lowest) P_detect seen at ``best_mu``, and every
    ``(mu, p_detect)`` evaluated, in order."""

    mu: float | None
    p_detect: float | None
    best_mu: float
    best_p_detect: float
    evaluated: tuple[tuple[float, float], ...]


def smallest_mu(p_of: Callable[[float], float], budget: float, *, mu_floor: float = 0.0,
                mu_max: float = MU_MAX_M, steps: int = BISECT_STEPS) -> BudgetSearch:
    """The smallest mu >= ``mu_floor`` with ``p_of(mu) <= budget``: mu_floor (or 0) first,
    then MU_FIRST_M growing by MU_GROWTH to ``mu_max``, then ``steps`` bisections in
    log(mu) between the last miss and the first meet."""
    if not 0.0 < budget < 1.0:
        raise ValueError(f"invalid value for 'budget'; must be in (0, 1), got {budget}")
    seen: list[tuple[float, float]] = []

    def ev(mu: float) -> float:
        p = float(p_of(mu))
        seen.append((mu, p))
        return p

    def result(mu: float | None, p: float | None) -> BudgetSearch:
        best_mu, best_p = min(seen, key=lambda e: (e[1], e[0]))
        return BudgetSearch(mu=mu, p_detect=p, best_mu=best_mu, best_p_detect=best_p,
                            evaluated=tuple(seen))

    lo = mu_floor
    p = ev(lo)
    if p <= budget:
        return result(lo, p)
    hi = max(MU_FIRST_M, lo * MU_GROWTH)
    while True:
        p = ev(hi)
        if p <= budget:
            break
        if hi >= mu_max:
            return result(None, None)
        lo, hi = hi, min(hi * MU_GROWTH, mu_max)
    p_hi = p
    for _ in range(steps):
        mid = math.sqrt(lo * hi) if lo > 0.0 else hi / MU_GROWTH
        pm = ev(mid)
        if pm <= budget:
            hi, p_hi = mid, pm
        else:
            lo = mid
    return result(hi, p_hi)
