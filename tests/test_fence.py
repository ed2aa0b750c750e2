"""The compiled fence kernels (mission/fence.py, mission/polygon.py, mission/regions.py)
against independent oracles: matplotlib's point-in-path, scipy's labelling / hole filling /
erosion, and exact geometry written out by hand in tests/harness/geometry.py (rational
arithmetic: simplicity, segment contact, containment of cell squares, clearance of a path,
Douglas-Peucker, the mitred offset). The previous implementation (tests/benchmarks/
bench_fence.py) is the benchmark's reference only, not an oracle here."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath
from scipy import ndimage

from harness import geometry as geo
from stealthplan.mission import fence, polygon, polygon_vec, regions

SCALES = [1.0, 27.631214202569755, 0.1, 30.0]


def lattice_polygon(rng: np.random.Generator, n: int, span: int) -> np.ndarray:
    """n vertices on an integer lattice (so points on edges and vertices occur), any shape."""
    return rng.integers(0, span + 1, size=(n, 2)).astype(np.float64)


def blob_ring(rng: np.random.Generator, n: int) -> np.ndarray:
    """A noisy CCW ring of n points, sometimes with repeated points."""
    a = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = 100.0 * (1.0 + 0.3 * rng.standard_normal(n).cumsum() / np.sqrt(n))
    p = np.column_stack([np.abs(r) * np.cos(a), np.abs(r) * np.sin(a)]) + 5000.0
    if n > 4 and rng.random() < 0.3:
        k = int(rng.integers(1, n - 1))
        p[k] = p[k - 1]
    return p


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 14), scale=st.sampled_from(SCALES))
def test_points_in_polygon_is_matplotlibs_test(seed, n, scale):
    rng = np.random.default_rng(seed)
    poly = lattice_polygon(rng, n, 8) * scale
    gx, gy = np.meshgrid(np.arange(-1, 10) * 0.5, np.arange(-1, 10) * 0.5)
    pts = np.concatenate([np.column_stack([gx.ravel(), gy.ravel()]) * scale,
                          rng.uniform(-1, 9, size=(200, 2)) * scale, poly])
    got = polygon.points_in_polygon(poly, pts)
    want = MplPath(poly).contains_points(pts)
    assert np.array_equal(got, want)


def test_points_in_polygon_edge_cases_match_matplotlib():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    pts = np.array([[1.0, 1.0], [0.0, 0.0], [2.0, 1.0], [0.0, 1.0], [1.0, 2.0], [1.0, 0.0],
                    [3.0, 1.0], [np.nan, 1.0], [1.0, np.inf]])
    assert np.array_equal(polygon.points_in_polygon(square, pts),
                          MplPath(square).contains_points(pts))
    assert polygon.points_in_polygon(square, pts)[0]
    two = square[:2]  # fewer than 3 vertices: nothing is inside
    assert not polygon.points_in_polygon(two, pts).any()
    assert not MplPath(two).contains_points(pts).any()


def random_mask(rng: np.random.Generator) -> np.ndarray:
    h, w = int(rng.integers(1, 70)), int(rng.integers(1, 70))
    m = rng.random((h, w)) < rng.uniform(0.05, 0.9)
    if rng.random() < 0.5:  # blobs with holes, like viewshed shadows
        m = ndimage.binary_opening(ndimage.gaussian_filter(m.astype(float), 2) > 0.5) | (
            rng.random((h, w)) < 0.01)
    return m


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), compiled=st.sampled_from([True, False, None]))
def test_regions_are_ndimage_label_order_boxes_and_boundaries(seed, compiled):
    # the kernels (large grids), scipy (small ones) and the choice by size all give this
    mask = random_mask(np.random.default_rng(seed))
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    boxes = ndimage.find_objects(labels)
    got = regions.region_masks(mask, compiled=compiled)
    assert len(got) == n
    for lab, (box, (r0, c0, region, filled, er, ec)) in enumerate(
            zip(boxes, got, strict=True), start=1):
        want = labels[box] == lab
        assert (r0, c0) == (box[0].start, box[1].start)
        assert region.shape == want.shape and np.array_equal(region, want)
        assert np.array_equal(filled, ndimage.binary_fill_holes(want))
        wr, wc = np.nonzero(want & ~ndimage.binary_erosion(want, border_value=0))
        assert np.array_equal(er, wr) and np.array_equal(ec, wc)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 400),
       tol=st.sampled_from([0.0, 0.5, 3.0, 27.6, 400.0]))
def test_simplify_ring_is_douglas_peucker_by_hand(seed, n, tol):
    ring = blob_ring(np.random.default_rng(seed), n)
    keep = geo.douglas_peucker_ring(ring, tol)
    want = ring[keep]
    got = polygon.simplify_ring(ring, tol)
    assert got.shape == want.shape and np.array_equal(got, want)
    vec = polygon.simplify_ring(ring, tol, compiled=False)  # the small grids' form
    assert vec.shape == want.shape and np.array_equal(vec, want)
    assert np.array_equal(polygon.simplify_ring(ring[::-1], tol),
                          ring[::-1][geo.douglas_peucker_ring(ring[::-1], tol)])
    # Douglas-Peucker's bound: every dropped vertex is within tol of the line of the kept
    # vertices either side of it (for tol 0 only exactly collinear ones go)
    if n > 3:
        ring_keep = [*keep, len(ring)]
        for a, b in zip(ring_keep[:-1], ring_keep[1:], strict=True):
            for i in range(a + 1, b):
                assert geo.line_distance(ring[a], ring[b % len(ring)], ring[i]) <= tol


def _offset_by_hand(p: np.ndarray, d: float) -> list[np.ndarray]:
    """The CCW ring moved outward by d: at each vertex the two edges' lines shifted by d
    along their outward (right-hand) normals meet at the mitre point, unless the mitre is
    longer than 2 d (turn sharper than 120 degrees: 1 + cos < 0.5), where the corner is
    squared: the shifted edges each run on by d past the vertex instead."""
    out = []
    n = len(p)
    for k in range(n):
        a, v, b = p[k - 1], p[k], p[(k + 1) % n]
        t1 = (v - a) / math.hypot(*(v - a))
        t2 = (b - v) / math.hypot(*(b - v))
        n1, n2 = np.array([t1[1], -t1[0]]), np.array([t2[1], -t2[0]])
        if 1.0 + float(n1 @ n2) > 0.5:
            # solve v + d n1 + s t1 = v + d n2 + u t2 for the meeting point
            m = np.column_stack([t1, -t2])
            s, _ = np.linalg.solve(m, d * (n2 - n1))
            out.append(v + d * n1 + s * t1)
        else:
            out += [v + d * n1 + d * t1, v + d * n2 - d * t2]
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 40), d=st.sampled_from([0.0, 1e-3, 7.5]))
def test_offset_ring_is_the_mitred_offset_by_hand(seed, n, d):
    ring = polygon.simplify_ring(blob_ring(np.random.default_rng(seed), n), 1.0)
    edges = np.hypot(*(np.roll(ring, -1, axis=0) - ring).T)
    assume(len(ring) >= 3 and edges.min() > 1e-6)  # a repeated point has no direction
    e_in, e_out = ring - np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0) - ring
    turn = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
    assume(np.all(np.abs(turn) > 1e-9 * edges.max() ** 2))  # no straight or reversed corner
    got = polygon.offset_ring(ring, d)
    want = np.array(_offset_by_hand(ring, d))
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * (1.0 + float(np.abs(ring).max())))


def _exact_inputs(rng: np.random.Generator, n: int, scale: float):
    poly = lattice_polygon(rng, n, 6) * scale  # collinear, touching and crossing edges occur
    path = lattice_polygon(rng, int(rng.integers(2, 6)), 6) * scale
    rows, cols = rng.integers(0, 6, 5), rng.integers(0, 6, 5)
    return poly, path, rows, cols


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 12), scale=st.sampled_from(SCALES))
@example(seed=817976, n=3, scale=0.1)
def test_simplicity_clearance_and_containment_are_exact(seed, n, scale):
    rng = np.random.default_rng(seed)
    poly, path, rows, cols = _exact_inputs(rng, n, scale)
    P = geo.exact(poly)
    simple = geo.is_simple(P)
    assert polygon.is_simple(poly) == simple
    assert polygon.clear_of(poly, path) == geo.clear_of(P, geo.exact(path))
    # the cells' south-west corners: column * c east, (n_rows - 1 - row) * c north
    lo = np.ascontiguousarray(polygon.cell_lo(rows, cols, 6, scale))
    assert np.array_equal(lo, np.column_stack([cols * scale, (6 - 1 - rows) * scale]))
    # Containment is decided in floats (Liang-Barsky divisions): it agrees with the exact
    # answer except for a cell within rounding (1e-9 of a cell) of an edge, where it may
    # only say "not contained", the safe side for a fence (seed 817976: a cell whose corner
    # is 1e-17 from an edge)
    ulp = Fraction(1, 10**9) * Fraction(scale)
    for r, c in ((rows, cols), (rows[:1], cols[:1])):
        if simple:  # containment is defined for a simple polygon
            sq = geo.exact(np.column_stack([c * scale, (6 - 1 - r) * scale]))
            want = geo.contains_squares(P, sq, scale)
            got = polygon.contains_cells(poly, r, c, n_rows=6, cell_size_m=scale)
            assert got == want or (want and not got
                                   and not geo.contains_squares(P, sq, scale, grow=ulp))
    # the whole verdict, compiled and vectorised (small grids), on the same inputs
    corners = polygon.cell_corners(lo, scale)
    want = 0
    if simple and geo.contains_squares(P, geo.exact(lo), scale):
        want = 2 if geo.clear_of(P, geo.exact(path)) else 1
    near = want > 0 and not geo.contains_squares(P, geo.exact(lo), scale, grow=ulp)
    for verify in (polygon.verify_polygon, polygon_vec.verify_polygon):
        got = verify(poly, corners, lo, scale, path)
        assert got == want or (near and got == 0)


def test_containment_agrees_on_a_fitting_and_a_crossing_polygon():
    cs = 30.0
    cells = (np.array([2, 2, 3]), np.array([1, 2, 2]))  # an L of three cells, n_rows = 5
    big = np.array([[0.0, 0.0], [150.0, 0.0], [150.0, 150.0], [0.0, 150.0]])
    tight = np.array([[30.0, 30.0], [90.0, 30.0], [90.0, 90.0], [30.0, 90.0]])  # touches
    for poly, inside in ((big, True), (tight, False)):
        assert polygon.contains_cells(poly, *cells, n_rows=5, cell_size_m=cs) is inside
    # by hand: a bow tie is not simple, a square is; a path through a corner is not clear
    assert not polygon.is_simple(np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    assert polygon.is_simple(big)
    assert not polygon.clear_of(big, np.array([[-10.0, -10.0], [0.0, 0.0]]))
    assert polygon.clear_of(big, np.array([[-10.0, -10.0], [-1.0, 200.0]]))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(4, 60))
def test_outside_distance_is_the_formula_on_every_point(seed, n):
    rng = np.random.default_rng(seed)
    q = polygon.simplify_ring(blob_ring(rng, n), 2.0)
    cs = float(rng.choice([27.631214202569755, 30.0, 11.0]))  # corners of 40-100 cells a side
    x, y = np.meshgrid(np.arange(int(4500 / cs), int(5600 / cs)) * cs,
                       np.arange(int(4500 / cs), int(5600 / cs)) * cs)
    pts = np.column_stack([x.ravel(), y.ravel()])
    pts = pts[rng.random(len(pts)) < 0.3]
    got = polygon.outside_distance(q, pts)
    # the same in any visiting order
    assert polygon.outside_distance(q, pts, rng.permutation(len(pts))) == got
    assert polygon.outside_distance(q, pts, compiled=False) == got  # the small grids' form
    scale = float(np.abs(q).max())
    k_idx, k_edges = polygon._outside_parts(q, pts, polygon.angular_order(pts), scale)
    v_idx, v_edges = polygon_vec.outside_parts(q, pts, scale)
    assert np.array_equal(k_idx, v_idx) and np.array_equal(k_edges, v_edges)
    # and, within rounding, the largest point-to-boundary distance over all outside points
    # (the vectorised formula's last bit depends on how many rows it is given)
    out = pts[~MplPath(q).contains_points(pts)]
    want = 0.0
    if len(out):
        a, ab = q, np.roll(q, -1, axis=0) - q
        best = np.full(len(out), np.inf)
        for k in range(len(a)):
            L2 = float(ab[k] @ ab[k])
            t = np.clip((out - a[k]) @ ab[k] / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(out))
            best = np.minimum(best, np.hypot(*(out - a[k] - t[:, None] * ab[k]).T))
        want = float(best.max())
    assert abs(got - want) <= 1e-12 * (1.0 + want)
    assert polygon.outside_distance(q, pts[:0]) == 0.0
    assert polygon.outside_distance(q, pts[:0], compiled=False) == 0.0


def blob_mask(rng: np.random.Generator, rows: int, cols: int) -> np.ndarray:
    yy, xx = np.mgrid[0:rows, 0:cols]
    m = np.zeros((rows, cols), dtype=bool)
    for _ in range(int(rng.integers(1, 6))):
        r, c, rad = rng.uniform(0, rows), rng.uniform(0, cols), rng.uniform(0.5, 25)
        ang = np.arctan2(yy - r, xx - c)
        m |= np.hypot(yy - r, xx - c) <= rad * (1 + 0.2 * np.sin(5 * ang + rng.uniform(0, 6)))
    m &= rng.random(m.shape) > 0.02  # holes
    m |= rng.random(m.shape) < 0.002  # lone cells
    return m


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6), tol=st.sampled_from([5.0, 30.0, 90.0]),
       budget=st.sampled_from([None, 20, 40]), with_path=st.booleans(),
       compiled=st.sampled_from([True, False, None]))
def test_fence_polygons_keep_their_contract(seed, tol, budget, with_path, compiled):
    """fence_polygons' promise, checked without its code: one polygon per 8-connected region
    of the mask (scipy's labels) but the skipped ones; each counter-clockwise, simple (exact),
    of at most max_vertices, holding every cell square of its region (matplotlib's
    point-in-path on the centres, and no edge meeting a square), clear of the path (exact);
    a skipped region only with a path. The kernels (large grids), the vectorised forms (small
    ones) and the choice by size give the same polygons."""
    rng = np.random.default_rng(seed)
    mask = blob_mask(rng, 110, 140)
    cs = 30.0
    path = None
    if with_path:  # a random polyline: it crosses some regions and passes near others
        path = np.column_stack([rng.uniform(0, 140 * cs, 6), rng.uniform(0, 110 * cs, 6)])
    kw = dict(cell_size_m=cs, tolerance_m=tol, max_vertices=40, max_total_vertices=budget,
              keep_clear_xy=path)
    got = fence.fence_polygons(mask, **kw, compiled=compiled)
    other = fence.fence_polygons(mask, **kw, compiled=not compiled)
    assert len(other.polygons_xy_m) == len(got.polygons_xy_m)
    for p, q in zip(got.polygons_xy_m, other.polygons_xy_m, strict=True):
        assert np.array_equal(p, q)
    labels, n_regions = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    assert len(got.polygons_xy_m) + got.skipped_regions == n_regions
    assert len(got.tolerances_m) == len(got.polygons_xy_m)
    # a region is left out where every candidate touched the path, or where a vertex budget
    # too small for all regions drove the tolerance up until its candidates failed
    assert path is not None or budget is not None or got.skipped_regions == 0
    rows = mask.shape[0]
    r, c = np.nonzero(mask)
    lab_of = labels[r, c]
    centres = np.column_stack([(c + 0.5) * cs, (rows - r - 0.5) * cs])
    covered = np.zeros(n_regions + 1, dtype=bool)
    for poly in got.polygons_xy_m:
        assert 3 <= len(poly) <= 40
        assert polygon.area2(poly) > 0  # counter-clockwise
        P = geo.exact(poly)
        assert geo.is_simple(P)
        if path is not None:
            assert geo.clear_of(P, geo.exact(path))
        inside = MplPath(poly).contains_points(centres)
        # the regions all of whose cells it holds (its own; a region in a hole of it too)
        whole = [lab for lab in np.unique(lab_of[inside]) if inside[lab_of == lab].all()]
        assert whole, "a polygon holds no whole region"
        covered[whole] = True
        # its own region's squares whole: no edge meets one (the centres are inside)
        assert any(not _edges_meet_squares(poly, c[lab_of == lab] * cs,
                                           (rows - 1 - r[lab_of == lab]) * cs, cs)
                   for lab in whole), "an edge cuts a cell of its region"
    # every region is held by a polygon but (at most) the skipped ones
    assert int((~covered[1:]).sum()) <= got.skipped_regions


def _edges_meet_squares(poly: np.ndarray, x0: np.ndarray, y0: np.ndarray, c: float) -> bool:
    """Does any polygon edge meet any closed square [x0, x0 + c] x [y0, y0 + c]? By clipping
    each edge's parameter range to the square's slabs (numpy, written here)."""
    a = poly[:, None, :]
    d = (np.roll(poly, -1, axis=0) - poly)[:, None, :]
    lo = np.stack([x0, y0], axis=-1)[None, :, :].astype(float)
    hi = lo + c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a, t_b = (lo - a) / d, (hi - a) / d
    flat = d == 0
    inside_slab = (a >= lo) & (a <= hi)
    t_lo = np.where(flat, np.where(inside_slab, -np.inf, np.inf), np.minimum(t_a, t_b))
    t_hi = np.where(flat, np.where(inside_slab, np.inf, -np.inf), np.maximum(t_a, t_b))
    t0 = np.maximum(0.0, t_lo.max(axis=-1))
    t1 = np.minimum(1.0, t_hi.min(axis=-1))
    return bool((t0 <= t1).any())
