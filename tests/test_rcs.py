"""RCS tables (eqs. 2-4): the CSV reader's errors, multilinear interpolation against scipy's
RegularGridInterpolator (periodic and mirrored in aspect), the eq. 2 elevation angle against
independent geometry, and the one reference sigma."""

from __future__ import annotations

import shutil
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
    assert ei.value.key is not None
    assert ei.value.key == f"line {line}" or ei.value.key.startswith(f"line {line}, column ")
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


# ---------------------------------------------------------------------------------------------
# any subset of the angle columns, in any order, against scipy's RegularGridInterpolator

COLUMNS = ("aspect_deg", "elevation_deg", "bank_deg")
RANGES = {"aspect_deg": (-180.0, 180.0), "elevation_deg": (-80.0, 80.0), "bank_deg": (0.0, 60.0)}


@st.composite
def tables(draw: st.DrawFn) -> tuple[dict[str, np.ndarray], np.ndarray, list[str]]:
    cols = draw(st.lists(st.sampled_from(COLUMNS), min_size=1, max_size=3, unique=True))
    axes = {}
    for c in COLUMNS:
        if c in cols:
            lo, hi = RANGES[c]
            if c == "aspect_deg" and draw(st.booleans()):
                lo = 0.0 if draw(st.booleans()) else 10.0  # a mirrored half table
                hi = 180.0
            vals = draw(st.lists(st.integers(int(lo), int(hi)), min_size=2, max_size=5,
                                 unique=True))
            axes[c] = np.array(sorted(vals), dtype=float)
    shape = tuple(len(axes[c]) for c in COLUMNS if c in axes)
    seed = draw(st.integers(0, 2**31))
    values = np.round(np.random.default_rng(seed).uniform(0.01, 5.0, shape), 4)
    order = draw(st.permutations([*cols, "rcs_m2"]))
    return axes, values, list(order)


def write_table(path: Path, axes: dict[str, np.ndarray], values: np.ndarray,
                order: list[str], seed: int) -> None:
    names = [c for c in COLUMNS if c in axes]
    grids = np.meshgrid(*[axes[c] for c in names], indexing="ij")
    rows = [dict({c: g.ravel()[k] for c, g in zip(names, grids, strict=True)},
                 rcs_m2=values.ravel()[k]) for k in range(values.size)]
    np.random.default_rng(seed).shuffle(rows)  # type: ignore[arg-type]
    lines = [",".join(order)] + [",".join(f"{r[c]:g}" for c in order) for r in rows]
    path.write_text("# generated\n" + "\n".join(lines) + "\n")


def wrapped(axes: dict[str, np.ndarray], values: np.ndarray
            ) -> tuple[list[np.ndarray], np.ndarray]:
    """The grid scipy interpolates on: aspect mirrored (half tables) and closed by hand."""
    names = [c for c in COLUMNS if c in axes]
    pts = [axes[c].copy() for c in names]
    v = values.copy()
    if "aspect_deg" in axes:
        a = pts[0]
        if a[0] >= 0 and a[-1] <= 180:
            keep = a > 0
            a = np.concatenate([-a[keep][::-1], a])
            v = np.concatenate([v[keep][::-1], v])
        if a[-1] - a[0] < 360:
            a = np.append(a, a[0] + 360)
            v = np.concatenate([v, v[:1]])
        pts[0] = a
    return pts, v


