"""The flight envelope: what the aircraft can fly (eq. 1) and the altitude band it is planned
in (section 4). One type for the scenario's ``[flight]`` table (:class:`~stealthplan.scenario.
FlightSpec` extends it with the altitude frame), the trajectory planner and the simulated
vehicle (:class:`~stealthplan.vehicle.FlightParams` extends it with its guidance settings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Standard gravity (m/s^2).
G_MPS2 = 9.80665


@dataclass(frozen=True, kw_only=True)
class FlightEnvelope:
    """Cruise speed (m/s) and bank limit (deg) of the aircraft; the threshold altitude (m AMSL)
    the planner keeps under and the terrain clearance (m) below it (section 4: cells with
    terrain <= threshold - clearance are flyable). No threshold (inf): no ceiling, as for a
    simulated vehicle, which flies the altitudes its mission gives."""

    speed_mps: float = 25.0
    max_bank_deg: float = 30.0
    threshold_altitude_m: float = math.inf
    clearance_m: float = 30.0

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

    def turn_radius_m(self, speed_mps: float) -> float:
        """v^2 / U (m): the tightest turn the aircraft can fly at ``speed_mps`` (eq. 1)."""
        return speed_mps**2 / self.max_lateral_accel_mps2

    @property
    def min_turn_radius_m(self) -> float:
        """The tightest turn at the cruise speed, :meth:`turn_radius_m` of ``speed_mps``."""
        return self.turn_radius_m(self.speed_mps)
