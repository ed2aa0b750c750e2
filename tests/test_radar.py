"""Radar risk (SPEC section 3, eqs. 5-9): range equation, masking, high-risk cells."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, detection_range_m, risk_field
from stealthplan.terrain import Terrain

FRAME = LocalFrame.centred(36.5, -84.4)


def flat(rows: int = 40, cols: int = 50, cell: float = 50.0, z: float = 100.0) -> Terrain:
    return Terrain(elevation_m=np.full((rows, cols), z), cell_size_m=cell, frame=FRAME)


def test_eq7_round_trip_with_eq6() -> None:
    # At R = R_max the received energy of eq. 6 equals S_min exactly.
    p = dict(power_w=2.0e5, gain=3000.0, aperture_m2=4.0, dwell_s=0.02, min_signal_j=1e-16,
             rcs_m2=0.5)
    r_max = detection_range_m(**p)
    s = (p["power_w"] * p["gain"] * p["rcs_m2"] * p["dwell_s"] * p["aperture_m2"]
         / ((4 * math.pi) ** 2 * r_max**4))
    assert s == pytest.approx(p["min_signal_j"], rel=1e-12)
    # fourth root of RCS (section 2.2)
    p2 = dict(p, rcs_m2=p["rcs_m2"] * 16)
    assert detection_range_m(**p2) == pytest.approx(2 * r_max, rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(100.0, 5000.0), st.floats(0.1, 3.0), st.floats(0.0, 50.0),
       st.floats(150.0, 900.0))
def test_unmasked_field_is_the_range_equation(r_max, alpha, h_agl, alt) -> None:
    t = flat()
    radar = Radar(x_m=1234.0, y_m=987.0, range_m=r_max, height_agl_m=h_agl, weight=alpha,
                  masking=False)
    z = np.full(t.shape, alt)
    rf = risk_field(t, [radar], z, high_risk_ratio=1.0)
    rows, cols = t.shape
    x, y = t.cell_centre(*np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"))
    big_r = np.sqrt((x - 1234.0) ** 2 + (y - 987.0) ** 2 + (alt - 100.0 - h_agl) ** 2)
    expect = alpha * (r_max / np.maximum(big_r, 1.0)) ** 4
    assert np.allclose(rf.rho, expect, rtol=1e-6)
    assert np.array_equal(rf.high_risk, expect >= 1.0)
    # exact point evaluation agrees with the grid at cell centres
    assert np.allclose(rf.rho_at(x.ravel(), y.ravel()), expect.ravel(), rtol=1e-12)


def test_risk_sums_over_radars_and_high_risk_is_per_radar() -> None:
    t = flat()
    z = np.full(t.shape, 150.0)
    a = Radar(x_m=500.0, y_m=500.0, range_m=300.0, masking=False)
    b = Radar(x_m=2000.0, y_m=1500.0, range_m=300.0, masking=False)
    fa = risk_field(t, [a], z)
    fb = risk_field(t, [b], z)
    fab = risk_field(t, [a, b], z)
    assert np.allclose(fab.rho, fa.rho + fb.rho)
    assert np.array_equal(fab.high_risk, fa.high_risk | fb.high_risk)
    # two radars each at 0.6 of threshold: the sum exceeds 1 but no single one does
    f2 = risk_field(t, [a, a], z, high_risk_ratio=1.0)
    assert np.array_equal(f2.high_risk, fa.high_risk)


def test_terrain_masks_radar() -> None:
    rows, cols, cell = 30, 60, 50.0
    elev = np.full((rows, cols), 100.0)
    elev[:, 30] = 600.0  # a north-south wall east of the radar
    t = Terrain(elevation_m=elev, cell_size_m=cell, frame=FRAME)
    radar = Radar(x_m=10 * cell, y_m=15 * cell, range_m=2000.0, height_agl_m=10.0)
    rf = risk_field(t, [radar], np.full(t.shape, 300.0))
    vis = rf.visible(0)
    assert vis[:, 5:29].all()
    assert not vis[:, 32:].any()
    assert (rf.rho[:, 32:] == 0).all() and (rf.rho[:, 5:29] > 0).all()
    # point evaluation honours the mask too
    assert float(rf.rho_at(45 * cell, 15 * cell)[0]) == 0.0


def test_radar_on_a_node_is_finite() -> None:
    t = flat()
    radar = Radar(x_m=t.cell_size_m * 10.5, y_m=t.cell_size_m * 20.5, range_m=500.0,
                  height_agl_m=0.0, masking=False)
    rf = risk_field(t, [radar], np.full(t.shape, 100.0))
    assert np.isfinite(rf.rho).all()
    assert rf.high_risk.any()
    assert np.isfinite(rf.rho_at([radar.x_m], [radar.y_m])).all()


def test_no_radars() -> None:
    t = flat()
    rf = risk_field(t, [], np.full(t.shape, 200.0))
    assert not rf.rho.any() and not rf.high_risk.any()
    assert rf.rho_at([10.0], [10.0]).tolist() == [0.0]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n_radars=st.integers(1, 6))
def test_point_risk_is_the_range_equation_with_each_mask(seed: int, n_radars: int) -> None:
    """rho_i at arbitrary points (on and off the grid, on radar sites) is alpha_i V_i
    (R_max_i / R_i)^4 with V_i the point's cell of the unpacked mask, and rho_at their sum."""
    rng = np.random.default_rng(seed)
    rows, cols, cell = int(rng.integers(5, 40)), int(rng.integers(5, 40)), 50.0
    elev = 100.0 + 400.0 * (rng.random((rows, cols)) < 0.15)  # scattered walls
    t = Terrain(elevation_m=elev, cell_size_m=cell, frame=FRAME)
    radars = [Radar(x_m=float(rng.uniform(0, cols * cell)), y_m=float(rng.uniform(0, rows * cell)),
                    range_m=float(rng.uniform(100, 3000)), height_agl_m=float(rng.uniform(0, 30)),
                    weight=float(rng.uniform(0.1, 3)), masking=bool(rng.random() < 0.7))
              for _ in range(n_radars)]
    z = 300.0 + 50.0 * rng.random((rows, cols))
    rf = risk_field(t, radars, z)
    x = np.concatenate([rng.uniform(-2 * cell, (cols + 2) * cell, 300), [r.x_m for r in radars]])
    y = np.concatenate([rng.uniform(-2 * cell, (rows + 2) * cell, 300), [r.y_m for r in radars]])
    row, col = t.cell_of(x, y)
    row, col = np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)
    alt = rf.altitude_at(x, y)
    per = rf.per_radar_at(x, y)
    assert per.shape == (n_radars, x.size)
    for i, r in enumerate(radars):
        big_r = np.sqrt((x - r.x_m) ** 2 + (y - r.y_m) ** 2 + (alt - rf.antenna_alt_m[i]) ** 2)
        want = r.weight * (r.range_m / np.maximum(big_r, 1.0)) ** 4
        if r.masking:
            want = want * rf.visible(i)[row, col]
        assert np.allclose(per[i], want, rtol=1e-12, atol=0)
    assert np.array_equal(rf.rho_at(x, y), per.sum(axis=0))


