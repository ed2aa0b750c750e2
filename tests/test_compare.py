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


@pytest.mark.slow
def test_compare_agrees_with_plan_for_each_method(base_scenario: str, write_scenario,
                                                  run_cli, tmp_path: Path) -> None:
    sc = write_scenario(base_scenario + RADARS)
    png = tmp_path / "cmp.png"
    code, out, err = run_cli("compare", sc, "--format", "json", "--plot", png, "-q")
    assert code == 0, err
    rows = {r["method"]: r for r in json.loads(out)}
    assert set(rows) == {"fair", "paper"}
    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 500
    assert not list(tmp_path.glob(".*tmp*"))
    for method in ("fair", "paper"):
        text = base_scenario + RADARS + f'[trajectory]\nmethod = "{method}"\n'
        out_dir = tmp_path / method
        code, _, err = run_cli("plan", write_scenario(text, f"{method}.toml"), "--out",
                               out_dir, "-q", "--no-plot")
        row = rows[method]
        assert row["flyable"] is True and row["problem"] is None  # this route is gentle
        assert code == 0, err
        rep = json.loads((out_dir / "report.json").read_text())
        t = rep["trajectory"]
        assert t["method"] == method
        assert t["control_points"] == row["control_points"]
        assert t["exposure"] == pytest.approx(row["exposure"], rel=1e-12)
        assert t["length_m"] == pytest.approx(row["length_m"], rel=1e-12)
        assert row["path_cost"] == pytest.approx(t["length_m"] + 50.0 * t["exposure"])
        assert rep["mission"]["waypoints"] == row["waypoints"]
    # the paper's curve: two middle knots per edge, and n + 1 knots give n + 3 control points
    rep = json.loads((tmp_path / "paper" / "report.json").read_text())["trajectory"]
    assert rep["control_points"] == 3 * rep["edges"] + 3
    assert rows["paper"]["control_points"] < rows["fair"]["control_points"] / 4


def test_compare_table_and_csv(base_scenario: str, write_scenario, run_cli) -> None:
    sc = write_scenario(base_scenario + RADARS)
    code, out, err = run_cli("compare", sc, "--format", "csv", "-q")
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert [r["method"] for r in rows] == ["fair", "paper"]
    assert {"flyable", "exposure", "length_m", "path_cost", "control_points", "waypoints",
            "time_s"} <= set(rows[0])
    assert float(rows[0]["exposure"]) > 0
    code, out, err = run_cli("compare", sc, "-q")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["method", "flyable", "exposure"]
    assert lines[1].split()[0] == "fair" and lines[2].split()[0] == "paper"


def test_plan_with_an_unflyable_paper_curve_exits_3_and_writes_nothing(
        write_scenario, run_cli, tmp_path: Path) -> None:
    text = (MISSIONS / "table1.toml").read_text() + '\n[trajectory]\nmethod = "paper"\n'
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
