"""``[trajectory] method`` and ``stealthplan compare``: the paper's section 5.2 method through the
CLI (planned and exported when flyable, exit 3 with the violation and nothing written when
not), and the side-by-side table agreeing with what ``plan`` reports for each method."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import matplotlib.image
import pytest

from conftest import RADARS

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def reading_keys(row: dict) -> str:
    """The [trajectory] table that plans ``row``'s method and reading."""
    text = f'[trajectory]\nmethod = "{row["method"]}"\n'
    if row["paper_fit"] is not None:
        text += (f'paper_fit = "{row["paper_fit"]}"\n'
                 f'paper_vertices = {str(row["paper_vertices"]).lower()}\n'
                 f'paper_smoothing_knots = {str(row["paper_smoothing_knots"]).lower()}\n')
        if row["paper_parametrization"] is not None:
            text += f'paper_parametrization = "{row["paper_parametrization"]}"\n'
    return text


@pytest.mark.slow
def test_compare_agrees_with_plan_for_each_method_and_reading(
        base_scenario: str, write_scenario, run_cli, tmp_path: Path) -> None:
    sc = write_scenario(base_scenario + RADARS)
    png = tmp_path / "cmp.png"
    code, out, err = run_cli("compare", sc, "--format", "json", "--plot", png, "-q")
    assert code == 0, err
    rows = json.loads(out)
    # fair, then the eight readings of section 5.2 (issue 27), each its own row
    assert [r["method"] for r in rows] == ["fair"] + ["paper"] * 8
    readings = {(r["paper_fit"], r["paper_parametrization"], r["paper_vertices"])
                for r in rows[1:]}
    assert len(readings) == 8
    assert rows[0]["paper_fit"] is None and rows[0]["flyable"] is True
    assert all(r["paper_parametrization"] is None for r in rows if r["paper_fit"] ==
               "approximate")
    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 500
    assert not list(tmp_path.glob(".*tmp*"))
    flown = 0
    for i, row in enumerate(rows):
        out_dir = tmp_path / f"r{i}"
        code, _, err = run_cli("plan", write_scenario(base_scenario + RADARS + reading_keys(row),
                                                      f"r{i}.toml"),
                               "--out", out_dir, "-q", "--no-plot")
        if not row["flyable"]:
            # plan refuses the same curve: exit 3 with the row's problem, nothing written
            assert code == 3, err
            assert err.strip().splitlines()[-1].endswith(row["problem"])
            assert row["failures"] and row["waypoints"] is None
            assert not out_dir.exists()
            continue
        flown += 1
        assert code == 0, err
        assert row["problem"] is None and row["failures"] == []
        rep = json.loads((out_dir / "report.json").read_text())
        t = rep["trajectory"]
        assert t["method"] == row["method"]
        for key in ("paper_fit", "paper_parametrization", "paper_vertices",
                    "paper_smoothing_knots"):
            assert t.get(key) == row[key], key
        assert t["control_points"] == row["control_points"]
        assert t["exposure"] == pytest.approx(row["exposure"], rel=1e-12)
        assert t["length_m"] == pytest.approx(row["length_m"], rel=1e-12)
        assert t["track_margin_m"] == row["track_margin_m"]
        assert row["path_cost"] == pytest.approx(t["length_m"] + 50.0 * t["exposure"])
        assert rep["mission"]["waypoints"] == row["waypoints"]
        if row["paper_fit"] == "interpolate":
            # n + 1 fitted points give n + 3 control points: 3 per edge (+3) with the vertices
            n_pts = 3 * t["edges"] + 1 if row["paper_vertices"] else 2 * t["edges"] + 2
            if row["paper_smoothing_knots"]:  # the knots added where the check failed
                assert t["control_points"] >= n_pts + 2
            else:
                assert t["control_points"] == n_pts + 2
    assert flown >= 2  # fair and at least one reading fly this gentle route


def test_compare_table_and_csv(base_scenario: str, write_scenario, run_cli) -> None:
    sc = write_scenario(base_scenario + RADARS)
    code, out, err = run_cli("compare", sc, "--format", "csv", "-q")
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert [r["method"] for r in rows] == ["fair"] + ["paper"] * 8
    assert {"flyable", "exposure", "length_m", "path_cost", "control_points", "waypoints",
            "time_s", "paper_fit", "paper_parametrization", "paper_vertices",
            "failures"} <= set(rows[0])
    assert float(rows[0]["exposure"]) > 0
    assert rows[0]["paper_fit"] == "" and rows[1]["paper_fit"] == "interpolate"
    assert {r["paper_parametrization"] for r in rows[1:]} == {"uniform", "chord",
                                                              "centripetal", ""}
    code, out, err = run_cli("compare", sc, "-q")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["reading", "flyable", "failures"]
    assert lines[1].split()[0] == "fair"
    # the scenario's paper_smoothing_knots (default on) in every paper reading
    assert lines[2].split()[:2] == ["paper", "interpolate/uniform/vertices+smoothing"]
    assert all(ln.split()[1].endswith("+smoothing") for ln in lines[2:10])
    assert len({ln.split()[1] for ln in lines[2:10]}) == 8


def test_plan_with_an_unflyable_paper_curve_exits_3_and_writes_nothing(
        write_scenario, run_cli, tmp_path: Path) -> None:
    text = (MISSIONS / "table1.toml").read_text() + (
        '\n[trajectory]\nmethod = "paper"\npaper_fit = "interpolate"\n'
        'paper_parametrization = "uniform"\npaper_vertices = true\n'
        'paper_smoothing_knots = false\n')  # the reading first coded: a too-tight turn here
    out = tmp_path / "out"
    code, _, err = run_cli("plan", write_scenario(text), "--out", out)
    assert code == 3, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("stealthplan: error: the paper's section 5.2 curve is not flyable")
    assert "turn radius" in line and "m <" in line
    assert not out.exists() and not list(tmp_path.glob(".out*"))


def test_unknown_method_is_exit_2(base_scenario: str, write_scenario, run_cli,
                                  tmp_path: Path) -> None:
    p = write_scenario(base_scenario + '[trajectory]\nmethod = "bezier"\n')
    code, _, err = run_cli("plan", p, "--out", tmp_path / "o")
    assert code == 2
    assert f"{p}: trajectory.method: must be one of 'fair', 'paper', got 'bezier'" in err
    p = write_scenario(base_scenario + '[trajectory]\nmethd = "paper"\n')
    code, _, err = run_cli("compare", p)
    assert code == 2 and "trajectory.methd: unknown key" in err


def test_compare_smoothing_knots_both(base_scenario: str, write_scenario, run_cli) -> None:
    sc = write_scenario(base_scenario + RADARS)
    code, out, err = run_cli("compare", sc, "--format", "json", "--smoothing-knots", "both",
                             "-q")
    assert code == 0, err
    rows = json.loads(out)
    assert [r["paper_smoothing_knots"] for r in rows] == [None] + [False] * 8 + [True] * 8
    plain, smooth = rows[1:9], rows[9:]
    for a, b in zip(plain, smooth, strict=True):
        assert (a["paper_fit"], a["paper_parametrization"], a["paper_vertices"]) == \
            (b["paper_fit"], b["paper_parametrization"], b["paper_vertices"])
        if a["flyable"]:  # nothing to smoothen: the same curve
            assert b["flyable"] and b["control_points"] == a["control_points"]
            assert b["exposure"] == a["exposure"]
