"""Writes the shapefiles of this folder (see README.md): the same radars and zones as
intel.kml, reprojected to UTM zone 16N (EPSG:32616) by pyproj and written by GDAL's ESRI
Shapefile driver through pyogrio, with DBF field names cut to 10 characters as ArcGIS and
QGIS must (hence ``range_km`` and ``height_ft``: the scenario maps them with ``rename``).

Run from the repository root: ``python3 tests/data/threats/make_fixtures.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyogrio.raw
import shapely
from pyproj import Transformer

HERE = Path(__file__).resolve().parent
UTM = "EPSG:32616"
TO_UTM = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)

RADARS = [("SR-1", 36.54686, -84.396649, 1.2, 12.0 / 0.3048),
          ("SR-2", 36.507196, -84.344186, 1.0, 15.0 / 0.3048)]
AIRBASE = [(36.540551, -84.383249), (36.513514, -84.372091), (36.522518, -84.349757),
           (36.540546, -84.360913)]


def utm(lat: float, lon: float) -> tuple[float, float]:
    x, y = TO_UTM.transform(lon, lat)
    return float(x), float(y)


def main() -> None:
    pts = [shapely.Point(*utm(la, lo)) for _, la, lo, _, _ in RADARS]
    pyogrio.raw.write(
        HERE / "sites_utm.shp", np.array(shapely.to_wkb(pts), dtype=object),
        [np.array([r[0] for r in RADARS], dtype=object),
         np.array([r[3] for r in RADARS]), np.array([r[4] for r in RADARS])],
        fields=["site", "range_km", "height_ft"], geometry_type="Point", crs=UTM,
        driver="ESRI Shapefile", encoding="UTF-8")
    poly = shapely.Polygon([utm(la, lo) for la, lo in AIRBASE])
    pyogrio.raw.write(
        HERE / "restricted_utm.shp", np.array([shapely.to_wkb(poly)], dtype=object),
        [np.array(["Airbase"], dtype=object)], fields=["name"], geometry_type="Polygon",
        crs=UTM, driver="ESRI Shapefile", encoding="UTF-8")


if __name__ == "__main__":
    main()
