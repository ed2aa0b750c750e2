"""Scenario files (SPEC section 2): TOML -> frozen, validated dataclasses.

The only module that knows the file format. Every rule raises :class:`ScenarioError` naming
the file and the dotted key; unknown keys are rejected so that a typo is never silently
ignored.

Why one long module: it is the one place that knows the file format (SPEC section 2), so every
table's reader and rule lives here; splitting it per table would scatter the format.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..rcs import read_rcs_csv, reference_rcs_m2
from .keys import KEYS, doc_anchor, nearest, table_of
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
    TRAJECTORY_METHODS,
    AircraftSpec,
    FlightSpec,
    MissionSpec,
    PaperReading,
    Position,
    RadarSpec,
    Scenario,
    SearchSpec,
    TerrainSpec,
    TrajectorySpec,
    ZoneSpec,
    unsupported_altitude_frame,
)


class _Reader:
    """Typed access to one TOML table, tracking the dotted key for messages."""

    def __init__(self, data: Mapping[str, Any], prefix: str, file: str,
                 table: str | None = None) -> None:
        self.data = data
        self.prefix = prefix
        self.file = file
        self.used: set[str] = set()
        # the table's name in the key lists and the docs (a threats file's feature is read
        # as a [radar] table under its own prefix)
        self.table_name = table_of(prefix) if table is None else table
        # every key this table may hold: the listed ones and each one the reader asks about
        self.asked: set[str] = set(KEYS.get(self.table_name, ()))

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str, message: str) -> ScenarioError:
        return ScenarioError(message, file=self.file, key=self.key(name))

    def has(self, name: str) -> bool:
        self.asked.add(name)
        return name in self.data

    def unknown_first(self) -> None:
        """Raise for the first key of this table that is not a valid one (before a "missing"
        error: a misspelled key is named as what it is, with the nearest valid key)."""
        unknown = sorted(set(self.data) - self.used - self.asked)
        if unknown:
            raise self.unknown(unknown[0])

    def unknown(self, name: str) -> ScenarioError:
        what = "table" if isinstance(self.data.get(name), dict) else "key"
        guess = nearest(name, self.asked | self.used)
        hint = ""
        if guess is not None:
            hint = f"; did you mean [{self.key(guess)}]?" if what == "table" \
                else f"; did you mean {guess}?"
        table = self.table_name
        where = f"the [{table}] keys" if table else "the tables and keys"
        anchor = doc_anchor(table if table in KEYS else self.prefix)
        return self.fail(name, f"unknown {what}{hint} ({where}: {anchor})")

    def missing(self, name: str, message: str) -> ScenarioError:
        """A required key is absent: unless an unknown key (a misspelling) explains it."""
        self.unknown_first()
        return self.fail(name, message)

    def raw(self, name: str) -> Any:
        self.asked.add(name)
        self.used.add(name)
        return self.data[name]

    def number(self, name: str, default: float | None = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None,
               lt: float | None = None) -> float:
        if not self.has(name):
            if default is None:
                raise self.missing(name, "missing (a number is required)")
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(name, f"must be a number, got {_show(v)}")
        try:
            v = float(v)
        except OverflowError:  # an integer beyond the float range
            raise self.fail(name, f"must be finite, got a {len(str(abs(v)))}-digit integer"
                            ) from None
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {v}")
        if gt is not None and not v > gt:
            raise self.fail(name, f"must be > {_fmt(gt)}, got {_fmt(v)}")
        if ge is not None and not v >= ge:
            raise self.fail(name, f"must be >= {_fmt(ge)}, got {_fmt(v)}")
        if lt is not None and not v < lt:
            raise self.fail(name, f"must be < {_fmt(lt)}, got {_fmt(v)}")
        if le is not None and not v <= le:
            raise self.fail(name, f"must be <= {_fmt(le)}, got {_fmt(v)}")
        return v

    def optional_number(self, name: str, *, gt: float | None = None,
                        ge: float | None = None, le: float | None = None) -> float | None:
        if not self.has(name):
            return None
        return self.number(name, gt=gt, ge=ge, le=le)

    def integer(self, name: str, default: int, *, ge: int | None = None) -> int:
        if not self.has(name):
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(name, f"must be an integer, got {_show(v)}")
        if ge is not None and v < ge:
            raise self.fail(name, f"must be >= {ge}, got {v}")
        return int(v)

    def boolean(self, name: str, default: bool) -> bool:
        if not self.has(name):
            return default
        v = self.raw(name)
        if not isinstance(v, bool):
            raise self.fail(name, f"must be true or false, got {_show(v)}")
        return v

    def string(self, name: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str:
        if not self.has(name):
            if default is None:
                raise self.missing(name, "missing (a string is required)")
            return default
        v = self.raw(name)
        if not isinstance(v, str):
            raise self.fail(name, f"must be a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.fail(name, f"must be one of {', '.join(map(repr, choices))}, got {v!r}")
        return v

    def table(self, name: str) -> _Reader:
        v = self.raw(name)
        if not isinstance(v, dict):
            raise self.fail(name, f"must be a table, got {_show(v)}")
        return _Reader(v, f"{self.key(name)}.", self.file)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.unknown(unknown[0])


def _fmt(v: float) -> str:
    return f"{v:g}"


def _show(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return f"{type(v).__name__} {v!r}"


def _position(r: _Reader) -> Position:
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


def _terrain_files(r: _Reader, base: Path) -> list[Path]:
    """``terrain.file``: a string or a list of strings, each a path or a glob pattern
    (SPEC section 2), as the files it names (at least one)."""
    from ..terrain.mosaic import expand_terrain_files

    v = r.raw("file")
    if isinstance(v, str):
        patterns = [v]
    elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        patterns = list(v)
    else:
        raise r.fail("file", f"must be a string or a non-empty list of strings, got {_show(v)}")
    if not all(patterns):
        raise r.fail("file", "must not be empty")
    files, problem = expand_terrain_files(base, patterns)
    if problem is not None:
        raise r.fail("file", problem)
    return files


def _terrain(r: _Reader, base: Path) -> TerrainSpec:
    has_file, has_syn = r.has("file"), r.has("synthetic")
    if has_file == has_syn:
        r.unknown_first()
        raise r.fail("file", "give exactly one of 'file' or 'synthetic'")
    origin = None
    if r.has("origin"):
        o = r.table("origin")
        origin = _position(o)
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
            raise r.fail("size", f"must be [rows, cols] (two integers), got {_show(v)}")
        if min(v) < 2:
            raise r.fail("size", f"rows and cols must be >= 2, got {v}")
        size = (int(v[0]), int(v[1]))
    cell = r.number("cell_size_m", 30.0, gt=0.0, le=MAX_CELL_M)
    base_m = r.number("base_m", 200.0, ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    relief = r.number("relief_m", 500.0, ge=0.0, le=MAX_HEIGHT_M)
    r.finish()
    return TerrainSpec(synthetic=kind, seed=seed, size=size, cell_size_m=cell, origin=origin,
                       base_m=base_m, relief_m=relief)


def _flight(r: _Reader) -> FlightSpec:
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


def _radar(r: _Reader, index: int) -> RadarSpec:
    from ..radar import detection_range_m

    pos = _position(r)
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


def _objective(r: _Reader, spec: SearchSpec) -> SearchSpec:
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


def _search(r: _Reader) -> SearchSpec:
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


def _mission(r: _Reader) -> MissionSpec:
    tol = r.number("tolerance_m", 5.0, ge=MIN_TOLERANCE_M, le=MAX_DISTANCE_M)
    spacing = r.number("max_spacing_m", 1000.0, gt=0.0, le=MAX_DISTANCE_M)
    if spacing < tol:
        raise r.fail("max_spacing_m", f"must be >= tolerance_m ({_fmt(tol)}), got {_fmt(spacing)}")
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


def _aircraft(r: _Reader, base: Path) -> AircraftSpec:
    rcs = r.optional_number("rcs_m2", gt=0.0, le=1e9)
    path = None
    if r.has("rcs_table"):
        rel = r.string("rcs_table")
        path = (base / rel).resolve()
        if not path.is_file():
            raise r.fail("rcs_table", f"no such file: {rel}")
    r.finish()
    return AircraftSpec(rcs_m2=rcs, rcs_table=path)


def _signature(spec: AircraftSpec, radars: list[RadarSpec], source: str) -> AircraftSpec:
    """The table read (errors name the CSV) and sigma_ref reconciled across the aircraft and
    every eq. 7 radar (errors name the disagreeing key)."""
    table = read_rcs_csv(spec.rcs_table, nominal_m2=1.0) if spec.rcs_table else None
    ref = reference_rcs_m2(aircraft_m2=spec.rcs_m2, radar_m2=[rd.rcs_m2 for rd in radars],
                           table=table, source=source)
    if table is not None:
        table = table.with_nominal(ref)
    return AircraftSpec(rcs_m2=spec.rcs_m2, rcs_table=spec.rcs_table, table=table,
                        reference_rcs_m2=ref)


def _paper_reading(tr: _Reader) -> PaperReading:
    """The ``paper_*`` keys of ``[trajectory]`` (SPEC section 2), defaults from PaperReading."""
    d = PaperReading()
    return PaperReading(
        fit=tr.string("paper_fit", d.fit, PAPER_FITS),  # type: ignore[arg-type]
        parametrization=tr.string("paper_parametrization",  # type: ignore[arg-type]
                                  d.parametrization, PAPER_PARAMETRIZATIONS),
        vertices=tr.boolean("paper_vertices", d.vertices),
        smoothing_knots=tr.boolean("paper_smoothing_knots", d.smoothing_knots))


def parse_scenario(data: Mapping[str, Any], *, source: str, base_dir: Path) -> Scenario:
    """Validate a parsed TOML mapping into a :class:`Scenario`; paths relative to ``base_dir``."""
    r = _Reader(data, "", source)
    name = r.string("name", Path(source).stem)
    for required in ("terrain", "flight", "start", "goal"):
        if not r.has(required):
            raise r.missing(required, f"missing table [{required}] ({doc_anchor(required)})")
    terrain = _terrain(r.table("terrain"), base_dir)
    flight = _flight(r.table("flight"))
    start_r, goal_r = r.table("start"), r.table("goal")
    start, goal = _position(start_r), _position(goal_r)
    start_r.finish()
    goal_r.finish()
    radars: list[RadarSpec] = []
    if r.has("radar"):
        v = r.raw("radar")
        if not isinstance(v, list):
            raise r.fail("radar", "must be an array of tables ([[radar]])")
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise ScenarioError("must be a table", file=source, key=f"radar[{i}]")
            radars.append(_radar(_Reader(item, f"radar[{i}].", source), i))
    radars, zones, notes = _zones_and_threats(r, base_dir, radars)
    search = _search(r.table("search")) if r.has("search") else SearchSpec()
    mission = _mission(r.table("mission")) if r.has("mission") else MissionSpec()
    aircraft = _aircraft(r.table("aircraft"), base_dir) if r.has("aircraft") else AircraftSpec()
    aircraft = _signature(aircraft, radars, source)
    trajectory = TrajectorySpec()
    if r.has("trajectory"):
        tr = r.table("trajectory")
        trajectory = TrajectorySpec(
            method=tr.string("method", "fair", TRAJECTORY_METHODS),  # type: ignore[arg-type]
            paper=_paper_reading(tr))
        tr.finish()
    why = unsupported_altitude_frame(mission.autopilot, flight.altitude_frame)
    if why is not None:
        # checked here, not only when the items are built, so it fails before any work
        raise ScenarioError(why, file=source, key="flight.altitude_frame")
    if (terrain.file is None and terrain.origin is None
            and (start.is_geographic or goal.is_geographic
                 or any(rd.position.is_geographic for rd in radars)
                 or any(_zone_geographic(z) for z in zones))):
        raise ScenarioError("required: positions are given as lat/lon but synthetic terrain has "
                            "no geographic origin", file=source, key="terrain.origin")
    r.finish()
    return Scenario(name=name, source=source, terrain=terrain, flight=flight, start=start,
                    goal=goal, radars=tuple(radars), search=search, mission=mission,
                    aircraft=aircraft, trajectory=trajectory, zones=tuple(zones),
                    threat_notes=tuple(notes))


def _geo(lat: float, lon: float) -> Position:
    """A WGS84 position, longitude wrapped to [-180, 180) as :func:`_position` does."""
    return Position(lat_deg=lat, lon_deg=((lon + 180.0) % 360.0) - 180.0)


def _zone_geographic(z: ZoneSpec) -> bool:
    return (z.centre.is_geographic if z.centre is not None
            else any(v.is_geographic for v in z.vertices))


def _pair(r: _Reader, name: str, k: int, v: Any, local: bool) -> Position:
    key = f"{name}[{k}]"
    if isinstance(v, dict):
        pr = _Reader(v, f"{r.key(key)}.", r.file)
        pos = _position(pr)
        pr.finish()
        return pos
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)):
        raise r.fail(key, "must be a [lat, lon] pair of numbers (or [x_m, y_m] with frame = "
                     f"\"local\"), got {_show(v)}")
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
    return _geo(a, b)


def _band(r: _Reader) -> tuple[float | None, float | None]:
    floor = r.optional_number("floor_m", ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    ceiling = r.optional_number("ceiling_m", ge=-MAX_HEIGHT_M, le=MAX_HEIGHT_M)
    if floor is not None and ceiling is not None and not ceiling > floor:
        raise r.fail("ceiling_m", f"must be > floor_m ({_fmt(floor)}), got {_fmt(ceiling)}")
    return floor, ceiling


def _no_fly(r: _Reader, index: int, base: Path, notes: list[str]) -> list[ZoneSpec]:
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
            raise r.fail("polygon", f"must be an array of >= 3 [lat, lon] pairs, got {_show(v)}")
        verts = [_pair(r, "polygon", k, p, frame == "local") for k, p in enumerate(v)]
        if len(verts) > 3 and verts[0] == verts[-1]:
            verts = verts[:-1]  # a closed ring, as GIS tools write it
        if len(set(verts)) < 3:
            raise r.fail("polygon", "needs >= 3 distinct vertices")
        zones.append(ZoneSpec(name=name, vertices=tuple(verts), floor_m=floor,
                              ceiling_m=ceiling, key=key))
    elif kinds[0] == "circle":
        c = r.table("circle")
        centre = _position(c)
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


def _existing(r: _Reader, name: str, base: Path, suffixes: tuple[str, ...],
              value: Any = None) -> Path:
    rel = r.string(name) if value is None else value
    if not isinstance(rel, str) or not rel:
        raise r.fail(name, f"must be a file name, got {_show(rel)}")
    path = (base / rel).resolve()
    if path.suffix.lower() not in suffixes:
        raise r.fail(name, f"{rel}: not a supported file (one of {', '.join(suffixes)})")
    if not path.is_file():
        raise r.fail(name, f"no such file: {rel}")
    return path


def _threats(r: _Reader, base: Path, first_radar: int, notes: list[str]
             ) -> tuple[list[RadarSpec], list[ZoneSpec]]:
    from .threats import NUMBER_KEYS, SUFFIXES, Rename, parse_rename_target, read_threat_file

    files = r.raw("files") if r.has("files") else []
    if isinstance(files, str):
        files = [files]
    if not isinstance(files, list):
        raise r.fail("files", f"must be an array of file names, got {_show(files)}")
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


def _zones_and_threats(r: _Reader, base: Path, radars: list[RadarSpec]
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
            zones.extend(_no_fly(_Reader(item, f"no_fly[{i}].", r.file), i, base, notes))
    if r.has("threats"):
        more, zs = _threats(r.table("threats"), base, len(radars), notes)
        radars = [*radars, *more]
        zones.extend(zs)
    return radars, zones, notes


def _read_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    src = str(path)
    try:
        text = p.read_bytes()
    except FileNotFoundError:
        raise ScenarioError("no such file", file=src) from None
    except OSError as exc:
        raise ScenarioError(f"cannot read: {exc.strerror}", file=src) from None
    try:
        return tomllib.loads(text.decode("utf-8-sig"))  # a BOM (Windows editors) is fine
    except UnicodeDecodeError:
        raise ScenarioError("not UTF-8 text", file=src) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}", file=src) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (SPEC section 2)."""
    data = _read_toml(path)
    return parse_scenario(data, source=str(path), base_dir=Path(path).parent.resolve())


