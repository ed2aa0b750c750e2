"""Threat and zone files (SPEC section 2, ``[threats] files`` and ``[[no_fly]] file``).

KML/KMZ (Google Earth: Placemarks in Folders, ExtendedData ``Data``/``SimpleData``,
MultiGeometry), GeoJSON, GeoPackage and ESRI Shapefile are read through GDAL's own drivers
(pyogrio; LIBKML for KML), every layer in order, reprojected to WGS84 from the layer's CRS;
CSV through the standard library (``lat``,``lon`` or ``x_m``,``y_m`` columns). Points become
:class:`RadarSpec`, polygons :class:`ZoneSpec` (the outer ring: a hole only excludes less).
Attributes named as the ``[[radar]]`` keys are validated by the same rules as the TOML
tables, so a file and the same radar written inline give the same spec; other attributes
(KML's ``description``, QGIS's ``fid``, ...) are ignored. Every error names the file, the
feature (its name, else its 1-based number) and the attribute.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ScenarioError
from .spec import EQ7_KEYS, RadarSpec, ZoneSpec

if TYPE_CHECKING:
    import shapely

#: Radar attributes a feature may carry (the ``[[radar]]`` keys but the position).
NUMBER_KEYS = ("detection_range_m", "height_agl_m", "weight", "position_sigma_m",
               "detection_range_sigma_m", "scan_period_s", "pfa", *EQ7_KEYS)
RADAR_KEYS = (*NUMBER_KEYS, "masking", "name")
#: Zone attributes a polygon may carry.
ZONE_KEYS = ("name", "floor_m", "ceiling_m")
#: Unit suffixes a ``rename`` target may use in place of ``_m`` (to metres).
UNITS_TO_M = {"m": 1.0, "km": 1000.0, "ft": 0.3048, "nmi": 1852.0, "mi": 1609.344}
VECTOR_SUFFIXES = (".kml", ".kmz", ".geojson", ".json", ".gpkg", ".shp")
SUFFIXES = (*VECTOR_SUFFIXES, ".csv")


@dataclass(frozen=True)
class Rename:
    """A crew's column mapped to a radar or zone key, times ``scale`` (to the key's unit)."""

    key: str
    scale: float = 1.0


def parse_rename_target(target: str) -> Rename | None:
    """``"detection_range_km"`` -> Rename("detection_range_m", 1000); None if unknown."""
    if target in RADAR_KEYS or target in ZONE_KEYS:
        return Rename(target)
    stem, _, unit = target.rpartition("_")
    key = f"{stem}_m"
    if unit in UNITS_TO_M and (key in NUMBER_KEYS or key in ZONE_KEYS):
        return Rename(key, UNITS_TO_M[unit])
    return None


@dataclass(frozen=True)
class ThreatFile:
    """What one file holds: its radars and zones in file order, then feature order."""

    radars: tuple[RadarSpec, ...]
    zones: tuple[ZoneSpec, ...]
    #: what was left out, and why ("file: feature: ..."), for report.json
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Feature:
    attrs: dict[str, Any]
    geometry: shapely.Geometry | None  # WGS84 lon/lat; None for CSV rows
    xy: tuple[str, float, float] | None  # CSV: ("geo", lat, lon) or ("local", x, y)
    number: int  # 1-based in the file


def _blank(v: Any) -> bool:
    if v is None:
        return True
    if isinstance(v, str):
        return not v.strip()
    if isinstance(v, float | np.floating):
        return bool(np.isnan(v))
    if isinstance(v, np.datetime64):
        return bool(np.isnat(v))
    return False


def _name_of(attrs: Mapping[str, Any], rename: Mapping[str, Rename]) -> str | None:
    """The feature's name: a column renamed to ``name``, else one called name (any case)."""
    for k, v in attrs.items():
        if k in rename and rename[k].key == "name" and not _blank(v):
            return str(v).strip()
    for k, v in attrs.items():
        if k.lower() == "name" and k not in rename and not _blank(v):
            return str(v).strip()
    return None


def _number(v: Any, scale: float, fail: Any) -> float:
    if isinstance(v, bool | np.bool_):
        raise fail(f"not a number: {v!r}")
    if isinstance(v, str):
        try:
            x = float(v.strip())
        except ValueError:
            raise fail(f"not a number: {v.strip()!r}") from None
    elif isinstance(v, int | float | np.integer | np.floating):
        x = float(v)
    else:
        raise fail(f"not a number: {v!r}")
    return x * scale


_TRUE = ("true", "yes", "1", "on")
_FALSE = ("false", "no", "0", "off")


def _boolean(v: Any, fail: Any) -> bool:
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer) and int(v) in (0, 1):
        return bool(v)
    if isinstance(v, str) and v.strip().lower() in _TRUE + _FALSE:
        return v.strip().lower() in _TRUE
    raise fail(f"not true/false: {v!r}")


