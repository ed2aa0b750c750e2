"""Coarse to fine (search/levels.py): one level below the size threshold is the plain search;
above it the route is a path of the full-resolution graph, its cost no less than the optimum
and close to it, and a corridor that pinches the way off is widened."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from stealthplan.errors import NoPathError
from stealthplan.geodesy import LocalFrame
from stealthplan.search import EDGE_OFFSETS, edge_costs, search
from stealthplan.search.levels import LevelledPath, coarsen, search_levels
from stealthplan.terrain import synthetic_terrain

KW = dict(w=1.0, risk_weight=50.0, node_risk_weight=0.0)


def world(seed: int, n: int = 240) -> tuple[np.ndarray, np.ndarray]:
    """Passable cells and a masked-looking rho of a seeded synthetic hills grid."""
    t = synthetic_terrain("hills", seed=seed, size=(n, n), cell_size_m=30.0,
                          frame=LocalFrame.centred(36.5, -84.4))
    passable = t.elevation_m <= np.nanpercentile(t.elevation_m, 75)
    rng = np.random.default_rng(seed)
    rho = np.zeros((n, n), dtype=np.float32)
    yy, xx = np.mgrid[0:n, 0:n]
    for _ in range(6):
        r, c, rad = rng.integers(0, n), rng.integers(0, n), rng.integers(n // 10, n // 4)
        d = np.hypot(yy - r, xx - c) / rad
        rho += np.where(d < 1, (1 - d) * 0.8, 0).astype(np.float32)
    return passable, rho


def endpoints(passable: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    ii, jj = np.nonzero(passable)
    a = int(np.argmin(ii + jj))
    b = int(np.argmax(ii + jj))
    return (int(ii[a]), int(jj[a])), (int(ii[b]), int(jj[b]))


def check_path(passable: np.ndarray, rho: np.ndarray, cell: float, p: LevelledPath) -> float:
    """The path is a walk of the full-resolution graph (passable cells, 8-connected steps, no
    corner cutting); returns its eq. 11 cost summed independently from edge_costs."""
    costs = edge_costs(rho, passable, cell, risk_weight=KW["risk_weight"])
    offsets = [tuple(o) for o in EDGE_OFFSETS]
    total = 0.0
    for (r0, c0), (r1, c1) in zip(p.cells[:-1], p.cells[1:], strict=True):
        assert passable[r0, c0] and passable[r1, c1]
        dr, dc = int(r1 - r0), int(c1 - c0)
        assert max(abs(dr), abs(dc)) == 1
        if dr and dc:
            assert passable[r0, c1] and passable[r1, c0]
        if (dr, dc) in offsets:
            total += float(costs[offsets.index((dr, dc)), r0, c0])
        else:
            total += float(costs[offsets.index((-dr, -dc)), r1, c1])
    return total


def test_below_the_threshold_it_is_the_one_level_search() -> None:
    passable, rho = world(1, 120)
    s, g = endpoints(passable)
    a = search(passable, rho, 30.0, s, g, **KW)
    b = search_levels(passable, rho, 30.0, s, g, **KW)
    assert np.array_equal(a.cells, b.cells) and a.path_cost == b.path_cost
    assert a.explored_nodes == b.explored_nodes
    assert len(b.levels) == 1 and b.levels[0].cells == 120 * 120


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_two_levels_give_a_fine_path_near_the_optimum(seed: int) -> None:
    passable, rho = world(seed)
    s, g = endpoints(passable)
    try:
        opt = search(passable, rho, 30.0, s, g, **KW)
    except NoPathError:
        pytest.fail("the seeded scenario must have a path")
    p = search_levels(passable, rho, 30.0, s, g, min_cells=0, coarse_target_cells=900, **KW)
    assert len(p.levels) in (2, 3)  # one or two coarse routes, then the corridor
    assert all(lv.cell_size_m > 30.0 for lv in p.levels[:-1])
    assert p.levels[-1].cell_size_m == 30.0
    assert p.levels[-1].cells < passable.size  # a corridor, not the whole grid
    assert tuple(p.cells[0]) == s and tuple(p.cells[-1]) == g
    cost = check_path(passable, rho, 30.0, p)
    assert cost == pytest.approx(p.path_cost, rel=1e-9)
    assert p.path_cost >= opt.path_cost * (1 - 1e-12)  # a path of the same graph
    assert p.path_cost <= opt.path_cost * 1.05
    assert p.explored_nodes == sum(lv.explored_nodes for lv in p.levels)
    rows = passable.shape[0]
    assert np.allclose(p.xy_m[:, 0], (p.cells[:, 1] + 0.5) * 30.0)
    assert np.allclose(p.xy_m[:, 1], (rows - p.cells[:, 0] - 0.5) * 30.0)


def test_a_pinched_corridor_is_widened() -> None:
    n = 200
    passable = np.ones((n, n), dtype=bool)
    # a wall across the grid; one gap far off the straight line
    passable[100, :] = False
    passable[100, 5] = True
    # the coarse blocks over the wall hold passable cells too (any-passable), so the coarse
    # route goes straight through and the narrow corridor is cut off: it must widen
    rho = np.zeros((n, n), dtype=np.float32)
    s, g = (10, 150), (190, 150)
    opt = search(passable, rho, 30.0, s, g, **KW)
    p = search_levels(passable, rho, 30.0, s, g, min_cells=0, coarse_target_cells=400,
                      corridor_blocks=1, **KW)
    check_path(passable, rho, 30.0, p)
    assert any(tuple(c) == (100, 5) for c in p.cells)
    assert p.path_cost >= opt.path_cost * (1 - 1e-12)
    assert p.path_cost == pytest.approx(opt.path_cost, rel=1e-9)  # the only way through


def test_unreachable_goal_is_no_path_on_levels_too() -> None:
    passable = np.ones((100, 100), dtype=bool)
    passable[50, :] = False
    rho = np.zeros((100, 100), dtype=np.float32)
    with pytest.raises(NoPathError, match="unreachable"):
        search_levels(passable, rho, 30.0, (5, 5), (95, 95), min_cells=0,
                      coarse_target_cells=100, **KW)


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(3, 40), cols=st.integers(3, 40), k=st.integers(2, 7),
       seed=st.integers(0, 10_000), frac=st.sampled_from([0.0, 0.5, 0.9]))
def test_coarsen_is_the_passable_share_and_the_mean_rho(rows: int, cols: int, k: int,
                                                        seed: int, frac: float) -> None:
    rng = np.random.default_rng(seed)
    passable = rng.random((rows, cols)) < 0.6
    assume(passable.any())
    rho = rng.random((rows, cols)).astype(np.float32)
    cp, crho = coarsen(passable, rho, k, min_fraction=frac)
    assert cp.shape == (math.ceil(rows / k), math.ceil(cols / k))
    for i in range(cp.shape[0]):
        for j in range(cp.shape[1]):
            bp = passable[i * k:(i + 1) * k, j * k:(j + 1) * k]
            br = rho[i * k:(i + 1) * k, j * k:(j + 1) * k]
            assert cp[i, j] == (bp.any() and bp.mean() >= frac)
            if bp.any():
                assert crho[i, j] == pytest.approx(float(br[bp].astype(np.float64).mean()),
                                                   rel=1e-6)


def test_risk_within_reach_is_the_whole_grid_field_inside_and_zero_beyond(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from stealthplan import radar as radar_mod
    from stealthplan.radar import Radar, reach_window, risk_field

    t = synthetic_terrain("hills", seed=5, size=(300, 260), cell_size_m=30.0,
                          frame=LocalFrame.centred(36.5, -84.4))
    alt = np.full(t.shape, float(np.nanmax(t.elevation_m)) + 50.0)  # wide views
    radars = (Radar(x_m=2000.0, y_m=3000.0, range_m=300.0, height_agl_m=15.0, name="a"),
              Radar(x_m=6000.0, y_m=6500.0, range_m=250.0, height_agl_m=15.0, name="b",
                    masking=False))
    whole = risk_field(t, radars, alt)
    alone = [risk_field(t, (r,), alt) for r in radars]
    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    seen: list[tuple[int, int]] = []
    part = risk_field(t, radars, alt, on_radar=lambda k, n: seen.append((k, n)))
    assert sorted(seen) == [(1, 2), (2, 2)]
    inside = np.zeros(t.shape, dtype=bool)
    for i, r in enumerate(radars):
        win = reach_window(t, r)
        assert win is not None
        r0, r1, c0, c1 = win
        assert (r1 - r0 + 1) * 30.0 >= 2 * 5 * r.range_m
        box = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        mine = np.zeros(t.shape, dtype=bool)
        mine[box] = True
        inside |= mine
        # each radar's V_i within its reach is the whole grid's (wide views: the window's
        # sub-grid sweep, reach.window_viewshed, sees what the whole one does), nothing beyond
        assert np.array_equal(part.visible(i)[box], whole.visible(i)[box])
        assert not part.visible(i)[~mine].any()
        assert alone[i].rho[~mine].max() > 0  # the whole-grid field does reach beyond
        # the windows do not overlap here: inside each, rho is that radar's whole-grid rho_i
        assert np.array_equal(part.rho[box], alone[i].rho[box])
    assert not part.rho[~inside].any()
    assert np.array_equal(part.high_risk, whole.high_risk)  # rho_i >= 1 lies within R_max
