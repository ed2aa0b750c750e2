"""rho in two levels (corridor_rho.py, issue 24): a refined cell is the one-pass field's value
bit for bit, the coarse level is the passable-cell mean the search's coarsen takes (exactly on
a lattice of step 1, close on the default one), the high-risk mask and the lines of sight do
not change, and a plan searched coarse to fine reads rho only where it was refined."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan import corridor_rho as cr
from stealthplan import radar as radar_mod
from stealthplan.corridor_rho import CorridorRho, high_box
from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, risk_field
from stealthplan.search.levels import coarsen, search_levels
from stealthplan.terrain import synthetic_terrain

KW = dict(w=1.0, risk_weight=50.0, node_risk_weight=0.0)
DEMO = Path(__file__).resolve().parents[1] / "missions" / "demo.toml"


def fields(monkeypatch: pytest.MonkeyPatch, *, ratio: float = 1.0, seed: int = 5,
           per_cell_alt: bool = False):  # type: ignore[no-untyped-def]
    """A windowed grid's one-pass field and its rho_blocks twin (same terrain, radars)."""
    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    t = synthetic_terrain("hills", seed=seed, size=(330, 290), cell_size_m=30.0,
                          frame=LocalFrame.centred(36.5, -84.4))
    top = float(np.nanmax(t.elevation_m))
    alt = (t.elevation_m + 60.0 if per_cell_alt
           else np.full(t.shape, float(np.nanpercentile(t.elevation_m, 60)) + 40.0))
    radars = (Radar(x_m=2500.0, y_m=3000.0, range_m=900.0, height_agl_m=15.0, name="a"),
              Radar(x_m=6000.0, y_m=6500.0, range_m=600.0, height_agl_m=15.0, name="b",
                    masking=False),
              Radar(x_m=4200.0, y_m=5200.0, range_m=1200.0, height_agl_m=25.0, name="c",
                    weight=0.5))
    assert top > 0
    one = risk_field(t, radars, alt, high_risk_ratio=ratio)
    two = risk_field(t, radars, alt, high_risk_ratio=ratio, rho_blocks=True)
    return t, one, two


@pytest.mark.parametrize("ratio", [1.0, 0.05])
def test_the_lines_of_sight_and_high_risk_cells_do_not_change(
        monkeypatch: pytest.MonkeyPatch, ratio: float) -> None:
    _, one, two = fields(monkeypatch, ratio=ratio)
    assert np.array_equal(one.visible_bits, two.visible_bits)
    assert np.array_equal(one.high_risk, two.high_risk)
    assert one.high_risk.any()
    assert not two.rho.any()  # left for CorridorRho
    # the lattice the risk stage added radar by radar is the one made from V_i afterwards
    assert two.rho_lattice is not None and two.rho_lattice.any()
    passable = ~one.high_risk
    a = CorridorRho(two, passable, 11, lattice=two.rho_lattice).coarse
    b = CorridorRho(two, passable, 11).coarse
    assert np.array_equal(a, b)


@pytest.mark.parametrize("per_cell_alt", [False, True])
def test_refined_everywhere_it_is_the_one_pass_field_bit_for_bit(
        monkeypatch: pytest.MonkeyPatch, per_cell_alt: bool) -> None:
    t, one, two = fields(monkeypatch, per_cell_alt=per_cell_alt)
    passable = ~one.high_risk
    levels = CorridorRho(two, passable, 7)
    assert not np.array_equal(two.rho, one.rho)  # the coarse level before refining
    before = int(levels.refined.sum())  # blocks with no passable lattice cell, if any
    n = levels.refine_all()
    assert n == levels.refined.size - before and levels.refined.all()
    assert np.array_equal(two.rho, one.rho)
    assert levels.refine_all() == 0  # a cache: nothing is computed twice


