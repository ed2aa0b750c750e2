"""Scenario files (SPEC section 2): TOML -> frozen, validated dataclasses.

The only code that knows the file format, in three modules: this one reads the file and puts
the scenario together (and a threats file, ``replan --radar``); :mod:`.tables` holds one
reader per table; :mod:`.table_reader` the typed access to a table. Every rule raises
:class:`ScenarioError` naming the file and the dotted key; unknown keys are rejected so that a
typo is never silently ignored.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from . import tables
from .keys import doc_anchor
from .spec import (
    TRAJECTORY_METHODS,
    AircraftSpec,
    MissionSpec,
    RadarSpec,
    Scenario,
    SearchSpec,
    TrajectorySpec,
    unsupported_altitude_frame,
)
from .table_reader import TableReader


def parse_scenario(data: Mapping[str, Any], *, source: str, base_dir: Path) -> Scenario:
    """Validate a parsed TOML mapping into a :class:`Scenario`; paths relative to ``base_dir``."""
    r = TableReader(data, "", source)
    name = r.string("name", Path(source).stem)
    for required in ("terrain", "flight", "start", "goal"):
        if not r.has(required):
            raise r.missing(required, f"missing table [{required}] ({doc_anchor(required)})")
    terrain = tables.terrain(r.table("terrain"), base_dir)
    flight = tables.flight(r.table("flight"))
    start_r, goal_r = r.table("start"), r.table("goal")
    start, goal = tables.position(start_r), tables.position(goal_r)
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
            radars.append(tables.radar(TableReader(item, f"radar[{i}].", source), i))
    radars, zones, notes = tables.zones_and_threats(r, base_dir, radars)
    search = tables.search(r.table("search")) if r.has("search") else SearchSpec()
    mission = tables.mission(r.table("mission")) if r.has("mission") else MissionSpec()
    aircraft = (tables.aircraft(r.table("aircraft"), base_dir) if r.has("aircraft")
                else AircraftSpec())
    aircraft = tables.signature(aircraft, radars, source)
    trajectory = TrajectorySpec()
    if r.has("trajectory"):
        tr = r.table("trajectory")
        trajectory = TrajectorySpec(
            method=tr.string("method", "fair", TRAJECTORY_METHODS),  # type: ignore[arg-type]
            paper=tables.paper_reading(tr))
        tr.finish()
    why = unsupported_altitude_frame(mission.autopilot, flight.altitude_frame)
    if why is not None:
        # checked here, not only when the items are built, so it fails before any work
        raise ScenarioError(why, file=source, key="flight.altitude_frame")
    if (terrain.file is None and terrain.origin is None
            and (start.is_geographic or goal.is_geographic
                 or any(rd.position.is_geographic for rd in radars)
                 or any(tables.zone_geographic(z) for z in zones))):
        raise ScenarioError("required: positions are given as lat/lon but synthetic terrain has "
                            "no geographic origin", file=source, key="terrain.origin")
    r.finish()
    return Scenario(name=name, source=source, terrain=terrain, flight=flight, start=start,
                    goal=goal, radars=tuple(radars), search=search, mission=mission,
                    aircraft=aircraft, trajectory=trajectory, zones=tuple(zones),
                    threat_notes=tuple(notes))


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
    r = TableReader(_read_toml(path), "", src, table="threats file")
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
        spec = tables.radar(TableReader(item, f"radar[{i}].", src), i)
        if not spec.name or spec.name == f"radar {i + 1}":
            spec = RadarSpec(position=spec.position, detection_range_m=spec.detection_range_m,
                             height_agl_m=spec.height_agl_m, weight=spec.weight,
                             masking=spec.masking, name=f"{Path(src).stem} {i + 1}")
        out.append(spec)
    r.finish()
    return tuple(out)
