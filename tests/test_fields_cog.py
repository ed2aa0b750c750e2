"""``--save-fields`` of a plan searched coarse to fine (issue 24, formats/fields_cog.py): a COG
with the corridor at full resolution and block means elsewhere, a band and a tag saying
which, and fields.npz at the coarse level. Written for the demo's plan with a corridor and
small tiles chosen here, read back with rasterio."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from scipy import ndimage

from stealthplan import outputs
from stealthplan.formats import fields_cog
from stealthplan.pipeline import PlanResult, plan_mission
from stealthplan.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
K = 4


@pytest.fixture(scope="module")
def demo() -> PlanResult:
    return plan_mission(load_scenario(ROOT / "missions" / "demo.toml"))


def corridor_of(result: PlanResult) -> np.ndarray:
    rows, cols = result.world.terrain.shape
    band = np.zeros((-(-rows // K), -(-cols // K)), dtype=bool)
    cells = result.grid_path.cells
    band[cells[:, 0] // K, cells[:, 1] // K] = True
    out: np.ndarray = ndimage.binary_dilation(band, iterations=2)
    return out


def block_mean(a: np.ndarray, i: int, j: int) -> float:
    part = np.asarray(a[i * K:(i + 1) * K, j * K:(j + 1) * K], dtype=np.float64)
    fin = part[np.isfinite(part)]
    return float(fin.mean()) if fin.size else float("nan")


def test_fields_of_a_levelled_plan_are_a_cog_full_resolution_in_the_corridor(
        demo: PlanResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fields_cog, "TILE", 64)  # several tile rows and overviews
    monkeypatch.setattr(fields_cog, "levelled", lambda r: (K, corridor_of(r)))
    notes: list[str] = []
    written = outputs.write_plan_outputs(demo, tmp_path, save_fields=True, plot=False,
                                         on_note=notes.append)
    assert {p.name for p in written} >= {"fields.tif", "fields.npz"}
    assert not (tmp_path / "fields.strips.tif").exists()
    assert len(notes) == 1 and "full resolution" in notes[0] and f"{K} x {K}" in notes[0]
    w = demo.world
    rows, cols = w.terrain.shape
    corridor = corridor_of(demo)
    inside = np.repeat(np.repeat(corridor, K, axis=0), K, axis=1)[:rows, :cols]
    seen_by = sum(w.risk.visible(i).astype(np.float64) for i in range(len(w.risk.radars)))
    with rasterio.open(tmp_path / "fields.tif") as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert ds.block_shapes[0] == (64, 64) and ds.overviews(1)
        assert ds.compression is not None and ds.compression.name.lower() == "deflate"
        assert ds.descriptions == ("elevation_m", "flyable", "rho", "seen_by",
                                   "full_resolution")
        assert ds.tags()["STEALTHPLAN_RESOLUTION"] == notes[0].split(": ", 1)[1]
        assert (ds.width, ds.height) == (cols, rows)
        assert ds.transform.to_gdal() == pytest.approx(w.terrain.crs_transform)
        got = ds.read()
    full = {"elevation_m": w.terrain.elevation_m, "flyable": w.flyable, "rho": w.risk.rho,
            "seen_by": seen_by}
    assert np.array_equal(got[4], inside.astype(np.float32))
    assert inside.any() and not inside.all()
    rng = np.random.default_rng(0)
    for b, name in enumerate(full):
        want = np.asarray(full[name], dtype=np.float32)
        assert np.array_equal(got[b][inside], want[inside], equal_nan=True), name
        out_r, out_c = np.nonzero(~inside)
        for n in rng.choice(out_r.size, 40, replace=False):
            r, c = int(out_r[n]), int(out_c[n])
            assert got[b][r, c] == pytest.approx(block_mean(full[name], r // K, c // K),
                                                 rel=1e-5, nan_ok=True), name
    z = np.load(tmp_path / "fields.npz")
    assert int(z["block_cells"]) == K and np.array_equal(z["corridor"], corridor)
    assert z["rho"].shape == corridor.shape
    for i in range(corridor.shape[0]):
        j = int(rng.integers(0, corridor.shape[1]))
        assert z["elevation_m"][i, j] == pytest.approx(
            block_mean(w.terrain.elevation_m, i, j), rel=1e-5, nan_ok=True)
        for k in range(len(w.risk.radars)):
            assert z["visible"][k, i, j] == w.risk.visible(k)[i * K:(i + 1) * K,
                                                               j * K:(j + 1) * K].any()
    g = w.terrain.crs_transform
    assert tuple(z["transform"]) == pytest.approx((g[0], g[1] * K, 0.0, g[3], 0.0, g[5] * K))


def test_a_one_level_plan_writes_the_fields_as_before(demo: PlanResult, tmp_path: Path
                                                      ) -> None:
    assert fields_cog.levelled(demo) is None
    outputs.write_plan_outputs(demo, tmp_path, save_fields=True, plot=False)
    z = np.load(tmp_path / "fields.npz")
    assert z["visible"].shape == (len(demo.world.risk.radars),) + demo.world.terrain.shape
    with rasterio.open(tmp_path / "fields.tif") as ds:
        assert ds.count == 3 + len(demo.world.risk.radars)
