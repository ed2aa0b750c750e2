"""What separates the start from the goal when the search finds no path, in the user's terms.

The search's graph is the passable cells, 8-connected without corner cutting, so its
components are the 4-connected components of the passable mask (``search.astar``). When start
and goal lie in different ones, this module says why: the terrain above threshold - clearance
alone (then the lowest threshold that would join them, a minimax "saddle" over the DEM), or a
radar's high-risk zone (each named radar whose removal alone joins them), and whether the
start's region reaches the grid's edge (a way round may lie outside the DEM).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from .arrays import BoolArray

if TYPE_CHECKING:
    from .pipeline import World
    from .scenario.spec import Position

IntArray = npt.NDArray[np.int32]

#: Grids larger than this skip the saddle search (a label per bisection step).
SADDLE_MAX_CELLS = 25_000_000


@dataclass(frozen=True)
class Blockage:
    """Why start and goal are not connected. ``kind`` is ``"terrain"`` or ``"radar"``;
    ``radars`` names the zones that block (each alone, or together when none does alone);
    ``saddle_threshold_m`` the lowest threshold altitude (m AMSL) at which the flyable ground
    joins them (None if not searched or never); ``both_reach_edge`` whether both regions
    reach the grid's edge (a way round may lie outside the DEM); ``start_region`` and
    ``goal_region`` the labels of their passable regions in ``labels``."""

    kind: str
    radars: tuple[str, ...]
    radars_alone: bool
    saddle_threshold_m: float | None
    start_cells: int
    goal_cells: int
    both_reach_edge: bool
    labels: IntArray
    start_region: int
    goal_region: int


def _label(mask: BoolArray) -> IntArray:
    labels, _ = ndimage.label(mask)
    return np.asarray(labels, dtype=np.int32)


def _joined(mask: BoolArray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    if not (mask[a] and mask[b]):
        return False
    labels = _label(mask)
    return bool(labels[a] == labels[b])


def _touches_edge(region: BoolArray) -> bool:
    return bool(region[0].any() or region[-1].any() or region[:, 0].any()
                or region[:, -1].any())


def _saddle_threshold_m(world: World) -> float | None:
    """The lowest threshold (m AMSL) at which terrain <= threshold - clearance joins start and
    goal (bisection over the DEM's elevations), or None."""
    elev = world.terrain.elevation_m
    if elev.size > SADDLE_MAX_CELLS:
        return None
    clearance = world.scenario.flight.clearance_m
    s, g = world.start_cell, world.goal_cell
    finite = np.isfinite(elev)
    levels = np.unique(elev[finite])
    lo, hi = 0, len(levels) - 1
    if not _joined(finite & (elev <= levels[hi]), s, g):
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if _joined(finite & (elev <= levels[mid]), s, g):
            hi = mid
        else:
            lo = mid + 1
    return float(levels[lo]) + clearance


def _zones(world: World) -> list[BoolArray]:
    """Each radar's high-risk cells (rho_i >= high_risk_ratio), from the exact rho_i at the
    high-risk cells' centres."""
    risk = world.risk
    rows, cols = world.terrain.shape
    r, c = np.nonzero(risk.high_risk)
    out = [np.zeros((rows, cols), dtype=bool) for _ in risk.radars]
    if r.size == 0:
        return out
    ratios = risk.per_radar_at(*world.terrain.cell_centre(r, c))
    for i, zone in enumerate(out):
        hit = ratios[i] >= risk.high_risk_ratio
        zone[r[hit], c[hit]] = True
    return out


def find_blockage(world: World) -> Blockage | None:
    """Why the world's start and goal are in different passable regions, or None if they
    are not (the search failed for another reason)."""
    s, g = world.start_cell, world.goal_cell
    labels = _label(world.passable)
    if labels[s] == labels[g]:
        return None
    start_region = labels == labels[s]
    base = Blockage(kind="terrain", radars=(), radars_alone=False, saddle_threshold_m=None,
                    start_cells=int(np.count_nonzero(start_region)),
                    goal_cells=int(np.count_nonzero(labels == labels[g])),
                    both_reach_edge=_touches_edge(start_region)
                    and _touches_edge(labels == labels[g]),
                    labels=labels, start_region=int(labels[s]), goal_region=int(labels[g]))
    if not _joined(world.flyable, s, g):
        return replace(base, saddle_threshold_m=_saddle_threshold_m(world))
    zones = _zones(world)
    names = tuple(r.name for r in world.risk.radars)
    alone = []
    for i in range(len(zones)):
        others = np.zeros_like(world.passable)
        for j, z in enumerate(zones):
            if j != i:
                others |= z
        if _joined(world.flyable & ~others, s, g):
            alone.append(names[i])
    if alone:
        return replace(base, kind="radar", radars=tuple(alone), radars_alone=True)
    # together: the zones that border the start's region
    grown = ndimage.binary_dilation(start_region)
    touching = tuple(n for n, z in zip(names, zones, strict=True) if (z & grown).any())
    return replace(base, kind="radar", radars=touching or names)


def describe_position(position: Position | None, xy_m: tuple[float, float]) -> str:
    """A position as the user gave it, with local metres: ``(36.47772, -84.11254; local x
    27000, y 3500 m)`` or ``(x 300, y 300 m)``."""
    x, y = xy_m
    if position is not None and position.lat_deg is not None:
        return (f"({position.lat_deg:.5f}, {position.lon_deg:.5f}; local x {x:.0f}, "
                f"y {y:.0f} m)")
    return f"(x {x:.0f}, y {y:.0f} m)"


def unreachable_message(world: World, blockage: Blockage, *, geographic_start: bool = False,
                        explain_hint: bool = True) -> str:
    """The one-line exit-3 message: where, what blocks, what to try. ``geographic_start``:
    the start is not the scenario's (a re-plan's lead-in end): shown in lat/lon from the
    frame."""
    sc = world.scenario
    f = sc.flight
    goal = describe_position(sc.goal, world.goal_xy_m)
    given: Position | None = sc.start
    if geographic_start:
        from .scenario.spec import Position

        lat, lon = world.terrain.frame.to_wgs84(*world.start_xy_m)
        given = Position(lat_deg=float(lat), lon_deg=float(lon))
    start = describe_position(given, world.start_xy_m)
    regions = (f"the start's region has {blockage.start_cells} passable cells, the goal's "
               f"{blockage.goal_cells}")
    limit = f.threshold_altitude_m - f.clearance_m
    if blockage.kind == "terrain":
        what = (f"terrain above threshold - clearance ({f.threshold_altitude_m:g} - "
                f"{f.clearance_m:g} = {limit:g} m AMSL) separates them")
        if blockage.saddle_threshold_m is not None and math.isfinite(blockage.saddle_threshold_m):
            need = math.ceil(blockage.saddle_threshold_m)
            tries = (f"flight.threshold_altitude_m = {need} (or clearance_m lower by "
                     f"{need - f.threshold_altitude_m:.0f} m) would join them over the "
                     "lowest pass (radar coverage changes with the altitude)")
        else:
            tries = "raise flight.threshold_altitude_m or lower flight.clearance_m"
    else:
        zones = ", ".join(repr(n) for n in blockage.radars)
        ratio = f"rho_i >= high_risk_ratio {sc.search.high_risk_ratio:g}"
        if blockage.radars_alone and len(blockage.radars) == 1:
            what = f"the high-risk zone ({ratio}) of radar {zones} separates them"
        elif blockage.radars_alone:
            what = (f"the high-risk zones ({ratio}) of the radars {zones} together separate "
                    "them (without any one of them there is a way)")
        else:
            what = f"the high-risk zones ({ratio}) of the radars {zones} together separate them"
        tries = ("raise search.high_risk_ratio to let the route through weak coverage, lower "
                 "flight.threshold_altitude_m so that the terrain masks it, or move the start "
                 "or goal")
    edge = ("; both regions reach the grid's edge, so a way round may lie outside the "
            "terrain (extend the DEM)" if blockage.both_reach_edge else "")
    hint = "; plan --explain PNG draws the regions" if explain_hint else ""
    return (f"goal {goal} unreachable from start {start}: {what} ({regions}){edge}; try: "
            f"{tries}{hint}")
