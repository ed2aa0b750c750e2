"""Tests of the weighted A* of eq. 10 (search.py) against an independently built graph."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from stealthplan.errors import NoPathError
from stealthplan.search import EDGE_OFFSETS, GridPath, edge_costs, search
from stealthplan.terrain import bilinear

CELL = 10.0
FORWARD = ((0, 1), (1, 0), (1, 1), (1, -1))
SAMPLES = (1.0 / 6.0, 0.5, 5.0 / 6.0)


# ---------------------------------------------------------------------------------------------
# reference graph: built straight from SPEC section 3, sampling rho bilinearly (no closed form)


def reference_edges(
    passable: np.ndarray, rho: np.ndarray, cell: float, lam: float
) -> dict[tuple[int, int], float]:
    """{(flat a, flat b): cost} for both directions of every edge of the search graph."""
    rows, cols = passable.shape
    edges: dict[tuple[int, int], float] = {}
    ii, jj = np.nonzero(passable)
    for dr, dc in FORWARD:
        vi, vj = ii + dr, jj + dc
        inside = (vi >= 0) & (vi < rows) & (vj >= 0) & (vj < cols)
        a_i, a_j, b_i, b_j = ii[inside], jj[inside], vi[inside], vj[inside]
        ok = passable[b_i, b_j]
        if dr and dc:  # the two cells a diagonal passes between
            ok &= passable[a_i, b_j] & passable[b_i, a_j]
        a_i, a_j, b_i, b_j = a_i[ok], a_j[ok], b_i[ok], b_j[ok]
        length = cell * math.hypot(dr, dc)
        mean = sum(bilinear(rho, a_i + t * dr, a_j + t * dc) for t in SAMPLES) / 3.0
        cost = length * (1.0 + lam * mean)
        fa, fb = a_i * cols + a_j, b_i * cols + b_j
        for x, y, c in zip(fa.tolist(), fb.tolist(), cost.tolist(), strict=True):
            edges[(x, y)] = c
            edges[(y, x)] = c
    return edges


def reference_distance(
    passable: np.ndarray, rho: np.ndarray, cell: float, lam: float, start: tuple[int, int]
) -> np.ndarray:
    """Dijkstra distances (rows, cols) from start on the reference graph (scipy csgraph)."""
    rows, cols = passable.shape
    edges = reference_edges(passable, rho, cell, lam)
    n = rows * cols
    if edges:
        src, dst = np.array(list(edges)).T
        mat = sp.csr_array((np.array(list(edges.values())), (src, dst)), shape=(n, n))
    else:
        mat = sp.csr_array((n, n))
    dist = dijkstra(mat, directed=True, indices=start[0] * cols + start[1])
    return np.asarray(dist).reshape(rows, cols)


def assert_valid_path(
    path: GridPath, passable: np.ndarray, rho: np.ndarray, lam: float,
    start: tuple[int, int], goal: tuple[int, int],
) -> None:
    """Consecutive cells 8-adjacent, all passable, no corner cut, cost = sum of edge costs."""
    cells = path.cells
    rows, cols = passable.shape
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert passable[cells[:, 0], cells[:, 1]].all()
    steps = np.diff(cells, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all() if len(steps) else True
    for (r, c), (dr, dc) in zip(cells[:-1], steps, strict=True):
        if dr and dc:
            assert passable[r, c + dc] and passable[r + dr, c], "corner cut"
    edges = reference_edges(passable, rho, CELL, lam)
    flat = cells[:, 0] * cols + cells[:, 1]
    total = sum(edges[(int(a), int(b))] for a, b in zip(flat[:-1], flat[1:], strict=True))
    assert path.path_cost == pytest.approx(total, rel=1e-9, abs=1e-12)
    expected_xy = np.stack([(cells[:, 1] + 0.5) * CELL, (rows - cells[:, 0] - 0.5) * CELL], 1)
    np.testing.assert_allclose(path.xy_m, expected_xy)
    seg = np.hypot(*np.diff(expected_xy, axis=0).T).sum() if len(cells) > 1 else 0.0
    assert path.length_m == pytest.approx(seg)


def random_grid(
    seed: int, shape: tuple[int, int] = (50, 50), obstacles: float = 0.25
) -> tuple[np.ndarray, np.ndarray, tuple[int, int], tuple[int, int]]:
    rng = np.random.default_rng(seed)
    passable = rng.random(shape) >= obstacles
    rho = rng.random(shape) * rng.uniform(0.0, 3.0)
    start, goal = (0, 0), (shape[0] - 1, shape[1] - 1)
    passable[:3, :3] = passable[-3:, -3:] = True  # so corners are rarely walled in
    return passable, rho, start, goal


def radar_grid(
    shape: tuple[int, int] = (90, 90), seed: int = 3
) -> tuple[np.ndarray, np.ndarray, tuple[int, int], tuple[int, int]]:
    """A Table-1-like scenario: a few radars (1/R^4 risk), high-risk cores excluded."""
    rng = np.random.default_rng(seed)
    rows, cols = shape
    r, c = np.mgrid[0:rows, 0:cols].astype(np.float64)
    rho = np.zeros(shape)
    for _ in range(4):
        rr, rc = rng.uniform(0.2, 0.8, 2) * (rows, cols)
        dist = np.hypot(r - rr, c - rc) + 1.0
        rho += (rng.uniform(8.0, 14.0) / dist) ** 4
    passable = (rho < 1.0) & (rng.random(shape) >= 0.05)  # high risk and scattered peaks
    start, goal = (2, 2), (rows - 3, cols - 3)
    passable[start] = passable[goal] = True
    return passable, rho, start, goal


def run(passable: np.ndarray, rho: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
        w: float, *, lam: float = 1.0, beta: float = 0.0, plain: bool = False) -> GridPath:
    return search(passable, rho, CELL, start, goal, w=w, risk_weight=lam,
                  node_risk_weight=beta, plain_astar=plain)


# ---------------------------------------------------------------------------------------------
# the edge rule


def test_edge_costs_closed_form_equals_direct_bilinear_sampling() -> None:
    rng = np.random.default_rng(11)
    shape = (9, 13)
    rho = rng.random(shape) * 4.0
    passable = rng.random(shape) > 0.2
    lam = 2.5
    costs = edge_costs(rho, passable, CELL, risk_weight=lam)
    assert costs.shape == (4, *shape)
    ref = reference_edges(passable, rho, CELL, lam)
    cols = shape[1]
    n_edges = 0
    for k, (dr, dc) in enumerate(EDGE_OFFSETS):
        for i in range(shape[0]):
            for j in range(shape[1]):
                key = (i * cols + j, (i + dr) * cols + (j + dc))
                inside = 0 <= i + dr < shape[0] and 0 <= j + dc < shape[1]
                if inside and key in ref:
                    assert costs[k, i, j] == pytest.approx(ref[key], rel=1e-12)
                    n_edges += 1
                else:
                    assert costs[k, i, j] == np.inf
    assert 2 * n_edges == len(ref)


def test_diagonal_weights_35_19_over_108() -> None:
    # One 2x2 block, one rho cell at a time: the diagonal mean picks out its weight.
    passable = np.ones((2, 2), dtype=bool)
    for cell, weight in (((0, 0), 35), ((1, 1), 35), ((0, 1), 19), ((1, 0), 19)):
        rho = np.zeros((2, 2))
        rho[cell] = 1.0
        direct = sum(bilinear(rho, np.array([t]), np.array([t]))[0] for t in SAMPLES) / 3.0
        assert direct == pytest.approx(weight / 108.0, rel=1e-12)
        se = edge_costs(rho, passable, 1.0, risk_weight=1.0)[2, 0, 0]
        assert se == pytest.approx(math.sqrt(2.0) * (1.0 + weight / 108.0), rel=1e-12)


# ---------------------------------------------------------------------------------------------
# optimality and the w = 0.5 / A* identity


@pytest.mark.parametrize("seed", range(6))
def test_w1_matches_scipy_dijkstra_and_path_is_valid(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    shape = (int(rng.integers(30, 61)), int(rng.integers(30, 61)))
    passable, rho, start, goal = random_grid(seed, shape)
    lam = float(rng.uniform(0.0, 5.0))
    dist = reference_distance(passable, rho, CELL, lam, start)
    if not np.isfinite(dist[goal]):
        with pytest.raises(NoPathError):
            run(passable, rho, start, goal, 1.0, lam=lam)
        return
    path = run(passable, rho, start, goal, 1.0, lam=lam)
    assert path.path_cost == pytest.approx(dist[goal], rel=1e-9)
    assert_valid_path(path, passable, rho, lam, start, goal)
    # Dijkstra closes every node strictly cheaper than the goal before the goal.
    assert path.explored_nodes >= int((dist < dist[goal]).sum()) + 1
    assert path.explored_nodes <= int(np.isfinite(dist).sum())


@pytest.mark.parametrize("seed", range(6))
def test_w_half_explores_exactly_what_astar_explores(seed: int) -> None:
    passable, rho, start, goal = random_grid(seed, (45, 55), obstacles=0.2)
    dist = reference_distance(passable, rho, CELL, 1.0, start)
    if not np.isfinite(dist[goal]):
        pytest.fail("seeded grid unexpectedly disconnected; pick another seed")
    astar = run(passable, rho, start, goal, 0.0, plain=True)
    half = run(passable, rho, start, goal, 0.5)
    assert half.explored_nodes == astar.explored_nodes
    np.testing.assert_array_equal(half.cells, astar.cells)
    assert half.path_cost == astar.path_cost
    # h is admissible and consistent (every edge costs >= its length): A* is optimal.
    assert astar.path_cost == pytest.approx(dist[goal], rel=1e-9)
    # ... and explores no more than Dijkstra does.
    assert astar.explored_nodes <= run(passable, rho, start, goal, 1.0).explored_nodes


def test_w_half_equals_astar_with_ties_on_a_uniform_grid() -> None:
    # rho = 0 and no obstacles: f values tie massively, the tie-break must match too.
    passable = np.ones((40, 40), dtype=bool)
    passable[10:30, 20] = False
    rho = np.zeros((40, 40))
    astar = run(passable, rho, (0, 0), (39, 39), 0.0, plain=True)
    half = run(passable, rho, (0, 0), (39, 39), 0.5)
    assert half.explored_nodes == astar.explored_nodes
    np.testing.assert_array_equal(half.cells, astar.cells)


OPEN_SEEDS = range(8)


def test_w_below_half_explores_fewer_nodes_than_astar() -> None:
    ratios = []
    for seed in OPEN_SEEDS:
        passable, rho, start, goal = random_grid(seed, (60, 60), obstacles=0.1)
        astar = run(passable, rho, start, goal, 0.0, plain=True).explored_nodes
        for w in (0.2, 0.3):
            greedy = run(passable, rho, start, goal, w)
            assert greedy.explored_nodes < astar, (seed, w)
            assert_valid_path(greedy, passable, rho, 1.0, start, goal)
            ratios.append(greedy.explored_nodes / astar)
    assert float(np.mean(ratios)) < 0.5


def test_w0_greedy_on_open_grid_walks_the_diagonal() -> None:
    # f = h: each step takes the neighbour nearest the goal, nothing else is closed.
    n = 25
    passable = np.ones((n, n), dtype=bool)
    path = run(passable, np.zeros((n, n)), (0, 0), (n - 1, n - 1), 0.0)
    assert path.explored_nodes == n
    np.testing.assert_array_equal(path.cells, np.stack([np.arange(n)] * 2, axis=1))
    assert path.path_cost == pytest.approx((n - 1) * CELL * math.sqrt(2.0))


def test_table1_trend_explored_nodes_grow_with_w() -> None:
    passable, rho, start, goal = radar_grid()
    lam = 20.0
    results = {w: run(passable, rho, start, goal, w, lam=lam) for w in (0.5, 0.7, 0.9, 1.0)}
    explored = [results[w].explored_nodes for w in sorted(results)]
    assert explored == sorted(explored), explored
    assert explored[-1] > explored[0]
    optimum = reference_distance(passable, rho, CELL, lam, start)[goal]
    assert results[1.0].path_cost == pytest.approx(optimum, rel=1e-9)
    for path in results.values():
        assert path.path_cost >= optimum * (1 - 1e-12)
        assert_valid_path(path, passable, rho, lam, start, goal)


def test_node_risk_term_steers_but_keeps_a_valid_path() -> None:
    passable, rho, start, goal = radar_grid()
    plain = run(passable, rho, start, goal, 0.2, lam=20.0, beta=0.0)
    steered = run(passable, rho, start, goal, 0.2, lam=20.0, beta=50.0)
    assert_valid_path(steered, passable, rho, 20.0, start, goal)
    # beta only changes the expansion order, not the edge costs.
    assert not np.array_equal(plain.cells, steered.cells) or (
        plain.explored_nodes != steered.explored_nodes
    )
    # plain A* ignores beta
    a = run(passable, rho, start, goal, 0.2, lam=20.0, beta=50.0, plain=True)
    b = run(passable, rho, start, goal, 0.9, lam=20.0, beta=0.0, plain=True)
    assert a.explored_nodes == b.explored_nodes and a.path_cost == b.path_cost


def test_heap_growth_gives_the_same_search(monkeypatch: pytest.MonkeyPatch) -> None:
    # Start the open queue tiny so the kernel's grow-and-resume path runs many times.
    import stealthplan.search.astar as search_astar

    passable, rho, start, goal = random_grid(2, (60, 60), obstacles=0.1)
    for w, beta in ((1.0, 0.0), (0.3, 1.0)):
        ref = run(passable, rho, start, goal, w, beta=beta)
        monkeypatch.setattr(search_astar, "_HEAP_CAPACITY", 9)
        small = run(passable, rho, start, goal, w, beta=beta)
        monkeypatch.undo()
        assert small.explored_nodes == ref.explored_nodes and small.path_cost == ref.path_cost
        np.testing.assert_array_equal(small.cells, ref.cells)


def test_float32_rho_gives_the_float64_result() -> None:
    passable, rho, start, goal = random_grid(4, (40, 40), obstacles=0.15)
    rho32 = rho.astype(np.float32)
    a = run(passable, rho32, start, goal, 0.3, beta=1.0)
    b = run(passable, rho32.astype(np.float64), start, goal, 0.3, beta=1.0)
    assert a.explored_nodes == b.explored_nodes and a.path_cost == b.path_cost
    np.testing.assert_array_equal(a.cells, b.cells)


# ---------------------------------------------------------------------------------------------
# edge cases and errors


def test_unreachable_goal_raises_no_path_with_region_size() -> None:
    passable = np.ones((20, 20), dtype=bool)
    passable[:, 12] = False  # a wall splits the grid into 20x12 and 20x7 parts
    with pytest.raises(NoPathError, match=r"region of 240 passable cells.*goal's region has 140"):
        run(passable, np.zeros((20, 20)), (5, 2), (5, 15), 1.0)


def test_the_corridor_search_fails_without_labelling_the_grid(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """goal_region=False (the corridor search, which only widens its corridor on failure):
    the same failure, its start region counted, and no label of the grid (0.5 GB on the
    3 x 3 mosaic)."""
    from stealthplan.search import astar

    passable = np.ones((20, 20), dtype=bool)
    passable[:, 12] = False
    labelled: list[int] = []
    real = astar.ndimage.label

    def counting(*a: object, **k: object) -> object:
        labelled.append(1)
        return real(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(astar.ndimage, "label", counting)
    with pytest.raises(NoPathError, match=r"region of 240 passable cells does not contain it$"):
        astar.search(passable, np.zeros((20, 20)), 30.0, (5, 2), (5, 15), w=1.0,
                     risk_weight=50.0, node_risk_weight=0.0, goal_region=False)
    assert labelled == []
    with pytest.raises(NoPathError, match=r"goal's region has 140"):
        astar.search(passable, np.zeros((20, 20)), 30.0, (5, 2), (5, 15), w=1.0,
                     risk_weight=50.0, node_risk_weight=0.0)
    assert labelled == [1]


def test_diagonal_gap_is_no_passage() -> None:
    # Two cells touching only at a corner: 8-connected, yet no edge (no corner cutting).
    passable = np.array([[True, False], [False, True]])
    with pytest.raises(NoPathError, match=r"region of 1 passable cells.*goal's region has 1\)"):
        run(passable, np.zeros((2, 2)), (0, 0), (1, 1), 1.0)


@pytest.mark.parametrize("which", ["start", "goal"])
def test_impassable_endpoint_raises_naming_it(which: str) -> None:
    passable = np.ones((5, 5), dtype=bool)
    blocked = (0, 0) if which == "start" else (4, 4)
    passable[blocked] = False
    with pytest.raises(NoPathError, match=which):
        run(passable, np.zeros((5, 5)), (0, 0), (4, 4), 0.5)


@pytest.mark.parametrize("cell", [(-1, 0), (0, 5), (5, 0)])
def test_endpoint_outside_grid_raises_no_path(cell: tuple[int, int]) -> None:
    with pytest.raises(NoPathError, match="outside"):
        run(np.ones((5, 5), dtype=bool), np.zeros((5, 5)), cell, (2, 2), 0.5)


def test_start_equals_goal_is_a_one_cell_path() -> None:
    passable = np.ones((3, 3), dtype=bool)
    path = run(passable, np.ones((3, 3)), (1, 1), (1, 1), 0.2)
    assert path.cells.tolist() == [[1, 1]]
    assert path.path_cost == 0.0 and path.length_m == 0.0 and path.explored_nodes == 1
    np.testing.assert_allclose(path.xy_m, [[15.0, 15.0]])


def test_two_cell_path() -> None:
    passable = np.ones((3, 3), dtype=bool)
    rho = np.arange(9.0).reshape(3, 3)
    path = run(passable, rho, (0, 0), (1, 1), 1.0, lam=2.0)
    assert path.cells.tolist() == [[0, 0], [1, 1]]
    expected = CELL * math.sqrt(2.0) * (1.0 + 2.0 * (35.0 * (0 + 4) + 19.0 * (1 + 3)) / 108.0)
    assert path.path_cost == pytest.approx(expected, rel=1e-12)
    assert path.length_m == pytest.approx(CELL * math.sqrt(2.0))


@pytest.mark.parametrize("shape", [(1, 12), (12, 1)])
def test_single_row_or_column_grid(shape: tuple[int, int]) -> None:
    passable = np.ones(shape, dtype=bool)
    rho = np.linspace(0.0, 1.0, 12).reshape(shape)
    end = (shape[0] - 1, shape[1] - 1)
    path = run(passable, rho, (0, 0), end, 0.7, lam=3.0)
    assert len(path.cells) == 12
    assert path.path_cost == pytest.approx(CELL * 11 * (1.0 + 3.0 * 0.5))
    passable.reshape(-1)[6] = False
    with pytest.raises(NoPathError):
        run(passable, rho, (0, 0), end, 0.7)


def test_bad_arguments_are_value_errors() -> None:
    p = np.ones((4, 4), dtype=bool)
    z = np.zeros((4, 4))
    with pytest.raises(ValueError, match="'w'"):
        search(p, z, 1.0, (0, 0), (3, 3), w=1.5, risk_weight=1.0, node_risk_weight=0.0)
    with pytest.raises(ValueError, match="shape"):
        search(p, np.zeros((4, 5)), 1.0, (0, 0), (3, 3), w=1, risk_weight=1.0,
               node_risk_weight=0.0)
    bad = z.copy()
    bad[2, 2] = -1.0
    with pytest.raises(ValueError, match="rho"):
        search(p, bad, 1.0, (0, 0), (3, 3), w=1, risk_weight=1.0, node_risk_weight=0.0)
    bad[2, 2] = np.nan
    p2 = p.copy()
    p2[2, 2] = False  # NaN risk on an excluded cell is fine
    search(p2, bad, 1.0, (0, 0), (3, 3), w=1, risk_weight=1.0, node_risk_weight=0.0)


# ---------------------------------------------------------------------------------------------
# property: paths never cut corners nor touch impassable cells


def property_case(rows: int, cols: int, seed: int, obstacles: float, w: float, beta: float,
                  plain: bool) -> str:
    """One random grid: a found path is valid and never cheaper than Dijkstra's; a failure
    is real (Dijkstra finds none either). Returns "path" or "no_path"."""
    rng = np.random.default_rng(seed)
    passable = rng.random((rows, cols)) >= obstacles
    rho = rng.random((rows, cols)) * 2.0
    start = (int(rng.integers(rows)), int(rng.integers(cols)))
    goal = (int(rng.integers(rows)), int(rng.integers(cols)))
    passable[start] = passable[goal] = True
    dist = reference_distance(passable, rho, CELL, 1.5, start)
    if not np.isfinite(dist[goal]):
        with pytest.raises(NoPathError):
            run(passable, rho, start, goal, w, lam=1.5, beta=beta, plain=plain)
        return "no_path"
    path = run(passable, rho, start, goal, w, lam=1.5, beta=beta, plain=plain)
    assert_valid_path(path, passable, rho, 1.5, start, goal)
    assert path.path_cost >= dist[goal] * (1 - 1e-12)
    if plain or (w == 1.0 and beta == 0.0):
        assert path.path_cost == pytest.approx(dist[goal], rel=1e-9)
    return "path"


def test_property_paths_are_valid_and_failures_are_real() -> None:
    """Most cases find a path, so the path checks have work to do: of 3000 cases drawn from
    these strategies 87 % did (the rest check the NoPathError branch), so a floor of 60 % of
    the 60 cases fails by chance with probability < 1e-8."""
    outcomes: Counter[str] = Counter()

    @settings(max_examples=60, deadline=None, database=None)
    @given(
        rows=st.integers(1, 12), cols=st.integers(1, 12), seed=st.integers(0, 2**32 - 1),
        obstacles=st.floats(0.0, 0.5), w=st.sampled_from([0.0, 0.3, 0.5, 0.8, 1.0]),
        beta=st.sampled_from([0.0, 2.0]), plain=st.booleans(),
    )
    def case(rows: int, cols: int, seed: int, obstacles: float, w: float, beta: float,
             plain: bool) -> None:
        outcomes[property_case(rows, cols, seed, obstacles, w, beta, plain)] += 1

    case()
    assert outcomes["path"] >= 0.6 * sum(outcomes.values()), outcomes


# ---------------------------------------------------------------------------------------------
# aspect-aware edge costs (an RCS table): against an independent directed graph, and the
# route they give against the uniform-sigma route


def _aspect_world(seed: int, n: int, table_text: str, tmp_path):  # type: ignore[no-untyped-def]
    from stealthplan.geodesy import LocalFrame
    from stealthplan.radar import Radar, risk_field
    from stealthplan.rcs import read_rcs_csv
    from stealthplan.terrain import Terrain

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    z = 100.0 + 250.0 * np.exp(-((yy - rng.uniform(0, n)) ** 2 + (xx - rng.uniform(0, n)) ** 2)
                               / (2 * (0.15 * n) ** 2))
    cell = 30.0
    t = Terrain(elevation_m=z, cell_size_m=cell, frame=LocalFrame.centred(36.5, -84.4))
    radars = [Radar(x_m=float(rng.uniform(0.2, 0.8) * n * cell),
                    y_m=float(rng.uniform(0.2, 0.8) * n * cell), range_m=200.0,
                    height_agl_m=float(rng.uniform(5, 400)), masking=bool(k % 2 == 0))
              for k in range(2)]
    risk = risk_field(t, radars, np.full(t.shape, 300.0))
    p = tmp_path / "rcs.csv"
    p.write_text(table_text)
    return t, risk, read_rcs_csv(p, nominal_m2=0.7)


ASPECT_ELEV = "aspect_deg,elevation_deg,rcs_m2\n" + "".join(
    f"{a},{e},{v}\n" for a, e, v in [
        (-180, -10, 0.2), (-180, 20, 0.5), (-90, -10, 2.0), (-90, 20, 1.0), (0, -10, 0.05),
        (0, 20, 0.3), (90, -10, 1.5), (90, 20, 3.0)])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_aspect_costs_match_an_independent_directed_graph(seed: int, tmp_path_factory) -> None:
    from stealthplan.rcs import aspect_deg, elevation_deg
    from stealthplan.search import aspect_field

    n = 24
    t, risk, table = _aspect_world(seed, n, ASPECT_ELEV, tmp_path_factory.mktemp("a"))
    passable = ~risk.high_risk & (t.elevation_m < 280.0)
    cells = np.argwhere(passable)
    assume(len(cells) >= 2)
    start, goal = tuple(cells[0]), tuple(cells[-1])
    # rho at heading h at every cell centre, straight from eqs. 2-4 and radar.py's rho_i
    r_idx, c_idx = np.mgrid[0:n, 0:n]
    x, y = (c_idx + 0.5).ravel() * 30.0, (n - r_idx - 0.5).ravel() * 30.0
    per = risk.per_radar_at(x, y)
    z = risk.altitude_at(x, y)

    def rho_dir(h: float) -> np.ndarray:
        acc = np.zeros(x.size)
        for i, r in enumerate(risk.radars):
            lam = aspect_deg(np.arctan2(y - r.y_m, x - r.x_m), h)
            phi = elevation_deg(np.hypot(x - r.x_m, y - r.y_m), z - risk.antenna_alt_m[i])
            acc += per[i] * table.ratio(lam, 0.0, elevation_deg=phi)
        return acc.reshape(n, n)

    lam_w = 40.0
    src, dst, cost = [], [], []
    for dr, dc in [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)]:
        rd = rho_dir(math.atan2(-dr, dc))
        for i, j in cells:
            k, m = i + dr, j + dc
            if not (0 <= k < n and 0 <= m < n and passable[k, m]):
                continue
            if dr and dc:
                if not (passable[i, m] and passable[k, j]):
                    continue
                mean = (35 * (rd[i, j] + rd[k, m]) + 19 * (rd[i, m] + rd[k, j])) / 108
                length = 30.0 * math.sqrt(2.0)
            else:
                mean, length = 0.5 * (rd[i, j] + rd[k, m]), 30.0
            src.append(i * n + j)
            dst.append(k * n + m)
            cost.append(length * (1 + lam_w * mean))
    g = sp.coo_matrix((cost, (src, dst)), shape=(n * n, n * n)).tocsr()
    want = dijkstra(g, directed=True, indices=start[0] * n + start[1])[goal[0] * n + goal[1]]
    af = aspect_field(risk, table)
    if not np.isfinite(want):  # no path by the independent graph: none by the search either
        with pytest.raises(NoPathError):
            search(passable, risk.rho, 30.0, start, goal, w=1.0, risk_weight=lam_w,
                   node_risk_weight=0.0, aspect=af)
    else:
        got = search(passable, risk.rho, 30.0, start, goal, w=1.0, risk_weight=lam_w,
                     node_risk_weight=0.0, aspect=af)
        # the node values are float32 (as the plain search's rho): relative 1e-6
        assert got.path_cost == pytest.approx(want, rel=2e-6)
        cells = got.cells
        assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
        assert passable[cells[:, 0], cells[:, 1]].all()
        assert np.abs(np.diff(cells, axis=0)).max() == 1
        # the cost of the path found, by the independent graph, is what it reports
        flat = cells[:, 0] * n + cells[:, 1]
        assert sum(g[a, b] for a, b in zip(flat[:-1], flat[1:], strict=True)) == pytest.approx(
            got.path_cost, rel=2e-6)


NOSE_SMALL = ("aspect_deg,rcs_m2\n0,0.01\n30,0.05\n60,0.6\n90,1.0\n120,0.6\n150,0.05\n"
              "180,0.01\n")


def test_a_nose_on_small_table_turns_the_route_to_the_radar(tmp_path) -> None:
    """With sigma small nose- and tail-on and large abeam, the aspect-aware route flies
    towards and away from the radar where the uniform-sigma route flies round it."""
    from stealthplan.geodesy import LocalFrame
    from stealthplan.radar import Radar, risk_field
    from stealthplan.rcs import aspect_deg, read_rcs_csv
    from stealthplan.search import aspect_field
    from stealthplan.terrain import Terrain

    t = Terrain(elevation_m=np.full((120, 120), 100.0), cell_size_m=30.0,
                frame=LocalFrame.centred(36.5, -84.4))
    radar = Radar(x_m=1800.0, y_m=1800.0, range_m=600.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 400.0))
    passable = ~risk.high_risk
    p = tmp_path / "nose.csv"
    p.write_text(NOSE_SMALL)
    table = read_rcs_csv(p, nominal_m2=1.0)

    def figures(path: GridPath) -> tuple[float, float, float]:
        xy = path.xy_m
        d = np.diff(xy, axis=0)
        mid = 0.5 * (xy[1:] + xy[:-1])
        seg = np.hypot(d[:, 0], d[:, 1]) * risk.rho_at(mid[:, 0], mid[:, 1])
        lam = aspect_deg(np.arctan2(mid[:, 1] - 1800.0, mid[:, 0] - 1800.0),
                         np.arctan2(d[:, 1], d[:, 0]))
        # exposure-weighted |cos(aspect)|: 1 all nose- or tail-on, 0 all abeam
        radial = float(np.sum(seg * np.abs(np.cos(np.radians(lam)))) / np.sum(seg))
        return radial, float(np.sum(seg)), float(np.sum(seg * table.ratio(lam)))

    kw = dict(w=1.0, risk_weight=500.0, node_risk_weight=0.0)
    uniform = search(passable, risk.rho, 30.0, (60, 10), (60, 110), **kw)  # type: ignore[arg-type]
    aware = search(passable, risk.rho, 30.0, (60, 10), (60, 110),
                   aspect=aspect_field(risk, table), **kw)  # type: ignore[arg-type]
    r_u, exp_u, rcs_u = figures(uniform)
    r_a, exp_a, rcs_a = figures(aware)
    assert r_a > r_u + 0.3  # measured: 0.85 vs 0.39
    assert rcs_a < 0.5 * rcs_u  # the energy the radar gets back (sigma-weighted exposure)
    assert exp_u < exp_a  # ... while under uniform sigma the uniform route is the better one


def test_a_constant_table_is_the_uniform_search(tmp_path) -> None:
    from stealthplan.search import aspect_field

    t, risk, table = _aspect_world(5, 40, "aspect_deg,rcs_m2\n0,0.7\n180,0.7\n", tmp_path)
    passable = ~risk.high_risk & (t.elevation_m < 280.0)
    cells = np.argwhere(passable)
    start, goal = tuple(cells[0]), tuple(cells[-1])
    kw = dict(w=0.3, risk_weight=40.0, node_risk_weight=1.0)
    a = search(passable, risk.rho, 30.0, start, goal, **kw)  # type: ignore[arg-type]
    b = search(passable, risk.rho, 30.0, start, goal, aspect=aspect_field(risk, table),
               **kw)  # type: ignore[arg-type]
    assert b.path_cost == pytest.approx(a.path_cost, rel=1e-6)
    assert abs(b.explored_nodes - a.explored_nodes) <= 0.02 * a.explored_nodes


def test_heap_growth_gives_the_same_aspect_search(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path) -> None:
    # the aspect-aware kernel grows its open queue by the same _grow: tiny, the same search
    import stealthplan.search.astar as search_astar
    from stealthplan.search import aspect_field

    t, risk, table = _aspect_world(3, 40, ASPECT_ELEV, tmp_path)
    passable = ~risk.high_risk & (t.elevation_m < 280.0)
    cells = np.argwhere(passable)
    start, goal = tuple(cells[0]), tuple(cells[-1])
    kw = dict(w=0.3, risk_weight=40.0, node_risk_weight=1.0, aspect=aspect_field(risk, table))
    ref = search(passable, risk.rho, 30.0, start, goal, **kw)  # type: ignore[arg-type]
    monkeypatch.setattr(search_astar, "_HEAP_CAPACITY", 9)
    small = search(passable, risk.rho, 30.0, start, goal, **kw)  # type: ignore[arg-type]
    assert small.explored_nodes == ref.explored_nodes > 9
    assert small.path_cost == ref.path_cost
    np.testing.assert_array_equal(small.cells, ref.cells)
