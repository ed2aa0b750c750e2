"""zones.py (issue 26): the blocked cells are a superset of every cell that comes within the
track margin of a zone (hypothesis, against a distance written here), the band, and the exact
leg check."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from stealthplan.scenario.spec import Position, ZoneSpec
from stealthplan.zones import Zone, route_violations, zone_cells

CELL = 50.0
SHAPE = (40, 40)


def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.hypot(*(a + t[:, None] * ab - p).T)


def ring_dist(p: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """Distance of points from a polygon (0 inside): even-odd rule and edge distances."""
    d = np.full(len(p), np.inf)
    inside = np.zeros(len(p), dtype=bool)
    for i in range(len(ring)):
        a, b = ring[i], ring[(i + 1) % len(ring)]
        d = np.minimum(d, seg_dist(p, a, b))
        crosses = (a[1] > p[:, 1]) != (b[1] > p[:, 1])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x = a[0] + (p[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (p[:, 0] < x)
    return np.where(inside, 0.0, d)


coord = st.floats(-200.0, 2200.0)


@settings(max_examples=40, deadline=None)
@given(pts=st.lists(st.tuples(coord, coord), min_size=3, max_size=6),
       margin=st.floats(0.0, 120.0))
def test_unblocked_cells_keep_the_margin(pts: list[tuple[float, float]], margin: float) -> None:
    import shapely

    ring = np.asarray(pts)
    poly = shapely.Polygon(ring)
    assume(poly.is_valid and poly.area > 100.0)
    zone = Zone(spec=ZoneSpec(name="z"), ring_xy_m=ring)
    blocked = zone_cells(zone, shape=SHAPE, cell_size_m=CELL,
                         altitude_m=np.zeros(SHAPE), margin_m=margin)
    rows, cols = np.nonzero(~blocked)
    # points all over each free cell: corners, edge midpoints, centre
    offs = np.array([(u, v) for u in (0.0, 0.5, 1.0) for v in (0.0, 0.5, 1.0)]) * CELL
    x0 = cols * CELL
    y0 = (SHAPE[0] - rows - 1) * CELL
    p = (np.column_stack([x0, y0])[:, None, :] + offs[None]).reshape(-1, 2)
    assert (ring_dist(p, ring) >= margin - 1e-6).all()
    # and the mask is not everything: a cell more than margin + a cell diagonal away is free
    r, c = np.indices(SHAPE)
    centres = np.column_stack([((c + 0.5) * CELL).ravel(), ((SHAPE[0] - r - 0.5) * CELL).ravel()])
    far = ring_dist(centres, ring) > margin + 2.0 * CELL * math.sqrt(2.0)
    assert not blocked.ravel()[far].any()


def test_band_binds_only_where_the_altitude_is_in_it() -> None:
    ring = np.array([[500.0, 500.0], [1500.0, 500.0], [1500.0, 1500.0], [500.0, 1500.0]])
    alt = np.full(SHAPE, 600.0)
    alt[:, :20] = 300.0  # the west half flies low
    spec = ZoneSpec(name="band", vertices=tuple(Position(x_m=x, y_m=y) for x, y in ring),
                    floor_m=0.0, ceiling_m=400.0)
    blocked = zone_cells(Zone(spec=spec, ring_xy_m=ring), shape=SHAPE, cell_size_m=CELL,
                         altitude_m=alt, margin_m=25.0)
    assert blocked[:, :20].any() and not blocked[:, 20:].any()


def test_exact_leg_check_against_polygon_and_circle() -> None:
    square = Zone(spec=ZoneSpec(name="sq"),
                  ring_xy_m=np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]))
    circle = Zone(spec=ZoneSpec(name="c"), centre_xy_m=(500.0, 50.0), radius_m=40.0)
    leg = np.array([[-50.0, 120.0], [600.0, 120.0]])  # 20 m north of the square, 30 m of c
    got = route_violations(leg, (square, circle), margin_m=25.0)
    assert [(v.zone, round(v.distance_m, 6)) for v in got] == [("sq", 20.0)]
    assert route_violations(leg, (square, circle), margin_m=20.0) == []
    through = np.array([[50.0, -50.0], [50.0, 150.0]])
    assert route_violations(through, (square,), margin_m=0.0)[0].distance_m == 0.0


def test_row_blocks_give_the_same_cells(monkeypatch) -> None:
    import stealthplan.zones as zones_mod

    ring = np.array([[130.0, 170.0], [1700.0, 420.0], [1250.0, 1900.0], [300.0, 1400.0]])
    zone = Zone(spec=ZoneSpec(name="z"), ring_xy_m=ring)
    circle = Zone(spec=ZoneSpec(name="c"), centre_xy_m=(900.0, 900.0), radius_m=333.0)
    kw = dict(shape=SHAPE, cell_size_m=CELL, altitude_m=np.zeros(SHAPE), margin_m=30.0)
    whole = [zone_cells(z, **kw) for z in (zone, circle)]
    monkeypatch.setattr(zones_mod, "_BLOCK_CELLS", 7)  # a row or so per block
    assert all(np.array_equal(a, zone_cells(z, **kw)) for a, z in zip(whole, (zone, circle),
                                                                        strict=True))
    assert all(a.any() for a in whole)