@pytest.mark.parametrize("windowed", [False, True])
@pytest.mark.parametrize("per_cell_z", [False, True])
def test_viewsheds_computed_as_pieces_give_the_same_field_bitwise(
        monkeypatch: pytest.MonkeyPatch, windowed: bool, per_cell_z: bool) -> None:
    """The cluster's path (radar.compute_viewshed per masked radar, rho summed by risk_field
    with ``visibility``) against the field computed whole, bit for bit: windows too."""
    from stealthplan import radar as radar_mod
    from stealthplan.radar import compute_viewshed, viewshed_pieces
    from stealthplan.uncertainty.draws import GridContext

    if windowed:  # every grid counts as large: each radar's layer on its reach window
        monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)
    rng = np.random.default_rng(7)
    elev = 100.0 + rng.uniform(0.0, 250.0, (70, 90))
    t = Terrain(elevation_m=elev, cell_size_m=50.0, frame=FRAME)
    alt = elev + 120.0 if per_cell_z else np.full(t.shape, 380.0)
    radars = (Radar(x_m=900.0, y_m=2100.0, range_m=400.0, height_agl_m=15.0, name="a"),
              Radar(x_m=3000.0, y_m=1000.0, range_m=450.0, name="b", masking=False),
              Radar(x_m=2000.0, y_m=1500.0, range_m=300.0, weight=2.0, name="c"),
              Radar(x_m=4000.0, y_m=3000.0, range_m=350.0, name="d"),
              # windowed, its reach the whole grid and its outer ring on blocks
              Radar(x_m=2200.0, y_m=1800.0, range_m=1200.0, height_agl_m=10.0, name="e"))
    whole = risk_field(t, radars, alt, high_risk_ratio=1.0)
    grid = GridContext(terrain=t, altitude_m=alt)
    pieces = viewshed_pieces(t, radars)
    assert [p.index for p in pieces] == [0, 2, 3, 4]
    if windowed:
        from stealthplan.reach import inner_window

        assert pieces[3].window == (0, 69, 0, 89)
        assert inner_window(t, radars[4], (0, 69, 0, 89)) is not None
    assert all((p.window is not None) == windowed for p in pieces)
    got = {p.index: compute_viewshed(grid, p) for p in pieces}
    assert {g.worker for g in got.values()} == {"local"}
    split = risk_field(t, radars, alt, high_risk_ratio=1.0,
                       visibility=lambda i: got[i].visible())
    assert split.rho.tobytes() == whole.rho.tobytes()
    assert split.high_risk.tobytes() == whole.high_risk.tobytes()
    assert split.visible_bits.tobytes() == whole.visible_bits.tobytes()
    assert split.antenna_alt_m == whole.antenna_alt_m
    assert not whole.visible(0).all()  # the terrain masks something
