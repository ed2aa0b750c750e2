"""The flight models a mission can be flown in: the paper's point mass or JSBSim's 6-DOF."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from ..mission import MissionItem
from ..wind import Wind
from .flight import Flight, FlightParams

FdmName = Literal["pointmass", "jsbsim"]


@dataclass(frozen=True)
class FlightModel:
    """Which model flies a mission, in what wind: ``pointmass`` (paper eq. 1) or ``jsbsim``
    with ``aircraft`` (one of JSBSim's shipped models)."""

    fdm: FdmName = "pointmass"
    aircraft: str = "J3Cub"
    wind: Wind = Wind()

    def fly(self, items: Sequence[MissionItem], params: FlightParams, *,
            start_seq: int | None = None,
            on_load: Callable[[int], None] | None = None) -> Flight:
        """A new flight of ``items`` under this model (``on_load``: see ``Flight``)."""
        if self.fdm == "jsbsim":
            from .jsbsim_flight import JSBSimFlight

            return JSBSimFlight(items, params, aircraft=self.aircraft, wind=self.wind,
                                start_seq=start_seq, on_load=on_load)
        return Flight(items, params, start_seq=start_seq, wind=self.wind, on_load=on_load)