def _typed(attrs: Mapping[str, Any], keys: Sequence[str], rename: Mapping[str, Rename],
           fail_for: Any) -> dict[str, Any]:
    """The feature's attributes named (or renamed) as ``keys``, typed as TOML would be."""
    out: dict[str, Any] = {}
    for col, v in attrs.items():
        if col in rename:
            target = rename[col]
        elif col in keys:
            target = Rename(col)
        elif col.lower() == "name" and "name" in keys and not any(
                r.key == "name" for r in rename.values()):
            target = Rename("name")
        else:
            continue
        if target.key not in keys or _blank(v):
            continue
        fail = fail_for(target.key)
        if target.key == "name":
            out["name"] = str(v).strip()
        elif target.key == "masking":
            out["masking"] = _boolean(v, fail)
        else:
            x = _number(v, target.scale, fail)
            if not math.isfinite(x):
                raise fail(f"not a finite number: {v!r}")
            out[target.key] = x
    return out


def _layers(path: Path, label: str) -> Iterator[tuple[str, dict[str, Any], bytes | None, str]]:
    """(layer, attributes, WKB, CRS) of every feature of every layer, in order."""
    import pyogrio
    import pyogrio.raw
    from pyogrio.errors import DataLayerError, DataSourceError

    try:
        layers = [str(n) for n, _ in pyogrio.list_layers(path)]
    except (DataSourceError, DataLayerError, OSError) as exc:
        raise ScenarioError(f"cannot read: {_first_line(exc)}", file=label) from None
    for layer in layers:
        try:
            meta, _, geoms, fields = pyogrio.raw.read(path, layer=layer)
        except (DataSourceError, DataLayerError, OSError) as exc:
            raise ScenarioError(f"layer {layer!r}: cannot read: {_first_line(exc)}",
                                file=label) from None
        names = [str(n) for n in meta["fields"]]
        crs = meta.get("crs")
        if geoms is None:
            continue
        for j, wkb in enumerate(geoms):
            attrs = {n: col[j] for n, col in zip(names, fields, strict=True)}
            yield layer, attrs, wkb, crs or ""


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _vector_features(path: Path, label: str) -> Iterator[_Feature]:
    import shapely

    from ..geodesy import wgs84_transform

    transforms: dict[str, Any] = {}
    for k, (layer, attrs, wkb, crs) in enumerate(_layers(path, label), start=1):
        geom = shapely.from_wkb(wkb) if wkb is not None else None
        if geom is not None and not geom.is_empty:
            if not crs:
                raise ScenarioError(f"layer {layer!r} has no coordinate reference system "
                                    "(a shapefile needs its .prj)", file=label)
            if crs not in transforms:
                try:
                    transforms[crs] = wgs84_transform(crs)
                except ValueError as exc:
                    raise ScenarioError(f"layer {layer!r}: unusable CRS {crs!r}: {exc}",
                                        file=label) from None
            tf = transforms[crs]
            if tf is not None:
                geom = shapely.transform(geom, tf)
        yield _Feature(attrs=attrs, geometry=geom, xy=None, number=k)


