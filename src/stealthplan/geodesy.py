"""Local metric frame: metres east/north of the terrain grid's south-west corner <-> WGS84.

The only module that imports pyproj. A frame is a metric CRS plus the CRS coordinates of the
local origin, so a UTM GeoTIFF keeps its own projection and an EPSG:4326 tile is planned in an
azimuthal equidistant projection centred on the area (distances true from the centre, and
within 0.1 % over a few hundred kilometres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Transformer

from .arrays import FloatArray
from .errors import TerrainError

WGS84_WKT = CRS.from_epsg(4326).to_wkt()


def aeqd_crs(lat_deg: float, lon_deg: float) -> CRS:
    """Azimuthal equidistant CRS on the WGS84 ellipsoid centred at (lat, lon)."""
    return CRS.from_proj4(
        f"+proj=aeqd +lat_0={lat_deg:.10f} +lon_0={lon_deg:.10f} +x_0=0 +y_0=0 "
        "+ellps=WGS84 +units=m +no_defs"
    )


def is_metric_projected(crs: CRS) -> bool:
    """True if ``crs`` is projected with both axes in metres."""
    if not crs.is_projected:
        return False
    units = {(ax.unit_name or "").lower() for ax in crs.axis_info}
    return units <= {"metre", "meter", "m"}


@dataclass(frozen=True)
class LocalFrame:
    """A metric CRS and the CRS coordinates (m) of the local origin (grid SW corner)."""

    crs_wkt: str
    x0_m: float = 0.0
    y0_m: float = 0.0

    @classmethod
    def centred(cls, lat_deg: float, lon_deg: float, *, x0_m: float = 0.0,
                y0_m: float = 0.0) -> LocalFrame:
        """Frame in an azimuthal equidistant projection centred at (lat, lon)."""
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 360.0):
            raise TerrainError(f"origin outside WGS84 range: lat={lat_deg}, lon={lon_deg}")
        return cls(aeqd_crs(lat_deg, lon_deg).to_wkt(), x0_m, y0_m)

    @cached_property
    def crs(self) -> CRS:
        return CRS.from_wkt(self.crs_wkt)

    @cached_property
    def _to_wgs84(self) -> Transformer:
        return Transformer.from_crs(self.crs, CRS.from_epsg(4326), always_xy=True)

    @cached_property
    def _from_wgs84(self) -> Transformer:
        return Transformer.from_crs(CRS.from_epsg(4326), self.crs, always_xy=True)

    def to_wgs84(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Local metres -> (lat_deg, lon_deg), longitudes in [-180, 180]."""
        x = np.asarray(x_m, dtype=np.float64) + self.x0_m
        y = np.asarray(y_m, dtype=np.float64) + self.y0_m
        lon, lat = self._to_wgs84.transform(x, y)
        lon = (np.asarray(lon, dtype=np.float64) + 180.0) % 360.0 - 180.0
        return np.asarray(lat, dtype=np.float64), lon

    def from_wgs84(
        self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """(lat_deg, lon_deg) -> local metres (x east, y north of the grid's SW corner)."""
        x, y = self._from_wgs84.transform(
            np.asarray(lon_deg, dtype=np.float64), np.asarray(lat_deg, dtype=np.float64)
        )
        return (np.asarray(x, dtype=np.float64) - self.x0_m,
                np.asarray(y, dtype=np.float64) - self.y0_m)

    def point_to_wgs84(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Scalar form of :meth:`to_wgs84`: (lat_deg, lon_deg)."""
        lat, lon = self.to_wgs84(x_m, y_m)
        return float(lat), float(lon)

    def point_from_wgs84(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """Scalar form of :meth:`from_wgs84`: (x_m, y_m)."""
        x, y = self.from_wgs84(lat_deg, lon_deg)
        return float(x), float(y)


def wgs84_transform(crs: str) -> Callable[[FloatArray], FloatArray] | None:
    """A function mapping (N, 2) coordinates of ``crs`` (any pyproj input: WKT, "EPSG:n")
    to (N, 2) WGS84 lon/lat degrees, or None when ``crs`` already is WGS84 lon/lat
    (threat files, SPEC section 2). ValueError if pyproj cannot use it."""
    try:
        src = CRS.from_user_input(crs)
    except Exception as exc:  # pyproj.exceptions.CRSError, a ValueError subclass or not
        raise ValueError(str(exc)) from None
    wgs84 = CRS.from_epsg(4326)
    if src.equals(wgs84, ignore_axis_order=True):
        return None
    tf = Transformer.from_crs(src, wgs84, always_xy=True)

    def apply(xy: FloatArray) -> FloatArray:
        lon, lat = tf.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([lon, lat])

    return apply
