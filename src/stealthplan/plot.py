"""Figures (Agg backend): the paper's Figures 7, 9 and 10, plus a route profile.

Why one module past 500 lines: ``plot.png`` and ``flown.png`` draw the same map (hillshade,
coverage, zones, route, layout and legend placement) and differ only in what is laid on it;
the shared helpers would otherwise be imported back and forth between two figure modules."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PathCollection
from matplotlib.colors import LogNorm
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath
from matplotlib.ticker import FuncFormatter

from .arrays import FloatArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .detection import RouteDetection
    from .pipeline import World

DPI = 110
#: PNG deflate level: 1 writes a ~30 % larger file than the default 6 in a fifth of the time
#: (the encoder was 10 % of the plot on an SRTM tile).
PNG_COMPRESS_LEVEL = 1


def _cumlen(xy: FloatArray) -> FloatArray:
    d = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(d)])


def _densify(xy: FloatArray, step_m: float) -> FloatArray:
    s = _cumlen(xy)
    if s[-1] <= 0:
        return xy
    t = np.linspace(0.0, s[-1], max(2, int(s[-1] / step_m) + 1))
    return np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])


def _thin(xy: FloatArray, step_m: float) -> FloatArray:
    """Every k-th vertex (ends kept) so consecutive ones are about ``step_m`` apart: a drawn
    line needs no more than a few vertices per pixel, and legend placement and drawing cost
    grow with the vertex count (a 150 km route sampled every 7 m has 20 000)."""
    if len(xy) < 3:
        return xy
    mean = float(_cumlen(xy)[-1]) / (len(xy) - 1)
    k = int(step_m / mean) if mean > 0 else 1
    if k <= 1:
        return xy
    return np.vstack([xy[::k], xy[-1:]])


@dataclass(frozen=True)
class Layout:
    """Figure size and axes rectangles (inches from the bottom left) of ``plot_plan``."""

    width_in: float
    height_in: float
    map_in: tuple[float, float, float, float]  # left, bottom, width, height
    cbar_in: tuple[float, float, float, float]
    profile_in: tuple[float, float, float, float]
    title: str

    @property
    def size_px(self) -> tuple[int, int]:
        """PNG width and height in pixels at ``DPI`` (Agg truncates)."""
        return int(self.width_in * DPI), int(self.height_in * DPI)


# Margins (inches) for tick labels, axis labels, the colorbar and its label, the twin axis.
_LEFT, _RIGHT, _BOTTOM, _GAP, _PROFILE_H = 0.8, 0.25, 0.55, 0.75, 2.3
_CBAR_PAD, _CBAR_W, _CBAR_LABEL = 0.12, 0.22, 0.85
_TWIN_RIGHT, _MAP_MAX_IN, _MIN_W_IN, _TITLE_LINE_IN = 0.8, 8.0, 9.5, 0.19


def layout(width_m: float, height_m: float, *, title: str) -> Layout:
    """Fixed layout fitted to the map's aspect: the map fills an at most 8 x 8 in box
    with equal axes, so nothing needs ``bbox_inches="tight"`` (which draws the figure twice)."""
    aspect = height_m / width_m if width_m > 0 else 1.0
    # keep both sides >= 1.5 in so a thin strip of terrain still shows as a map
    map_w = min(_MAP_MAX_IN, _MAP_MAX_IN / aspect) if aspect > 0 else _MAP_MAX_IN
    map_h = max(1.5, map_w * aspect)
    map_w = max(1.5, map_h / aspect)
    right_of_map = _CBAR_PAD + _CBAR_W + _CBAR_LABEL
    fig_w = max(_MIN_W_IN, _LEFT + map_w + right_of_map + _RIGHT)
    # the title is centred over the map; wrap it to what fits (DejaVu Sans 10 pt: ~13 chars/in)
    centre = _LEFT + map_w / 2
    room_in = 2 * min(centre, fig_w - centre) - 0.2
    lines = textwrap.wrap(title, width=max(20, int(room_in * 12.5))) or [""]
    top = 0.2 + _TITLE_LINE_IN * len(lines)
    fig_h = _BOTTOM + _PROFILE_H + _GAP + map_h + top
    map_b = _BOTTOM + _PROFILE_H + _GAP
    return Layout(
        width_in=fig_w, height_in=fig_h,
        map_in=(_LEFT, map_b, map_w, map_h),
        cbar_in=(_LEFT + map_w + _CBAR_PAD, map_b, _CBAR_W, map_h),
        profile_in=(_LEFT, _BOTTOM, fig_w - _LEFT - _TWIN_RIGHT, _PROFILE_H),
        title="\n".join(lines))


def _rect(fig_in: tuple[float, float], r: tuple[float, float, float, float]
          ) -> tuple[float, float, float, float]:
    w, h = fig_in
    return r[0] / w, r[1] / h, r[2] / w, r[3] / h


_TERRAIN_ALPHA, _UNFLY_ALPHA, _RISK_ALPHA = 0.55, 0.45, 0.45
_UNCERTAIN_ALPHA = 0.6
_UNCERTAIN_RGB = (0.42, 0.1, 0.6)


def _colours(cmap_name: str, z01: npt.NDArray[np.floating]) -> npt.NDArray[np.float32]:
    """RGB of ``z01`` (0..1) in a colormap, indexed as ``Colormap.__call__`` does (x * N,
    truncated; 1.0 is the last entry), from a float32 table: 5x faster on a million pixels."""
    cmap = plt.get_cmap(cmap_name)
    lut = np.asarray(cmap(np.linspace(0.0, 1.0, cmap.N))[:, :3], dtype=np.float32)
    idx = np.clip((z01 * cmap.N).astype(np.intp), 0, cmap.N - 1)
    out: npt.NDArray[np.float32] = lut[idx]
    return out


def _over(rgb: npt.NDArray[np.float32], colour: npt.ArrayLike,
          alpha: npt.NDArray[np.float32]) -> None:
    """The "over" compositing of a translucent layer, in place: rgb += alpha (colour - rgb);
    ``alpha`` (rows x cols) is 0 where the layer is masked."""
    rgb += alpha[..., None] * (np.asarray(colour, dtype=np.float32) - rgb)


#: Maps more cells across than this (beyond one SRTM1 tile's planning grid: a mosaic) are
#: drawn over a hillshade, with half the contour levels, labelled where long.
LARGE_MAP_CELLS = 4200


def _map_image(world: World, shape_px: tuple[int, int]
               ) -> tuple[npt.NDArray[np.uint8], LogNorm | None]:
    """The map's raster layers at ``shape_px`` (rows, cols; nearest cell per pixel) blended
    over white as three translucent images would be: terrain ("terrain" colours, alpha 0.55),
    unflyable cells (grey, 0.45) and the masked risk rho above its 5th percentile (log
    "Reds", 0.45); on a large map (LARGE_MAP_CELLS) the terrain is shaded by a hillshade of
    the pixels' elevations (light from the north-west). Returns RGBA bytes and the risk
    colour scale (None when no cell has risk)."""
    terrain, risk = world.terrain, world.risk
    rows, cols = terrain.shape
    h, w = shape_px
    ri = ((np.arange(h) + 0.5) * (rows / h)).astype(np.intp)
    ci = ((np.arange(w) + 0.5) * (cols / w)).astype(np.intp)
    cells = np.ix_(ri, ci)
    rgb = np.ones((h, w, 3), dtype=np.float32)
    elev = np.asarray(terrain.elevation_m[cells], dtype=np.float32)
    ok = np.isfinite(elev)
    if ok.any():
        lo, hi = float(elev[ok].min()), float(elev[ok].max())
        z = np.where(ok, (elev - lo) / (hi - lo) if hi > lo else 0.0, 0.0)
        _over(rgb, _colours("terrain", z), np.where(ok, np.float32(_TERRAIN_ALPHA),
                                                     np.float32(0.0)))
        if max(rows, cols) > LARGE_MAP_CELLS and hi > lo:
            from matplotlib.colors import LightSource

            px_m = terrain.cell_size_m * max(rows / h, cols / w)
            shade = LightSource(azdeg=315, altdeg=45).hillshade(
                np.where(ok, elev, lo), vert_exag=1.0, dx=px_m, dy=px_m)
            rgb *= (0.45 + 0.55 * shade.astype(np.float32))[..., None]
    unfly = ~np.asarray(world.flyable)[cells]
    if unfly.any():
        _over(rgb, plt.get_cmap("Greys")(1.0 / 2.5)[:3],
              unfly.astype(np.float32) * np.float32(_UNFLY_ALPHA))
    norm = None
    rho = np.asarray(risk.rho[cells], dtype=np.float32)
    if risk.radars and np.any(rho > 0):
        vmin = max(float(np.percentile(rho[rho > 0], 5)), 1e-4)
        vmax = max(float(rho.max()), vmin * 10)
        norm = LogNorm(vmin=vmin, vmax=vmax)
        shown = rho > vmin
        if shown.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                z = np.log(np.maximum(rho, vmin) / vmin) / np.float32(np.log(vmax / vmin))
            _over(rgb, _colours("Reds", z),
                  shown.astype(np.float32) * np.float32(_RISK_ALPHA))
    out = np.full((h, w, 4), 255, dtype=np.uint8)
    out[..., :3] = np.round(rgb * 255.0)
    return out, norm


# matplotlib's legend location codes in the order loc="best" tries them (ties go to the
# first): 1 upper right, 2 upper left, 3 lower left, 4 lower right, 5 right, 6 center left,
# 7 center right, 8 lower center, 9 upper center, 10 center; as (x, y) anchors 0/0.5/1.
_LOCS = {1: (1.0, 1.0), 2: (0.0, 1.0), 3: (0.0, 0.0), 4: (1.0, 0.0), 5: (1.0, 0.5),
         6: (0.0, 0.5), 7: (1.0, 0.5), 8: (0.5, 0.0), 9: (0.5, 1.0), 10: (0.5, 0.5)}


def _legend_loc(box: tuple[float, float], pts: FloatArray, *, pad: tuple[float, float]) -> int:
    """The legend location code whose ``box`` (width, height in axes fractions, ``pad`` from
    the edges) covers the fewest of ``pts`` (axes fractions): loc="best" from the points we
    drew instead of matplotlib's search over every artist, which measures each contour
    label and costs 0.15 s a draw on an SRTM tile."""
    (bw, bh), (px, py) = box, pad
    x, y = pts[:, 0], pts[:, 1]
    best, best_n = 1, -1
    for code, (ax_, ay) in _LOCS.items():
        x0 = px + ax_ * (1 - 2 * px - bw)
        y0 = py + ay * (1 - 2 * py - bh)
        n = int(np.count_nonzero((x >= x0) & (x <= x0 + bw) & (y >= y0) & (y <= y0 + bh)))
        if best_n < 0 or n < best_n:
            best, best_n = code, n
    return best


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _decade(value: float, _pos: int | None = None) -> str:
    """Log-axis tick label: 10 to a superscript power for decades, else %g."""
    if value > 0:
        e = round(float(np.log10(value)))
        if np.isclose(value, 10.0 ** e, rtol=1e-9):
            return "10" + str(e).translate(_SUPERSCRIPT)
    return f"{value:g}"


def _contour_labels(ax: Any, cs: Any, *, fontsize: float, fmt: str, colour: str,
                    min_span_widths: float | None = None) -> FloatArray:
    """Label ``cs`` where and as ``clabel`` would (its placement, rotation and inline breaks),
    but draw all labels as one collection of glyph outlines instead of one Text each: an
    SRTM tile gets ~200 labels, and creating and drawing them as Texts was a third of the
    plot. ``min_span_widths``: label only contours spanning that many label widths (clabel:
    1.2). Returns the label positions (data units)."""
    placed: list[tuple[float, float, float, str]] = []
    if min_span_widths is not None:
        span = float(min_span_widths)

        def long_enough(line: FloatArray, width: float) -> bool:
            return len(line) > 0 and bool((np.ptp(line, axis=0) > span * width).any())

        setattr(cs, "print_label", long_enough)  # noqa: B010 (an instance override)

    def record(x: float, y: float, rotation: float, lev: float, cvalue: float) -> None:
        placed.append((x, y, rotation, cs.get_text(lev, fmt)))
        cs.labelXYs.append((x, y))  # clabel's too_close() keeps labels apart with these

    setattr(cs, "add_label", record)  # noqa: B010 (an instance override, not an attribute)
    ax.clabel(cs, fontsize=fontsize, fmt=fmt)
    if not placed:
        return np.zeros((0, 2))
    prop = FontProperties(size=fontsize)
    glyphs: dict[str, tuple[FloatArray, Any]] = {}
    inv = ax.transData.inverted()
    paths = []
    xy = np.array([(x, y) for x, y, _, _ in placed])
    for (x, y, rotation, text) in placed:
        if text not in glyphs:
            tp = TextPath((0.0, 0.0), text, prop=prop)
            # centred like ha/va="center" (on the control points' box: Path.get_extents
            # solves every Bezier segment, 3 ms a string); points -> display pixels
            mid = (tp.vertices.min(axis=0) + tp.vertices.max(axis=0)) / 2
            glyphs[text] = ((tp.vertices - mid) * (DPI / 72.0), tp.codes)
        v, codes = glyphs[text]
        c, s = np.cos(np.radians(rotation)), np.sin(np.radians(rotation))
        paths.append(MplPath(inv.transform(v @ np.array([[c, s], [-s, c]]) + (x, y)), codes))
    ax.add_collection(PathCollection(paths, facecolors=colour, edgecolors="none",
                                     linewidths=0, zorder=cs.get_zorder() + 2,
                                     transform=ax.transData), autolim=False)
    out: FloatArray = inv.transform(xy)
    return out


# the first three as before; more for compare's rows (a curve per reading of section 5.2)
_CURVE_COLOURS = ("k", "darkorange", "green", "purple", "crimson", "teal", "saddlebrown",
                  "magenta", "olive", "dodgerblue")
_CURVE_STYLES = ("-", "-", "-.", "--", "-.", ":", "--", "-", "-.", ":")


def _draw_zones(ax: Any, zones: Any, km: float) -> list[FloatArray]:
    """The no-fly zones, hatched purple outlines named at their centroid (issue 26); their
    outlines (km) for the legend to keep clear of."""
    from matplotlib.patches import Circle, Polygon

    out: list[FloatArray] = []
    for k, z in enumerate(zones):
        label = "no-fly zone" if k == 0 else None
        style = dict(fill=False, hatch="///", edgecolor="purple", lw=1.4, label=label)
        if z.ring_xy_m is not None:
            ring = np.asarray(z.ring_xy_m, dtype=float) * km
            ax.add_patch(Polygon(ring, closed=True, **style))
            cx, cy = ring.mean(axis=0)
        else:
            cx, cy = z.centre_xy_m[0] * km, z.centre_xy_m[1] * km
            ax.add_patch(Circle((cx, cy), z.radius_m * km, **style))
            a = np.linspace(0.0, 2.0 * np.pi, 24)
            ring = np.column_stack([cx + z.radius_m * km * np.cos(a),
                                    cy + z.radius_m * km * np.sin(a)])
        ax.annotate(z.name, (cx, cy), fontsize=7, color="purple", ha="center")
        out.append(ring)
    return out


def _map_figure(world: World, lay: Layout
                ) -> tuple[Figure, Axes, tuple[int, int], LogNorm | None]:
    """The figure of ``lay`` with the map's axes (km, equal aspect) and its background image;
    the image's shape (rows, cols of pixels) and the risk's colour scale (None: no risk)
    for what is drawn over it."""
    terrain = world.terrain
    km = 1e-3
    rows, cols = terrain.shape
    extent = (0.0, terrain.width_m * km, 0.0, terrain.height_m * km)
    fig_in = (lay.width_in, lay.height_in)
    fig = plt.figure(figsize=fig_in, dpi=DPI)
    ax = fig.add_axes(_rect(fig_in, lay.map_in))
    # limits and aspect first: the contour labels are placed in screen space (the axes box
    # already has the map's aspect, so "equal" moves nothing)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    # One RGB image at about the axes' pixel size, the three layers (terrain, unflyable,
    # masked risk) blended over white as matplotlib would: three full-grid images cost
    # 0.2-0.3 s to colour-map and resample on an SRTM tile, this one ~30 ms.
    shape_px = (min(rows, int(np.ceil(lay.map_in[3] * DPI))),
                min(cols, int(np.ceil(lay.map_in[2] * DPI))))
    rgb, rho_norm = _map_image(world, shape_px)
    ax.imshow(rgb, extent=extent, origin="upper", interpolation="nearest")
    return fig, ax, shape_px, rho_norm


def _high_risk_outline(ax: Any, world: World) -> None:
    """The outline of the high-risk cells, from at most ~1200 cells across, like the images
    used to be."""
    terrain = world.terrain
    km = 1e-3
    rows, cols = terrain.shape
    k = max(1, int(np.ceil(max(rows, cols) / 1200)))
    hr = world.risk.high_risk[::k, ::k]
    if hr.any():
        x = (np.arange(cols)[::k] + 0.5) * terrain.cell_size_m * km
        y = (rows - np.arange(rows)[::k] - 0.5) * terrain.cell_size_m * km
        ax.contour(x, y, hr.astype(float), levels=[0.5], colors="darkred", linewidths=1.0)


def plot_plan(path: str | Path, *, world: World, grid_xy_m: FloatArray,
              spline_xy_m: FloatArray | None = None, waypoints_xy_m: FloatArray | None = None,
              title: str = "", detection: RouteDetection | None = None,
              seen_share: npt.NDArray[np.floating] | None = None,
              curves: list[tuple[FloatArray, str]] | None = None) -> None:
    """Map (contours, radars, masked coverage, start, goal, grid path, spline, waypoints) and
    the route profile (terrain and flight altitude, risk along the route). ``detection`` (a
    detection.RouteDetection of the waypoint polyline) adds the cumulative P_detect to the
    profile; ``seen_share`` (rows x cols, the share of uncertainty draws in which a radar
    sees each cell) shades the map where coverage is uncertain (0 < share < 1). ``curves``
    are further (points, label) trajectories drawn over the map (``compare``: the paper's
    Figure 10 with both methods); the profile follows the first of them without a spline.

    Why one function of ~140 lines: it is the figure's drawing list, layer over layer in the
    order they are stacked on the two axes; every layer is a few matplotlib calls, and the
    shared pieces (the map figure, the high-risk outline) are helpers already."""
    terrain = world.terrain
    risk = world.risk
    km = 1e-3
    rows, cols = terrain.shape
    extent = (0.0, terrain.width_m * km, 0.0, terrain.height_m * km)
    f = world.scenario.flight
    lay = layout(terrain.width_m, terrain.height_m, title=title or (
        f"{world.scenario.name}: threshold {f.threshold_altitude_m:g} m AMSL "
        f"(grey: unflyable, red: radar risk, dark red: high-risk outline)"))
    fig_in = (lay.width_in, lay.height_in)
    fig, ax, shape_px, rho_norm = _map_figure(world, lay)
    if seen_share is not None:
        ri = ((np.arange(shape_px[0]) + 0.5) * (rows / shape_px[0])).astype(np.intp)
        ci = ((np.arange(shape_px[1]) + 0.5) * (cols / shape_px[1])).astype(np.intp)
        share = np.asarray(seen_share, dtype=np.float32)[np.ix_(ri, ci)]
        some = (share > 0.0) & (share < 1.0)
        if some.any():
            # opaque where a cell is seen in half the draws, clear where in none or all
            layer = np.zeros(share.shape + (4,), dtype=np.float32)
            layer[..., :3] = np.asarray(_UNCERTAIN_RGB, dtype=np.float32)
            layer[..., 3] = np.float32(_UNCERTAIN_ALPHA) * 4.0 * share * (1.0 - share)
            ax.imshow(layer, extent=extent, origin="upper", interpolation="nearest")
            ax.plot([], [], "s", ms=8, color=_UNCERTAIN_RGB, alpha=_UNCERTAIN_ALPHA,
                    label="coverage uncertain (seen in ~half the draws)")
    # Contours from at most ~600 cells across: on rough terrain a finer grid only adds tiny
    # closed loops, each labelled, which costs seconds and clutters the map.
    kc = max(1, int(np.ceil(max(rows, cols) / 600)))
    elev_c = terrain.elevation_m[::kc, ::kc]
    finite = np.isfinite(elev_c)
    marks: list[FloatArray] = []  # what the legend should not cover (km)
    if finite.any():
        lo, hi = np.nanmin(elev_c), np.nanmax(elev_c)
        if hi > lo:
            xc = (np.arange(cols)[::kc] + 0.5) * terrain.cell_size_m * km
            yc = (rows - np.arange(rows)[::kc] - 0.5) * terrain.cell_size_m * km
            large = max(rows, cols) > LARGE_MAP_CELLS  # over a hillshade
            cs = ax.contour(xc, yc, np.where(finite, elev_c, lo), levels=6 if large else 12,
                            colors="0.35", linewidths=0.4 if large else 0.5)
            # a map beyond one SRTM tile (a mosaic: ~2000 labels, 3-5 s of clabel) labels
            # only the contours that span three label widths (a few hundred)
            marks.append(_contour_labels(ax, cs, fontsize=6, fmt="%.0f", colour="0.35",
                                         min_span_widths=3.0 if large else None))
    cax = fig.add_axes(_rect(fig_in, lay.cbar_in))
    if rho_norm is not None:
        cb = fig.colorbar(ScalarMappable(norm=rho_norm, cmap="Reds"), cax=cax,
                          alpha=_RISK_ALPHA, label="risk rho = sum alpha (R_max/R)^4 (masked)")
        # decades as 10 and Unicode superscripts: the same look as the default mathtext
        # labels, which parse each label anew on every figure (30 ms)
        cb.ax.yaxis.set_major_formatter(FuncFormatter(_decade))
        _high_risk_outline(ax, world)
    else:
        cax.set_axis_off()
    for r in risk.radars:
        ax.plot(r.x_m * km, r.y_m * km, marker="^", ms=11, color="red", mec="k", ls="none")
        ax.annotate(r.name, (r.x_m * km, r.y_m * km), textcoords="offset points",
                    xytext=(6, 6), fontsize=7)
    if risk.radars:
        marks.append(np.array([(r.x_m * km, r.y_m * km) for r in risk.radars]))
    marks.extend(_draw_zones(ax, getattr(world, "zones", ()), km))
    # vertices ~ a third of a pixel apart at the figure's ~1000 px map width
    px_m = max(terrain.width_m, terrain.height_m) / 3000.0
    grid_xy_m = _thin(np.asarray(grid_xy_m, dtype=float), px_m)
    ax.plot(grid_xy_m[:, 0] * km, grid_xy_m[:, 1] * km, "--", color="royalblue", lw=1.2,
            label=f"grid path (A*, w={world.scenario.search.w:g})")
    step_m = max(terrain.width_m, terrain.height_m) / 200  # legend-placement probes
    marks.append(_densify(grid_xy_m, step_m) * km)
    if spline_xy_m is not None:
        drawn = _thin(np.asarray(spline_xy_m, dtype=float), px_m)
        ax.plot(drawn[:, 0] * km, drawn[:, 1] * km, "-", color="k", lw=1.8,
                label="B-spline trajectory")
        marks.append(_densify(drawn, step_m) * km)
    for k, (xy, label) in enumerate(curves or []):
        drawn = _thin(np.asarray(xy, dtype=float), px_m)
        ax.plot(drawn[:, 0] * km, drawn[:, 1] * km, _CURVE_STYLES[k % len(_CURVE_STYLES)],
                color=_CURVE_COLOURS[k % len(_CURVE_COLOURS)], lw=1.6, label=label)
        marks.append(_densify(drawn, step_m) * km)
    if waypoints_xy_m is not None and len(waypoints_xy_m):
        ax.plot(waypoints_xy_m[:, 0] * km, waypoints_xy_m[:, 1] * km, "o", ms=3.5,
                mfc="yellow", mec="k", ls="none", label=f"waypoints ({len(waypoints_xy_m)})")
        marks.append(np.asarray(waypoints_xy_m, dtype=float) * km)
    sx, sy = world.start_xy_m
    gx, gy = world.goal_xy_m
    ax.plot(sx * km, sy * km, "o", ms=13, mfc="none", mec="red", mew=2.2, label="start")
    ax.plot(gx * km, gy * km, "*", ms=17, color="gold", mec="k", label="goal")
    marks.append(np.array([[sx, sy], [gx, gy]]) * km)
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(lay.title, fontsize=10, y=1.0)  # y: no search for top ticks
    leg = ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    box = leg.get_window_extent(fig.canvas.get_renderer())  # type: ignore[attr-defined]
    ax_w_px, ax_h_px = lay.map_in[2] * DPI, lay.map_in[3] * DPI
    pad_px = leg.borderaxespad * leg.prop.get_size_in_points() * DPI / 72
    pts = np.vstack(marks) / np.array([max(extent[1], 1e-9), max(extent[3], 1e-9)])
    leg.set_loc(_legend_loc((box.width / ax_w_px, box.height / ax_h_px), pts,
                            pad=(pad_px / ax_w_px, pad_px / ax_h_px)))

    prof = fig.add_axes(_rect(fig_in, lay.profile_in))
    route = spline_xy_m if spline_xy_m is not None else (
        curves[0][0] if curves else grid_xy_m)
    dense = _densify(route, max(terrain.cell_size_m / 3, 1.0))
    s = _cumlen(dense) * km
    ground = terrain.sample(dense[:, 0], dense[:, 1])
    alt = risk.altitude_at(dense[:, 0], dense[:, 1])
    prof.fill_between(s, np.nan_to_num(ground, nan=0.0), color="saddlebrown", alpha=0.35,
                      label="terrain under route")
    prof.plot(s, alt, color="k", lw=1.2, label="flight altitude z(p)")
    prof.axhline(f.threshold_altitude_m, color="0.3", ls=":", lw=1, label="threshold")
    prof.axhline(f.threshold_altitude_m - f.clearance_m, color="orange", ls=":", lw=1,
                 label="threshold - clearance")
    prof.set_xlabel("distance along route (km)")
    prof.set_ylabel("m AMSL")
    prof.set_xlim(0, max(float(s[-1]), 1e-3))
    prof.legend(loc="upper left", fontsize=7, ncol=2)
    if risk.radars:
        tw = prof.twinx()
        tw.plot(s, risk.rho_at(dense[:, 0], dense[:, 1]), color="red", lw=1.0)
        tw.set_ylabel("risk rho", color="red")
        tw.set_ylim(bottom=0)
    if detection is not None and waypoints_xy_m is not None and len(waypoints_xy_m):
        # P_detect after the looks so far, along the waypoint polyline (flown from the first
        # NAV_WAYPOINT), placed on the route's distance axis from the start
        wp = np.asarray(waypoints_xy_m, dtype=np.float64)
        d = np.linspace(0.0, float(_cumlen(wp)[-1]), 400)
        lead = float(np.hypot(*(wp[0] - np.asarray(route[0], dtype=np.float64))))
        tp = pdetect_axis(fig, prof, fig_in)
        tp.plot((d + lead) * km, detection.profile(d), color=_UNCERTAIN_RGB, lw=1.3)
        tp.set_ylim(0.0, max(1.05 * float(detection.p_detect), 1e-6))
        tp.text(0.995, 0.97, f"P_detect so far (total {detection.p_detect:.3g})",
                transform=tp.transAxes, ha="right", va="top", fontsize=7,
                color=_UNCERTAIN_RGB, bbox={"fc": "white", "ec": "none", "alpha": 0.7})
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    plt.close(fig)


#: The P_detect axis's spine, outside rho's tick labels and axis label (inches), and the
#: width the profile gives up for it.
_PDETECT_OUT_IN, _PDETECT_W_IN = 0.72, 0.5


def pdetect_axis(fig: Any, prof: Any, fig_in: tuple[float, float]) -> Any:
    """A third y axis for the profile's P_detect, its spine and tick labels right of the rho
    axis's labels (not inside the panel): the profile narrows by ``_PDETECT_W_IN``."""
    before = prof.get_position().bounds
    x0, y0, w, h = before
    narrower = (x0, y0, w - _PDETECT_W_IN / fig_in[0], h)
    for ax in fig.axes:  # the profile and its rho twin
        if np.allclose(ax.get_position().bounds, before):
            ax.set_position(narrower)
    tp = prof.twinx()
    tp.spines["right"].set_position(("outward", _PDETECT_OUT_IN * 72.0))
    tp.spines["right"].set_color(_UNCERTAIN_RGB)
    tp.tick_params(axis="y", labelsize=7, labelcolor=_UNCERTAIN_RGB, colors=_UNCERTAIN_RGB)
    return tp