@settings(max_examples=60, deadline=None)
@given(tab=tables(), seed=st.integers(0, 2**31), data=st.data())
def test_interpolation_is_scipy_regular_grid(tab: tuple, seed: int, data: st.DataObject,
                                             tmp_path_factory: pytest.TempPathFactory) -> None:
    from scipy.interpolate import RegularGridInterpolator

    axes, values, order = tab
    p = tmp_path_factory.mktemp("rcs") / "t.csv"
    write_table(p, axes, values, order, seed)
    t = read_rcs_csv(p, nominal_m2=2.0)
    assert t.columns == tuple(c for c in COLUMNS if c in axes)
    pts, v = wrapped(axes, values)
    rgi = RegularGridInterpolator(pts, v, method="linear")
    rng = np.random.default_rng(seed)
    n = 50
    q = {}
    for c, ax in zip([c for c in COLUMNS if c in axes], pts, strict=True):
        q[c] = rng.uniform(ax[0], ax[-1], n)
    got = t.sigma(q.get("aspect_deg", 0.0), q.get("bank_deg", 0.0),
                  elevation_deg=q.get("elevation_deg", 0.0))
    want = rgi(np.column_stack([q[c] for c in COLUMNS if c in axes]))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(t.ratio(q.get("aspect_deg", 0.0), q.get("bank_deg", 0.0),
                                       elevation_deg=q.get("elevation_deg", 0.0)), want / 2.0,
                               rtol=1e-12, atol=1e-12)
    if "aspect_deg" in axes:  # periodic: a turn more or less changes nothing
        k = data.draw(st.integers(-2, 2))
        again = t.sigma(q["aspect_deg"] + 360.0 * k, q.get("bank_deg", 0.0),
                        elevation_deg=q.get("elevation_deg", 0.0))
        np.testing.assert_allclose(again, got, rtol=1e-9, atol=1e-12)
    for c, ax in zip([c for c in COLUMNS if c in axes], pts, strict=True):
        if c == "aspect_deg":
            continue
        # held at the edges beyond the table
        beyond = dict(q)
        beyond[c] = np.full(n, ax[-1] + 5.0)
        at_edge = dict(q)
        at_edge[c] = np.full(n, ax[-1])
        f = [t.sigma(d.get("aspect_deg", 0.0), d.get("bank_deg", 0.0),
                     elevation_deg=d.get("elevation_deg", 0.0)) for d in (beyond, at_edge)]
        np.testing.assert_allclose(f[0], f[1], rtol=1e-12)


