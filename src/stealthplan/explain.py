"""``plan --explain PNG``: the passable regions, the start, the goal and what separates them
(:mod:`.blockage`), drawn whether or not the plan succeeds (a file of its own, so that
``--out`` stays all or nothing)."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.artist import Artist
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from .blockage import Blockage, find_blockage, unreachable_message

if TYPE_CHECKING:
    from .pipeline import World


#: Region colours: unflyable, high-risk, other passable, the start's region, the goal's, the
#: pass that a higher threshold would open.
_COLOURS = ("#9e9e9e", "#e57373", "#fff59d", "#a5d6a7", "#90caf9", "#ff9800")
_LABELS = ("unflyable terrain (above threshold - clearance)", "high-risk radar zone",
           "passable, reached from neither", "passable: the start's region",
           "passable: the goal's region", "the lowest pass (opens at the threshold named)")


def region_map(world: World, blockage: Blockage | None) -> npt.NDArray[np.int8]:
    """Each cell's category, an index into the colours above."""
    cat = np.zeros(world.terrain.shape, dtype=np.int8)
    cat[world.flyable & world.risk.high_risk] = 1
    cat[world.passable] = 2
    if blockage is None:  # connected: one region holds both
        from scipy import ndimage

        labels, _ = ndimage.label(world.passable)
        cat[labels == labels[world.start_cell]] = 3
        return cat
    cat[blockage.labels == blockage.start_region] = 3
    cat[blockage.labels == blockage.goal_region] = 4
    if blockage.saddle_threshold_m is not None:
        clearance = world.scenario.flight.clearance_m
        elev = world.terrain.elevation_m
        opens = np.isfinite(elev) & (elev <= blockage.saddle_threshold_m - clearance)
        cat[opens & ~world.flyable] = 5
    return cat


def plot_explain(path: str | Path, world: World) -> str:
    """Draw the regions of ``world`` to ``path`` (PNG); returns the one-line verdict."""
    blockage = find_blockage(world)
    verdict = ("start and goal are in one passable region: the search can connect them"
               if blockage is None else unreachable_message(world, blockage))
    cat = region_map(world, blockage)
    t = world.terrain
    km = 1e-3
    extent = (0.0, t.width_m * km, 0.0, t.height_m * km)
    aspect = t.height_m / max(t.width_m, 1e-9)
    width_in = 9.0
    fig = plt.figure(figsize=(width_in, min(14.0, max(4.0, width_in * aspect)) + 2.0), dpi=100)
    ax = fig.add_axes((0.08, 0.22, 0.88, 0.66))
    ax.imshow(cat, cmap=ListedColormap(_COLOURS), vmin=0, vmax=len(_COLOURS) - 1,
              extent=extent, origin="upper", interpolation="nearest")
    blocking = set(blockage.radars) if blockage is not None else set()
    for r in world.risk.radars:
        colour = "darkred" if r.name in blocking else "black"
        ax.plot(r.x_m * km, r.y_m * km, "^", color=colour, ms=9, mec="white")
        ax.annotate(r.name + (" (blocks)" if r.name in blocking else ""),
                    (r.x_m * km, r.y_m * km), xytext=(5, 5), textcoords="offset points",
                    color=colour, fontsize=9)
    sx, sy = world.start_xy_m
    gx, gy = world.goal_xy_m
    ax.plot(sx * km, sy * km, "o", mfc="none", mec="red", mew=2.5, ms=12, label="start")
    ax.plot(gx * km, gy * km, "*", color="gold", mec="black", ms=16, label="goal")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    used = sorted(set(np.unique(cat).tolist()))
    handles: list[Artist] = [Patch(color=_COLOURS[i], label=_LABELS[i]) for i in used]
    handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2,
              fontsize=8, frameon=False)
    f = world.scenario.flight
    ax.set_title(f"{world.scenario.name}: passable regions at threshold "
                 f"{f.threshold_altitude_m:g} m AMSL, clearance {f.clearance_m:g} m",
                 fontsize=10)
    fig.text(0.02, 0.98, "\n".join(textwrap.wrap(verdict, 150)), va="top", fontsize=7.5)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    plt.close(fig)
    return verdict
