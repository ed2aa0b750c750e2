"""Holds for a rolling upload (issue 25) checked against the scenario: a loiter circle that
lies over flyable terrain and outside every radar's coverage, found among the route's own
waypoints at the end of a window (the check ``replan --on-fail loiter`` relies on: the
aircraft circles where no radar sees it, not in view and not across coverage on its way home).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..arrays import FloatArray
from ..link.ring import Hold, HoldChooser, route_alt
from ..mission import MAV_CMD_NAV_WAYPOINT, MissionItem
from ..pipeline import World

#: points on each circle checked (every 10 degrees)
CIRCLE_POINTS = 36


def circle_clear(world: World, x_m: float, y_m: float, radius_m: float) -> str | None:
    """Why the circle (local m, radius m) is not a safe hold, or None: every point of it on
    the grid, over flyable terrain, and outside every radar's coverage: rho_i < alpha_i
    (eq. 8: beyond R_max) or rho_i = 0 (masked by the terrain)."""
    ang = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS, endpoint=False)
    xs: FloatArray = x_m + radius_m * np.cos(ang)
    ys: FloatArray = y_m + radius_m * np.sin(ang)
    row, col = world.terrain.cell_of(xs, ys)
    rows, cols = world.terrain.shape
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    if not inside.all():
        return "off the terrain grid"
    if not world.flyable[row, col].all():
        return "over terrain above the flight threshold"
    rho = world.risk.per_radar_at(xs, ys)
    radars = world.risk.radars
    seen = [radars[i].name for i in range(rho.shape[0]) if rho[i].max() >= radars[i].weight]
    if seen:
        return f"in view of radar {', '.join(seen)}"
    return None


#: a hold circle's radius, in the aircraft's tightest turns (a loiter flown with room to spare)
HOLD_TURN_RADII = 1.5


def hold_radius_m(world: World) -> float:
    """The radius (m) of the holds of ``world``'s aircraft: HOLD_TURN_RADII of its
    tightest turn (eq. 1)."""
    return HOLD_TURN_RADII * float(world.scenario.flight.min_turn_radius_m)


def scenario_hold(world: World, radius_m: float, *, look_back: int = 30) -> HoldChooser:
    """Hold at the last route waypoint of the window whose circle is clear
    (``circle_clear``), looking back at most ``look_back`` waypoints; if none is, at the
    window's last waypoint, marked unchecked with the reason."""
    frame = world.terrain.frame

    def choose(route: Sequence[MissionItem], last: int) -> Hold:
        why = "no waypoint"
        for k in range(last, max(0, last - look_back), -1):
            it = route[k]
            if it.command != MAV_CMD_NAV_WAYPOINT or (it.lat_e7 == 0 and it.lon_e7 == 0):
                continue
            x, y = frame.from_wgs84(it.lat_deg, it.lon_deg)
            reason = circle_clear(world, float(x), float(y), radius_m)
            if reason is None:
                return Hold(it.lat_deg, it.lon_deg, route_alt(route, k), radius_m, True,
                            f"around route item {k}")
            if k == last:
                why = reason
        it = route[last]
        k = last
        while k > 0 and it.lat_e7 == 0 and it.lon_e7 == 0:
            k -= 1
            it = route[k]
        return Hold(it.lat_deg, it.lon_deg, route_alt(route, k), radius_m, False,
                    f"at route item {k}: no clear circle within {look_back} waypoints "
                    f"({why})")

    return choose
