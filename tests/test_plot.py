"""plot.png: a valid PNG of the declared layout whose pixels show the route, the raster layers
as matplotlib would draw them, clabel's labels, and a legend placed off the data."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import LogNorm
from PIL import Image

from conftest import BASE_SCENARIO, RADARS
from stealthplan import plot
from stealthplan.pipeline import prepare, run_search
from stealthplan.scenario import load_scenario


@dataclass(frozen=True)
class Case:
    """plot_plan's inputs: a prepared world, its A* path, a smooth route near it (standing in
    for the B-spline: the plot only draws it) and waypoints along that route."""

    world: Any
    grid_xy_m: np.ndarray
    spline_xy_m: np.ndarray
    waypoints_xy_m: np.ndarray


def _case(text: str, path: Path) -> Case:
    path.write_text(text)
    world = prepare(load_scenario(path))
    grid = run_search(world).xy_m
    dense = plot._densify(grid, world.terrain.cell_size_m / 4.0)  # as outputs.py samples
    k = 8  # a moving average over two cells, ends kept
    kernel = np.ones(k) / k
    smooth = np.column_stack([np.convolve(np.pad(dense[:, i], k // 2, mode="edge"), kernel,
                                          mode="same")[k // 2: -(k // 2)] for i in (0, 1)])
    smooth[0], smooth[-1] = dense[0], dense[-1]
    return Case(world, grid, smooth, smooth[::40][1:])


@pytest.fixture(scope="module")
def case(tmp_path_factory: pytest.TempPathFactory) -> Case:
    return _case(BASE_SCENARIO + RADARS, tmp_path_factory.mktemp("plot") / "scenario.toml")


def _plot(path: Path, c: Case, *, spline: Any = None, grid: Any = None) -> None:
    plot.plot_plan(path, world=c.world, grid_xy_m=c.grid_xy_m if grid is None else grid,
                   spline_xy_m=c.spline_xy_m if spline is None else spline,
                   waypoints_xy_m=c.waypoints_xy_m)


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB")).astype(int)


def _to_px(xy_m: np.ndarray, world: Any, lay: plot.Layout) -> np.ndarray:
    """(row, col) image pixels of local points, from the declared map rectangle."""
    left, bottom, w_in, h_in = lay.map_in
    t = world.terrain
    col = (left + xy_m[:, 0] / t.width_m * w_in) * plot.DPI
    row = lay.size_px[1] - (bottom + xy_m[:, 1] / t.height_m * h_in) * plot.DPI
    return np.column_stack([row, col])


def _black_hits(img: np.ndarray, px: np.ndarray, *, radius: int = 2) -> float:
    """Share of points with a near-black pixel (the spline's colour) within ``radius``."""
    hits = 0
    for r, c in np.round(px).astype(int):
        win = img[max(r - radius, 0): r + radius + 1, max(c - radius, 0): c + radius + 1]
        hits += bool((win.max(axis=2) < 60).any())
    return hits / len(px)


def _probe_points(xy_m: np.ndarray, n: int = 60) -> np.ndarray:
    """n points evenly along a polyline, leaving out the ends (start/goal markers)."""
    s = plot._cumlen(xy_m)
    t = np.linspace(0.08, 0.92, n) * s[-1]
    return np.column_stack([np.interp(t, s, xy_m[:, 0]), np.interp(t, s, xy_m[:, 1])])


def test_png_has_the_declared_size(case: Case, tmp_path: Path) -> None:
    out = tmp_path / "plot.png"
    _plot(out, case)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out) as im:
        im.verify()
    with Image.open(out) as im:
        size = im.size
    t = case.world.terrain
    lay = plot.layout(t.width_m, t.height_m, title="x")
    assert size == lay.size_px
    # the map box keeps the terrain's aspect (square grid here) and fits in the figure
    _, _, w_in, h_in = lay.map_in
    assert w_in == pytest.approx(h_in * t.width_m / t.height_m)
    assert lay.map_in[0] + w_in < lay.cbar_in[0] < lay.width_in


