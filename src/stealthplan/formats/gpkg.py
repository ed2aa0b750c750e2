"""``layers.gpkg``: the plan as a GeoPackage a GIS user opens in QGIS (issue 26).

Layers (EPSG:4326, written by GDAL's GPKG driver through pyogrio): ``route`` (the waypoint
line), ``waypoints`` (``seq``, ``alt_m``, ``frame``), ``radars`` (``name``, ``range_m``),
``coverage`` (the high-risk polygons), ``no_fly`` (``name``, ``floor_m``, ``ceiling_m``,
``source``), ``holds`` (the mission's loiter items: ``seq``, ``command``, ``radius_m``); a
layer with nothing in it is not written. Small on purpose: no spatial index
(a few features per layer), and the dense spline stays in path.geojson.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..arrays import FloatArray
from ..errors import InputError
from ..mission.items import (
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_UNLIM,
    MissionItem,
)
from .geojson import PathLayers, RadarMark, ZoneMark

CRS = "EPSG:4326"


def _lonlat(latlon: npt.ArrayLike) -> FloatArray:
    a = np.asarray(latlon, dtype=np.float64).reshape(-1, 2)
    return np.ascontiguousarray(a[:, ::-1])


def _layers(layers: PathLayers) -> list[tuple[str, str, list[Any], dict[str, Any]]]:
    import shapely

    out: list[tuple[str, str, list[Any], dict[str, Any]]] = []
    wps = layers.waypoints_latlon
    if wps is not None and len(wps) >= 2:
        out.append(("route", "LineString", [shapely.LineString(_lonlat(wps))],
                    {"name": np.array(["waypoint route"], dtype=object)}))
    if wps is not None and len(wps):
        n = len(wps)
        out.append(("waypoints", "Point", list(shapely.points(_lonlat(wps))), {
            "seq": np.array(layers.waypoint_seq or range(n), dtype=np.int32),
            "alt_m": np.array(layers.waypoint_alt_m or [np.nan] * n, dtype=np.float64),
            "frame": np.full(n, layers.waypoint_frame, dtype=np.int32)}))
    if layers.radars:
        out.append(("radars", "Point",
                    [shapely.Point(r.lon_deg, r.lat_deg) for r in layers.radars], {
                        "name": np.array([r.name for r in layers.radars], dtype=object),
                        "range_m": np.array([r.range_m for r in layers.radars])}))
    if layers.high_risk_polygons_latlon:
        polys = [shapely.Polygon(_lonlat(p)) for p in layers.high_risk_polygons_latlon]
        out.append(("coverage", "Polygon", polys, {
            "name": np.array([f"high-risk area {k + 1}" for k in range(len(polys))],
                             dtype=object)}))
    if layers.zones:
        zs = layers.zones
        out.append(("no_fly", "Polygon", [shapely.Polygon(_lonlat(z.ring_latlon)) for z in zs], {
            "name": np.array([z.name for z in zs], dtype=object),
            "floor_m": np.array([np.nan if z.floor_m is None else z.floor_m for z in zs]),
            "ceiling_m": np.array([np.nan if z.ceiling_m is None else z.ceiling_m for z in zs]),
            "source": np.array([z.source or "inline" for z in zs], dtype=object)}))
    return out


@dataclass(frozen=True)
class Hold:
    """A hold of the mission (a NAV_LOITER_* item): where, its seq, its command and radius."""

    lat_deg: float
    lon_deg: float
    seq: int
    command: str
    radius_m: float


def holds_of(items: Sequence[MissionItem]) -> tuple[Hold, ...]:
    """The loiter items of a mission list (the end hold, a rolling window's hold)."""
    names = {MAV_CMD_NAV_LOITER_UNLIM: "LOITER_UNLIM", MAV_CMD_NAV_LOITER_TURNS: "LOITER_TURNS",
             MAV_CMD_NAV_LOITER_TIME: "LOITER_TIME", MAV_CMD_NAV_LOITER_TO_ALT: "LOITER_TO_ALT"}
    out = []
    for it in items:
        if it.command in names:
            radius = it.param2 if it.command == MAV_CMD_NAV_LOITER_TO_ALT else it.param3
            out.append(Hold(it.lat_deg, it.lon_deg, it.seq, names[it.command], abs(radius)))
    return tuple(out)


def write(path: str | os.PathLike[str], layers: PathLayers, *,
          holds: Sequence[Hold] = ()) -> None:
    """Write ``layers`` (and ``holds``) as a GeoPackage (one GPKG layer per kind; see the
    module docstring). ``path`` is replaced if it exists (the caller writes inside an atomic
    directory)."""
    import pyogrio.raw
    import shapely

    p = Path(path)
    p.unlink(missing_ok=True)
    todo = _layers(layers)
    if holds:
        todo.append(("holds", "Point", [shapely.Point(h.lon_deg, h.lat_deg) for h in holds], {
            "seq": np.array([h.seq for h in holds], dtype=np.int32),
            "command": np.array([h.command for h in holds], dtype=object),
            "radius_m": np.array([h.radius_m for h in holds])}))
    for k, (name, gtype, geoms, fields) in enumerate(todo):
        pyogrio.raw.write(p, np.array(shapely.to_wkb(geoms), dtype=object),
                          list(fields.values()), fields=list(fields), layer=name,
                          geometry_type=gtype, crs=CRS, driver="GPKG", append=k > 0,
                          layer_options={"SPATIAL_INDEX": "NO"})


def read(path: str | os.PathLike[str]) -> PathLayers:
    """Read a file written by :func:`write` back into :class:`PathLayers` (the route layer is
    the waypoints')."""
    import pyogrio
    import pyogrio.raw
    import shapely
    from pyogrio.errors import DataSourceError

    name = str(path)
    try:
        names = [str(n) for n, _ in pyogrio.list_layers(path)]
    except DataSourceError as exc:
        raise InputError(f"cannot read: {exc}", file=name) from None
    got: dict[str, Any] = {}
    for layer in names:
        meta, _, geoms, cols = pyogrio.raw.read(path, layer=layer)
        fields = dict(zip((str(f) for f in meta["fields"]), cols, strict=True))
        got[layer] = ([shapely.from_wkb(g) for g in geoms], fields)

    def latlon(g: Any) -> FloatArray:
        xy = np.asarray(g.exterior.coords if g.geom_type == "Polygon" else g.coords)[:, :2]
        if g.geom_type == "Polygon":
            xy = xy[:-1]
        return np.ascontiguousarray(xy[:, ::-1])

    wps = seq = alt = None
    frame = 0
    if "waypoints" in got:
        gs, f = got["waypoints"]
        wps = np.array([[g.y, g.x] for g in gs]).reshape(-1, 2)
        seq = tuple(int(s) for s in f["seq"])
        alt = tuple(float(a) for a in f["alt_m"])
        frame = int(f["frame"][0]) if len(f["frame"]) else 0
    radars: tuple[RadarMark, ...] = ()
    if "radars" in got:
        gs, f = got["radars"]
        radars = tuple(RadarMark(g.y, g.x, float(r), str(n))
                       for g, r, n in zip(gs, f["range_m"], f["name"], strict=True))
    zones: tuple[ZoneMark, ...] = ()
    if "no_fly" in got:
        gs, f = got["no_fly"]
        zones = tuple(
            ZoneMark(str(n), latlon(g), None if np.isnan(lo) else float(lo),
                     None if np.isnan(hi) else float(hi), str(s))
            for g, n, lo, hi, s in zip(gs, f["name"], f["floor_m"], f["ceiling_m"],
                                       f["source"], strict=True))
    return PathLayers(
        name="", waypoints_latlon=wps, waypoint_seq=seq or (), waypoint_alt_m=alt or (),
        waypoint_frame=frame, radars=radars,
        high_risk_polygons_latlon=tuple(latlon(g) for g in got.get("coverage", ([], {}))[0]),
        zones=zones)
