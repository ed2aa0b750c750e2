"""The uncertainty stage of a plan (SPEC section 2, ``position_sigma_m``,
``detection_range_sigma_m``): the scenario's draws, their memory check, where they run (this
process or a Dask cluster, whose workers load the grid from the scenario file themselves),
and the world planned on with ``robust = "mean"`` (the expected risk)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ScenarioError
from ..memory import BYTES_PER_CELL, DEFAULT_MEMORY_SHARE, available_memory_bytes
from ..pipeline import World, flight_altitude, load_terrain, scenario_key
from ..radar import risk_field
from ..scenario.spec import Scenario
from .draws import DrawPlan, Ensemble, GridContext, RadarUncertainty, run_draws

if TYPE_CHECKING:
    from ..distributed import Runner


def load_grid(scenario_path: str) -> GridContext:
    """The terrain and flight altitude of a scenario file: what a worker loads for itself."""
    from ..scenario import load_scenario

    scenario = load_scenario(scenario_path)
    terrain = load_terrain(scenario)
    return GridContext(terrain=terrain, altitude_m=flight_altitude(scenario, terrain))


def draw_plan(scenario: Scenario, world: World) -> DrawPlan:
    """The uncertainty draws of the scenario's radars (SPEC section 2)."""
    s = scenario.search
    unc = tuple(RadarUncertainty(position_sigma_m=r.position_sigma_m,
                                 detection_range_sigma_m=r.detection_range_sigma_m)
                for r in scenario.radars)
    return DrawPlan(radars=world.risk.radars, uncertainties=unc, seed=s.seed,
                    samples=s.samples, high_risk_ratio=s.high_risk_ratio)


#: Working memory of the draws besides the kept records: sums, counts and per-thread grids.
DRAW_BYTES_PER_CELL = 40


def check_draw_memory(scenario: Scenario, world: World, plan: DrawPlan, *,
                      max_memory_bytes: int | None = None) -> None:
    """Refuse ``search.samples`` whose kept lines of sight (at worst one bit per window cell,
    uncompressed) and running sums would not fit in memory."""
    cells = world.terrain.shape[0] * world.terrain.shape[1]
    per_draw = 0
    for i in plan.uncertain_indices:
        r0, r1, c0, c1 = plan.window(i, world.terrain)
        per_draw += ((r1 - r0 + 1) * (c1 - c0 + 1) + 7) // 8
    limit = max_memory_bytes or int(available_memory_bytes() * DEFAULT_MEMORY_SHARE)
    need = plan.samples * per_draw + cells * (DRAW_BYTES_PER_CELL + BYTES_PER_CELL)
    if need > limit:
        raise ScenarioError(
            f"{plan.samples} draws of {len(plan.uncertain_indices)} uncertain radars on "
            f"{cells:,} cells may need {need / 2**30:.1f} GiB, over the limit of "
            f"{limit / 2**30:.1f} GiB; use fewer samples or raise --max-memory",
            file=scenario.source, key="search.samples")


def run_uncertainty(scenario: Scenario, world: World, *, runner: Runner | None = None,
                    max_memory_bytes: int | None = None) -> Ensemble:
    """The scenario's draws, on ``runner`` (default: this process; the world's terrain is
    reused here, a worker loads it from the scenario file)."""
    from ..distributed import DaskRunner, prime

    plan = draw_plan(scenario, world)
    check_draw_memory(scenario, world, plan, max_memory_bytes=max_memory_bytes)
    key = scenario_key(scenario)
    if isinstance(runner, DaskRunner) and not Path(key).is_file():
        raise ScenarioError("the scenario must be a file the cluster's workers can read",
                            file=scenario.source)
    prime(load_grid, key, GridContext(terrain=world.terrain, altitude_m=world.altitude_m))
    return run_draws(plan, grid_key=key, loader=load_grid, runner=runner,
                     shape=world.terrain.shape)


def robust_world(world: World, ensemble: Ensemble) -> World:
    """The world planned on with robust = "mean": the expected risk over the draws."""
    sc = world.scenario
    certain = [r for r, spec in zip(world.risk.radars, sc.radars, strict=True)
               if not spec.uncertain]
    fixed = risk_field(world.terrain, certain, world.altitude_m,
                       high_risk_ratio=sc.search.high_risk_ratio)
    risk = ensemble.expected_risk(fixed, world.risk)
    for key, (row, col) in (("start", world.start_cell), ("goal", world.goal_cell)):
        if risk.high_risk[row, col]:
            raise ScenarioError(
                "inside the coverage of the uncertain radars in at least half of the draws "
                f"(search.robust = \"mean\", {ensemble.samples} draws)", file=sc.source,
                key=key)
    return replace(world, risk=risk, passable=world.flyable & ~risk.high_risk)