def test_route_is_drawn_where_it_is(case: Case, tmp_path: Path) -> None:
    w = case.world
    t = w.terrain
    lay = plot.layout(t.width_m, t.height_m, title="x")
    route = case.spline_xy_m
    # another route: along the bottom edge then up the right one
    other = np.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9]]) * [t.width_m, t.height_m]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    _plot(a, case)
    _plot(b, case, spline=plot._densify(other, 5.0), grid=other)
    img_a, img_b = _pixels(a), _pixels(b)
    on_a = _black_hits(img_a, _to_px(_probe_points(route), w, lay))
    on_b = _black_hits(img_b, _to_px(_probe_points(other), w, lay))
    assert on_a >= 0.85, on_a
    assert on_b >= 0.85, on_b
    # each route is absent from the other picture (up to crossings and black labels)
    assert _black_hits(img_a, _to_px(_probe_points(other), w, lay)) <= 0.4
    assert _black_hits(img_b, _to_px(_probe_points(route), w, lay)) <= 0.4


def test_map_image_is_matplotlibs_three_layers(case: Case) -> None:
    """The pre-blended raster equals terrain, unflyable and masked-risk images drawn by
    matplotlib with the same colormaps and alphas (the plot before this one drew those)."""
    w = case.world
    t, risk = w.terrain, w.risk
    rows, cols = t.shape
    img, norm = plot._map_image(w, (rows, cols))
    assert norm is not None
    fig = plt.figure(figsize=(cols / 100, rows / 100), dpi=100)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    ext = (0, cols, 0, rows)
    ax.imshow(np.ma.masked_invalid(t.elevation_m), extent=ext, cmap="terrain", origin="upper",
              alpha=0.55, interpolation="nearest")
    unfly = ~w.flyable
    ax.imshow(np.ma.masked_where(~unfly, unfly.astype(float)), extent=ext, origin="upper",
              cmap="Greys", vmin=0, vmax=2.5, alpha=0.45, interpolation="nearest")
    rho = np.asarray(risk.rho, dtype=float)
    ax.imshow(np.ma.masked_less_equal(rho, norm.vmin), extent=ext, origin="upper", cmap="Reds",
              norm=LogNorm(norm.vmin, norm.vmax), alpha=0.45, interpolation="nearest")
    ax.set_xlim(0, cols)
    ax.set_ylim(0, rows)
    fig.canvas.draw()
    ref = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)  # type: ignore[attr-defined]
    plt.close(fig)
    assert unfly.any() and (rho > norm.vmin).any()  # every layer shows somewhere
    diff = np.abs(ref - img[..., :3].astype(int)).max(axis=2)
    assert np.median(diff) <= 2
    assert (diff > 8).mean() < 0.01


def test_contour_labels_are_clabels(case: Case) -> None:
    """Same count and places as ax.clabel's own Texts, drawn as one glyph collection."""
    e = case.world.terrain.elevation_m
    placed = []
    for ours in (True, False):
        fig = plt.figure(figsize=(5, 5), dpi=plot.DPI)
        ax = fig.add_axes((0.1, 0.1, 0.8, 0.8))
        cs = ax.contour(e, levels=8, colors="0.35", linewidths=0.5)
        if ours:
            xy = plot._contour_labels(ax, cs, fontsize=6, fmt="%.0f", colour="0.35")
            colls = [c for c in ax.collections if isinstance(c, PathCollection)]
            assert len(colls) == 1 and len(colls[0].get_paths()) == len(xy)
            assert not ax.texts
        else:
            xy = np.array([tx.get_position() for tx in ax.clabel(cs, fontsize=6, fmt="%.0f")])
        placed.append(xy)
        plt.close(fig)
    assert len(placed[0]) > 0
    np.testing.assert_allclose(placed[0], placed[1], atol=1e-6)


def test_a_large_map_is_shaded_and_labels_only_long_contours(
        case: Case, monkeypatch: pytest.MonkeyPatch) -> None:
    """Beyond LARGE_MAP_CELLS (a mosaic) the terrain layer is shaded by a hillshade (never
    lighter; slopes facing away from the north-west light darkest) and clabel places
    labels only on contours spanning ``min_span_widths`` label widths: fewer of them."""
    w = case.world
    rows, cols = w.terrain.shape
    flat_img, _ = plot._map_image(w, (rows, cols))
    monkeypatch.setattr(plot, "LARGE_MAP_CELLS", 10)
    shaded, _ = plot._map_image(w, (rows, cols))
    darker = shaded[..., :3].astype(int).sum(axis=2) < flat_img[..., :3].astype(int).sum(axis=2)
    assert darker.mean() > 0.3
    assert (shaded[..., :3].astype(int) <= flat_img[..., :3].astype(int) + 1).all()
    counts = []
    for span in (None, 3.0):
        fig = plt.figure(figsize=(5, 5), dpi=plot.DPI)
        ax = fig.add_axes((0.1, 0.1, 0.8, 0.8))
        cs = ax.contour(w.terrain.elevation_m, levels=8, colors="0.35", linewidths=0.5)
        counts.append(len(plot._contour_labels(ax, cs, fontsize=6, fmt="%.0f", colour="0.35",
                                               min_span_widths=span)))
        plt.close(fig)
    assert 0 < counts[1] < counts[0]