def load_radar_file(path: str | Path) -> tuple[RadarSpec, ...]:
    """Read a threats file: one or more ``[[radar]]`` tables as in a scenario (SPEC section
    4, ``replan --radar``), or a KML/KMZ/GeoJSON/GeoPackage/Shapefile/CSV whose points are
    radars (issue 26, :mod:`.threats`); ScenarioError names the file and the key."""
    from .threats import SUFFIXES, read_threat_file

    src = str(path)
    if Path(path).suffix.lower() in SUFFIXES:
        if not Path(path).is_file():
            raise ScenarioError("no such file", file=src)
        got = read_threat_file(Path(path), label=src, defaults={}, rename={})
        if not got.radars:
            raise ScenarioError("holds no point (a radar)", file=src)
        return got.radars
    r = _Reader(_read_toml(path), "", src, table="threats file")
    if not r.has("radar"):
        raise r.missing("radar", "missing: a threats file holds [[radar]] tables "
                        f"({doc_anchor('radar')})")
    v = r.raw("radar")
    if not isinstance(v, list) or not v:
        raise r.fail("radar", "must be a non-empty array of tables ([[radar]])")
    out: list[RadarSpec] = []
    for i, item in enumerate(v):
        if not isinstance(item, dict):
            raise ScenarioError("must be a table", file=src, key=f"radar[{i}]")
        spec = _radar(_Reader(item, f"radar[{i}].", src), i)
        if not spec.name or spec.name == f"radar {i + 1}":
            spec = RadarSpec(position=spec.position, detection_range_m=spec.detection_range_m,
                             height_agl_m=spec.height_agl_m, weight=spec.weight,
                             masking=spec.masking, name=f"{Path(src).stem} {i + 1}")
        out.append(spec)
    r.finish()
    return tuple(out)