def _csv_features(path: Path, label: str, rename: Mapping[str, Rename]
                  ) -> Iterator[_Feature]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read: {_first_line(exc)}", file=label) from None
    lines = text.splitlines()
    try:  # a spreadsheet in a comma-decimal locale writes ';' (or tabs)
        dialect: type[csv.Dialect] | csv.Dialect = csv.Sniffer().sniff(
            lines[0] if lines else "", delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    rows = csv.DictReader(lines, dialect=dialect)
    cols = {c.strip().lower(): c for c in rows.fieldnames or ()}
    geo = "lat" in cols and "lon" in cols
    local = "x_m" in cols and "y_m" in cols
    if geo == local:
        raise ScenarioError("a threats CSV needs the columns lat,lon or x_m,y_m (one pair), "
                            f"got {', '.join(rows.fieldnames or ()) or 'none'}", file=label)
    a, b = (cols["lat"], cols["lon"]) if geo else (cols["x_m"], cols["y_m"])
    for k, row in enumerate(rows, start=1):
        attrs = {c.strip(): v for c, v in row.items() if c is not None and c not in (a, b)}
        who = _who(label, "row", _name_of(attrs, rename), k)
        vals = []
        for col in (a, b):
            v = row.get(col)
            if v is None or not v.strip():
                raise ScenarioError("missing", file=label, key=f"{who}: {col.strip()}")
            try:
                vals.append(float(v))
            except ValueError:
                raise ScenarioError(f"not a number: {v.strip()!r}", file=label,
                                    key=f"{who}: {col.strip()}") from None
        yield _Feature(attrs=attrs, geometry=None,
                       xy=("geo" if geo else "local", vals[0], vals[1]), number=k)


def _who(label: str, kind: str, name: str | None, number: int) -> str:
    return f'{kind} "{name}"' if name is not None else f"{kind} {number}"


def _parts(geom: shapely.Geometry) -> list[shapely.Geometry]:
    import shapely

    if geom.geom_type in ("MultiPoint", "MultiPolygon", "MultiLineString",
                          "GeometryCollection"):
        out: list[shapely.Geometry] = []
        for g in shapely.get_parts(geom):
            out.extend(_parts(g))
        return out
    return [geom]


def read_threat_file(path: Path, *, label: str, defaults: Mapping[str, Any],
                     rename: Mapping[str, Rename], first_radar: int = 0,
                     zones_only: bool = False) -> ThreatFile:
    """The radars and zones of one file (see the module docstring). ``label`` names it in
    messages and sources (as the scenario gave it); ``defaults`` fills missing radar keys;
    ``first_radar`` is how many radars come before (for default names); with
    ``zones_only`` (``[[no_fly]] file``) points are left out. Lines are left out, and so
    is a point beside polygons in one feature (a label pin); ``notes`` says so."""
    import shapely

    from . import tables
    from .table_reader import TableReader

    suffix = path.suffix.lower()
    kind = "placemark" if suffix in (".kml", ".kmz") else "feature"
    stem = Path(label).name
    if suffix == ".csv":
        if zones_only:
            raise ScenarioError("a CSV holds points (radars), not no-fly polygons; list it "
                                "under [threats] files", file=label)
        feats: Iterator[_Feature] = _csv_features(path, label, rename)
        kind = "row"
    else:
        feats = _vector_features(path, label)
    radars: list[RadarSpec] = []
    zones: list[ZoneSpec] = []
    notes: list[str] = []
    for f in feats:
        fname = _name_of(f.attrs, rename)
        who = _who(label, kind, fname, f.number)
        tag = fname if fname is not None else str(f.number)

        def fail_for(key: str, who: str = who) -> Any:
            return lambda msg: ScenarioError(msg, file=label, key=f"{who}: {key}")

        if f.xy is not None:
            points: list[tuple[str, float, float]] = [f.xy]
            polys: list[shapely.Geometry] = []
        else:
            if f.geometry is None or f.geometry.is_empty:
                notes.append(f"{label}: {who}: no geometry, ignored")
                continue
            parts = _parts(f.geometry)
            other = sorted({p.geom_type for p in parts if p.geom_type not in ("Point",
                                                                               "Polygon")})
            if other:
                notes.append(f"{label}: {who}: {' and '.join(other)} ignored (neither a "
                             "radar, a point, nor a no-fly zone, a polygon)")
            points = [("geo", p.y, p.x) for p in parts if p.geom_type == "Point"]
            polys = [p for p in parts if p.geom_type == "Polygon"]
            if points and polys:  # a zone's label pin (Google Earth MultiGeometry)
                notes.append(f"{label}: {who}: its point ignored beside its polygon(s)")
                points = []
        if points and zones_only:
            notes.append(f"{label}: {who}: a point in a no-fly file ignored (list the file "
                         "under [threats] files to make it a radar)")
            points = []
        for j, (frame, a, b) in enumerate(points):
            data: dict[str, Any] = dict(defaults)
            data.update(_typed(f.attrs, RADAR_KEYS, rename, fail_for))
            data.update({"lat": a, "lon": b} if frame == "geo" else {"x_m": a, "y_m": b})
            suffix_j = f" part {j + 1}" if len(points) > 1 else ""
            data["name"] = (f"{fname}{suffix_j}" if fname is not None
                            else f"{Path(stem).stem} {f.number}{suffix_j}")
            spec = tables.radar(TableReader(data, f"{who}: ", label, table="radar"),
                                first_radar + len(radars))
            radars.append(replace(spec, source=f"{stem}#{tag}{suffix_j}"))
        for j, poly in enumerate(polys):
            zattrs = _typed(f.attrs, ZONE_KEYS, rename, fail_for)
            suffix_j = f" part {j + 1}" if len(polys) > 1 else ""
            name = (f"{fname}{suffix_j}" if fname is not None
                    else f"{Path(stem).stem} {f.number}{suffix_j}")
            ring = np.asarray(poly.exterior.coords, dtype=np.float64)[:, :2]
            if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
                ring = ring[:-1]
            if len(np.unique(ring, axis=0)) >= 3 and not poly.is_valid:
                raise ScenarioError(f"no-fly zone {name!r} is not a simple polygon "
                                    f"({shapely.is_valid_reason(poly)})", file=label, key=who)
            if len(np.unique(ring, axis=0)) < 3 or poly.area <= 0.0:
                raise ScenarioError("degenerate polygon (fewer than 3 distinct vertices or "
                                    "no area)", file=label, key=who)
            floor, ceiling = zattrs.get("floor_m"), zattrs.get("ceiling_m")
            if floor is not None and ceiling is not None and not floor < ceiling:
                raise fail_for("ceiling_m")(f"must be > floor_m ({floor:g}), got {ceiling:g}")
            zones.append(ZoneSpec(
                name=name, vertices=tuple(tables.wgs84_position(float(la), float(lo))
                                for lo, la in ring),
                floor_m=floor, ceiling_m=ceiling, source=f"{stem}#{tag}{suffix_j}",
                key=f"{label}: {who}"))
    return ThreatFile(radars=tuple(radars), zones=tuple(zones), notes=tuple(notes))
