"""RCS tables: the CSV reader's errors, and (bi)linear interpolation periodic in aspect."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stealthplan.errors import InputError
from stealthplan.rcs import read_rcs_csv

DATA = Path(__file__).parent / "data" / "rcs"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "t.csv"
    p.write_text(text)
    return p


def test_aspect_table_reads_values_comments_and_symmetry() -> None:
    t = read_rcs_csv(DATA / "aspect.csv", nominal_m2=0.5)
    assert t.symmetric_aspect and t.bank_deg.size == 0
    assert t.sigma(90.0) == pytest.approx(1.5)
    assert t.sigma(45.0) == pytest.approx(0.25)  # halfway between 0.10 and 0.40
    assert t.sigma(-45.0) == pytest.approx(0.25)  # mirror image
    assert t.sigma(315.0) == pytest.approx(0.25)  # = -45
    assert t.ratio(90.0) == pytest.approx(3.0)


def test_default_nominal_is_mean_over_aspect() -> None:
    t = read_rcs_csv(DATA / "aspect.csv")
    assert t.nominal_m2 == pytest.approx(np.mean([0.05, 0.10, 0.40, 1.50, 0.40, 0.20, 0.08]))


def test_aspect_bank_table_bilinear_periodic_and_mirrored() -> None:
    t = read_rcs_csv(DATA / "aspect_bank.csv", nominal_m2=1.0)
    assert not t.symmetric_aspect and t.symmetric_bank
    assert t.sigma(0.0, 15.0) == pytest.approx(0.175)
    assert t.sigma(-90.0, 30.0) == pytest.approx(3.0)
    # Between 90 and 180 (= -180) the table wraps round: midpoint of 1.00 and 0.08 at bank 0.
    assert t.sigma(135.0, 0.0) == pytest.approx(0.54)
    assert t.sigma(-225.0, 0.0) == pytest.approx(0.54)
    # Negative bank: sigma(lambda, -mu) = sigma(-lambda, mu).
    assert t.sigma(90.0, -30.0) == pytest.approx(3.0)
    assert t.sigma(-90.0, -30.0) == pytest.approx(0.5)
    # Beyond the table's banks: clamped.
    assert t.sigma(0.0, 60.0) == pytest.approx(0.3)
    assert t.sigma(np.array([0.0, 90.0]), np.array([0.0, 0.0])) == pytest.approx([0.05, 1.0])


@settings(max_examples=40, deadline=None)
@given(a=st.floats(-720, 720), b=st.floats(-80, 80))
def test_interpolation_periodic_and_bounded(a: float, b: float) -> None:
    t = read_rcs_csv(DATA / "aspect_bank.csv", nominal_m2=1.0)
    s = float(t.sigma(a, b))
    assert float(t.sigma(a + 360.0, b)) == pytest.approx(s, rel=1e-9, abs=1e-12)
    assert t.rcs_m2.min() - 1e-12 <= s <= t.rcs_m2.max() + 1e-12
    t1 = read_rcs_csv(DATA / "aspect.csv", nominal_m2=1.0)
    assert float(t1.sigma(a)) == pytest.approx(float(t1.sigma(-a)), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("aspect_deg,rcs_m2\n0,1\n90,x\n", 3),
        ("# c\naspect_deg,rcs_m2\n0,1\n\n90,1,2\n", 5),
        ("aspect_deg,rcs_m2\n0,1\n90,nan\n", 3),
        ("aspect_deg,rcs_m2\n0,1\n90,-1\n", 3),
        ("aspect_deg,rcs_m2\n0,1\n400,1\n", 3),
        ("aspect_deg,rcs_m2\n0,1\n0,2\n", 3),
        ("aspect_deg,bank_deg,rcs_m2\n0,0,1\n0,95,1\n", 3),
        ("angle,rcs\n0,1\n", 1),
    ],
)
def test_bad_rows_name_file_and_line(tmp_path: Path, text: str, line: int) -> None:
    p = write(tmp_path, text)
    with pytest.raises(InputError) as ei:
        read_rcs_csv(p)
    assert ei.value.file == str(p)
    assert ei.value.key == f"line {line}"
    assert ei.value.exit_code == 2


@pytest.mark.parametrize(
    "text",
    [
        "",
        "# only a comment\n",
        "aspect_deg,rcs_m2\n0,1\n",  # one row
        "aspect_deg,bank_deg,rcs_m2\n0,0,1\n90,0,1\n0,30,1\n",  # (90, 30) missing
        "aspect_deg,rcs_m2\n0,0\n90,0\n",  # all zero: no usable nominal
    ],
)
def test_file_level_errors(tmp_path: Path, text: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(InputError) as ei:
        read_rcs_csv(p)
    assert ei.value.file == str(p)


def test_missing_file_and_bad_nominal(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        read_rcs_csv(tmp_path / "nope.csv")
    with pytest.raises(InputError):
        read_rcs_csv(DATA / "aspect.csv", nominal_m2=0.0)
