"""``tradeoff``: route length against P_detect over a range of mu (the detection objective's
front), the exposure objective's route marked, as a table, CSV or JSON, and a plot."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ..errors import InputError
from .args import Subcommands, add_command, add_format, add_max_memory, write_rows
from .console import Console

COLUMNS = ("objective", "mu", "length_m", "p_detect", "exposure_m", "flight_time_s",
           "marginal_m_per_pp")


def _mus(text: str) -> list[float]:
    try:
        out = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of numbers: {text!r}") from None
    if not out or any(not (math.isfinite(m) and m >= 0.0) for m in out):
        raise argparse.ArgumentTypeError(f"mu values must be finite and >= 0, got {text!r}")
    return sorted(out)


def register(sub: Subcommands) -> None:
    """Add ``tradeoff`` to the main parser's subcommands."""
    c = add_command(sub, "tradeoff", cmd_tradeoff,
                    help="route length against P_detect over a range of mu",
                    description="Plan the scenario with the detection objective at each mu "
                    "(metres per unit of -ln(1 - P_detect)) and once with the exposure "
                    "objective; print each exported route's length, P_detect, exposure and "
                    "flight time, and how many metres each percentage point of P_detect "
                    "removed costs (marginal_m_per_pp).")
    c.add_argument("scenario", type=Path, help="scenario TOML file")
    c.add_argument("--mu", type=_mus, metavar="LIST",
                   help="comma-separated mu values (default 0,1e3,1e4,...,1e9)")
    add_format(c)
    c.add_argument("--plot", type=Path, metavar="PNG", help="also write the front as a plot")
    add_max_memory(c)


def _fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _plot(path: Path, rows: list[dict[str, object]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    det = [r for r in rows if r["objective"] == "detection" and r["p_detect"] is not None]
    exp = [r for r in rows if r["objective"] == "exposure"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot([float(r["length_m"]) / 1e3 for r in det],  # type: ignore[arg-type]
            [float(r["p_detect"]) for r in det], "o-",  # type: ignore[arg-type]
            label="detection objective")
    for j, r in enumerate(det):  # labels alternate above and below: neighbours crowd
        ax.annotate(f"mu={float(r['mu']):.0e}", (float(r["length_m"]) / 1e3,  # type: ignore[arg-type]
                                               float(r["p_detect"])),  # type: ignore[arg-type]
                    fontsize=7, xytext=(4, 6 if j % 2 == 0 else -12),
                    textcoords="offset points")
    for r in exp:
        ax.plot(float(r["length_m"]) / 1e3, float(r["p_detect"]),  # type: ignore[arg-type]
                "r*", markersize=12, label="exposure objective")
    ax.set_xlabel("route length (km)")
    ax.set_ylabel("P_detect (exported waypoints)")
    ps = [float(r["p_detect"]) for r in det + exp]  # type: ignore[arg-type]
    if ps and min(ps) > 0.0:  # a front spans decades of P_detect
        ax.set_yscale("log")
    else:
        ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    target = path.absolute()
    tmp = target.with_name(f".{target.stem}.{os.getpid()}.tmp.png")
    try:
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, target)
    except OSError as exc:
        raise InputError(f"cannot write the plot: {exc.strerror or exc}",
                         file=str(path)) from None
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


def cmd_tradeoff(args: argparse.Namespace, con: Console) -> int:
    from ..scenario import load_scenario
    from ..tradeoff import DEFAULT_MUS, tradeoff

    scenario = load_scenario(args.scenario)
    res = tradeoff(scenario, args.mu or DEFAULT_MUS, max_memory_bytes=args.max_memory,
                   on_stage=con.stage)
    rows = [r.as_dict() for r in res]
    if args.plot is not None:
        con.stage("writing plot")
        _plot(args.plot, rows, f"{scenario.name}: length against P_detect")
    con.close()
    out = sys.stdout
    if not write_rows(out, args.format, rows, COLUMNS):
        width = {k: max(len(k), *(len(_fmt(r[k])) for r in rows)) for k in COLUMNS}
        out.write("  ".join(k.rjust(width[k]) for k in COLUMNS) + "\n")
        for r in rows:
            out.write("  ".join(_fmt(r[k]).rjust(width[k]) for k in COLUMNS) + "\n")
        for r in rows:
            if r["problem"]:
                out.write(f"mu {r['mu']}: {r['problem']}\n")
    return 0
