"""Route length against P_detect over a range of mu (the detection objective's front), with
the exposure objective's route beside it (SPEC section 4, ``tradeoff``; issue 28).

Each mu is planned as the budget search plans its candidates (exact A*, w = 0.5, beta = 0;
the fairing on the hazard; the exported waypoints' exact P_detect), so a row is what
``plan`` with that route would write. ``marginal_m_per_pp`` is how much longer each step of
safety costs: the extra length over the previous row of the front per percentage point of
P_detect removed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from .errors import NoPathError
from .scenario.spec import Scenario

#: The default weights: the shortest route, then decades up to where every seen cell
#: outweighs any detour.
DEFAULT_MUS: tuple[float, ...] = (0.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9)


@dataclass(frozen=True)
class TradeoffRow:
    """One route: ``mu`` None for the exposure objective's; figures of the exported route."""

    objective: str
    mu: float | None
    length_m: float
    p_detect: float
    exposure_m: float
    flight_time_s: float
    marginal_m_per_pp: float | None = None
    problem: str | None = None

    def as_dict(self) -> dict[str, Any]:
        def num(v: float | None) -> float | None:
            return None if v is None or not math.isfinite(v) else v

        return {"mu": self.mu, "length_m": num(self.length_m),
                "p_detect": num(self.p_detect), "exposure_m": num(self.exposure_m),
                "objective": self.objective, "flight_time_s": num(self.flight_time_s),
                "marginal_m_per_pp": num(self.marginal_m_per_pp), "problem": self.problem}


def tradeoff(scenario: Scenario, mus: Sequence[float] = DEFAULT_MUS, *,
             max_memory_bytes: int | None = None,
             on_stage: Callable[[str], None] | None = None) -> list[TradeoffRow]:
    """The front: one row per mu (ascending, as given), then the exposure objective's route.
    A mu whose route cannot be faired gets a row with ``problem`` set and NaN figures.
    ``on_stage`` is told each route as it starts (for progress)."""
    from .detection_plan import candidate, detection_search, hazard_grid
    from .pipeline import plan_mission, prepare

    sc = replace(scenario, search=replace(scenario.search, p_detect_max=None))
    world = prepare(sc, max_memory_bytes=max_memory_bytes)
    hz = hazard_grid(world)
    v = sc.flight.speed_mps
    rows: list[TradeoffRow] = []
    timings: dict[str, float] = {}
    for mu in mus:
        if on_stage is not None:
            on_stage(f"route for mu = {mu:g}")
        path = detection_search(world, hz, float(mu), w=0.5, beta=0.0)
        try:
            c = candidate(world, world, None, hz, path, float(mu), timings, None)
        except NoPathError as exc:
            nan = math.nan
            rows.append(TradeoffRow("detection", float(mu), nan, nan, nan, nan,
                                    problem=str(exc)))
            continue
        rows.append(TradeoffRow("detection", float(mu), c.report.length_m,
                                c.detection.p_detect, c.report.exposure,
                                c.report.length_m / v))
    if on_stage is not None:
        on_stage("the exposure objective's route")
    exposure = plan_mission(replace(sc, search=replace(sc.search, objective="exposure")),
                            max_memory_bytes=max_memory_bytes)
    assert exposure.detection is not None
    rows = with_marginals(rows)
    rows.append(TradeoffRow("exposure", None, exposure.trajectory_report.length_m,
                            exposure.detection.p_detect, exposure.trajectory_report.exposure,
                            exposure.trajectory_report.length_m / v))
    return rows


def with_marginals(rows: list[TradeoffRow]) -> list[TradeoffRow]:
    """Each row's extra length per percentage point of P_detect removed, against the last
    row before it that had a higher P_detect (None where there is none)."""
    out: list[TradeoffRow] = []
    prev: TradeoffRow | None = None
    for r in rows:
        m = None
        if r.problem is None and prev is not None and prev.p_detect > r.p_detect:
            m = (r.length_m - prev.length_m) / (100.0 * (prev.p_detect - r.p_detect))
        out.append(replace(r, marginal_m_per_pp=m))
        if r.problem is None:
            prev = r
    return out
