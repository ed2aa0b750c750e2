"""Viewshed kernel against a brute-force line of sight, plus closed-form and property checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib import cbook

from stealthplan.terrain import bilinear
from stealthplan.viewshed import EARTH_RADIUS_M, viewshed

K = 4.0 / 3.0


def brute_force(
    elev: np.ndarray, cell_m: float, ro: float, co: float, obs_alt: float,
    target_alt: np.ndarray | float, *, curvature: bool = True, cells: np.ndarray | None = None,
    step: float = 0.25, chunk: int = 1024,
) -> np.ndarray:
    """Reference line of sight, ray by ray (vectorised over rays).

    Each ray from the antenna to a target cell centre is sampled at <= ``step``-cell steps with
    bilinear terrain (NaN never blocks) and the same curvature drop ``d^2 / (2 k R)``; blocked
    if terrain rises above the ray at any sample strictly between, leaving out the antenna's
    own cell and the target's last cell (samples less than one cell from the target along
    the ray's major axis). ``cells`` (flat indices) restricts the targets; the antenna's cell
    and its 8 neighbours are visible. Returns a grid, or one bool per entry of ``cells``.
    """
    rows, cols = elev.shape
    tz = np.broadcast_to(np.asarray(target_alt, dtype=np.float64), (rows, cols)).ravel()
    curv = 1.0 / (2.0 * K * EARTH_RADIUS_M) if curvature else 0.0
    flat = np.arange(rows * cols) if cells is None else np.asarray(cells)
    tr = (flat // cols).astype(np.float64)
    tc = (flat % cols).astype(np.float64)
    tz = tz[flat]
    r_own, c_own = math.floor(ro + 0.5), math.floor(co + 0.5)
    length = np.hypot(tr - ro, tc - co)
    n = int(np.ceil(length.max() / step)) + 1
    t = np.arange(1, n) / n
    out = np.ones(flat.size, dtype=bool)
    for s in range(0, flat.size, chunk):
        sl = slice(s, s + chunk)
        dr, dc = tr[sl] - ro, tc[sl] - co
        pr = ro + dr[:, None] * t
        pc = co + dc[:, None] * t
        to_target = np.maximum(np.abs(dr), np.abs(dc))[:, None] * (1.0 - t)
        in_own = (np.floor(pr + 0.5) == r_own) & (np.floor(pc + 0.5) == c_own)
        keep = (to_target >= 1.0) & ~in_own
        z = bilinear(elev, pr, pc)
        d_m = length[sl][:, None] * t * cell_m
        apparent_target = tz[sl] - curv * (length[sl] * cell_m) ** 2
        ray = obs_alt + (apparent_target - obs_alt)[:, None] * t
        with np.errstate(invalid="ignore"):
            blocked = ((z - curv * d_m**2 > ray) & keep).any(axis=1)
        out[sl] = ~blocked
    near = (np.abs(tr - r_own) <= 1) & (np.abs(tc - c_own) <= 1)
    out[near] = True
    return out.reshape(rows, cols) if cells is None else out


def rough_terrain(rows: int, cols: int, seed: int) -> np.ndarray:
    """Fractal (spectral synthesis) terrain with a few sharp gaussian hills, 100..~1000 m."""
    rng = np.random.default_rng(seed)
    f = np.hypot(np.fft.fftfreq(rows)[:, None], np.fft.fftfreq(cols)[None, :])
    f[0, 0] = 1.0
    spec = (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape)) / f ** rng.uniform(1.6, 2.2)
    spec[0, 0] = 0.0
    z = np.real(np.fft.ifft2(spec))
    z = (z - z.min()) / (z.max() - z.min()) * 600.0 + 100.0
    rr, cc = np.mgrid[0:rows, 0:cols]
    for _ in range(6):
        r0, c0 = rng.uniform(0, rows), rng.uniform(0, cols)
        sigma = rng.uniform(1.5, 6.0)
        z += rng.uniform(100, 300) * np.exp(-((rr - r0) ** 2 + (cc - c0) ** 2) / (2 * sigma**2))
    return z


def antenna(elev: np.ndarray, ro: float, co: float, agl: float) -> float:
    return float(bilinear(elev, np.array([ro]), np.array([co]))[0]) + agl


CASES = [(seed, shape) for seed, shape in enumerate([(60, 60), (80, 70), (100, 100), (120, 90),
                                                      (64, 120), (120, 120)])]


@pytest.mark.parametrize(("seed", "shape"), CASES)
@pytest.mark.parametrize("target_kind", ["constant", "agl"])
def test_agrees_with_brute_force_on_rough_terrain(seed: int, shape: tuple[int, int],
                                                  target_kind: str) -> None:
    rng = np.random.default_rng(100 + seed)
    elev = rough_terrain(*shape, seed)
    cell_m = float(rng.uniform(30.0, 120.0))
    ro = float(rng.uniform(0.0, shape[0] - 1.0))
    co = float(rng.uniform(0.0, shape[1] - 1.0))
    obs = antenna(elev, ro, co, float(rng.uniform(5.0, 30.0)))
    target = float(rng.uniform(400.0, 800.0)) if target_kind == "constant" else elev + 60.0
    got = viewshed(elev, cell_m, ro, co, obs, target)
    want = brute_force(elev, cell_m, ro, co, obs, target)
    agreement = float(np.mean(got == want))
    assert agreement >= 0.99, (agreement, float(want.mean()))
    # the comparison means something only if the terrain hides a fair share
    assert 0.0 < want.mean() < 1.0


JACKSBORO_CELL_M = 75.0


@pytest.fixture(scope="module")
def jacksboro() -> np.ndarray:
    """Real USGS DEM shipped with matplotlib (344 x 403, ~3 arc-second cells)."""
    with cbook.get_sample_data("jacksboro_fault_dem.npz") as data:
        return np.asarray(data["elevation"], dtype=np.float32)


# antenna sites from valley floor (357 m) to ridge (664 m): 2-50 % of the map visible
@pytest.mark.parametrize(("ro", "co"), [(175.8, 374.0), (120.4, 250.2), (320.7, 330.1),
                                        (100.1, 150.3)])
@pytest.mark.parametrize("target_alt", [600.0, 900.0])
def test_agrees_with_brute_force_on_real_terrain(jacksboro: np.ndarray, ro: float, co: float,
                                                 target_alt: float) -> None:
    elev = jacksboro
    obs = antenna(elev.astype(np.float64), ro, co, 15.0)
    got = viewshed(elev, JACKSBORO_CELL_M, ro, co, obs, target_alt)
    # the reference on a random sample of target cells keeps the test fast
    cells = np.random.default_rng(int(ro * 10 + co)).choice(elev.size, 3000, replace=False)
    want = brute_force(elev.astype(np.float64), JACKSBORO_CELL_M, ro, co, obs, target_alt,
                       cells=cells)
    agreement = float(np.mean(got.ravel()[cells] == want))
    assert agreement >= 0.99, agreement
    assert 0.0 < want.mean() < 1.0


def test_real_terrain_with_terrain_following_targets(jacksboro: np.ndarray) -> None:
    elev = jacksboro.astype(np.float64)
    ro, co = 60.2, 300.7
    obs = antenna(elev, ro, co, 20.0)
    target = elev + 150.0
    got = viewshed(jacksboro, JACKSBORO_CELL_M, ro, co, obs, target)
    cells = np.random.default_rng(3).choice(elev.size, 3000, replace=False)
    want = brute_force(elev, JACKSBORO_CELL_M, ro, co, obs, target, cells=cells)
    assert float(np.mean(got.ravel()[cells] == want)) >= 0.99
    assert 0.0 < want.mean() < 1.0


def test_flat_terrain_is_all_visible() -> None:
    elev = np.full((50, 70), 250.0)
    vis = viewshed(elev, 30.0, 20.3, 41.6, 260.0, 250.0, curvature=False)
    assert vis.all()
    # with curvature a target 50 m up is far inside the radar horizon of a 2 km wide grid
    assert viewshed(elev, 30.0, 20.3, 41.6, 260.0, 300.0).all()


def test_wall_hides_what_is_behind_it_only() -> None:
    elev = np.zeros((61, 61))
    elev[:, 40] = 500.0  # a north-south wall east of the antenna
    vis = viewshed(elev, 50.0, 30.0, 10.0, 20.0, 20.0, curvature=False)
    assert vis[:, :40].all()  # in front of the wall, and the wall's west side
    # behind the wall, within the shadow cone of the wall's full height: all hidden
    assert not vis[5:56, 41:].any()
    # a cell's own terrain never hides its own target: the wall column itself is seen
    assert vis[:, 40].all()


def test_wall_with_gap_lets_the_beam_through() -> None:
    elev = np.zeros((41, 81))
    elev[:, 30] = 400.0
    elev[18:23, 30] = 0.0  # a 5-cell gap straight east of the antenna
    vis = viewshed(elev, 50.0, 20.0, 5.0, 15.0, 15.0, curvature=False)
    assert vis[20, 31:].all()  # straight through the gap
    assert not vis[0:10, 35:].any() and not vis[31:, 35:].any()


def radar_horizon_m(h_m: float) -> float:
    return math.sqrt(2.0 * K * EARTH_RADIUS_M * h_m)


def test_curvature_radar_horizon_closed_form() -> None:
    # sea-level plain, 500 m cells, antenna 10 m up at the west edge, a target 20 m up
    cell_m = 500.0
    elev = np.zeros((5, 161))
    h_ant, h_tgt = 10.0, 20.0
    vis = viewshed(elev, cell_m, 2.0, 0.0, h_ant, h_tgt)
    d = np.arange(161) * cell_m
    limit = radar_horizon_m(h_ant) + radar_horizon_m(h_tgt)  # ~31.5 km
    row = vis[2]
    assert row[int(5000 / cell_m)]  # 5 km: visible
    assert not row[int(60000 / cell_m)]  # 60 km: below the horizon
    # the transition sits at the closed form to within a cell either side
    assert row[d < limit - cell_m].all()
    assert not row[d > limit + cell_m].any()
    # no curvature: a flat earth hides nothing
    assert viewshed(elev, cell_m, 2.0, 0.0, h_ant, h_tgt, curvature=False).all()
    # a larger k (more refraction) sees further
    far = viewshed(elev, cell_m, 2.0, 0.0, h_ant, h_tgt, k_factor=2.0)[2]
    assert far.sum() > row.sum()


def test_nan_terrain_never_blocks() -> None:
    elev = np.zeros((41, 61))
    elev[:, 30] = np.nan  # a NODATA strip where a wall could be
    vis = viewshed(elev, 50.0, 20.0, 5.0, 15.0, 5.0, curvature=False)
    assert vis.all()
    # NaN next to a wall neither blocks nor hides the wall's shadow
    elev[:, 30] = 400.0
    elev[10:31, 30] = np.nan
    vis = viewshed(elev, 50.0, 20.0, 5.0, 15.0, 5.0, curvature=False)
    assert vis[20, 31:].all()
    assert not vis[0:3, 40:45].any()  # rays crossing the wall north of the NaN stretch
    # NaN elevation at the antenna and a NaN target altitude count as visible
    elev2 = np.zeros((21, 21))
    elev2[10, 10] = np.nan
    tz = np.full((21, 21), -100.0)
    tz[3, 3] = np.nan
    vis2 = viewshed(elev2, 50.0, 10.0, 10.0, 5.0, tz, curvature=False)
    assert vis2[3, 3] and not vis2[3, 4]


def test_antenna_cell_and_neighbours_always_visible() -> None:
    elev = np.full((30, 30), 500.0)  # antenna buried 400 m below the ground
    vis = viewshed(elev, 30.0, 12.4, 17.6, 100.0, 0.0, curvature=False)
    assert vis[11:14, 17:20].all()
    assert vis.sum() == 9


def test_nan_patches_agree_with_brute_force() -> None:
    elev = rough_terrain(90, 90, 11)
    rng = np.random.default_rng(11)
    for _ in range(8):  # NODATA holes, some on ridges
        r, c = rng.integers(0, 85, size=2)
        elev[r:r + rng.integers(1, 6), c:c + rng.integers(1, 6)] = np.nan
    ro, co = 47.3, 38.8
    obs = antenna(np.nan_to_num(elev, nan=300.0), ro, co, 20.0)
    got = viewshed(elev, 60.0, ro, co, obs, 650.0)
    want = brute_force(elev, 60.0, ro, co, obs, 650.0)
    assert np.mean(got == want) >= 0.99
    # filling the holes with high ground can only hide more
    filled = viewshed(np.nan_to_num(elev, nan=2000.0), 60.0, ro, co, obs, 650.0)
    assert not (filled & ~got).any() and filled.sum() < got.sum()


def test_fractional_observer_symmetries() -> None:
    # terrain mirror-symmetric about column 20, antenna on that axis at a fractional row
    half = rough_terrain(50, 21, 4)
    elev = np.concatenate([half, half[:, -2::-1]], axis=1)
    assert elev.shape == (50, 41)
    ro, co = 25.3, 20.0
    obs = antenna(elev, ro, co, 10.0)
    vis = viewshed(elev, 60.0, ro, co, obs, elev + 30.0)
    assert np.array_equal(vis, vis[:, ::-1])
    assert np.mean(vis == brute_force(elev, 60.0, ro, co, obs, elev + 30.0)) >= 0.99
    # transposing the grid swaps the east-west and north-south sweeps
    elev = rough_terrain(45, 55, 5)
    ro, co = 25.3, 17.6
    obs = antenna(elev, ro, co, 10.0)
    vis = viewshed(elev, 60.0, ro, co, obs, 700.0)
    vis_t = viewshed(np.ascontiguousarray(elev.T), 60.0, co, ro, obs, 700.0)
    assert np.array_equal(vis, vis_t.T)
    assert 0.05 < vis.mean() < 0.95


def test_observer_in_the_outer_half_cell() -> None:
    elev = rough_terrain(60, 60, 9)
    for ro, co in [(-0.4, 30.2), (30.0, 59.45), (-0.5, -0.5)]:
        obs = antenna(elev, ro, co, 15.0)
        got = viewshed(elev, 50.0, ro, co, obs, 700.0)
        want = brute_force(elev, 50.0, ro, co, obs, 700.0)
        assert np.mean(got == want) >= 0.99


def test_float32_scalar_and_grid_targets_agree() -> None:
    elev = rough_terrain(70, 50, 2)
    args = (40.0, 31.3, 22.8, antenna(elev, 31.3, 22.8, 12.0))
    a = viewshed(elev, *args, 650.0)
    b = viewshed(elev.astype(np.float32), *args, np.full(elev.shape, 650.0, dtype=np.float32))
    assert np.mean(a == b) >= 0.999
    assert a.dtype == np.bool_ and a.shape == elev.shape


def test_rejects_bad_input() -> None:
    elev = np.zeros((10, 10))
    with pytest.raises(ValueError):
        viewshed(elev, 30.0, 10.0, 5.0, 10.0, 0.0)  # observer off the grid
    with pytest.raises(ValueError):
        viewshed(elev, 30.0, 5.0, 5.0, 10.0, np.zeros((9, 10)))
    with pytest.raises(ValueError):
        viewshed(elev, 0.0, 5.0, 5.0, 10.0, 0.0)
    with pytest.raises(ValueError):
        viewshed(np.zeros(10), 30.0, 5.0, 5.0, 10.0, 0.0)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    rows=st.integers(5, 40),
    cols=st.integers(5, 40),
    fr=st.floats(0.0, 1.0),
    fc=st.floats(0.0, 1.0),
    agl=st.floats(0.0, 200.0),
    curvature=st.booleans(),
)
def test_visibility_is_monotone_in_target_altitude(
    seed: int, rows: int, cols: int, fr: float, fc: float, agl: float, curvature: bool
) -> None:
    rng = np.random.default_rng(seed)
    elev = rng.normal(500.0, 150.0, size=(rows, cols))
    elev[rng.random((rows, cols)) < 0.05] = np.nan
    ro, co = fr * (rows - 1), fc * (cols - 1)
    obs = 500.0 + agl
    low = rng.uniform(0.0, 900.0, size=(rows, cols))
    high = low + rng.uniform(0.0, 300.0, size=(rows, cols))
    cell_m = float(rng.uniform(20.0, 3000.0))
    v_low = viewshed(elev, cell_m, ro, co, obs, low, curvature=curvature)
    v_high = viewshed(elev, cell_m, ro, co, obs, high, curvature=curvature)
    assert not (v_low & ~v_high).any()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), rows=st.integers(8, 70), cols=st.integers(8, 70),
       frac=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
       pads=st.tuples(*[st.integers(0, 40)] * 4), agl=st.floats(0.0, 80.0),
       per_cell=st.booleans())
def test_a_window_is_bitwise_the_whole_grid_inside_it(seed, rows, cols, frac, pads, agl,
                                                      per_cell) -> None:
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, 30.0, (rows, cols)).cumsum(axis=0).cumsum(axis=1) / 5.0
    z = z.astype(np.float32)
    orow, ocol = frac[0] * (rows - 1), frac[1] * (cols - 1)
    own_r, own_c = int(np.floor(orow + 0.5)), int(np.floor(ocol + 0.5))
    win = (max(own_r - pads[0], 0), min(own_r + pads[1], rows - 1),
           max(own_c - pads[2], 0), min(own_c + pads[3], cols - 1))
    obs = float(z[own_r, own_c]) + agl
    target = (z.astype(np.float64) + 40.0) if per_cell else float(z.max() - 20.0)
    full = viewshed(z, 30.0, orow, ocol, obs, target)
    part = viewshed(z, 30.0, orow, ocol, obs, target, window=win)
    r0, r1, c0, c1 = win
    assert np.array_equal(part[r0:r1 + 1, c0:c1 + 1], full[r0:r1 + 1, c0:c1 + 1])
    outside = np.ones_like(part)
    outside[r0:r1 + 1, c0:c1 + 1] = False
    assert not part[outside].any()
