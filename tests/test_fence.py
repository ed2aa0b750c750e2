"""The compiled fence kernels against what they replaced: matplotlib's point-in-path, scipy's
labelling / hole filling / erosion, and the vectorised geometry of the previous fence.py (kept
verbatim as the reference of tests/benchmarks/bench_fence.py; now mission/fence.py,
mission/polygon.py and mission/regions.py). Every comparison is exact."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath
from scipy import ndimage

from stealthplan.mission import fence, polygon, polygon_vec, regions

sys.path.insert(0, str(Path(__file__).resolve().parent / "benchmarks"))
import bench_fence as ref  # the previous implementation, verbatim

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
def test_simplify_ring_is_the_vectorised_douglas_peucker(seed, n, tol):
    ring = blob_ring(np.random.default_rng(seed), n)
    got, want = polygon.simplify_ring(ring, tol), ref.simplify_ring(ring, tol)
    assert got.shape == want.shape and np.array_equal(got, want)
    vec = polygon.simplify_ring(ring, tol, compiled=False)  # the small grids' form
    assert vec.shape == want.shape and np.array_equal(vec, want)
    assert np.array_equal(polygon.simplify_ring(ring[::-1], tol),
                          ref.simplify_ring(ring[::-1], tol))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 40), d=st.sampled_from([0.0, 1e-3, 7.5]))
def test_offset_ring_is_the_loop_version(seed, n, d):
    ring = polygon.simplify_ring(blob_ring(np.random.default_rng(seed), n), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        got, want = polygon.offset_ring(ring, d), ref.offset_ring(ring, d)
    assert got.shape == want.shape and np.array_equal(got, want, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 12), scale=st.sampled_from(SCALES))
def test_simplicity_clearance_and_containment_match_the_vectorised_forms(seed, n, scale):
    rng = np.random.default_rng(seed)
    poly = lattice_polygon(rng, n, 6) * scale  # collinear, touching and crossing edges occur
    assert polygon.is_simple(poly) == ref.is_simple(poly)
    path = lattice_polygon(rng, int(rng.integers(1, 6)), 6) * scale
    assert polygon.clear_of(poly, path) == ref.clear_of(poly, path)
    rows, cols = rng.integers(0, 6, 5), rng.integers(0, 6, 5)
    for cells in ((rows, cols), (rows[:1], cols[:1])):
        assert polygon.contains_cells(poly, *cells, n_rows=6, cell_size_m=scale) == \
            ref.contains_cells(poly, *cells, n_rows=6, cell_size_m=scale)
    # the whole verdict, compiled and vectorised (small grids), on the same inputs
    lo = np.ascontiguousarray(polygon.cell_lo(rows, cols, 6, scale))
    corners = polygon.cell_corners(lo, scale)
    want = 0
    if ref.is_simple(poly) and ref.contains_cells(poly, rows, cols, n_rows=6,
                                                   cell_size_m=scale):
        want = 2 if ref.clear_of(poly, path) else 1
    assert polygon.verify_polygon(poly, corners, lo, scale, path) == want
    assert polygon_vec.verify_polygon(poly, corners, lo, scale, path) == want


def test_containment_agrees_on_a_fitting_and_a_crossing_polygon():
    cs = 30.0
    cells = (np.array([2, 2, 3]), np.array([1, 2, 2]))  # an L of three cells, n_rows = 5
    big = np.array([[0.0, 0.0], [150.0, 0.0], [150.0, 150.0], [0.0, 150.0]])
    tight = np.array([[30.0, 30.0], [90.0, 30.0], [90.0, 90.0], [30.0, 90.0]])  # touches
    for poly, inside in ((big, True), (tight, False)):
        assert polygon.contains_cells(poly, *cells, n_rows=5, cell_size_m=cs) is inside
        assert ref.contains_cells(poly, *cells, n_rows=5, cell_size_m=cs) is inside


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(4, 60))
def test_outside_distance_is_the_previous_one_and_the_formula_on_every_point(seed, n):
    rng = np.random.default_rng(seed)
    q = polygon.simplify_ring(blob_ring(rng, n), 2.0)
    cs = float(rng.choice([27.631214202569755, 30.0, 11.0]))  # corners of 40-100 cells a side
    x, y = np.meshgrid(np.arange(int(4500 / cs), int(5600 / cs)) * cs,
                       np.arange(int(4500 / cs), int(5600 / cs)) * cs)
    pts = np.column_stack([x.ravel(), y.ravel()])
    pts = pts[rng.random(len(pts)) < 0.3]
    got = polygon.outside_distance(q, pts)
    # bitwise the previous implementation's, in any visiting order
    assert got == ref._outside_distance(q, pts)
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
def test_fence_polygons_are_the_previous_implementations(seed, tol, budget, with_path,
                                                         compiled):
    # the kernels (large grids), the vectorised forms (small ones) and the choice by size
    rng = np.random.default_rng(seed)
    mask = blob_mask(rng, 110, 140)
    cs = 30.0
    path = None
    if with_path:  # a random polyline: it crosses some regions and passes near others
        path = np.column_stack([rng.uniform(0, 140 * cs, 6), rng.uniform(0, 110 * cs, 6)])
    kw = dict(cell_size_m=cs, tolerance_m=tol, max_vertices=40, max_total_vertices=budget,
              keep_clear_xy=path)
    got = fence.fence_polygons(mask, **kw, compiled=compiled)
    want = ref._reference_fence_polygons(mask, **kw)
    assert got.skipped_regions == want.skipped_regions
    assert got.tolerances_m == want.tolerances_m
    assert len(got.polygons_xy_m) == len(want.polygons_xy_m)
    for p, q in zip(got.polygons_xy_m, want.polygons_xy_m, strict=True):
        assert np.array_equal(p, q)