def test_legend_goes_where_points_are_fewest() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 1, (500, 2))
    box, pad = (0.3, 0.2), (0.01, 0.01)
    for code, (ax_, ay) in plot._LOCS.items():
        # clear a region around one location's box: that location wins
        x0, y0 = 0.01 + ax_ * (0.98 - 0.3), 0.01 + ay * (0.98 - 0.2)
        inside = ((pts[:, 0] >= x0) & (pts[:, 0] <= x0 + 0.3)
                  & (pts[:, 1] >= y0) & (pts[:, 1] <= y0 + 0.2))
        got = plot._legend_loc(box, pts[~inside], pad=pad)
        if code == 7:  # "center right" is the same box as 5 ("right"), which comes first
            assert got == 5
        else:
            assert got == code
    assert plot._legend_loc(box, np.zeros((0, 2)), pad=pad) == 1  # like "best": upper right


def test_layout_follows_aspect_and_wraps_title() -> None:
    wide = plot.layout(90_000.0, 30_000.0, title="t")
    tall = plot.layout(30_000.0, 90_000.0, title="t")
    assert wide.map_in[2] / wide.map_in[3] == pytest.approx(3.0)
    assert tall.map_in[3] / tall.map_in[2] == pytest.approx(3.0)
    assert tall.height_in > wide.height_in
    long = plot.layout(30_000.0, 90_000.0, title="word " * 60)
    assert long.title.count("\n") >= 1
    assert long.height_in > tall.height_in
    assert long.title.replace("\n", " ").split() == ["word"] * 60


def test_decade_labels() -> None:
    assert [plot._decade(v) for v in (1e-3, 1.0, 10.0, 1e7, 2.5)] == [
        "10\u207b\u00b3", "10\u2070", "10\u00b9", "10\u2077", "2.5"]


def test_without_radars_or_spline(tmp_path: Path) -> None:
    c = _case(BASE_SCENARIO, tmp_path / "plain.toml")
    out = tmp_path / "plain.png"
    plot.plot_plan(out, world=c.world, grid_xy_m=c.grid_xy_m)
    t = c.world.terrain
    lay = plot.layout(t.width_m, t.height_m, title="x")
    img = _pixels(out)
    assert img.shape[:2] == (lay.size_px[1], lay.size_px[0])
    # the dashed grid path (royal blue) shows along the grid route
    px = np.round(_to_px(_probe_points(c.grid_xy_m), c.world, lay)).astype(int)
    blue = [np.abs(img[max(r - 2, 0): r + 3, max(k - 2, 0): k + 3] - (65, 105, 225))
            .max(axis=2).min() < 40 for r, k in px]
    assert np.mean(blue) >= 0.5  # dashes: about 3/4 of the length is drawn


def test_pdetect_tick_labels_sit_outside_the_profile_and_rho_labels() -> None:
    """issue 29 item 13: the P_detect labels are not drawn inside the panel on rho's spine."""
    import matplotlib.pyplot as plt

    from stealthplan.plot import pdetect_axis

    fig_in = (9.5, 4.0)
    fig = plt.figure(figsize=fig_in, dpi=110)
    prof = fig.add_axes((0.08, 0.15, 0.84, 0.75))
    tw = prof.twinx()
    tw.plot([0, 1], [0, 123.0])
    tw.set_ylabel("risk rho")
    tp = pdetect_axis(fig, prof, fig_in)
    tp.plot([0, 1], [0, 0.9])
    tp.set_ylim(0, 1)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    panel = prof.get_window_extent(r)
    assert tw.get_window_extent(r).bounds == pytest.approx(panel.bounds)  # moved together
    rho_right = max(t.get_window_extent(r).x1 for t in
                    [*tw.get_yticklabels(), tw.yaxis.label] if t.get_text())
    labels = [t for t in tp.get_yticklabels() if t.get_text()]
    assert labels
    for t in labels:
        box = t.get_window_extent(r)
        assert box.x0 >= panel.x1 and box.x0 >= rho_right - 1, (t.get_text(), box, rho_right)
        assert box.x1 <= fig.bbox.x1  # and on the figure
    plt.close(fig)
