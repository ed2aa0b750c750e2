"""report.json (SPEC section 5) as typed values, serialised to the keys and order of the spec.

:class:`Report` holds one section per stage: :class:`SearchReport`, the trajectory's
:class:`~stealthplan.trajectory.TrajectoryReport` (with the track margin it was planned
with, :class:`TrajectorySection`), :class:`MissionReport`, and the stage timings. Each
section's ``as_dict`` gives its JSON object; non-finite search and trajectory figures become
``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from .detection import RouteDetection
from .mission import RtlLeg
from .scenario.spec import PaperReading
from .trajectory import TrajectoryReport
from .wind import Wind

if TYPE_CHECKING:
    from .mission import MissionExport
    from .pipeline import World
    from .search import GridPath


class ReportSection(Protocol):
    """Anything that serialises to one JSON object of report.json."""

    def as_dict(self) -> dict[str, Any]: ...


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True)
class SearchReport:
    """The weighted A* (eq. 10): its weight, effort and path, and the graph it ran on."""

    w: float
    explored_nodes: int
    path_cost: float
    path_length_m: float
    cells: int
    grid_shape: tuple[int, int]
    cell_size_m: float
    passable_cells: int
    high_risk_cells: int
    #: each level of the search (search/levels.py): cell_size_m, cells, explored_nodes
    levels: tuple[dict[str, float | int], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "w": self.w, "explored_nodes": self.explored_nodes,
            "path_cost": _json_float(self.path_cost),
            "path_length_m": _json_float(self.path_length_m), "cells": self.cells,
            "grid_shape": list(self.grid_shape), "cell_size_m": self.cell_size_m,
            "passable_cells": self.passable_cells, "high_risk_cells": self.high_risk_cells,
            "levels": [dict(lv) for lv in self.levels],
        }


@dataclass(frozen=True)
class TrajectorySection:
    """The curve's figures plus how it was planned: ``track_margin_m`` is the lateral margin
    kept (0 where the terrain was too tight for the scenario's). ``method`` is the scenario's
    ``[trajectory] method`` (``"fair"`` or ``"paper"``; ``control_points`` is in the
    figures); written when set, as ``plan`` always does."""

    figures: TrajectoryReport
    track_margin_m: float
    method: str | None = None
    wind: Wind | None = None
    paper_reading: PaperReading | None = None  # method "paper": its paper_* keys

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.figures.as_dict())
        # eq. 9's exposure is a length (rho is dimensionless): each SPEC key keeps its name
        # and gets a twin that carries the unit
        out.update({f"{k}_m": v for k, v in list(out.items()) if "exposure" in k})
        out["track_margin_m"] = self.track_margin_m
        if self.method is not None:
            out["method"] = self.method
        if self.paper_reading is not None:
            out.update(self.paper_reading.as_fields())
        if self.wind is not None and not self.wind.calm:
            # the turn limit above (min_turn_radius_m) is the ground radius at the
            # worst-case ground speed: airspeed + wind + gust (a tailwind at any heading)
            out["wind"] = {"wind_mps": self.wind.speed_mps,
                           "wind_from_deg": self.wind.from_deg,
                           "gust_mps": self.wind.gust_mps,
                           "turn_limit_basis": "worst-case ground speed (tailwind + gust)"}
        return out


@dataclass(frozen=True)
class MissionReport:
    """The items built (SPEC section 6): counts, the navigation frame and altitude (None
    without waypoints), the longest leg, the RTL leg home (only with ``end = "rtl"``) and the
    fence (``fence_polygons`` is 0 unless the scenario uploads fences)."""

    items: int
    waypoints: int
    frame: int | None
    altitude_m: float | None
    autopilot: str
    fence_items: int
    max_leg_m: float
    tolerance_m: float
    rtl_leg: RtlLeg | None
    fence_polygons: int
    fence_skipped_regions: int

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "items": self.items, "waypoints": self.waypoints, "frame": self.frame,
            "altitude_m": self.altitude_m, "autopilot": self.autopilot,
            "fence_items": self.fence_items, "max_leg_m": self.max_leg_m,
            "tolerance_m": self.tolerance_m,
        }
        if self.rtl_leg is not None:
            out["rtl_leg_exposure"] = self.rtl_leg.exposure_m
            out["rtl_leg_exposure_m"] = self.rtl_leg.exposure_m
            out["rtl_leg_intrudes_high_risk"] = self.rtl_leg.intrudes_high_risk
            out["rtl_leg_over_unflyable_terrain"] = self.rtl_leg.over_unflyable_terrain
        out["fence_polygons"] = self.fence_polygons
        out["fence_skipped_regions"] = self.fence_skipped_regions
        return out


@dataclass(frozen=True)
class DetectionReport:
    """The route's detection probability (SPEC sections 3 and 5): against the radars as given,
    per radar by name, how it was planned (``objective``, the budget ``p_detect_max`` and the
    ``mu`` used; None with the exposure objective), and where any radar is uncertain, its
    mean and 95th percentile over the draws."""

    p_detect: float
    per_radar: tuple[float, ...]
    samples: int | None = None
    p_detect_mean: float | None = None
    p_detect_p95: float | None = None
    robust: str = "nominal"
    names: tuple[str, ...] = ()
    objective: str = "exposure"
    p_detect_max: float | None = None
    mu: float | None = None

    @classmethod
    def of(cls, detection: RouteDetection, draws: npt.NDArray[np.float64] | None, *,
           robust: str = "nominal", names: tuple[str, ...] = (), objective: str = "exposure",
           p_detect_max: float | None = None, mu: float | None = None) -> DetectionReport:
        how: dict[str, Any] = dict(robust=robust, names=names, objective=objective,
                                   p_detect_max=p_detect_max, mu=mu)
        if draws is None:
            return cls(p_detect=detection.p_detect, per_radar=detection.per_radar, **how)
        return cls(p_detect=detection.p_detect, per_radar=detection.per_radar,
                   samples=len(draws), p_detect_mean=float(np.mean(draws)),
                   p_detect_p95=float(np.percentile(draws, 95)), **how)

    def as_dict(self) -> dict[str, Any]:
        # + 0.0: a route no radar sees has -expm1(0) = -0.0, which JSON would keep
        names = self.names or tuple(f"radar {i}" for i in range(len(self.per_radar)))
        out: dict[str, Any] = {
            "p_detect": self.p_detect + 0.0,
            "per_radar": [{"name": n, "p_detect": p + 0.0}
                          for n, p in zip(names, self.per_radar, strict=True)],
            "objective": self.objective, "p_detect_max": self.p_detect_max, "mu": self.mu}
        if self.samples is not None:
            out["uncertain"] = {"samples": self.samples, "p_detect_mean": self.p_detect_mean,
                                "p_detect_p95": self.p_detect_p95, "robust": self.robust}
        return out


@dataclass(frozen=True)
class Report:
    """report.json (``Report.of`` assembles it from one plan's stages). ``timings_s`` maps
    stage name to wall seconds (written rounded to 0.1 ms).
    ``detection`` is reserved for the route's detection probability (SPEC section 5,
    issue 11): written, between ``mission`` and ``timings_s``, only when set; so is
    ``replan``, the re-plan in flight (:class:`ReplanSection`)."""

    scenario: str
    search: SearchReport
    trajectory: TrajectorySection
    mission: MissionReport
    timings_s: Mapping[str, float] = field(default_factory=dict)
    detection: ReportSection | None = None
    replan: ReportSection | None = None
    #: each radar and no-fly zone with its source (issue 26): written when there are zones
    #: or radars from files
    threats: ReportSection | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "scenario": self.scenario, "search": self.search.as_dict(),
            "trajectory": self.trajectory.as_dict(), "mission": self.mission.as_dict(),
        }
        if self.detection is not None:
            out["detection"] = self.detection.as_dict()
        if self.replan is not None:
            out["replan"] = self.replan.as_dict()
        if self.threats is not None:
            out["threats"] = self.threats.as_dict()
        out["timings_s"] = {k: round(v, 4) for k, v in self.timings_s.items()}
        return out

    @classmethod
    def of(cls, world: World, path: GridPath, trep: TrajectoryReport,
           export: MissionExport, *, track_margin_m: float,
           timings_s: Mapping[str, float]) -> Report:
        """report.json (SPEC section 5) of one plan."""
        sc = world.scenario
        mission = export.mission
        nav = mission.nav_waypoints
        wps = export.waypoints_xy_m
        legs = np.hypot(*np.diff(wps, axis=0).T) if len(wps) > 1 else np.zeros(1)
        search_report = SearchReport(
            w=sc.search.w, explored_nodes=int(path.explored_nodes), path_cost=path.path_cost,
            path_length_m=path.length_m, cells=int(len(path.cells)),
            grid_shape=world.terrain.shape, cell_size_m=world.terrain.cell_size_m,
            passable_cells=int(world.passable.sum()),
            high_risk_cells=int(world.risk.high_risk.sum()), levels=search_levels_of(path))
        mission_report = MissionReport(
            items=len(mission.items), waypoints=len(nav),
            frame=int(nav[0].frame) if nav else None,
            altitude_m=float(nav[0].alt_m) if nav else None, autopilot=mission.autopilot,
            fence_items=len(mission.fence), max_leg_m=float(legs.max()),
            tolerance_m=sc.mission.tolerance_m, rtl_leg=export.rtl_leg,
            fence_polygons=len(export.fence_polygons_xy_m) if sc.mission.fence else 0,
            fence_skipped_regions=export.fence_skipped_regions)
        paper = sc.trajectory.paper if sc.trajectory.method == "paper" else None
        return cls(scenario=sc.name, search=search_report,
                   trajectory=TrajectorySection(figures=trep, track_margin_m=track_margin_m,
                                                wind=world.scenario.flight.wind,
                                                method=sc.trajectory.method,
                                                paper_reading=paper),
                   mission=mission_report, timings_s=dict(timings_s))

    def to_json(self) -> str:
        """The text of report.json (2-space indent, a final newline; NaN is refused)."""
        return json.dumps(self.as_dict(), indent=2, allow_nan=False) + "\n"


@dataclass(frozen=True)
class ReplanSection:
    """report.json ``replan`` (SPEC section 4, issue 14): the vehicle state read, the
    predicted start, the latency and what happened on board, as ``replan.replan_in_flight``
    builds it (plain JSON values)."""

    data: Mapping[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return dict(self.data)


def radar_names(world: World) -> tuple[str, ...]:
    """The radars' names, in order (report.json ``detection.per_radar``)."""
    return tuple(r.name for r in world.risk.radars)


def search_levels_of(path: GridPath) -> tuple[dict[str, float | int], ...]:
    """report.json ``search.levels`` of a path (one level for a path found in one)."""
    from .search.levels import LevelledPath

    if isinstance(path, LevelledPath):
        return tuple(lv.as_dict() for lv in path.levels)
    return ()
