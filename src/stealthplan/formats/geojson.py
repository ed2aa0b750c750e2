"""``path.geojson``: the plan as an RFC 7946 FeatureCollection ([lon, lat] order, WGS84).

Features carry a ``name`` property: "grid_path" and "spline" (LineStrings), "waypoint"
(Points with ``seq``, ``alt_m``, ``frame``), "start" and "goal" (Points), "radar" (Points
with ``range_m``), "high_risk" (Polygons, exterior rings counter-clockwise, closed), and
"no_fly" (Polygons with ``label``, ``floor_m``, ``ceiling_m``, ``source``) where there are
zones.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ..arrays import FloatArray
from ..errors import InputError
from .text import atomic_write_bytes, read_text


@dataclass(frozen=True)
class RadarMark:
    """A radar site on the map: position (deg) and detection range R_max (m)."""

    lat_deg: float
    lon_deg: float
    range_m: float
    name: str = "radar"


@dataclass(frozen=True, eq=False)
class ZoneMark:
    """A no-fly zone on the map: its ring ((K, 2) lat/lon deg, not closed; a circle as a
    72-gon on it), its AMSL band (None: unbounded) and where it came from."""

    name: str
    ring_latlon: FloatArray
    floor_m: float | None = None
    ceiling_m: float | None = None
    source: str = ""


@dataclass(frozen=True, eq=False)
class PathLayers:
    """Everything path.geojson shows; (K, 2) arrays are lat, lon in degrees."""

    name: str = ""
    grid_path_latlon: FloatArray | None = None
    spline_latlon: FloatArray | None = None
    waypoints_latlon: FloatArray | None = None
    waypoint_seq: tuple[int, ...] = ()
    waypoint_alt_m: tuple[float, ...] = ()
    waypoint_frame: int = 0
    start_latlon: tuple[float, float] | None = None
    goal_latlon: tuple[float, float] | None = None
    radars: tuple[RadarMark, ...] = ()
    high_risk_polygons_latlon: tuple[FloatArray, ...] = field(default=())
    zones: tuple[ZoneMark, ...] = ()


def _lonlat(latlon: npt.ArrayLike) -> list[list[float]]:
    a = np.asarray(latlon, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(a)) or np.any(np.abs(a[:, 0]) > 90) or np.any(np.abs(a[:, 1]) > 180):
        raise ValueError("lat/lon must be finite and in range")
    return [[float(lon), float(lat)] for lat, lon in a]


def _ring_ccw(ring: list[list[float]]) -> list[list[float]]:
    if ring[0] != ring[-1]:
        ring = [*ring, ring[0]]
    area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring[:-1], ring[1:], strict=True))
    return ring if area2 >= 0 else ring[::-1]


def _feature(name: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": {"name": name, **props}}


def to_json(layers: PathLayers) -> dict[str, Any]:
    """The FeatureCollection for ``layers``."""
    feats: list[dict[str, Any]] = []
    for name, line in (("grid_path", layers.grid_path_latlon), ("spline", layers.spline_latlon)):
        if line is not None and len(line) >= 2:
            feats.append(_feature(name, {"type": "LineString", "coordinates": _lonlat(line)}))
    if layers.waypoints_latlon is not None:
        pts = _lonlat(layers.waypoints_latlon)
        seqs = layers.waypoint_seq or tuple(range(len(pts)))
        alts = layers.waypoint_alt_m or (math.nan,) * len(pts)
        if len(seqs) != len(pts) or len(alts) != len(pts):
            raise ValueError("waypoint_seq/waypoint_alt_m must match waypoints_latlon")
        for p, s, a in zip(pts, seqs, alts, strict=True):
            feats.append(_feature("waypoint", {"type": "Point", "coordinates": p}, seq=int(s),
                                  alt_m=None if math.isnan(a) else float(a),
                                  frame=layers.waypoint_frame))
    for name, pt in (("start", layers.start_latlon), ("goal", layers.goal_latlon)):
        if pt is not None:
            feats.append(_feature(name, {"type": "Point", "coordinates": _lonlat([pt])[0]}))
    for r in layers.radars:
        feats.append(_feature("radar", {"type": "Point",
                                        "coordinates": _lonlat([(r.lat_deg, r.lon_deg)])[0]},
                              range_m=float(r.range_m), label=r.name))
    for poly in layers.high_risk_polygons_latlon:
        feats.append(_feature("high_risk", {"type": "Polygon",
                                            "coordinates": [_ring_ccw(_lonlat(poly))]}))
    for z in layers.zones:
        feats.append(_feature("no_fly", {"type": "Polygon",
                                         "coordinates": [_ring_ccw(_lonlat(z.ring_latlon))]},
                              label=z.name, floor_m=z.floor_m, ceiling_m=z.ceiling_m,
                              source=z.source))
    return {"type": "FeatureCollection", "name": layers.name, "features": feats}


def write(path: str | os.PathLike[str], layers: PathLayers) -> None:
    """Write ``layers`` as GeoJSON (atomically)."""
    # compact: indent= forces Python's pure encoder, 3x slower on an SRTM-sized route
    text = json.dumps(to_json(layers), separators=(",", ":"), allow_nan=False) + "\n"
    atomic_write_bytes(path, text.encode("utf-8"))


# --------------------------------------------------------------------------- reading

def _coords(v: Any, *, file: str, key: str) -> list[tuple[float, float]]:
    if not isinstance(v, list):
        raise InputError("expected an array of positions", file=file, key=key)
    out = []
    for k, pos in enumerate(v):
        if (not isinstance(pos, list) or len(pos) not in (2, 3)
                or any(isinstance(c, bool) or not isinstance(c, int | float) for c in pos)):
            raise InputError("expected [lon, lat]", file=file, key=f"{key}[{k}]")
        lon, lat = float(pos[0]), float(pos[1])
        if not (math.isfinite(lon) and math.isfinite(lat)) or abs(lat) > 90 or abs(lon) > 180:
            raise InputError(f"position out of range: {pos}", file=file, key=f"{key}[{k}]")
        out.append((lat, lon))
    return out


def _optional_number(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def read(path: str | os.PathLike[str]) -> PathLayers:
    """Read a file written by :func:`write` back into :class:`PathLayers`."""
    name = str(path)
    try:
        root = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", file=name, key=f"line {exc.lineno}") from None
    if not isinstance(root, dict) or root.get("type") != "FeatureCollection":
        raise InputError("expected a FeatureCollection", file=name, key="type")
    feats = root.get("features")
    if not isinstance(feats, list):
        raise InputError("expected an array", file=name, key="features")
    got: dict[str, Any] = {"waypoints": [], "seq": [], "alt": [], "radars": [], "polys": [],
                           "zones": []}
    frame = 0
    for k, f in enumerate(feats):
        key = f"features[{k}]"
        if not isinstance(f, dict) or not isinstance(f.get("geometry"), dict) \
                or not isinstance(f.get("properties"), dict):
            raise InputError("expected a Feature with geometry and properties", file=name, key=key)
        g, props = f["geometry"], f["properties"]
        kind, what = g.get("type"), props.get("name")
        c = g.get("coordinates")
        ckey = f"{key}.geometry.coordinates"
        if kind == "LineString" and what in ("grid_path", "spline"):
            got[what] = np.array(_coords(c, file=name, key=ckey))
        elif kind == "Point" and what in ("waypoint", "start", "goal", "radar"):
            (pt,) = _coords([c], file=name, key=ckey)
            if what == "waypoint":
                got["waypoints"].append(pt)
                got["seq"].append(int(props.get("seq", len(got["seq"]))))
                alt = props.get("alt_m")
                got["alt"].append(math.nan if alt is None else float(alt))
                frame = int(props.get("frame", 0))
            elif what == "radar":
                rng = props.get("range_m")
                if isinstance(rng, bool) or not isinstance(rng, int | float):
                    raise InputError("expected a number", file=name,
                                     key=f"{key}.properties.range_m")
                got["radars"].append(RadarMark(pt[0], pt[1], float(rng),
                                               str(props.get("label", "radar"))))
            else:
                got[what] = pt
        elif kind == "Polygon" and what in ("high_risk", "no_fly"):
            if not isinstance(c, list) or not c:
                raise InputError("expected rings", file=name, key=ckey)
            ring = _coords(c[0], file=name, key=f"{ckey}[0]")
            if len(ring) < 4 or ring[0] != ring[-1]:
                raise InputError("a ring needs >= 4 positions, first == last", file=name,
                                 key=f"{ckey}[0]")
            if what == "no_fly":
                lo, hi = (_optional_number(props.get(b)) for b in ("floor_m", "ceiling_m"))
                got["zones"].append(ZoneMark(
                    str(props.get("label", "")), np.array(ring[:-1]), floor_m=lo,
                    ceiling_m=hi, source=str(props.get("source", ""))))
            else:
                got["polys"].append(np.array(ring[:-1]))
        else:
            raise InputError(f"unexpected feature {what!r} of type {kind!r}", file=name, key=key)
    wps = np.array(got["waypoints"]).reshape(-1, 2) if got["waypoints"] else None
    return PathLayers(
        name=str(root.get("name", "")), grid_path_latlon=got.get("grid_path"),
        spline_latlon=got.get("spline"), waypoints_latlon=wps,
        waypoint_seq=tuple(got["seq"]), waypoint_alt_m=tuple(got["alt"]),
        waypoint_frame=frame, start_latlon=got.get("start"), goal_latlon=got.get("goal"),
        radars=tuple(got["radars"]), high_risk_polygons_latlon=tuple(got["polys"]),
        zones=tuple(got["zones"]))
