"""Long range in little memory (issue 24): windowed line-of-sight bits (los.py), the risk
field within each radar's reach on its window's sub-grid (reach.py), the compact dtypes of
a large grid (float32 elevation, a broadcast constant altitude) and the corridor's lazily
filled cells (search/levels.py). Large grids are simulated by lowering the thresholds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import given, settings
from hypothesis import strategies as st
from rasterio.transform import from_origin

from stealthplan import los
from stealthplan import radar as radar_mod
from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, risk_field
from stealthplan.terrain import Terrain, synthetic_terrain
from stealthplan.terrain import grid as grid_mod

FRAME = LocalFrame.centred(36.5, -84.4)
ROOT = Path(__file__).resolve().parents[1]
DEM = ROOT / "missions" / "terrain" / "jacksboro.tif"


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 5))
def test_windowed_bits_read_back_what_was_packed(seed: int, n: int) -> None:
    """Each window's V_i packed flat reads back through bits_at, rows_of and whole_bits as
    the grid that is V_i inside the window and False outside."""
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    wins, grids = [], []
    for _ in range(n):
        r0, c0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        r1, c1 = int(rng.integers(r0, rows)), int(rng.integers(c0, cols))
        g = np.zeros((rows, cols), dtype=bool)
        g[r0:r1 + 1, c0:c1 + 1] = rng.random((r1 - r0 + 1, c1 - c0 + 1)) < 0.5
        wins.append((r0, r1, c0, c1))
        grids.append(g)
    windows = np.array(wins, dtype=np.int64)
    offsets = los.window_offsets(windows)
    bits = np.concatenate([np.packbits(g[r0:r1 + 1, c0:c1 + 1])
                           for g, (r0, r1, c0, c1) in zip(grids, wins, strict=True)])
    assert offsets[-1] == bits.size
    flat = rng.integers(0, rows * cols, 50)
    a, b = sorted(int(v) for v in rng.integers(0, rows + 1, 2))
    whole = los.whole_bits(bits, offsets, windows, (rows, cols))
    for i, g in enumerate(grids):
        assert np.array_equal(los.bits_at(bits, offsets, windows, i, cols, flat),
                              g.reshape(-1)[flat])
        assert np.array_equal(los.rows_of(bits, offsets, windows, i, (rows, cols), a, b),
                              g[a:b])
        assert np.array_equal(np.unpackbits(whole[i], count=rows * cols).astype(bool),
                              g.reshape(-1))
    # a window cut to a box (a corridor tile's): the bits of that part of V_i, or None
    br0, bc0 = int(rng.integers(0, rows)), int(rng.integers(0, cols))
    box = (br0, int(rng.integers(br0, rows)), bc0, int(rng.integers(bc0, cols)))
    for i, g in enumerate(grids):
        r0, r1, c0, c1 = wins[i]
        got = los.cut(bits, offsets, windows, i, box)
        meets = max(r0, box[0]) <= min(r1, box[1]) and max(c0, box[2]) <= min(c1, box[3])
        assert (got is not None) == meets
        if got is not None:
            cut_bits, (a0, a1, d0, d1) = got
            assert (a0, a1, d0, d1) == (max(r0, box[0]), min(r1, box[1]),
                                        max(c0, box[2]), min(c1, box[3]))
            n_cut = (a1 - a0 + 1) * (d1 - d0 + 1)
            assert np.array_equal(np.unpackbits(cut_bits, count=n_cut).astype(bool),
                                  g[a0:a1 + 1, d0:d1 + 1].reshape(-1))
    # the whole-grid layout through the same readers: views of the same bits
    full = np.stack([np.packbits(g.reshape(-1)) for g in grids])
    fb, fo, fw = los.layout(full, None, (rows, cols))
    for i, g in enumerate(grids):
        assert np.array_equal(los.bits_at(fb, fo, fw, i, cols, flat), g.reshape(-1)[flat])


def hills(n: int = 160, cell: float = 30.0) -> Terrain:
    return synthetic_terrain("hills", seed=3, size=(n, n + 20), cell_size_m=cell, frame=FRAME)


RADARS = (Radar(x_m=1500.0, y_m=2000.0, range_m=150.0, height_agl_m=15.0, name="a"),
          Radar(x_m=3600.0, y_m=3000.0, range_m=120.0, name="b", masking=False),
          Radar(x_m=2500.0, y_m=2600.0, range_m=200.0, weight=2.0, height_agl_m=5.0, name="c"))


@pytest.fixture
def windowed(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every grid counts as large: windowed layers and bits."""
    monkeypatch.setattr(radar_mod, "WINDOW_MIN_CELLS", 0)