def plot_flown(path: str | Path, *, world: World, planned: list[tuple[str, FloatArray]],
               flown: list[tuple[str, FloatArray, FloatArray]], title: str = "") -> None:
    """Planned polylines against flown tracks on the risk map, and each track's cross-track
    error over time. ``planned`` holds (label, waypoint polyline x/y in m); ``flown`` holds
    (label, track x/y in m (n x 2), cross-track error (m)), in the same order."""
    terrain = world.terrain
    km = 1e-3
    lay = layout(terrain.width_m, terrain.height_m, title=title or
                 f"{world.scenario.name}: planned route and flown tracks")
    fig_in = (lay.width_in, lay.height_in)
    fig, ax, _, _ = _map_figure(world, lay)
    _high_risk_outline(ax, world)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:cyan"]
    for i, (label, xy) in enumerate(planned):
        p = np.asarray(xy, dtype=float)
        ax.plot(p[:, 0] * km, p[:, 1] * km, "--o", color=colours[i % len(colours)], lw=0.9,
                ms=2.5, alpha=0.8, label=label)
    prof = fig.add_axes(_rect(fig_in, lay.profile_in))
    for i, (label, xy, xte) in enumerate(flown):
        c = colours[i % len(colours)]
        ax.plot(xy[:, 0] * km, xy[:, 1] * km, "-", color=c, lw=1.0, label=label)
        prof.plot(np.arange(len(xte)), xte, color=c, lw=0.9,
                  label=f"{label}: mean {np.mean(xte):.0f} m, max {np.max(xte):.0f} m")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(lay.title, fontsize=10, y=1.0)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    prof.set_xlabel("track sample (1 s each)")
    prof.set_ylabel("cross-track error (m)")
    prof.set_ylim(bottom=0)
    prof.legend(loc="upper right", fontsize=7)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    plt.close(fig)
