"""The tables of a scenario file (SPEC section 2), one reader each: [terrain], [flight],
[start]/[goal] positions, [[radar]] (detection range or the eq. 7 parameters), [search],
[mission], [aircraft] (sigma_ref reconciled with the eq. 7 radars), the ``paper_*`` keys of
[trajectory], [[no_fly]] zones and [threats] files. Each takes a :class:`TableReader` and
returns the spec type; the whole file is put together by :mod:`.reader`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..rcs import read_rcs_csv, reference_rcs_m2
from .keys import doc_anchor
from .spec import (
    ALTITUDE_FRAMES,
    AUTOPILOTS,
    DEFAULT_MU_M,
    END_ACTIONS,
    EQ7_KEYS,
    MAX_CELL_M,
    MAX_DISTANCE_M,
    MAX_HEIGHT_M,
    MAX_SAMPLES,
    MAX_SCAN_PERIOD_S,
    MAX_WEIGHT,
    MIN_TOLERANCE_M,
    OBJECTIVES,
    PAPER_FITS,
    PAPER_PARAMETRIZATIONS,
    ROBUST_MODES,
    SYNTHETIC_KINDS,
    AircraftSpec,
    FlightSpec,
    MissionSpec,
    PaperReading,
    Position,
    RadarSpec,
    SearchSpec,
    TerrainSpec,
    ZoneSpec,
)
from .table_reader import TableReader, fmt_number, show_value


def position(r: TableReader) -> Position:
    """A position: lat/lon (longitude wrapped to [-180, 180)) or local x_m/y_m."""
    geo = r.has("lat") or r.has("lon")
    local = r.has("x_m") or r.has("y_m")
    if geo and local:
        raise r.fail("lat" if r.has("lat") else "lon",
                     "give either lat/lon or x_m/y_m, not both")
    if geo:
        lat = r.number("lat", ge=-90.0, le=90.0)
        lon = r.number("lon", ge=-180.0, le=360.0)
        return Position(lat_deg=lat, lon_deg=((lon + 180.0) % 360.0) - 180.0)
    if local:
        lim = MAX_DISTANCE_M
        return Position(x_m=r.number("x_m", ge=-lim, le=lim), y_m=r.number("y_m", ge=-lim, le=lim))
    r.unknown_first()
    raise ScenarioError("missing position: give lat and lon, or x_m and y_m "
                        f"({doc_anchor(r.prefix)})", file=r.file, key=r.prefix.rstrip("."))


def _terrain_files(r: TableReader, base: Path) -> list[Path]:
    """``terrain.file``: a string or a list of strings, each a path or a glob pattern
    (SPEC section 2), as the files it names (at least one)."""
    from ..terrain.mosaic import expand_terrain_files

    v = r.raw("file")
    if isinstance(v, str):
        patterns = [v]
    elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        patterns = list(v)
    else:
        raise r.fail("file", "must be a string or a non-empty list of strings, "
                     f"got {show_value(v)}")
    if not all(patterns):
        raise r.fail("file", "must not be empty")
    files, problem = expand_terrain_files(base, patterns)
    if problem is not None:
        raise r.fail("file", problem)
    return files


def terrain(r: TableReader, base: Path) -> TerrainSpec:
    """``[terrain]``: a DEM file (or files) or a synthetic surface; paths relative to ``base``."""
    has_file, has_syn = r.has("file"), r.has("synthetic")
    if has_file == has_syn:
        r.unknown_first()
        raise r.fail("file", "give exactly one of 'file' or 'synthetic'")
    origin = None
    if r.has("origin"):
        o = r.table("origin")
        origin = position(o)
        if not origin.is_geographic:
            raise o.fail("lat", "origin must be given as lat/lon")
        o.finish()
    if has_file:
        files = _terrain_files(r, base)
        cell = r.optional_number("cell_size_m", gt=0.0, le=MAX_CELL_M)
        spec = TerrainSpec(file=files[0], origin=origin, cell_size_m=cell or 0.0,
                           files=tuple(files) if len(files) > 1 else ())
        r.finish()
        return spec
    kind = r.string("synthetic", choices=SYNTHETIC_KINDS)
    seed = r.integer("seed", 0, ge=0)
    size = (200, 200)
    if r.has("size"):
        v = r.raw("size")
        if (not isinstance(v, list) or len(v) != 2
                or not all(isinstance(n, int) and not isinstance(n, bool) for n in v)):
            raise r.fail("size", f"must be [rows, cols] (two integers), got {show_value(v)}")
        if min(v) < 2:
            raise r.fail("size", f"rows and cols must be >= 2, got {v}")
        size = (int(v[0]), int(v[1]))
    cell = r.number("cell_size_m", 30.0, gt=0.0, le=MAX_CELL_M)
    base_m = r.number("base_m", 200.0, ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    relief = r.number("relief_m", 500.0, ge=0.0, le=MAX_HEIGHT_M)
    r.finish()
    return TerrainSpec(synthetic=kind, seed=seed, size=size, cell_size_m=cell, origin=origin,
                       base_m=base_m, relief_m=relief)


def flight(r: TableReader) -> FlightSpec:
    """``[flight]``: the threshold altitude, its frame, the speed, bank and wind."""
    threshold = r.number("threshold_altitude_m", ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    clearance = r.number("clearance_m", 30.0, ge=0.0, le=MAX_HEIGHT_M)
    frame = r.string("altitude_frame", "amsl", ALTITUDE_FRAMES)
    agl = r.optional_number("terrain_agl_m", gt=0.0, le=MAX_HEIGHT_M)
    if frame == "terrain" and agl is None:
        raise r.fail("terrain_agl_m", "required when altitude_frame = \"terrain\"")
    if frame != "terrain" and agl is not None:
        raise r.fail("terrain_agl_m", "only used with altitude_frame = \"terrain\"")
    speed = r.number("speed_mps", 25.0, gt=0.0, le=400.0)
    bank = r.number("max_bank_deg", 30.0, gt=0.0, lt=90.0)
    wind = r.number("wind_mps", 0.0, ge=0.0, le=400.0)
    wind_from = r.number("wind_from_deg", 0.0, ge=0.0, le=360.0)
    gust = r.number("gust_mps", 0.0, ge=0.0, le=400.0)
    if wind >= speed:
        raise r.fail("wind_mps", f"must be below speed_mps ({speed:g}): a wind as fast as the "
                     f"aircraft leaves no ground speed into it, got {wind:g}")
    if wind + gust >= speed:
        raise r.fail("gust_mps", f"wind_mps + gust_mps must be below speed_mps ({speed:g}), "
                     f"got {wind + gust:g}")
    r.finish()
    return FlightSpec(threshold_altitude_m=threshold, clearance_m=clearance,
                      altitude_frame=frame, terrain_agl_m=agl,  # type: ignore[arg-type]
                      speed_mps=speed, max_bank_deg=bank, wind_mps=wind,
                      wind_from_deg=wind_from, gust_mps=gust)


def radar(r: TableReader, index: int) -> RadarSpec:
    """One ``[[radar]]``: a detection range, or the eq. 7 parameters it is computed from."""
    from ..radar import detection_range_m

    pos = position(r)
    height = r.number("height_agl_m", 10.0, ge=0.0, le=MAX_HEIGHT_M)
    present = [k for k in EQ7_KEYS if r.has(k)]
    rcs_eq7: float | None = None
    if r.has("detection_range_m"):
        if present:
            raise r.fail(present[0], "give detection_range_m or the eq. 7 parameters, not both")
        rng = r.number("detection_range_m", gt=0.0, le=MAX_DISTANCE_M)
    elif present:
        missing = [k for k in EQ7_KEYS if not r.has(k)]
        if missing:
            raise r.missing(missing[0], "missing: the eq. 7 parameters need all of "
                         + ", ".join(EQ7_KEYS))
        vals = {k: r.number(k, gt=0.0) for k in EQ7_KEYS}
        rcs_eq7 = vals["rcs_m2"]
        rng = detection_range_m(**vals)
        if not (math.isfinite(rng) and 0 < rng <= MAX_DISTANCE_M):
            raise r.fail("power_w", f"eq. 7 gives an unusable detection range {rng:g} m "
                         f"(must be in (0, {MAX_DISTANCE_M:g}])")
    else:
        raise r.missing("detection_range_m", "missing: give detection_range_m or the eq. 7 "
                     "parameters (" + ", ".join(EQ7_KEYS) + ")")
    weight = r.number("weight", 1.0, ge=0.0, le=MAX_WEIGHT)
    masking = r.boolean("masking", True)
    name = r.string("name", f"radar {index + 1}")
    sigma_p = r.number("position_sigma_m", 0.0, ge=0.0, le=MAX_DISTANCE_M)
    sigma_r = r.number("detection_range_sigma_m", 0.0, ge=0.0, le=MAX_DISTANCE_M)
    period = r.number("scan_period_s", 10.0, gt=0.0, le=MAX_SCAN_PERIOD_S)
    pfa = r.number("pfa", 1e-6, gt=0.0, lt=1.0)
    r.finish()
    return RadarSpec(position=pos, detection_range_m=rng, height_agl_m=height, weight=weight,
                     masking=masking, name=name, position_sigma_m=sigma_p,
                     detection_range_sigma_m=sigma_r, scan_period_s=period, pfa=pfa,
                     rcs_m2=rcs_eq7)


def _objective(r: TableReader, spec: SearchSpec) -> SearchSpec:
    # a budget implies the detection objective; the exposure objective cannot keep one
    budget = None
    if r.has("p_detect_max"):
        budget = r.number("p_detect_max", gt=0.0, lt=1.0)
    objective = r.string("objective", "detection" if budget is not None else "exposure",
                         OBJECTIVES)
    if budget is not None and objective != "detection":
        raise r.fail("p_detect_max", 'needs objective = "detection" (the exposure objective '
                     "does not price P_detect)")
    mu = r.number("mu", DEFAULT_MU_M, gt=0.0, le=1e15)
    return replace(spec, objective=objective, mu=mu,  # type: ignore[arg-type]
                   p_detect_max=budget)


def search(r: TableReader) -> SearchSpec:
    """``[search]``: the cost weights, the robust mode and its draws, the objective."""
    spec = SearchSpec(
        w=r.number("w", 0.2, ge=0.0, le=1.0),
        risk_weight=r.number("risk_weight", 50.0, ge=0.0, le=MAX_WEIGHT),
        node_risk_weight=r.number("node_risk_weight", 1.0, ge=0.0, le=MAX_WEIGHT),
        high_risk_ratio=r.number("high_risk_ratio", 1.0, gt=0.0),
        robust=r.string("robust", "nominal", ROBUST_MODES),  # type: ignore[arg-type]
        samples=r.integer("samples", 32, ge=1),
        seed=r.integer("seed", 0, ge=0),
    )
    spec = _objective(r, spec)
    if spec.samples > MAX_SAMPLES:
        raise r.fail("samples", f"must be <= {MAX_SAMPLES} (draws are counted in 16 bits), "
                     f"got {spec.samples}")
    if spec.seed >= 2**128:
        raise r.fail("seed", f"must be < 2^128, got {spec.seed}")
    r.finish()
    return spec


def mission(r: TableReader) -> MissionSpec:
    """``[mission]``: waypoint tolerance and spacing, end action, autopilot, fence."""
    tol = r.number("tolerance_m", 5.0, ge=MIN_TOLERANCE_M, le=MAX_DISTANCE_M)
    spacing = r.number("max_spacing_m", 1000.0, gt=0.0, le=MAX_DISTANCE_M)
    if spacing < tol:
        raise r.fail("max_spacing_m", f"must be >= tolerance_m ({fmt_number(tol)}), "
                     f"got {fmt_number(spacing)}")
    spec = MissionSpec(
        tolerance_m=tol, max_spacing_m=spacing,
        end=r.string("end", "rtl", END_ACTIONS),  # type: ignore[arg-type]
        autopilot=r.string("autopilot", "ardupilot", AUTOPILOTS),  # type: ignore[arg-type]
        fence=r.boolean("fence", False),
        takeoff_alt_m=r.number("takeoff_alt_m", 30.0, gt=0.0, le=MAX_HEIGHT_M),
        track_margin_m=r.number("track_margin_m", 25.0, ge=0.0, le=MAX_DISTANCE_M),
    )
    r.finish()
    return spec


def aircraft(r: TableReader, base: Path) -> AircraftSpec:
    """``[aircraft]``: the RCS (m^2) or an RCS table file (read by ``signature``)."""
    rcs = r.optional_number("rcs_m2", gt=0.0, le=1e9)
    path = None
    if r.has("rcs_table"):
        rel = r.string("rcs_table")
        path = (base / rel).resolve()
        if not path.is_file():
            raise r.fail("rcs_table", f"no such file: {rel}")
    r.finish()
    return AircraftSpec(rcs_m2=rcs, rcs_table=path)


def signature(spec: AircraftSpec, radars: list[RadarSpec], source: str) -> AircraftSpec:
    """The table read (errors name the CSV) and sigma_ref reconciled across the aircraft and
    every eq. 7 radar (errors name the disagreeing key)."""
    table = read_rcs_csv(spec.rcs_table, nominal_m2=1.0) if spec.rcs_table else None
    ref = reference_rcs_m2(aircraft_m2=spec.rcs_m2, radar_m2=[rd.rcs_m2 for rd in radars],
                           table=table, source=source)
    if table is not None:
        table = table.with_nominal(ref)
    return AircraftSpec(rcs_m2=spec.rcs_m2, rcs_table=spec.rcs_table, table=table,
                        reference_rcs_m2=ref)


def paper_reading(tr: TableReader) -> PaperReading:
    """The ``paper_*`` keys of ``[trajectory]`` (SPEC section 2), defaults from PaperReading."""
    d = PaperReading()
    return PaperReading(
        fit=tr.string("paper_fit", d.fit, PAPER_FITS),  # type: ignore[arg-type]
        parametrization=tr.string("paper_parametrization",  # type: ignore[arg-type]
                                  d.parametrization, PAPER_PARAMETRIZATIONS),
        vertices=tr.boolean("paper_vertices", d.vertices),
        smoothing_knots=tr.boolean("paper_smoothing_knots", d.smoothing_knots))


def wgs84_position(lat: float, lon: float) -> Position:
    """A WGS84 position, longitude wrapped to [-180, 180) as :func:`position` does."""
    return Position(lat_deg=lat, lon_deg=((lon + 180.0) % 360.0) - 180.0)


def zone_geographic(z: ZoneSpec) -> bool:
    """Whether the zone is given in lat/lon (its centre, or any vertex)."""
    return (z.centre.is_geographic if z.centre is not None
            else any(v.is_geographic for v in z.vertices))


def _pair(r: TableReader, name: str, k: int, v: Any, local: bool) -> Position:
    key = f"{name}[{k}]"
    if isinstance(v, dict):
        pr = TableReader(v, f"{r.key(key)}.", r.file)
        pos = position(pr)
        pr.finish()
        return pos
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)):
        raise r.fail(key, "must be a [lat, lon] pair of numbers (or [x_m, y_m] with frame = "
                     f"\"local\"), got {show_value(v)}")
    a, b = float(v[0]), float(v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise r.fail(key, f"must be finite, got {v}")
    if local:
        if max(abs(a), abs(b)) > MAX_DISTANCE_M:
            raise r.fail(key, f"must be within +-{MAX_DISTANCE_M:g} m, got {v}")
        return Position(x_m=a, y_m=b)
    if not (-90.0 <= a <= 90.0 and -180.0 <= b <= 360.0):
        raise r.fail(key, f"latitude must be in [-90, 90] and longitude in [-180, 360], got {v}"
                     " (pairs are [lat, lon]; give frame = \"local\" for [x_m, y_m])")
    return wgs84_position(a, b)


def _band(r: TableReader) -> tuple[float | None, float | None]:
    floor = r.optional_number("floor_m", ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    ceiling = r.optional_number("ceiling_m", ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    if floor is not None and ceiling is not None and not ceiling > floor:
        raise r.fail("ceiling_m", f"must be > floor_m ({fmt_number(floor)}), "
                     f"got {fmt_number(ceiling)}")
    return floor, ceiling


def _no_fly(r: TableReader, index: int, base: Path, notes: list[str]) -> list[ZoneSpec]:
    from .threats import VECTOR_SUFFIXES, read_threat_file

    kinds = [k for k in ("polygon", "circle", "file") if r.has(k)]
    if len(kinds) != 1:
        raise r.fail(kinds[1] if len(kinds) > 1 else "polygon",
                     "give exactly one of polygon, circle or file")
    default_name = f"no_fly {index + 1}"
    name = r.string("name", default_name)
    frame = r.string("frame", "wgs84", ("wgs84", "local"))
    floor, ceiling = _band(r)
    key = r.prefix.rstrip(".")
    zones: list[ZoneSpec] = []
    if kinds[0] == "polygon":
        v = r.raw("polygon")
        if not isinstance(v, list) or len(v) < 3:
            raise r.fail("polygon", "must be an array of >= 3 [lat, lon] pairs, "
                         f"got {show_value(v)}")
        verts = [_pair(r, "polygon", k, p, frame == "local") for k, p in enumerate(v)]
        if len(verts) > 3 and verts[0] == verts[-1]:
            verts = verts[:-1]  # a closed ring, as GIS tools write it
        if len(set(verts)) < 3:
            raise r.fail("polygon", "needs >= 3 distinct vertices")
        zones.append(ZoneSpec(name=name, vertices=tuple(verts), floor_m=floor,
                              ceiling_m=ceiling, key=key))
    elif kinds[0] == "circle":
        c = r.table("circle")
        centre = position(c)
        radius = c.number("radius_m", gt=0.0, le=MAX_DISTANCE_M)
        c.finish()
        zones.append(ZoneSpec(name=name, centre=centre, radius_m=radius, floor_m=floor,
                              ceiling_m=ceiling, key=key))
    else:
        path = _existing(r, "file", base, VECTOR_SUFFIXES)
        got = read_threat_file(path, label=r.string("file"), defaults={}, rename={},
                               zones_only=True)
        notes.extend(got.notes)
        if not got.zones:
            raise r.fail("file", "holds no polygon")
        for z in got.zones:
            zones.append(replace(
                z, name=z.name if name == default_name else f"{name}: {z.name}",
                floor_m=z.floor_m if z.floor_m is not None else floor,
                ceiling_m=z.ceiling_m if z.ceiling_m is not None else ceiling))
    if kinds[0] != "file" and frame == "local" and kinds[0] == "circle":
        raise r.fail("frame", "only for polygon pairs (a circle names x_m/y_m itself)")
    r.finish()
    return zones


def _existing(r: TableReader, name: str, base: Path, suffixes: tuple[str, ...],
              value: Any = None) -> Path:
    rel = r.string(name) if value is None else value
    if not isinstance(rel, str) or not rel:
        raise r.fail(name, f"must be a file name, got {show_value(rel)}")
    path = (base / rel).resolve()
    if path.suffix.lower() not in suffixes:
        raise r.fail(name, f"{rel}: not a supported file (one of {', '.join(suffixes)})")
    if not path.is_file():
        raise r.fail(name, f"no such file: {rel}")
    return path


def _threats(r: TableReader, base: Path, first_radar: int, notes: list[str]
             ) -> tuple[list[RadarSpec], list[ZoneSpec]]:
    from .threats import NUMBER_KEYS, SUFFIXES, Rename, parse_rename_target, read_threat_file

    files = r.raw("files") if r.has("files") else []
    if isinstance(files, str):
        files = [files]
    if not isinstance(files, list):
        raise r.fail("files", f"must be an array of file names, got {show_value(files)}")
    defaults: dict[str, Any] = {}
    if r.has("defaults"):
        d = r.table("defaults")
        for k in sorted(d.data):
            if k in NUMBER_KEYS:
                defaults[k] = d.number(k)
            elif k == "masking":
                defaults[k] = d.boolean(k, True)
        d.finish()
    rename: dict[str, Rename] = {}
    if r.has("rename"):
        rn = r.table("rename")
        for col in sorted(rn.data):
            target = rn.string(col)
            mapped = parse_rename_target(target)
            if mapped is None:
                raise rn.fail(col, f"{target!r} is not a [[radar]] or zone key (e.g. "
                              "detection_range_m, or detection_range_km for kilometres)")
            rename[col] = mapped
    radars: list[RadarSpec] = []
    zones: list[ZoneSpec] = []
    for i, rel in enumerate(files):
        path = _existing(r, f"files[{i}]", base, SUFFIXES, rel)
        tf = read_threat_file(path, label=rel, defaults=defaults, rename=rename,
                              first_radar=first_radar + len(radars))
        radars.extend(tf.radars)
        zones.extend(tf.zones)
        notes.extend(tf.notes)
    r.finish()
    return radars, zones


def zones_and_threats(r: TableReader, base: Path, radars: list[RadarSpec]
                       ) -> tuple[list[RadarSpec], list[ZoneSpec], list[str]]:
    """``[[no_fly]]`` zones and ``[threats] files`` (SPEC section 2): the files' radars
    follow the [[radar]] tables, their zones the [[no_fly]] ones."""
    zones: list[ZoneSpec] = []
    notes: list[str] = []
    if r.has("no_fly"):
        v = r.raw("no_fly")
        if not isinstance(v, list):
            raise r.fail("no_fly", "must be an array of tables ([[no_fly]])")
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise ScenarioError("must be a table", file=r.file, key=f"no_fly[{i}]")
            zones.extend(_no_fly(TableReader(item, f"no_fly[{i}].", r.file), i, base, notes))
    if r.has("threats"):
        more, zs = _threats(r.table("threats"), base, len(radars), notes)
        radars = [*radars, *more]
        zones.extend(zs)
    return radars, zones, notes

