"""Steady wind (plus an optional gust allowance) and what it does to a turn over the ground.

A fixed wing turns with the air mass: banked at ``phi`` it turns at ``g tan(phi) / v_air`` rad/s
relative to the air, so over the ground its track curvature is ``g tan(phi) / v_g^2`` at ground
speed ``v_g``. In a tailwind ``v_g = v_air + w`` and the ground radius of the tightest turn
grows from ``v^2 / (g tan phi)`` (paper eq. 1, still air) to ``(v + w)^2 / (g tan phi)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .envelope import G_MPS2


@dataclass(frozen=True)
class Wind:
    """A steady wind of ``speed_mps`` blowing FROM ``from_deg`` (compass, as METARs give it),
    plus ``gust_mps`` that may add to it in any direction."""

    speed_mps: float = 0.0
    from_deg: float = 0.0
    gust_mps: float = 0.0

    @property
    def calm(self) -> bool:
        return self.speed_mps == 0.0 and self.gust_mps == 0.0

    @property
    def east_north_mps(self) -> tuple[float, float]:
        """The air mass's velocity over the ground (east, north), m/s: it blows toward
        ``from_deg + 180``."""
        to = math.radians(self.from_deg + 180.0)
        return self.speed_mps * math.sin(to), self.speed_mps * math.cos(to)

    @property
    def worst_mps(self) -> float:
        """The strongest wind the plan must allow for: steady plus gust."""
        return self.speed_mps + self.gust_mps

    def ground_speed_mps(self, airspeed_mps: float, course_deg: float) -> float:
        """Ground speed along the compass course ``course_deg`` at ``airspeed_mps``: the
        aircraft crabs so that its ground track follows the course (steady wind only)."""
        we, wn = self.east_north_mps
        c = math.radians(course_deg)
        ce, cn = math.sin(c), math.cos(c)
        along = we * ce + wn * cn
        cross = -we * cn + wn * ce
        if abs(cross) >= airspeed_mps:
            raise ValueError(f"a {self.speed_mps:g} m/s wind leaves no ground speed on course "
                             f"{course_deg:g} deg at {airspeed_mps:g} m/s airspeed")
        return along + math.sqrt(airspeed_mps**2 - cross**2)


def ground_turn_radius_m(airspeed_mps: float, max_bank_deg: float, wind: Wind) -> float:
    """Tightest ground-track radius at any heading: ``(v + w + gust)^2 / (g tan(max_bank))``.

    The worst case (a tailwind, gusting) bounds every heading, so a curve whose radius is never
    below it is flyable whatever way it points; eq. 1 with the ground speed in place of v.
    """
    v_g = airspeed_mps + wind.worst_mps
    return v_g * v_g / (G_MPS2 * math.tan(math.radians(max_bank_deg)))