def test_windowed_field_is_each_window_sub_grid_field(windowed: None) -> None:
    """On the windowed path each radar's V_i is the viewshed of its reach window's sub-grid
    and rho, high risk and the point risk are eq. 8 with it; the bits hold only the windows."""
    from stealthplan.reach import radar_window

    t = hills()
    alt = np.full(t.shape, float(np.nanmean(t.elevation_m)) + 40.0)
    rf = risk_field(t, RADARS, alt)
    assert rf.los_windows is not None
    assert rf.visible_bits.ndim == 1
    assert rf.visible_bits.size < len(RADARS) * t.shape[0] * t.shape[1] / 8 / 4
    want_rho = np.zeros(t.shape, dtype=np.float32)
    for i, r in enumerate(RADARS):
        r0, r1, c0, c1 = radar_window(t, r)
        sub = Terrain(elevation_m=t.elevation_m[r0:r1 + 1, c0:c1 + 1].copy(),
                      cell_size_m=t.cell_size_m, frame=FRAME)
        shift_x, shift_y = c0 * t.cell_size_m, (t.shape[0] - 1 - r1) * t.cell_size_m
        local = Radar(x_m=r.x_m - shift_x, y_m=r.y_m - shift_y, range_m=r.range_m,
                      height_agl_m=r.height_agl_m, weight=r.weight, masking=r.masking)
        with pytest.MonkeyPatch.context() as mp:  # the sub-grid computed whole
            mp.setattr(radar_mod, "WINDOW_MIN_CELLS", 10**12)
            alone = risk_field(sub, [local], alt[r0:r1 + 1, c0:c1 + 1])
        vis = rf.visible(i)
        assert np.array_equal(vis[r0:r1 + 1, c0:c1 + 1], alone.visible(0))
        outside = np.ones(t.shape, dtype=bool)
        outside[r0:r1 + 1, c0:c1 + 1] = False
        assert not vis[outside].any()
        want_rho[r0:r1 + 1, c0:c1 + 1] += alone.rho
    assert not rf.visible(0).all()  # the terrain masks something
    assert np.allclose(rf.rho, want_rho, rtol=1e-6, atol=0)
    # the point risk reads the windowed bits: eq. 8 with the cell's V_i
    rng = np.random.default_rng(1)
    x = rng.uniform(0, t.width_m, 400)
    y = rng.uniform(0, t.height_m, 400)
    row, col = t.cell_of(x, y)
    per = rf.per_radar_at(x, y)
    for i, r in enumerate(RADARS):
        d2 = (x - r.x_m) ** 2 + (y - r.y_m) ** 2 + (rf.altitude_at(x, y)
                                                       - rf.antenna_alt_m[i]) ** 2
        want = r.weight * (r.range_m ** 2 / np.maximum(d2, 1.0)) ** 2
        seen = rf.visible(i)[np.clip(row, 0, t.shape[0] - 1), np.clip(col, 0, t.shape[1] - 1)]
        if r.masking:  # (an unmasked radar's point risk is the range equation anywhere)
            want = np.where(seen, want, 0.0)
            assert (want > 0).any() and (want == 0).any()
        assert np.allclose(per[i], want, rtol=1e-12, atol=0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(2, 5))
