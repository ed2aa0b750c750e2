"""LocalFrame round trips (hypothesis) and lat/lon vs x/y positions agreeing."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan.geodesy import LocalFrame, aeqd_crs

lats = st.floats(min_value=-84.0, max_value=84.0, allow_nan=False)
lons = st.floats(min_value=-180.0, max_value=180.0, allow_nan=False)
offsets = st.floats(min_value=-150_000.0, max_value=150_000.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(lats, lons, offsets, offsets)
def test_local_wgs84_round_trip_is_millimetre_exact(lat0, lon0, x, y) -> None:
    frame = LocalFrame.centred(lat0, lon0)
    lat, lon = frame.point_to_wgs84(x, y)
    x2, y2 = frame.point_from_wgs84(lat, lon)
    assert math.hypot(x2 - x, y2 - y) < 1e-3
    assert -180.0 <= lon <= 180.0


@settings(max_examples=100, deadline=None)
@given(lats, lons, offsets, offsets)
def test_aeqd_distance_from_centre_is_geodesic(lat0, lon0, x, y) -> None:
    from pyproj import Geod

    frame = LocalFrame.centred(lat0, lon0)
    lat, lon = frame.point_to_wgs84(x, y)
    _, _, dist = Geod(ellps="WGS84").inv(lon0, lat0, lon, lat)
    assert abs(dist - math.hypot(x, y)) < 1e-3 + 1e-9 * math.hypot(x, y)


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=1, max_value=60), st.booleans(),
       st.floats(0, 500_000), st.floats(0, 1_000_000))
def test_utm_frame_offsets(zone, north, x, y) -> None:
    from pyproj import CRS

    crs = CRS.from_epsg((32600 if north else 32700) + zone)
    x0, y0 = 300_000.0, (4_000_000.0 if north else 6_000_000.0)
    frame = LocalFrame(crs.to_wkt(), x0, y0)
    lat, lon = frame.point_to_wgs84(x, y)
    assert np.allclose(frame.point_from_wgs84(lat, lon), (x, y), atol=1e-3)


def test_antimeridian_and_high_latitude() -> None:
    for lat0, lon0 in ((0.0, 179.95), (-16.5, -179.9), (78.2, 15.6), (-77.8, 166.7)):
        frame = LocalFrame.centred(lat0, lon0)
        xs = np.array([-20_000.0, 0.0, 20_000.0])
        lat, lon = frame.to_wgs84(xs, xs * 0.5)
        assert np.all(np.abs(lon) <= 180.0)
        x2, y2 = frame.from_wgs84(lat, lon)
        assert np.allclose(x2, xs, atol=1e-3) and np.allclose(y2, xs * 0.5, atol=1e-3)


def test_crs_is_aeqd() -> None:
    crs = aeqd_crs(36.5, -84.4)
    assert crs.is_projected
    assert "Azimuthal Equidistant" in crs.to_wkt() or "aeqd" in crs.to_proj4()
