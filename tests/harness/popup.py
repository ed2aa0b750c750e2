"""A re-plan case on a planned route (the warm Planner's tests): the vehicle a share of the
way along, heading along its leg, and a point further on for a pop-up radar's site."""

from __future__ import annotations

import numpy as np

from stealthplan.replan.session import Departure


def departure_and_site(route: np.ndarray, depart_at: float, site_at: float,
                       speed_mps: float = 25.0
                       ) -> tuple[Departure, tuple[float, float], list[tuple[int, np.ndarray]],
                                  float]:
    """The departure ``depart_at`` of the way along ``route`` (waypoints, local m), the
    point ``site_at`` of the way, the waypoints ahead of the departure (seq, xy) and the
    route's length (m)."""
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    i0 = int(np.searchsorted(cum, depart_at * cum[-1]))
    d = route[i0 + 1] - route[i0]
    dep = Departure(x_m=float(route[i0][0]), y_m=float(route[i0][1]),
                    course_rad=float(np.arctan2(d[1], d[0])), speed_mps=speed_mps)
    x, y = route[int(np.searchsorted(cum, site_at * cum[-1]))]
    return dep, (float(x), float(y)), [(k, route[k]) for k in range(i0 + 1, len(route))], \
        float(cum[-1])
