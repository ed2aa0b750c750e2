"""The aircraft's flight envelope as the planner uses it (eq. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Standard gravity (m/s^2).
G_MPS2 = 9.80665


@dataclass(frozen=True)
class FlightLimits:
    """The aircraft's flight envelope for planning (scenario ``[flight]``)."""

    speed_mps: float
    max_bank_deg: float
    threshold_m: float
    clearance_m: float

    def __post_init__(self) -> None:
        if not (self.speed_mps > 0 and math.isfinite(self.speed_mps)):
            raise ValueError(f"invalid value for 'speed_mps'; must be > 0, got {self.speed_mps}")
        if not 0.0 < self.max_bank_deg < 90.0:
            raise ValueError(
                f"invalid value for 'max_bank_deg'; must be in (0, 90), got {self.max_bank_deg}"
            )

    @property
    def max_lateral_accel_mps2(self) -> float:
        """U = g tan(max_bank) (eq. 1), m/s^2."""
        return G_MPS2 * math.tan(math.radians(self.max_bank_deg))

    @property
    def min_turn_radius_m(self) -> float:
        """v^2 / U (m): the tightest turn the aircraft can fly (eq. 1)."""
        return self.speed_mps**2 / self.max_lateral_accel_mps2