def test_elevation_and_bank_columns_in_any_order(tmp_path: Path) -> None:
    p = write(tmp_path, "rcs_m2,bank_deg,elevation_deg,aspect_deg\n"
              + "".join(f"{1 + a / 90 + 2 * e / 30 + b / 60:g},{b},{e},{a}\n"
                        for a in (0, 90, 180) for e in (0, 30) for b in (0, 30)))
    t = read_rcs_csv(p, nominal_m2=1.0)
    assert t.columns == ("aspect_deg", "elevation_deg", "bank_deg")
    # trilinear on a function linear in each angle is exact
    assert float(t.sigma(45.0, 15.0, elevation_deg=10.0)) == pytest.approx(
        1 + 0.5 + 2 * 10 / 30 + 15 / 60)
    assert float(t.sigma(-45.0, 0.0, elevation_deg=30.0)) == pytest.approx(1 + 0.5 + 2)


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("aspect_deg,elevation_deg,rcs_m2\n0,0,1\n0,95,1\n", "line 3, column elevation_deg",
         "[-90, 90]"),
        ("elevation_deg,rcs_m2\n0,1\n10,x\n", "line 3, column rcs_m2", "not a number"),
        ("aspect_deg,aspect_deg,rcs_m2\n", "line 1", "twice"),
        ("aspect_deg,pitch_deg,rcs_m2\n", "line 1", "unknown column 'pitch_deg'"),
        ("aspect_deg,elevation_deg\n0,0\n", "line 1", "header must name"),
        ("aspect_deg,elevation_deg,rcs_m2\n0,0,1\n0,10,1\n90,0,1\n", None,
         "no row for aspect_deg 90, elevation_deg 10"),
        ("aspect_deg,elevation_deg,rcs_m2\n0,0,1\n90,0,1\n", "column elevation_deg",
         "two distinct"),
    ],
)
def test_gaps_and_bad_columns_are_named(tmp_path: Path, text: str, key: str | None,
                                        words: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(InputError) as ei:
        read_rcs_csv(p)
    assert ei.value.file == str(p) and ei.value.key == key and ei.value.exit_code == 2
    assert words in str(ei.value)


# ---------------------------------------------------------------------------------------------
# eq. 2's elevation: the line of sight from the radar, against independent geometry


@settings(max_examples=80, deadline=None)
@given(d=st.floats(1.0, 300_000.0), h_r=st.floats(0.0, 3000.0), h_t=st.floats(0.0, 9000.0),
       brg=st.floats(0.0, 2 * np.pi))
def test_elevation_angle_flat_and_effective_earth(d: float, h_r: float, h_t: float,
                                                  brg: float) -> None:
    from stealthplan.rcs import EARTH_RADIUS_M, K_FACTOR, elevation_deg

    # flat: the angle between the line of sight and the horizontal plane, by vectors
    radar = np.array([0.0, 0.0, h_r])
    target = np.array([d * np.cos(brg), d * np.sin(brg), h_t])
    los = target - radar
    flat = np.degrees(np.arcsin(los[2] / np.linalg.norm(los)))
    assert float(elevation_deg(d, h_t - h_r, curvature=False)) == pytest.approx(flat, abs=1e-9)
    # 4/3 earth: a sphere of radius k R, the target d along the ground; the elevation is the
    # angle between the line of sight and the radar's local horizontal plane
    re = K_FACTOR * EARTH_RADIUS_M
    g = d / re
    a = np.array([0.0, 0.0, re + h_r])
    b = (re + h_t) * np.array([np.sin(g), 0.0, np.cos(g)])
    los = b - a
    sphere = np.degrees(np.arcsin(los[2] / np.linalg.norm(los)))
    # the parabolic apparent height of the viewshed model is the sphere to relative terms of
    # order h / (k R) and (d / (k R))^2 (in radians)
    got = float(elevation_deg(d, h_t - h_r))
    assert got == pytest.approx(sphere, abs=np.degrees(2 * (h_r + h_t) / re + g * g) + 1e-6)
    # and the curvature matters: beyond ~20 km the flat angle is off by more than that
    if d > 20_000:
        assert abs(flat - sphere) > np.degrees(2 * (h_r + h_t) / re + g * g) / 10
    # level flight above the radar is not zero elevation (it is not the pitch)
    if h_t - h_r > 100 and d < 20_000:
        assert got > 0.1


def test_elevation_from_the_radar_to_a_level_aircraft() -> None:
    from stealthplan.rcs import elevation_deg

    assert float(elevation_deg(5000.0, 500.0, curvature=False)) == pytest.approx(
        np.degrees(np.arctan(0.1)))
    # at 100 km the 4/3-earth drop is 588 m: a 500 m-high aircraft is below the horizontal
    assert float(elevation_deg(100_000.0, 500.0)) < 0.0


# ---------------------------------------------------------------------------------------------
# one reference sigma


def test_reference_sigma_is_one_value() -> None:
    from stealthplan.rcs import reference_rcs_m2

    t = read_rcs_csv(DATA / "aspect.csv")
    assert reference_rcs_m2(aircraft_m2=None, radar_m2=[None], table=None) == 1.0
    assert reference_rcs_m2(aircraft_m2=None, radar_m2=[None], table=t) == pytest.approx(
        t.mean_m2)
    assert reference_rcs_m2(aircraft_m2=None, radar_m2=[None, 0.5, 0.5], table=t) == 0.5
    assert reference_rcs_m2(aircraft_m2=0.5, radar_m2=[0.5, None], table=t) == 0.5
    with pytest.raises(InputError) as ei:
        reference_rcs_m2(aircraft_m2=0.5, radar_m2=[None, 2.0], table=None, source="m.toml")
    assert ei.value.file == "m.toml" and ei.value.key == "radar[1].rcs_m2"
    assert "aircraft.rcs_m2" in str(ei.value)
    with pytest.raises(InputError) as ei:
        reference_rcs_m2(aircraft_m2=None, radar_m2=[1.0, 2.0], table=None)
    assert ei.value.key == "radar[1].rcs_m2"


EQ7 = ("[[radar]]\nx_m = 1.0\ny_m = 1.0\nmasking = false\npower_w = 1000.0\ngain = 1000.0\n"
       "aperture_m2 = 1.0\ndwell_s = 0.01\nmin_signal_j = 1e-18\nrcs_m2 = {}\n")


def test_scenario_reconciles_the_two_rcs_values(base_scenario: str, write_scenario,
                                                run_cli, tmp_path: Path) -> None:
    from stealthplan.scenario import load_scenario

    shutil.copy(DATA / "aspect.csv", tmp_path / "rcs.csv")
    table = '[aircraft]\nrcs_table = "rcs.csv"\n'
    sc = load_scenario(write_scenario(base_scenario + EQ7.format(0.4) + table))
    assert sc.aircraft.reference_rcs_m2 == 0.4 and sc.radars[0].rcs_m2 == 0.4
    assert sc.aircraft.table is not None and sc.aircraft.table.nominal_m2 == 0.4
    assert float(sc.aircraft.table.ratio(90.0)) == pytest.approx(1.5 / 0.4)
    sc = load_scenario(write_scenario(base_scenario + table))  # the table's mean
    assert sc.aircraft.reference_rcs_m2 == pytest.approx(read_rcs_csv(DATA / "aspect.csv")
                                                         .mean_m2)
    assert load_scenario(write_scenario(base_scenario)).aircraft.reference_rcs_m2 == 1.0
    same = load_scenario(write_scenario(base_scenario + EQ7.format(0.4)
                                        + "[aircraft]\nrcs_m2 = 0.4\n"))
    assert same.aircraft.reference_rcs_m2 == 0.4
    p = write_scenario(base_scenario + EQ7.format(2.0) + "[aircraft]\nrcs_m2 = 0.4\n")
    code, _, err = run_cli("plan", p, "--out", tmp_path / "out")
    assert code == 2 and not (tmp_path / "out").exists()
    line = err.strip()
    assert "\n" not in line and f"{p}: radar[0].rcs_m2: 2 m^2 disagrees with aircraft.rcs_m2" \
        in line, err


def test_radar_sigma_ratio_uses_aspect_and_line_of_sight_elevation(tmp_path: Path) -> None:
    from stealthplan.geodesy import LocalFrame
    from stealthplan.radar import Radar, risk_field
    from stealthplan.rcs import radar_sigma_ratio
    from stealthplan.terrain import Terrain

    t = Terrain(elevation_m=np.full((50, 50), 100.0), cell_size_m=100.0,
                frame=LocalFrame.centred(36.5, -84.4))
    radar = Radar(x_m=2500.0, y_m=2500.0, range_m=1000.0, height_agl_m=20.0, masking=False)
    risk = risk_field(t, [radar], np.full(t.shape, 620.0))  # 500 m above the antenna
    p = write(tmp_path, "aspect_deg,elevation_deg,rcs_m2\n0,0,1\n0,10,3\n90,0,5\n90,10,7\n"
              "180,0,1\n180,10,3\n")
    table = read_rcs_csv(p, nominal_m2=2.0)
    # 5 km east of the radar flying west, straight at it: nose-on; elevation atan(500 / 5000)
    # less the 4/3-earth drop of 1.47 m
    pts = np.array([[7500.0, 2500.0], [2500.0, 7500.0]])
    got = radar_sigma_ratio(pts, np.array([np.pi, 0.0]), risk=risk, rcs=table)
    phi = np.degrees(np.arctan2(500.0 - 5000.0**2 / (2 * 4 / 3 * 6371000.0), 5000.0))
    assert got.shape == (1, 2)
    assert got[0, 0] == pytest.approx((1 + 2 * phi / 10) / 2.0, rel=1e-9)
    # 5 km north flying east: the radar abeam on the right (aspect -90, mirrored to 90)
    assert got[0, 1] == pytest.approx((5 + 2 * phi / 10) / 2.0, rel=1e-9)


def test_shipped_table_with_elevation_plans_from_the_cli(base_scenario: str, write_scenario,
                                                         run_cli, tmp_path: Path) -> None:
    import json

    from conftest import RADARS

    table = Path(__file__).resolve().parents[1] / "missions" / "rcs_uav.csv"
    t = read_rcs_csv(table)
    assert t.columns == ("aspect_deg", "elevation_deg") and t.symmetric_aspect
    p = write_scenario(base_scenario + RADARS + f'[aircraft]\nrcs_table = "{table}"\n')
    code, _, err = run_cli("plan", p, "--out", tmp_path / "out", "-q", "--no-plot")
    assert code == 0, err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())["trajectory"]
    assert rep["exposure_rcs"] is not None and rep["exposure_rcs"] > 0
    assert rep["exposure_rcs"] != pytest.approx(rep["exposure"], rel=1e-3)
