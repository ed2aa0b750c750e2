"""``mission.kml`` for Google Earth: the planned route, waypoints, radars, high-risk areas and
the no-fly zones (a folder, each with its source and band).

Written with the standard library's ElementTree (KML 2.2 is a few elements; a dependency would
not earn its place). Altitudes are absolute (AMSL) for the waypoint line when the mission flies
frame 0, relative to ground otherwise.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from .geojson import PathLayers
from .text import atomic_write_bytes

KML_NS = "http://www.opengis.net/kml/2.2"


def _coords(latlon: np.ndarray, alt: np.ndarray | None = None) -> str:
    a = np.asarray(latlon, dtype=np.float64).reshape(-1, 2)
    z = np.zeros(len(a)) if alt is None else np.asarray(alt, dtype=np.float64)
    return " ".join(f"{lon:.8f},{lat:.8f},{h:.2f}" for (lat, lon), h in zip(a, z, strict=True))


def _style(doc: ET.Element, sid: str, line: str | None = None, poly: str | None = None,
           width: float = 2.0) -> None:
    st = ET.SubElement(doc, "Style", id=sid)
    if line:
        ls = ET.SubElement(st, "LineStyle")
        ET.SubElement(ls, "color").text = line
        ET.SubElement(ls, "width").text = f"{width:g}"
    if poly:
        ps = ET.SubElement(st, "PolyStyle")
        ET.SubElement(ps, "color").text = poly


def _placemark(parent: ET.Element, name: str, style: str | None = None) -> ET.Element:
    pm = ET.SubElement(parent, "Placemark")
    ET.SubElement(pm, "name").text = name
    if style:
        ET.SubElement(pm, "styleUrl").text = f"#{style}"
    return pm


def to_element(layers: PathLayers) -> ET.Element:
    """The KML document element for ``layers``."""
    root = ET.Element("kml", xmlns=KML_NS)
    doc = ET.SubElement(root, "Document")
    ET.SubElement(doc, "name").text = layers.name or "stealthplan mission"
    _style(doc, "route", line="ff00ffff", width=3)       # KML colours are aabbggrr
    _style(doc, "grid", line="ffff8040", width=1.5)
    _style(doc, "risk", line="ff0000a0", poly="400000ff")
    absolute = layers.waypoint_frame in (0, 5)
    if layers.waypoints_latlon is not None and len(layers.waypoints_latlon) >= 2:
        pm = _placemark(doc, "waypoint route (what the autopilot flies)", "route")
        ls = ET.SubElement(pm, "LineString")
        ET.SubElement(ls, "altitudeMode").text = "absolute" if absolute else "relativeToGround"
        ET.SubElement(ls, "coordinates").text = _coords(
            layers.waypoints_latlon, np.asarray(layers.waypoint_alt_m or [0.0] *
                                                len(layers.waypoints_latlon)))
    if layers.grid_path_latlon is not None and len(layers.grid_path_latlon) >= 2:
        pm = _placemark(doc, "grid path (A*)", "grid")
        ls = ET.SubElement(pm, "LineString")
        ET.SubElement(ls, "tessellate").text = "1"
        ET.SubElement(ls, "coordinates").text = _coords(layers.grid_path_latlon)
    folder = ET.SubElement(doc, "Folder")
    ET.SubElement(folder, "name").text = "waypoints"
    if layers.waypoints_latlon is not None:
        for k, (lat, lon) in enumerate(np.asarray(layers.waypoints_latlon).reshape(-1, 2)):
            seq = layers.waypoint_seq[k] if layers.waypoint_seq else k
            pm = _placemark(folder, f"WP {seq}")
            pt = ET.SubElement(pm, "Point")
            ET.SubElement(pt, "coordinates").text = f"{lon:.8f},{lat:.8f},0"
    for name, pos in (("start", layers.start_latlon), ("goal", layers.goal_latlon)):
        if pos is not None:
            pm = _placemark(doc, name)
            ET.SubElement(ET.SubElement(pm, "Point"), "coordinates").text = \
                f"{pos[1]:.8f},{pos[0]:.8f},0"
    for r in layers.radars:
        pm = _placemark(doc, f"radar {r.name} (R_max {r.range_m:.0f} m)")
        ET.SubElement(ET.SubElement(pm, "Point"), "coordinates").text = \
            f"{r.lon_deg:.8f},{r.lat_deg:.8f},0"
    for k, poly in enumerate(layers.high_risk_polygons_latlon):
        ring = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        ring = np.vstack([ring, ring[:1]])
        pm = _placemark(doc, f"high-risk area {k + 1}", "risk")
        pg = ET.SubElement(pm, "Polygon")
        ET.SubElement(pg, "tessellate").text = "1"
        lr = ET.SubElement(ET.SubElement(pg, "outerBoundaryIs"), "LinearRing")
        ET.SubElement(lr, "coordinates").text = _coords(ring)
    if layers.zones:
        _style(doc, "no_fly", line="ff0000ff", poly="600000ff", width=2.5)
        zf = ET.SubElement(doc, "Folder")
        ET.SubElement(zf, "name").text = "no-fly zones"
        for z in layers.zones:
            ring = np.asarray(z.ring_latlon, dtype=np.float64).reshape(-1, 2)
            ring = np.vstack([ring, ring[:1]])
            pm = _placemark(zf, z.name, "no_fly")
            band = [f"{k} {v:g} m AMSL" for k, v in (("floor", z.floor_m),
                                                     ("ceiling", z.ceiling_m)) if v is not None]
            ET.SubElement(pm, "description").text = "; ".join(
                [f"source {z.source}" if z.source else "inline", *band])
            pg = ET.SubElement(pm, "Polygon")
            ET.SubElement(pg, "tessellate").text = "1"
            lr = ET.SubElement(ET.SubElement(pg, "outerBoundaryIs"), "LinearRing")
            ET.SubElement(lr, "coordinates").text = _coords(ring)
    return root


def write(path: str | os.PathLike[str], layers: PathLayers) -> None:
    """Write ``layers`` as KML 2.2 (atomically)."""
    root = to_element(layers)
    ET.indent(root)
    data = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")
    atomic_write_bytes(path, data + b"\n")