def test_a_refined_block_is_exact_and_the_others_hold_their_coarse_value(
        monkeypatch: pytest.MonkeyPatch) -> None:
    t, one, two = fields(monkeypatch)
    k = 9
    levels = CorridorRho(two, ~one.high_risk, k)
    rng = np.random.default_rng(3)
    mask = rng.random(levels.refined.shape) < 0.3
    lone = levels.refined.copy()  # the edge's blocks narrower than the lattice's step
    assert levels.refine(mask) == int((mask & ~lone).sum())
    mask |= lone
    rows, cols = t.shape
    for i in range(mask.shape[0]):
        for j in range(mask.shape[1]):
            box = (slice(i * k, min(rows, (i + 1) * k)), slice(j * k, min(cols, (j + 1) * k)))
            if mask[i, j]:
                assert np.array_equal(two.rho[box], one.rho[box])
            else:
                assert (two.rho[box] == levels.coarse[i, j]).all()
    # a box refines the blocks holding its cells, and no others
    before = levels.refined.copy()
    levels.refine_box(20, 31, 40, 41)
    grown = levels.refined & ~before
    assert grown[20 // k:31 // k + 1, 40 // k].all() or before[20 // k:31 // k + 1, 40 // k].all()
    assert not np.delete(np.delete(grown, range(20 // k, 31 // k + 1), 0), [40 // k], 1).any()


def test_on_a_lattice_of_one_cell_the_coarse_level_is_coarsens_mean(
        monkeypatch: pytest.MonkeyPatch) -> None:
    _, one, two = fields(monkeypatch)
    passable = ~one.high_risk
    monkeypatch.setattr(cr, "SAMPLE_STEP", 1)
    levels = CorridorRho(two, passable, 8)
    cp, crho = coarsen(passable, one.rho, 8)
    some = crho > 1e-6
    assert some.sum() > 50
    np.testing.assert_allclose(levels.coarse[some], crho[some], rtol=2e-6)
    assert not levels.coarse[~cp].any()


def test_on_the_default_lattice_the_coarse_level_is_close_to_the_mean(
        monkeypatch: pytest.MonkeyPatch) -> None:
    _, one, two = fields(monkeypatch)
    passable = ~one.high_risk
    levels = CorridorRho(two, passable, 11)
    _, crho = coarsen(passable, one.rho, 11)
    some = crho > 1e-3
    rel = np.abs(levels.coarse[some] - crho[some]) / crho[some]
    assert np.median(rel) < 0.1  # a lattice of 2-3 x 2-3 cells a block: an estimate
    # the sampled blocks sum the same radars: no block's estimate is off by an order
    assert rel.max() < 3.0


@settings(max_examples=40, deadline=None)
@given(fr=st.floats(-50, 400), fc=st.floats(-50, 400), rng_m=st.floats(50, 3000),
       weight=st.floats(0.01, 4.0), t=st.floats(0.01, 10.0))
def test_the_high_risk_box_holds_every_cell_that_can_reach_the_threshold(
        fr: float, fc: float, rng_m: float, weight: float, t: float) -> None:
    """Any cell whose horizontal distance alone gives rho_i >= t lies in high_box."""
    win = (0, 299, 0, 299)
    box = high_box(win, fr, fc, 30.0, rng_m, weight, t)
    rr, cc = np.mgrid[0:300, 0:300]
    d2 = ((rr - fr) ** 2 + (cc - fc) ** 2) * 900.0
    with np.errstate(divide="ignore"):
        q = rng_m * rng_m / np.maximum(d2, 1.0)
    can = weight * q * q >= t
    if box is None:
        assert not can.any()
        return
    inside = np.zeros((300, 300), dtype=bool)
    inside[box[0]:box[1] + 1, box[2]:box[3] + 1] = True
    assert not (can & ~inside).any()


def test_a_coarse_to_fine_search_reads_only_refined_cells(
        monkeypatch: pytest.MonkeyPatch) -> None:
    t, one, two = fields(monkeypatch)
    passable = ~one.high_risk & (t.elevation_m <= np.nanpercentile(t.elevation_m, 80))
    k = 10
    levels = CorridorRho(two, passable, k)
    ii, jj = np.nonzero(passable)
    a, b = int(np.argmin(ii + jj)), int(np.argmax(ii + jj))
    s, g = (int(ii[a]), int(jj[a])), (int(ii[b]), int(jj[b]))
    p = search_levels(passable, two.rho, 30.0, s, g, min_cells=0, coarse_target_cells=900,
                      rho_levels=levels, **KW)
    assert levels.refined.any() and not levels.refined.all()
    assert p.corridor is not None
    assert levels.refined[p.corridor].all()
    assert levels.refined[p.cells[:, 0] // k, p.cells[:, 1] // k].all()
    # poison every unrefined cell's rho: a search that read one would price it there, and
    # the same search (the coarse level is the same, so the corridor is) would move
    cells_refined = np.kron(levels.refined, np.ones((k, k), dtype=bool))[:t.shape[0],
                                                                          :t.shape[1]]
    two.rho[~cells_refined] = 1e6
    again = search_levels(passable, two.rho, 30.0, s, g, min_cells=0,
                          coarse_target_cells=900, rho_levels=levels, **KW)
    assert np.array_equal(again.cells, p.cells) and again.path_cost == p.path_cost
    ref = search_levels(passable, one.rho, 30.0, s, g, min_cells=0, coarse_target_cells=900,
                        **KW)
    assert p.path_cost == pytest.approx(ref.path_cost, rel=0.03)


def test_a_block_with_no_passable_lattice_cell_takes_its_exact_mean(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """k = 3 < SAMPLE_STEP: some blocks hold no lattice cell at all; they are refined at
    once and their coarse value is coarsen's mean over their passable cells."""
    _, one, two = fields(monkeypatch)
    passable = ~one.high_risk
    levels = CorridorRho(two, passable, 3)
    _, crho = coarsen(passable, one.rho, 3)
    lone = levels.refined
    assert lone.any() and not lone.all()
    np.testing.assert_allclose(levels.coarse[lone], crho[lone], rtol=1e-6, atol=1e-12)


def _plan_levelled(monkeypatch: pytest.MonkeyPatch, run_cli, out: Path,  # type: ignore[no-untyped-def]
                   *, blocks: bool) -> dict:
    import json

    from stealthplan import pipeline
    from stealthplan.search import levels as levels_mod

    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "LEVELS_MIN_CELLS", 0)
    monkeypatch.setattr(levels_mod, "COARSE_TARGET_CELLS", 2500)
    if not blocks:
        monkeypatch.setattr(pipeline, "_rho_blocks", lambda terrain: False)
    code, _, err = run_cli("plan", DEMO, "--out", out, "-q")
    assert code == 0, err
    report: dict = json.loads((out / "report.json").read_text())
    return report


def test_a_plan_searched_coarse_to_fine_reads_rho_in_two_levels(
        monkeypatch: pytest.MonkeyPatch, run_cli, tmp_path: Path) -> None:
    """The demo planned as a long-range grid would be (thresholds lowered): with rho in two
    levels it plans, in three search levels, a route as good as the one-pass field's."""
    from stealthplan import pipeline

    made: list[object] = []
    real = pipeline.prepare

    def spy(*a, **k):  # type: ignore[no-untyped-def]
        w = real(*a, **k)
        made.append(w.risk.rho_levels)
        return w

    monkeypatch.setattr(pipeline, "prepare", spy)
    two = _plan_levelled(monkeypatch, run_cli, tmp_path / "two", blocks=True)
    levels = made[-1]
    assert isinstance(levels, CorridorRho)
    assert levels.refined.any() and not levels.refined.all()
    one = _plan_levelled(monkeypatch, run_cli, tmp_path / "one", blocks=False)
    assert made[-1] is None
    assert len(two["search"]["levels"]) == 3 == len(one["search"]["levels"])
    for key in ("length_m", "exposure"):
        a, b = two["trajectory"][key], one["trajectory"][key]
        assert a == pytest.approx(b, rel=0.05, abs=1e-6), key
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    assert loader.load(str(tmp_path / "two" / "mission.waypoints")) > 2


def test_a_pop_up_added_to_a_two_level_field_sums_full_resolution_fields(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The re-plan's extend_risk_field refines the two-level field everywhere first: the
    result is the one-pass field's with the pop-up, bit for bit."""
    from dataclasses import replace

    from stealthplan.reach import extend_risk_field

    _, one, two = fields(monkeypatch)
    two = replace(two, rho_levels=CorridorRho(two, ~two.high_risk, 9))
    popup = (Radar(x_m=5000.0, y_m=4000.0, range_m=700.0, height_agl_m=10.0, name="p"),)
    a = extend_risk_field(one, popup)
    b = extend_risk_field(two, popup)
    assert np.array_equal(a.rho, b.rho) and np.array_equal(a.high_risk, b.high_risk)
    assert b.rho_levels is None


def test_points_outside_the_refined_blocks_refine_their_neighbourhood(
        monkeypatch: pytest.MonkeyPatch) -> None:
    t, one, two = fields(monkeypatch)
    k = 10
    levels = CorridorRho(two, ~one.high_risk, k)
    inside = np.argwhere(levels.refined)
    fresh = np.argwhere(~levels.refined)
    bi, bj = (int(v) for v in fresh[len(fresh) // 2])
    x, y = t.cell_centre(bi * k + 2, bj * k + 3)
    n = levels.refine_along(t, np.array([[float(x), float(y)]]))
    m = cr.REFINE_MARGIN_BLOCKS
    want = np.zeros_like(levels.refined)
    want[max(0, bi - m):bi + m + 1, max(0, bj - m):bj + m + 1] = True
    assert levels.refined[want].all() and n > 0
    assert levels.refine_along(t, np.array([[float(x), float(y)]])) == 0
    assert len(inside) + n == int(levels.refined.sum())
    got = two.rho[want.repeat(k, 0).repeat(k, 1)[:t.shape[0], :t.shape[1]]]
    exact = one.rho[want.repeat(k, 0).repeat(k, 1)[:t.shape[0], :t.shape[1]]]
    assert np.array_equal(got, exact)


def test_a_curve_that_leaves_the_refined_blocks_is_faired_again_on_them(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The demo's world as a long-range grid, its rho refined only on the blocks of the
    grid path's cells (no corridor, no margin): the faired curve leaves them, they are
    refined around it, the trajectory is faired again, and the result is the one-pass
    field's curve."""
    from dataclasses import replace

    from stealthplan import pipeline
    from stealthplan.scenario import load_scenario

    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    monkeypatch.setattr(cr, "REFINE_MARGIN_BLOCKS", 1)
    world = pipeline.prepare(load_scenario(DEMO))  # below LEVELS_MIN_CELLS: one pass
    assert world.risk.rho_levels is None
    path = pipeline.run_search(world)
    ref, _, _ = pipeline.trajectory_stage(world, path)
    k = 4
    risk = replace(world.risk, rho=np.zeros_like(world.risk.rho))
    levels = CorridorRho(risk, world.passable, k)
    on_path = np.zeros_like(levels.refined)
    on_path[path.cells[:, 0] // k, path.cells[:, 1] // k] = True
    levels.refine(on_path)
    before = levels.refined.copy()
    two = replace(world, risk=replace(risk, rho_levels=levels))
    fairings: list[object] = []
    real = pipeline.trajectory_outcome

    def counted(*a, **kw):  # type: ignore[no-untyped-def]
        out = real(*a, **kw)
        fairings.append(out.trajectory)
        return out

    monkeypatch.setattr(pipeline, "trajectory_outcome", counted)
    traj, _, _ = pipeline.trajectory_stage(two, path)
    assert len(fairings) == 2  # the first curve left the path's blocks
    assert levels.refined.sum() > before.sum()
    pts = traj.sample(world.terrain.cell_size_m)
    r, c = world.terrain.cell_of(pts[:, 0], pts[:, 1])
    assert levels.refined[r // k, c // k].all()
    assert traj.length_m == pytest.approx(ref.length_m, rel=1e-9)


@pytest.mark.parametrize("per_cell_alt", [False, True])
def test_tiles_run_as_pieces_refine_bit_for_bit_what_the_client_refines(
        monkeypatch: pytest.MonkeyPatch, per_cell_alt: bool) -> None:
    """The cluster's path (one TilePiece per tile, each filled by fill_tile from a grid the
    runner loads by key) through the local runner: the same cells, bit for bit, as refining
    in the client. Small tiles, so a corridor spans many and a tile holds a partial block
    at the grid's edge."""
    from stealthplan import distributed
    from stealthplan.uncertainty.draws import GridContext
    from stealthplan.uncertainty.stage import load_grid

    monkeypatch.setattr(cr, "TILE_BLOCKS", 3)
    t, one, direct = fields(monkeypatch, per_cell_alt=per_cell_alt)
    _, _, tiled = fields(monkeypatch, per_cell_alt=per_cell_alt)
    key = "test-tiles-grid"
    distributed.clear_cache()
    distributed.prime(load_grid, key, GridContext(terrain=t, altitude_m=one.altitude_m))
    passable = ~one.high_risk
    k = 7
    a = CorridorRho(direct, passable, k)
    b = CorridorRho(tiled, passable, k, runner=distributed.LocalRunner(), grid_key=key)
    rng = np.random.default_rng(3)
    band = rng.random(a.refined.shape) < 0.15
    band[-1, -1] = True  # the corner block, partial both ways (330 x 290 cells, blocks of 7)
    assert a.refine(band) == b.refine(band) > 0
    assert np.array_equal(a.refined, b.refined)
    assert direct.rho.tobytes() == tiled.rho.tobytes()
    assert sum(b.tile_workers.values()) > 1 and set(b.tile_workers) == {"local"}
    assert not a.tile_workers  # refined in the client, no pieces
    b.detach()
    b.refine_all()
    assert np.array_equal(tiled.rho, one.rho)  # detached: in the client, the same values
    distributed.clear_cache()


def test_a_tile_on_a_different_grid_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    from stealthplan.uncertainty.draws import GridContext

    t, one, two = fields(monkeypatch)
    levels = CorridorRho(two, ~one.high_risk, 7)
    piece = levels.tile_pieces(np.array([[0, 0]], dtype=np.int64))[0]
    small = synthetic_terrain("hills", seed=1, size=(40, 40), cell_size_m=30.0,
                              frame=LocalFrame.centred(36.5, -84.4))
    with pytest.raises(ValueError, match="corridor tile ran on a"):
        cr.fill_tile(GridContext(terrain=small, altitude_m=np.zeros((40, 40))), piece)