def test_block_means_of_a_window_are_those_of_the_grid(seed: int, m: int) -> None:
    """reach.block_means: each m x m block's mean over its finite cells (NaN where none is),
    the same values for a window's blocks as for the whole grid's; _spread puts each block's
    value on its cells, from any offset."""
    from stealthplan.reach import _spread, block_means

    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 40)), int(rng.integers(1, 40))
    grid = rng.uniform(0.0, 500.0, (rows, cols)).astype(np.float32)
    grid[rng.random((rows, cols)) < 0.2] = np.nan
    whole = block_means(grid, m)
    br, bc = -(-rows // m), -(-cols // m)
    assert whole.shape == (br, bc) and whole.dtype == np.float32
    for i in range(br):
        for j in range(bc):
            cells = grid[i * m:(i + 1) * m, j * m:(j + 1) * m]
            fin = cells[np.isfinite(cells)]
            if fin.size:
                assert whole[i, j] == pytest.approx(float(fin.astype(np.float64).mean()),
                                                    rel=1e-6)
            else:
                assert np.isnan(whole[i, j])
    b0, d0 = int(rng.integers(0, br)), int(rng.integers(0, bc))
    b1, d1 = int(rng.integers(b0, br)), int(rng.integers(d0, bc))
    part = block_means(grid, m, (b0, b1, d0, d1))
    assert np.array_equal(part, whole[b0:b1 + 1, d0:d1 + 1], equal_nan=True)
    coarse = rng.random((b1 - b0 + 1, d1 - d0 + 1)) < 0.5
    off_r, off_c = int(rng.integers(0, m)), int(rng.integers(0, m))
    nr = int(rng.integers(1, (b1 - b0 + 1) * m - off_r + 1))
    nc = int(rng.integers(1, (d1 - d0 + 1) * m - off_c + 1))
    out = np.zeros((nr, nc), dtype=bool)
    _spread(coarse, m, off_r, off_c, out)
    want = np.repeat(np.repeat(coarse, m, axis=0), m, axis=1)[off_r:off_r + nr, off_c:off_c + nc]
    assert np.array_equal(out, want)


def test_outer_ring_is_swept_on_blocks_and_the_inner_disc_at_full_resolution(
        windowed: None) -> None:
    """A radar whose inner radius (INNER_RANGES R_max) spans OUTER_MIN_BLOCKS blocks: its
    V_i within inner_window is that sub-grid's full-resolution viewshed, beyond it the
    viewshed of the window's blocks (block-mean terrain, reach.block_means) on their cells;
    it departs from the window's full-resolution sweep on few cells, and rho is eq. 8 with
    it. A radar too small for that is swept at full resolution as before."""
    from stealthplan.reach import (
        INNER_RANGES,
        OUTER_BLOCK,
        _fine_viewshed,
        block_means,
        inner_window,
        radar_window,
    )
    from stealthplan.viewshed import viewshed

    t = synthetic_terrain("hills", seed=4, size=(420, 400), cell_size_m=30.0, frame=FRAME)
    z = float(np.nanpercentile(t.elevation_m, 60))  # hills hide part of the ring
    alt = np.full(t.shape, z)
    big = Radar(x_m=6000.0, y_m=6300.0, range_m=1000.0, height_agl_m=10.0, name="big")
    small = Radar(x_m=3000.0, y_m=3000.0, range_m=300.0, height_agl_m=10.0, name="small")
    rf = risk_field(t, (big, small), alt)
    win = radar_window(t, big)
    inner = inner_window(t, big, win)
    assert inner is not None and inner_window(t, small, radar_window(t, small)) is None
    r0, r1, c0, c1 = win
    i0, i1, j0, j1 = inner
    assert (i1 - i0 + 1) * 30.0 >= 2 * INNER_RANGES * 1000.0 - 60.0
    vis = rf.visible(0)[r0:r1 + 1, c0:c1 + 1]
    elev32 = np.asarray(t.elevation_m, dtype=np.float32)
    ant = rf.antenna_alt_m[0]
    fr, fc = (float(v) for v in t.fractional_index(big.x_m, big.y_m))
    fine = _fine_viewshed(t, elev32, fr, fc, ant, z, inner, curvature=True, threads=1,
                          scratch=None)
    assert np.array_equal(vis[i0 - r0:i1 - r0 + 1, j0 - c0:j1 - c0 + 1], fine)
    m = OUTER_BLOCK
    blk = (r0 // m, r1 // m, c0 // m, c1 // m)
    zc = np.ascontiguousarray(block_means(elev32, m, blk))
    vc = viewshed(zc, 30.0 * m, (fr - (m - 1) / 2) / m - blk[0], (fc - (m - 1) / 2) / m - blk[2],
                  ant, z)
    spread = np.repeat(np.repeat(vc, m, axis=0), m, axis=1)[r0 - blk[0] * m:, c0 - blk[2] * m:]
    ring = np.ones(vis.shape, dtype=bool)
    ring[i0 - r0:i1 - r0 + 1, j0 - c0:j1 - c0 + 1] = False
    assert np.array_equal(vis[ring], spread[:vis.shape[0], :vis.shape[1]][ring])
    assert vis[ring].any() and not vis[ring].all()  # the hills hide part of the ring
    full = viewshed(np.ascontiguousarray(elev32[r0:r1 + 1, c0:c1 + 1]), 30.0, fr - r0,
                    fc - c0, ant, z)
    assert np.mean(full[ring] != vis[ring]) < 0.1
    # rho is eq. 8 with this V_i (the small radar's window does not reach the big one's ring)
    rows, cols = t.shape
    yy = (rows - np.arange(rows)[:, None] - 0.5) * 30.0
    xx = (np.arange(cols)[None, :] + 0.5) * 30.0
    d2 = (xx - big.x_m) ** 2 + (yy - big.y_m) ** 2 + (z - ant) ** 2
    want = np.where(rf.visible(0), (1000.0 ** 2 / d2) ** 2, 0.0)
    sw = radar_window(t, small)
    away = np.ones(t.shape, dtype=bool)
    away[sw[0]:sw[1] + 1, sw[2]:sw[3] + 1] = False
    assert np.allclose(rf.rho[away], want[away], rtol=1e-5, atol=0)


def test_windowed_field_does_not_depend_on_threads(windowed: None) -> None:
    """rho is summed in radar order whatever the worker threads' timing: bitwise equal."""
    t = hills()
    alt = np.full(t.shape, float(np.nanmax(t.elevation_m)))
    one = risk_field(t, RADARS * 3, alt, workers=1)
    two = risk_field(t, RADARS * 3, alt, workers=2)
    assert one.rho.tobytes() == two.rho.tobytes()
    assert one.visible_bits.tobytes() == two.visible_bits.tobytes()
    assert np.array_equal(one.high_risk, two.high_risk)


def test_a_broadcast_altitude_gives_the_array_s_field_bitwise(windowed: None) -> None:
    """A constant z as a broadcast view (no memory) gives the field of the full array."""
    t = hills()
    z = float(np.nanmax(t.elevation_m)) - 30.0
    view = np.broadcast_to(np.float64(z), t.shape)
    a = risk_field(t, RADARS, view)
    b = risk_field(t, RADARS, np.full(t.shape, z))
    assert a.altitude_m.strides == (0, 0)  # kept as the view
    assert a.rho.tobytes() == b.rho.tobytes()
    assert a.visible_bits.tobytes() == b.visible_bits.tobytes()
    x, y = np.array([100.0, 2000.0, 4000.0]), np.array([300.0, 2500.0, 4500.0])
    assert np.array_equal(a.rho_at(x, y), b.rho_at(x, y))


def write_dem(path: Path, data: np.ndarray, *, nodata: float = -32768.0) -> None:
    """An int16 EPSG:4326 GeoTIFF of ``data`` (1/1200 degree posts) through rasterio."""
    step = 1.0 / 1200
    with rasterio.open(path, "w", driver="GTiff", height=data.shape[0], width=data.shape[1],
                       count=1, dtype="int16", crs="EPSG:4326",
                       transform=from_origin(-84.5, 36.6, step, step), nodata=nodata) as out:
        out.write(data.astype(np.int16), 1)


def test_a_large_grid_loads_float32_as_an_exact_bilinear(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """Above COMPACT_MIN_CELLS a GeoTIFF's planning grid is float32, warped by our kernel
    (terrain.warp): GDAL's grid's geometry and voids (but on the void's edge: a cell whose
    centre is within 1e-5 px of a void post's line keeps or loses its last valid post's
    sliver of weight by where the transform puts it; our lattice is within 1e-3 px of
    exact, not 1e-5), and an exact bilinear's values (pyproj at every cell, numpy) to 3 cm:
    GDAL's own departs by up to 4.5 m here (docs/longrange.md)."""
    from pyproj import CRS
    from scipy import ndimage

    from harness.bilinear import independent
    from stealthplan.terrain import load_terrain_file

    with rasterio.open(DEM) as ds:
        data = ds.read(1).astype(np.int16)
    data[100:110, 50:70] = -32768  # a void
    p = tmp_path / "dem.tif"
    write_dem(p, data)
    wide = load_terrain_file(p)
    monkeypatch.setattr(grid_mod, "COMPACT_MIN_CELLS", 0)
    compact = load_terrain_file(p)
    assert wide.elevation_m.dtype == np.float64
    assert compact.elevation_m.dtype == np.float32
    assert compact.shape == wide.shape and compact.cell_size_m == wide.cell_size_m
    assert compact.frame == wide.frame
    void = np.isnan(wide.elevation_m)
    assert void.any()
    edge = ndimage.binary_dilation(void, np.ones((3, 3), bool)) & ~ndimage.binary_erosion(
        void, np.ones((3, 3), bool))
    differ = np.isnan(compact.elevation_m) != void
    assert not (differ & ~edge).any()
    assert differ.sum() < 0.5 * edge.sum()
    with rasterio.open(p) as ds:
        src, src_t = ds.read(1), ds.transform
    rows, cell = compact.shape[0], compact.cell_size_m
    dst_t = from_origin(compact.frame.x0_m, compact.frame.y0_m + rows * cell, cell, cell)
    want, *_ = independent(src, src_t, compact.shape, dst_t, CRS.from_wkt(compact.frame.crs_wkt))
    both = ~np.isnan(want) & ~np.isnan(compact.elevation_m)
    assert np.array_equal(np.isnan(want)[~edge], np.isnan(compact.elevation_m)[~edge])
    assert np.max(np.abs(compact.elevation_m[both] - want[both])) < 0.03


def test_a_large_grid_flies_a_constant_altitude_as_a_view(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    from stealthplan.pipeline import flight_altitude
    from stealthplan.scenario import load_scenario

    sc = load_scenario(ROOT / "missions" / "demo.toml")
    t = hills()
    small = flight_altitude(sc, t)
    monkeypatch.setattr(grid_mod, "COMPACT_MIN_CELLS", 0)
    big = flight_altitude(sc, t)
    assert small.strides != (0, 0) and big.strides == (0, 0)
    assert np.array_equal(small, big)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(2, 6))
def test_band_cells_are_the_passable_cells_in_the_band(seed: int, k: int) -> None:
    """The corridor's lazily filled mask: the band's blocks of passable on the bounding
    box, False elsewhere (what the repeated block mask gave)."""
    from stealthplan.search.levels import _band_cells

    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(k, 40)), int(rng.integers(k, 40))
    passable = rng.random((rows, cols)) < 0.7
    band = rng.random((-(-rows // k), -(-cols // k))) < 0.4
    band[0, 0] = True
    br, bc = np.nonzero(band)
    r0, r1 = int(br.min()) * k, min(rows, (int(br.max()) + 1) * k)
    c0, c1 = int(bc.min()) * k, min(cols, (int(bc.max()) + 1) * k)
    mask = _band_cells(passable, band, k, (r0, r1, c0, c1))
    fine = np.repeat(np.repeat(band, k, axis=0), k, axis=1)[:rows, :cols][r0:r1, c0:c1]
    assert np.array_equal(mask, passable[r0:r1, c0:c1] & fine)


def _rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def test_lazy_zeros_are_resident_only_where_written() -> None:
    """Above LAZY_MIN_ELEMENTS the zeros are an mmap: a band of cells in each row of a
    64 MiB grid makes a few pages a row resident, not the grid (numpy's own zeros ask for
    2 MiB huge pages and become resident whole); below, plain numpy zeros."""
    from stealthplan.arrays import LAZY_MIN_ELEMENTS, lazy_zeros

    small = lazy_zeros((10, 7), dtype=np.float32)
    assert small.dtype == np.float32 and small.shape == (10, 7) and not small.any()
    rows, cols = 4096, 16384
    assert rows * cols > LAZY_MIN_ELEMENTS
    before = _rss_bytes()
    big = lazy_zeros((rows, cols), dtype=np.bool_)
    assert big.shape == (rows, cols) and big.flags.writeable and big.flags.c_contiguous
    for r in range(rows):
        big[r, 3 * r % cols:3 * r % cols + 40] = True
    grown = _rss_bytes() - before
    assert grown < 2 * rows * 4096 + 8 * 2**20  # at most two 4 KiB pages a row
    assert int(big.sum()) == 40 * rows


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), windowed_=st.booleans())
def test_a_viewshed_in_two_threads_is_the_one_thread_viewshed(seed: int, windowed_: bool
                                                              ) -> None:
    """The east/west and north/south cones swept in two threads fill the same cells."""
    from stealthplan.viewshed import viewshed

    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(3, 60)), int(rng.integers(3, 60))
    elev = (100.0 + 300.0 * rng.random((rows, cols))).astype(np.float32)
    ro, co = float(rng.uniform(-0.5, rows - 0.5)), float(rng.uniform(-0.5, cols - 0.5))
    own_r, own_c = int(np.floor(ro + 0.5)), int(np.floor(co + 0.5))
    win = ((max(own_r - 5, 0), min(own_r + 5, rows - 1), max(own_c - 7, 0),
            min(own_c + 7, cols - 1)) if windowed_ else None)
    target = float(rng.uniform(150.0, 450.0))
    one = viewshed(elev, 30.0, ro, co, 420.0, target, window=win)
    two = viewshed(elev, 30.0, ro, co, 420.0, target, window=win, threads=2)
    assert np.array_equal(one, two)
    assert one.any()
    # the transpose written into a reused buffer (in the east/west cones' thread): the same
    for threads in (1, 2):
        buf = np.full((cols, rows), np.nan, dtype=np.float32)
        into = viewshed(elev, 30.0, ro, co, 420.0, target, window=win, threads=threads,
                        transpose_into=buf)
        assert np.array_equal(into, one)
        assert np.array_equal(buf, elev.T)
    with pytest.raises(ValueError, match="transpose_into"):
        viewshed(elev, 30.0, ro, co, 420.0, target, transpose_into=np.zeros((rows, cols + 1),
                                                                            np.float32))
