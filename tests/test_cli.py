"""The CLI end to end on small scenarios: files of SPEC section 4, report keys, atomicity."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from conftest import BASE_SCENARIO, RADARS

REPORT_KEYS = {
    "search": {"w", "explored_nodes", "path_cost", "path_length_m"},
    "trajectory": {"length_m", "exposure", "straight_line_exposure", "min_turn_radius_m",
                   "required_turn_radius_m", "max_terrain_under_path_m", "intrudes_high_risk"},
    "mission": {"items", "frame", "altitude_m"},
    "timings_s": {"terrain", "risk", "search", "trajectory", "export"},
}


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from stealthplan.cli import main

    d = tmp_path_factory.mktemp("plan")
    sc = d / "s.toml"
    sc.write_text(BASE_SCENARIO + RADARS)
    out = d / "out"
    assert main(["plan", str(sc), "--out", str(out), "--save-fields", "-q"]) == 0
    return sc, out


def test_plan_writes_every_file(planned: tuple[Path, Path]) -> None:
    _, out = planned
    names = {p.name for p in out.iterdir()}
    assert {"mission.waypoints", "mission.plan", "path.geojson", "report.json", "plot.png",
            "fields.npz", "fields.tif"} <= names
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".out.")]


def test_report_has_spec_keys(planned: tuple[Path, Path]) -> None:
    _, out = planned
    report = json.loads((out / "report.json").read_text())
    assert report["scenario"] == "t"
    for part, keys in REPORT_KEYS.items():
        assert keys <= set(report[part]), (part, keys - set(report[part]))
    t = report["trajectory"]
    assert t["intrudes_high_risk"] is False
    assert t["max_terrain_under_path_m"] <= 560.0 - 20.0 + 1e-6
    assert report["search"]["explored_nodes"] > 0
    assert report["mission"]["frame"] == 0 and report["mission"]["altitude_m"] == 560.0
    # end = "rtl" (the default): the unplanned straight way home is assessed
    assert report["mission"]["rtl_leg_intrudes_high_risk"] is False
    assert report["mission"]["rtl_leg_exposure"] > 0
    assert report["trajectory"]["track_margin_m"] == 25.0
    # every exposure (eq. 9, a length) also under a name with its unit
    exposures = [k for k in report["trajectory"] if "exposure" in k and not k.endswith("_m")]
    assert {"exposure", "straight_line_exposure", "grid_path_exposure"} <= set(exposures)
    for k in exposures:
        assert report["trajectory"][f"{k}_m"] == report["trajectory"][k]
    assert report["mission"]["rtl_leg_exposure_m"] == report["mission"]["rtl_leg_exposure"]


def test_summary_line_gives_every_figure_its_unit(write_scenario, run_cli,
                                                  tmp_path: Path) -> None:
    import re

    code, _, err = run_cli("plan", write_scenario(BASE_SCENARIO + RADARS), "--out",
                           tmp_path / "o", "--no-plot")
    assert code == 0, err
    line = next(x for x in err.splitlines() if "nodes explored" in x)
    figures = re.findall(r"(?<![\w.])(-?\d[\d.]*(?:e[+-]?\d+)?) (\w+)", line)
    assert len(figures) == 6, line
    units = [u for _, u in figures]
    assert units == ["nodes", "km", "km", "km", "m", "mission"], line
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert float(figures[4][0]) == pytest.approx(report["trajectory"]["exposure_m"], rel=1e-2)


def test_waypoints_load_in_pymavlink(planned: tuple[Path, Path]) -> None:
    _, out = planned
    report = json.loads((out / "report.json").read_text())
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out / "mission.waypoints"))
    assert n == report["mission"]["items"]
    home = loader.wp(0)
    assert home.seq == 0 and abs(home.x - 36.5) < 0.1
    nav = [loader.wp(i) for i in range(1, n) if loader.wp(i).command == 16]
    assert nav and all(w.frame == 0 and w.z == pytest.approx(560.0) for w in nav)


def test_fields_npz_matches_spec(planned: tuple[Path, Path]) -> None:
    _, out = planned
    with np.load(out / "fields.npz") as f:
        assert set(f.files) == {"elevation_m", "flyable", "rho", "visible", "transform",
                                "crs_wkt"}
        rows, cols = f["elevation_m"].shape
        assert (rows, cols) == (60, 60)
        assert f["visible"].shape == (2, rows, cols) and f["visible"].dtype == bool
        assert f["flyable"].shape == (rows, cols)
        assert tuple(f["transform"]) == (0.0, 50.0, 0.0, 3000.0, 0.0, -50.0)
        assert "PROJCRS" in str(f["crs_wkt"]) or "PROJCS" in str(f["crs_wkt"])


def test_geojson_is_rfc7946(planned: tuple[Path, Path]) -> None:
    _, out = planned
    gj = json.loads((out / "path.geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    coords = [c for f in gj["features"] if f["geometry"]["type"] == "LineString"
              for c in f["geometry"]["coordinates"]]
    assert coords
    lon, lat = np.array(coords)[:, 0], np.array(coords)[:, 1]
    assert np.all((lon > -84.5) & (lon < -84.3)) and np.all((lat > 36.45) & (lat < 36.6))


def test_sweep_formats(write_scenario, run_cli) -> None:
    sc = write_scenario(BASE_SCENARIO + RADARS)
    code, out, _ = run_cli("sweep", sc, "--w", "0,0.5,1", "--format", "json")
    assert code == 0
    rows = json.loads(out)
    assert [r["w"] for r in rows] == [None, 0.0, 0.5, 1.0]
    assert set(rows[0]) == {"w", "explored_nodes", "path_cost", "exposure", "length_m",
                            "p_detect"}
    assert all(0.0 <= r["p_detect"] <= 1.0 for r in rows)
    # w = 1 is the optimum of the graph: no row is cheaper
    assert rows[-1]["path_cost"] <= min(r["path_cost"] for r in rows) + 1e-9
    # with beta = 0, w = 0.5 explores exactly what plain A* explores (SPEC section 3)
    code, out, _ = run_cli("sweep", sc, "--w", "0.5", "--beta", "0", "--format", "json")
    a_star, half = json.loads(out)
    assert code == 0 and a_star["explored_nodes"] == half["explored_nodes"]
    assert a_star["path_cost"] == half["path_cost"]
    code, out, _ = run_cli("sweep", sc, "--w", "0.2", "--format", "csv")
    assert code == 0
    assert out.splitlines()[0] == "w,explored_nodes,path_cost,exposure,length_m,p_detect"
    code, out, _ = run_cli("sweep", sc, "--w", "0.2")
    assert code == 0 and "w is not used" in out
    assert out.split()[:9] == ["w", "explored", "nodes", "path", "cost", "(m)", "exposure",
                                "(m)", "length"]


def test_failed_plan_leaves_existing_output_untouched(write_scenario, run_cli,
                                                      tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    # the goal sits on a radar: exit 2, naming the radar
    bad = BASE_SCENARIO.replace("x_m = 2700.0\ny_m = 2700.0", "x_m = 900.0\ny_m = 2100.0")
    code, _, err = run_cli("plan", write_scenario(bad + RADARS), "--out", out)
    assert code == 2 and "goal" in err and "'west'" in err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "scenario.toml"]


def test_no_path_exit_3(write_scenario, run_cli, tmp_path: Path) -> None:
    # a wall of radars across the map: the goal is unreachable
    wall = "".join(f"\n[[radar]]\nx_m = {x:.1f}\ny_m = 1500.0\ndetection_range_m = 350.0\n"
                   f"masking = false\n" for x in np.arange(0.0, 3001.0, 250.0))
    code, _, err = run_cli("plan", write_scenario(BASE_SCENARIO + wall), "--out",
                           tmp_path / "o")
    assert code == 3, err
    # one error line, last; progress lines may precede it (a cold numba cache makes the
    # search take over the ~2 s after which the CLI reports progress)
    lines = err.strip().splitlines()
    assert lines[-1].startswith("stealthplan: error:") and "Traceback" not in err
    assert sum(line.startswith("stealthplan:") for line in lines) == 1
    assert not (tmp_path / "o").exists()


def test_replanning_replaces_output(write_scenario, run_cli, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale.txt").write_text("x")
    code, _, err = run_cli("plan", write_scenario(BASE_SCENARIO), "--out", out, "--no-plot")
    assert code == 0, err
    assert "stale.txt" not in {p.name for p in out.iterdir()}
    assert (out / "mission.plan").is_file()


PLAN_FILES = {"mission.waypoints", "mission.plan", "path.geojson", "report.json", "plot.png"}

#: Moments a plan reports (stealthplan.cli.events), in order (tests/test_reliability.py
#: kills at each file).
MOMENTS = ["ready", "stage terrain", "stage risk", "stage search", "stage trajectory",
           "stage export", "stage writing files", "file report.json", "committed"]


def _check_interrupted(code: int, err: str, out: Path, tmp_path: Path, moment: str) -> bool:
    """The one outcome a Ctrl-C may have: exit 130 and one line saying whether --out was
    written; nothing half-written either way. Returns whether --out was written."""
    assert "Traceback" not in err and "Fatal Python error" not in err, (moment, err)
    assert code == 130, (moment, code, err)
    last = err.strip().splitlines()[-1]
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(f".{out.name}.")]
    assert not leftovers, (moment, leftovers)
    if last == "stealthplan: error: interrupted; nothing was written":
        assert not out.exists(), moment
        return False
    assert last == f"stealthplan: error: interrupted; {out} was written in full", (moment, err)
    assert PLAN_FILES <= {p.name for p in out.iterdir()}, moment
    json.loads((out / "report.json").read_text())
    return True


@pytest.mark.slow
def test_sigint_at_any_moment_is_clean(tmp_path: Path) -> None:
    """Ctrl-C at each moment a plan reports (the process paused there, so the signal lands at
    it): exit 130 and nothing written before the output directory is in place, the whole
    directory after; never a crash or a traceback. The moment that once failed: a signal
    between the directory's rename and the summary line said "nothing was written" (exit 130)
    with --out in place; and one before the handlers were installed gave a KeyboardInterrupt
    traceback from the imports (the CLI now leaves SIGINT at its default action until then)."""
    from harness.events import EventedRun

    sc = tmp_path / "s.toml"
    sc.write_text(BASE_SCENARIO + RADARS)
    for k, moment in enumerate(MOMENTS):
        out = tmp_path / f"out{k}"
        run = EventedRun("plan", sc, "--out", out)
        run.run_to(moment)
        run.signal(signal.SIGINT)
        run.resume()
        code, err = run.finish()
        written = _check_interrupted(code, err, out, tmp_path, moment)
        assert written == (moment == "committed"), (moment, err)


@pytest.mark.slow
def test_sigint_just_after_each_stage_starts(tmp_path: Path) -> None:
    """Ctrl-C right after a stage starts, the process running free (so it lands in the
    stage's first steps: numba loading or compiling its kernels, which defers it by 50 ms at a
    time): the same clean outcome."""
    from harness.events import EventedRun

    sc = tmp_path / "s.toml"
    sc.write_text(BASE_SCENARIO + RADARS)
    for k, stage in enumerate(("search", "trajectory", "export")):
        out = tmp_path / f"out{k}"
        run = EventedRun("plan", sc, "--out", out)
        run.run_to(f"stage {stage}")
        run.resume()
        run.signal(signal.SIGINT)
        code, err = run.finish()
        _check_interrupted(code, err, out, tmp_path, stage)


def test_interrupt_is_deferred_out_of_numba_internals() -> None:
    """A signal landing in numba's compiler or cache loader (Python called back from its C
    dispatcher) is sent again shortly instead of raising there; elsewhere it raises. A re-send
    still pending when the command returns counts as an interrupt."""
    import threading
    from types import SimpleNamespace

    from stealthplan.cli.interrupts import Interrupts

    ours = SimpleNamespace(f_code=SimpleNamespace(co_filename="/x/stealthplan/pipeline.py"),
                           f_back=None)
    inner = SimpleNamespace(
        f_code=SimpleNamespace(co_filename=f"/x/site-packages{os.sep}numba{os.sep}core/serialize.py"),
        f_back=ours)
    interrupts = Interrupts()
    with pytest.raises(KeyboardInterrupt):
        interrupts.handle(signal.SIGINT, ours)  # type: ignore[arg-type]
    resent = threading.Event()
    before = signal.signal(signal.SIGUSR1, lambda signum, frame: resent.set())
    try:
        interrupts.handle(signal.SIGUSR1, inner)  # type: ignore[arg-type]  # returns: deferred
        assert resent.wait(5.0)
        interrupts.check()  # re-sent already: nothing pending
        late = Interrupts()
        late.handle(signal.SIGUSR1, inner)  # type: ignore[arg-type]
        with pytest.raises(KeyboardInterrupt):
            late.check()  # pending (50 ms): cancelled, and counted as the interrupt
    finally:
        signal.signal(signal.SIGUSR1, before)


@pytest.mark.parametrize("wrapped", [False, True])
def test_interrupt_inside_a_compiled_call_is_an_interrupt(
    wrapped: bool, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C while numba loads a cached kernel reaches us as a SystemError caused by the
    KeyboardInterrupt: exit 130 with one line, like a plain Ctrl-C; other SystemErrors are
    bugs and propagate."""
    from stealthplan import cli
    from stealthplan.cli import plan

    def interrupted(args: object, con: object) -> int:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            if not wrapped:
                raise
            raise SystemError("CPUDispatcher returned a result with an exception set") from exc

    monkeypatch.setattr(plan, "cmd_plan", interrupted)
    assert cli.main(["plan", "x.toml", "--out", "o"]) == 130
    err = capsys.readouterr().err
    assert "interrupted; nothing was written" in err and "Traceback" not in err

    def broken(args: object, con: object) -> int:
        raise SystemError("a real bug")

    monkeypatch.setattr(plan, "cmd_plan", broken)
    with pytest.raises(SystemError, match="a real bug"):
        cli.main(["plan", "x.toml", "--out", "o"])


def test_console_reports_only_long_stages() -> None:
    import io

    from stealthplan.cli.console import Console

    now = [0.0]
    buf = io.StringIO()
    con = Console(stream=buf, clock=lambda: now[0], live=False)
    con.stage("long")
    now[0] = 1.9
    con.tick()
    assert buf.getvalue() == ""
    now[0] = 2.6
    con.tick()
    con.stage("short")
    now[0] = 2.7
    con.tick()
    con.close()
    lines = buf.getvalue().splitlines()
    assert lines == ["long ...", "long: done in 2.6 s"], lines


def test_every_command_and_argument_has_help() -> None:
    """issue 29 item 16: each subcommand has a description and each argument a help text."""
    import argparse

    from stealthplan.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    bare = [f"{name} {a.option_strings or a.dest}" for name, sp in sub.choices.items()
            for a in sp._actions if not a.help or a.help == argparse.SUPPRESS]
    undescribed = [name for name, sp in sub.choices.items() if not sp.description]
    assert not bare and not undescribed, (bare, undescribed)
