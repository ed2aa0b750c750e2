"""Hypothesis fuzzing of every reader: random mutations of valid files and random bytes.

Property: a reader either accepts the input or raises InputError naming the file (through
the CLI: exit 2 and exactly one ``stealthplan: error: FILE...`` line); never another
exception, never a traceback.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stealthplan.errors import InputError, ResourceError
from stealthplan.formats import read_mission
from stealthplan.rcs import read_rcs_csv
from stealthplan.scenario import load_scenario
from stealthplan.terrain import load_terrain_file
from stealthplan.vehicle.faults import load_script

FUZZ = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
GOLDEN = Path(__file__).parent / "data" / "golden"
PREFIX = "stealthplan: error: "

VALID: dict[str, Any] = {
    "name": "fuzz",
    "terrain": {"synthetic": "hills", "seed": 3, "size": [16, 16], "cell_size_m": 50.0,
                "origin": {"lat": 36.5, "lon": -84.4}},
    "flight": {"threshold_altitude_m": 2000.0, "clearance_m": 20.0, "speed_mps": 20.0,
               "max_bank_deg": 35.0},
    "start": {"x_m": 120.0, "y_m": 120.0},
    "goal": {"x_m": 680.0, "y_m": 690.0},
    "radar": [{"x_m": 400.0, "y_m": 400.0, "detection_range_m": 100.0, "height_agl_m": 10.0}],
    "search": {"w": 0.3},
    "mission": {"end": "rtl", "tolerance_m": 5.0},
}


# ------------------------------------------------------------------------------ tiny TOML writer

def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(doc: dict[str, Any]) -> str:
    """Top-level scalars, then each key as one inline value (valid TOML for any nesting)."""
    return "".join(f'"{k}" = {_toml_value(v)}\n' for k, v in doc.items())


# ------------------------------------------------------------------------------ mutations

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=10**300, max_value=10**301), st.floats(allow_nan=True),
    st.sampled_from([0.0, -1.0, 1e-300, 1e300, -1e300, 1e9, 2.0**60]),
    st.text(max_size=8), st.sampled_from(["hills", "terrain", "px4", "land", "none", ""]),
    st.lists(st.integers(-3, 100000), max_size=3),
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append((*prefix, i))
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    import copy

    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = draw(st.sampled_from(["delete", "rename", "replace", "replace", "table"]))
        if op == "delete" or (op == "rename" and isinstance(parent, list)):
            del parent[key]
        elif op == "rename":
            parent[key + draw(st.sampled_from(["_", "x", "s"]))] = parent.pop(key)
        elif op == "table":
            parent[key] = {"x": draw(st.integers(0, 9))}
        else:
            v = draw(scalars)
            if v is None:
                del parent[key]
            else:
                parent[key] = v
    return doc


# ------------------------------------------------------------------------------ properties

def _cli_error_or_ok(run_cli: Any, *args: Any, culprit: str) -> int:
    code, _, err = run_cli(*args)
    assert "Traceback" not in err, err
    if code == 0:
        return code
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert code in (2, 3), err
    assert lines[0].startswith(PREFIX), err
    if code == 2:
        assert culprit in lines[0], err
    return code


@FUZZ
@given(doc=mutated_scenarios())
def test_mutated_scenarios_through_cli(doc: dict[str, Any], run_cli: Any,
                                       tmp_path: Path) -> None:
    p = tmp_path / "mut.toml"
    p.write_text(dump_toml(doc))
    # sweep runs the reader, terrain, risk field and search: every scenario key is read
    _cli_error_or_ok(run_cli, "sweep", p, "--w", "0.5", "--format", "json", "--max-memory",
                     "64M", culprit="mut.toml")


@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_scenario(data: bytes, run_cli: Any, tmp_path: Path) -> None:
    p = tmp_path / "bytes.toml"
    p.write_bytes(data)
    code = _cli_error_or_ok(run_cli, "sweep", p, culprit="bytes.toml")
    assert code == 2  # random bytes are never a complete scenario


@FUZZ
@given(text=st.text(alphabet=st.sampled_from(list("[]=\"'{},.#\n ab_x0123456789-+einf")),
                    max_size=120))
def test_toml_like_noise(text: str, tmp_path: Path) -> None:
    p = tmp_path / "noise.toml"
    p.write_text(text)
    with pytest.raises(InputError) as info:
        load_scenario(p)
    assert info.value.file == str(p)


def _good_asc() -> str:
    vals = "\n".join(" ".join(str(100 + r + c) for c in range(4)) for r in range(4))
    return f"ncols 4\nnrows 4\nxllcorner 0\nyllcorner 0\ncellsize 50\n{vals}\n"


def _mutate_text(draw: st.DrawFn, text: str) -> str:
    chars = list(text)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["del", "ins", "sub", "cut", "dup"]))
        i = draw(st.integers(0, max(len(chars) - 1, 0)))
        if op == "del" and chars:
            del chars[i]
        elif op == "ins":
            chars.insert(i, draw(st.sampled_from(list("0123456789.-e nanif\n\t,#x\x00"))))
        elif op == "sub" and chars:
            chars[i] = draw(st.sampled_from(list("0123456789.-e nanif\n\t,x")))
        elif op == "cut":
            chars = chars[:i]
        elif op == "dup":
            chars = chars[:i] + chars[i:i + 20] + chars[i:]
    return "".join(chars)


@st.composite
def mutated_asc(draw: st.DrawFn) -> str:
    return _mutate_text(draw, _good_asc())


@FUZZ
@given(text=mutated_asc())
def test_mutated_asc(text: str, tmp_path: Path) -> None:
    p = tmp_path / "m.asc"
    p.write_text(text)
    try:
        t = load_terrain_file(p, origin=(36.5, -84.4), max_cells=100_000)
    except (InputError, ResourceError) as exc:
        assert str(p) in str(exc) and "\n" not in str(exc)
        return
    assert t.elevation_m.ndim == 2 and min(t.shape) >= 2
    assert math.isfinite(t.cell_size_m) and t.cell_size_m > 0
    assert np.isfinite(t.elevation_m).any()


@FUZZ
@given(data=st.binary(max_size=400), suffix=st.sampled_from([".npz", ".asc", ".tif"]))
def test_random_bytes_terrain(data: bytes, suffix: str, tmp_path: Path) -> None:
    p = tmp_path / f"r{suffix}"
    p.write_bytes(data)
    with pytest.raises(InputError) as info:
        load_terrain_file(p, origin=(36.5, -84.4), max_cells=100_000)
    assert info.value.file == str(p) and "\n" not in str(info.value)


arrays = st.one_of(
    st.floats(allow_nan=True), st.integers(-5, 5), st.text(max_size=3), st.booleans(),
    st.lists(st.floats(allow_nan=True), max_size=5),
    st.lists(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3), min_size=1, max_size=4),
    st.sampled_from([np.zeros((0, 3)), np.ones((2, 2, 2)), np.array(1 + 1j),
                     np.full((3, 3), np.nan), np.ones((3, 3), dtype=np.int8)]),
)


@FUZZ
@given(elev=arrays, cell=arrays, nodata=st.one_of(st.none(), arrays))
def test_fuzzed_npz_arrays(elev: Any, cell: Any, nodata: Any, tmp_path: Path) -> None:
    p = tmp_path / "f.npz"
    parts: dict[str, Any] = {"elevation_m": np.asarray(elev), "cell_size_m": np.asarray(cell)}
    if nodata is not None:
        parts["nodata"] = np.asarray(nodata)
    buf = io.BytesIO()
    np.savez(buf, **parts)
    p.write_bytes(buf.getvalue())
    try:
        t = load_terrain_file(p, origin=(36.5, -84.4), max_cells=100_000)
    except InputError as exc:
        assert exc.file == str(p) and "\n" not in str(exc)
        return
    assert t.elevation_m.dtype == np.float64 and min(t.shape) >= 2
    assert math.isfinite(t.cell_size_m) and t.cell_size_m > 0


# ------------------------------------------------------------------------------ mission files

@st.composite
def mutated_mission_text(draw: st.DrawFn) -> tuple[str, str]:
    name = draw(st.sampled_from(sorted(p.name for p in GOLDEN.iterdir()
                                       if p.suffix in (".plan", ".waypoints"))))
    return name, _mutate_text(draw, (GOLDEN / name).read_text())


@FUZZ
@given(case=mutated_mission_text())
def test_mutated_mission_files(case: tuple[str, str], tmp_path: Path) -> None:
    name, text = case
    p = tmp_path / name
    p.write_text(text)
    try:
        m = read_mission(p)
    except InputError as exc:
        assert exc.file == str(p) and "\n" not in str(exc)
        return
    assert all(-90 * 10**7 <= it.lat_e7 <= 90 * 10**7 for it in m.items if it.frame in (0, 3))


@FUZZ
@given(data=st.binary(max_size=300), suffix=st.sampled_from([".plan", ".waypoints"]))
def test_random_bytes_mission(data: bytes, suffix: str, tmp_path: Path) -> None:
    p = tmp_path / f"r{suffix}"
    p.write_bytes(data)
    with pytest.raises(InputError) as info:
        read_mission(p)
    assert info.value.file == str(p)


@pytest.mark.parametrize("content", [b"", b"{}", b"not json", b"\xff\xfe",
                                     b'{"fileType": "Plan", "version": 1}', b"[" * 50000])
def test_upload_rejects_bad_plan_before_connecting(content: bytes, run_cli: Any,
                                                   tmp_path: Path) -> None:
    p = tmp_path / "bad.plan"
    p.write_bytes(content)
    code, _, err = run_cli("upload", p, "--connect", "udpout:127.0.0.1:1", "--timeout", "1")
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(PREFIX + str(p)), err


# ------------------------------------------------------------------------------ rcs, fault scripts

@st.composite
def mutated_rcs(draw: st.DrawFn) -> str:
    base = "aspect_deg,bank_deg,rcs_m2\n" + "".join(
        f"{a},{b},{1 + a / 90 + b / 30}\n" for a in (0, 90, 180) for b in (0, 30))
    return _mutate_text(draw, base)


@FUZZ
@given(text=mutated_rcs())
def test_mutated_rcs_tables(text: str, tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text(text)
    try:
        t = read_rcs_csv(p)
    except InputError as exc:
        assert exc.file == str(p) and "\n" not in str(exc)
        return
    s = t.sigma(np.linspace(-360, 360, 13), np.linspace(-40, 40, 13))
    assert np.all(np.isfinite(s)) and np.all(s >= 0)


@st.composite
def fault_scripts(draw: st.DrawFn) -> str:
    keys = {"link": ["drop", "duplicate", "delay", "delay_s", "reorder", "oops"],
            "vehicle": ["max_items", "nack_at", "nack_code", "reboot_at", "reboot_s",
                        "legacy_requests", "silent", "storage", "corrupt_at", "oops"]}
    # values that TOML can hold and the script reader is meant to judge (the reader's
    # handling of >64-bit integers, non-UTF-8 bytes and list-valued nack_mission_type is
    # reported separately: vehicle/ is not ours to fix)
    vals = st.one_of(st.booleans(), st.integers(-5, 10**6), st.floats(allow_nan=True),
                     st.sampled_from(['"atomic"', '"in_place"', '"MAV_MISSION_DENIED"',
                                      '"nope"']))
    out = []
    for section, names in keys.items():
        out.append(f"[{section}]")
        for k in draw(st.lists(st.sampled_from(names), unique=True, max_size=4)):
            v = draw(vals)
            out.append(f"{k} = {v if isinstance(v, str) else _toml_value(v)}")
    return "\n".join(out) + "\n"


@FUZZ
@given(text=fault_scripts())
def test_fuzzed_fault_scripts(text: str, tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text(text)
    try:
        load_script(p)
    except InputError as exc:
        assert exc.file == str(p)
