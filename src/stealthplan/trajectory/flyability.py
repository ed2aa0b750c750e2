"""Flyability of a trajectory or polyline, checked densely (SPEC section 3).

A point is flyable if its cell, and every cell within a small box around it, is passable
(so a densely sampled curve never crosses an impassable cell between samples), and the
curvature ``kappa = |x'y'' - y'x''| / |v|^3`` is at most ``1 / R_min`` with
``R_min = v^2 / (g tan(max_bank))`` (eq. 1: lateral acceleration ``|u| <= U = g tan(max_bank)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import BoolArray, FloatArray
from ..envelope import FlightEnvelope
from ..radar import RiskField
from ..terrain import Terrain
from .bspline import Trajectory


@dataclass(frozen=True)
class Violation:
    """One flyability failure: ``kind`` in {"turn_radius", "terrain", "high_risk",
    "impassable", "off_grid"}, at local (x_m, y_m); ``value``/``limit`` in the kind's unit
    (turn radius m, terrain m AMSL)."""

    kind: str
    x_m: float
    y_m: float
    value: float
    limit: float
    detail: str


def _box_cells_ok(
    passable: BoolArray, terrain: Terrain, x: FloatArray, y: FloatArray, half_m: float
) -> tuple[BoolArray, npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Per point: every cell meeting the square of half-width ``half_m`` around it is passable.

    Returns (ok, row, col) with row/col the first failing cell (or the point's own cell).
    """
    ok = np.ones(x.shape, dtype=bool)
    bad_r, bad_c = terrain.cell_of(x, y)
    # the box's corners, and for boxes wider than a cell the points between them at most a
    # cell apart, so that every cell the box meets is looked at
    n_off = max(1, int(math.ceil(2.0 * half_m / terrain.cell_size_m)))
    offsets = np.linspace(-half_m, half_m, n_off + 1)
    _box_kernel(passable, float(terrain.cell_size_m), np.ascontiguousarray(x, dtype=np.float64),
                np.ascontiguousarray(y, dtype=np.float64), offsets, ok, bad_r, bad_c)
    return ok, bad_r, bad_c


@njit(cache=True, nogil=True)
def _box_kernel(passable: BoolArray, cell: float, x: FloatArray, y: FloatArray,
                offsets: FloatArray, ok: BoolArray, bad_r: npt.NDArray[np.intp],
                bad_c: npt.NDArray[np.intp]) -> None:
    """Per point, the box's probes (dx outer, dy inner, as ``Terrain.cell_of`` locates them):
    ``ok`` False and the first failing cell in ``bad_r``/``bad_c`` where one is impassable or
    off the grid (the numpy passes over every probe took 1.3 s of a 440 km fairing)."""
    rows, cols = passable.shape
    for i in range(x.shape[0]):
        for dx in offsets:
            for dy in offsets:
                fr = math.floor(rows - (y[i] + dy) / cell)
                fc = math.floor((x[i] + dx) / cell)
                good = False
                if fr >= 0 and fr < rows and fc >= 0 and fc < cols:  # False for NaN
                    good = passable[int(fr), int(fc)]
                if not good:
                    if math.isfinite(fr) and math.isfinite(fc):
                        bad_r[i], bad_c[i] = int(fr), int(fc)
                    ok[i] = False
                    break
            if not ok[i]:
                break


def true_runs(mask: BoolArray) -> list[tuple[int, int]]:
    """[start, stop) index runs where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def _cell_violations(
    x: FloatArray, y: FloatArray, ok: BoolArray, br: npt.NDArray[np.intp],
    bc: npt.NDArray[np.intp], *, terrain: Terrain, risk: RiskField, limits: FlightEnvelope,
) -> list[Violation]:
    """One violation per run of failing points (``ok``, ``br``, ``bc`` from _box_cells_ok)."""
    out: list[Violation] = []
    rows, cols = terrain.shape
    ceiling = limits.threshold_altitude_m - limits.clearance_m
    for a, b in true_runs(~ok):
        i = a + (b - a) // 2
        r, k = int(br[i]), int(bc[i])
        if not (0 <= r < rows and 0 <= k < cols):
            out.append(Violation("off_grid", float(x[i]), float(y[i]), math.nan, math.nan,
                                 "leaves the terrain grid"))
            continue
        elev = float(terrain.elevation_m[r, k])
        if not (elev <= ceiling):
            out.append(Violation("terrain", float(x[i]), float(y[i]), elev, ceiling,
                                 f"terrain {elev:.1f} m above threshold - clearance "
                                 f"{ceiling:.1f} m"))
        elif bool(risk.high_risk[r, k]):
            out.append(Violation("high_risk", float(x[i]), float(y[i]),
                                 float(risk.rho[r, k]), risk.high_risk_ratio,
                                 "enters a high-risk cell"))
        else:
            out.append(Violation("impassable", float(x[i]), float(y[i]), math.nan, math.nan,
                                 "enters an impassable cell"))
    return out


@dataclass(frozen=True, eq=False)
class SampleChecks:
    """check_flyable's dense samples of a trajectory and their per-sample verdicts."""

    u: FloatArray
    pts: FloatArray
    cells_ok: BoolArray
    bad_row: npt.NDArray[np.intp]
    bad_col: npt.NDArray[np.intp]
    kappa: FloatArray | None  # |curvature| (1/m), when turns are checked

    def faults(self, r_min_m: float) -> BoolArray:
        """Per sample: a cell fault, or a turn tighter than ``r_min_m``."""
        bad = ~self.cells_ok
        if self.kappa is not None:
            bad = bad | (self.kappa * r_min_m > 1.0)
        return bad


def sample_checks(
    path: Trajectory, *, terrain: Terrain, passable: BoolArray, step_m: float,
    margin_m: float, check_turn: bool,
) -> SampleChecks:
    u = path.sample_params(step_m)
    pts = path.evaluate(u)
    gap = float(np.max(np.hypot(*np.diff(pts, axis=0).T))) if len(pts) > 1 else 0.0
    ok, br, bc = _box_cells_ok(passable, terrain, pts[:, 0], pts[:, 1],
                               max(0.5 * gap, margin_m) + 1e-6)
    kappa = np.abs(path.curvature(u)) if check_turn else None
    return SampleChecks(u, pts, ok, br, bc, kappa)


def default_step_m(terrain: Terrain, limits: FlightEnvelope) -> float:
    """Check step (m): fine against both the cell size and the turn radius, but never below
    cell/64 (a near-zero turn radius must not ask for billions of samples)."""
    return float(max(min(terrain.cell_size_m / 8.0, limits.min_turn_radius_m / 16.0),
                     terrain.cell_size_m / 64.0))


def check_flyable(
    path: Trajectory | npt.ArrayLike,
    *,
    terrain: Terrain,
    risk: RiskField,
    passable: BoolArray,
    limits: FlightEnvelope,
    step_m: float | None = None,
    check_turn: bool | None = None,
    radius_margin: float = 1.0,
    margin_m: float = 0.0,
) -> list[Violation]:
    """Dense flyability check of a trajectory or a polyline (N, 2); [] when flyable.

    Points are taken at most ``step_m`` apart; each must have every cell within half a step
    (or within ``margin_m``, the lateral track margin, if larger) passable, so nothing between
    samples is missed. Turn radius is checked on trajectories
    (analytic curvature) and, if ``check_turn``, on polylines (circumradius of vertex
    triples); it must be >= ``radius_margin * limits.min_turn_radius_m``.
    """
    step = default_step_m(terrain, limits) if step_m is None else float(step_m)
    out: list[Violation] = []
    r_min = limits.min_turn_radius_m * radius_margin
    if isinstance(path, Trajectory):
        sc = sample_checks(path, terrain=terrain, passable=passable, step_m=step,
                           margin_m=margin_m, check_turn=check_turn is None or check_turn)
        pts = sc.pts
        out += _cell_violations(pts[:, 0], pts[:, 1], sc.cells_ok, sc.bad_row, sc.bad_col,
                                terrain=terrain, risk=risk, limits=limits)
        if sc.kappa is not None:
            kappa = sc.kappa
            bad = kappa * r_min > 1.0
            for a, b in true_runs(bad):
                i = a + int(np.argmax(kappa[a:b]))
                rad = 1.0 / kappa[i]
                out.append(Violation("turn_radius", float(pts[i, 0]), float(pts[i, 1]), rad,
                                     r_min, f"turn radius {rad:.1f} m < {r_min:.1f} m"))
        return out
    poly = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    dense = densify(poly, step)
    ok, br, bc = _box_cells_ok(passable, terrain, dense[:, 0], dense[:, 1],
                               max(0.5 * step, margin_m) + 1e-6)
    out += _cell_violations(dense[:, 0], dense[:, 1], ok, br, bc, terrain=terrain, risk=risk,
                            limits=limits)
    if check_turn and len(poly) >= 3:
        rad = circumradius(poly)
        for a, b in true_runs(rad < r_min):
            i = a + int(np.argmin(rad[a:b]))
            out.append(Violation("turn_radius", float(poly[i + 1, 0]), float(poly[i + 1, 1]),
                                 float(rad[i]), r_min,
                                 f"turn radius {rad[i]:.1f} m < {r_min:.1f} m"))
    return out


def circumradius(poly: FloatArray) -> FloatArray:
    """Radius (m) of the circle through each vertex triple (inf where collinear)."""
    a = poly[:-2]
    b = poly[1:-1]
    c = poly[2:]
    ab = np.hypot(*(b - a).T)
    bc = np.hypot(*(c - b).T)
    ca = np.hypot(*(a - c).T)
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ab * bc * ca / (2.0 * cross)
    out: FloatArray = np.where(cross > 0, r, np.inf)
    return out


def densify(poly: FloatArray, step_m: float) -> FloatArray:
    """Polyline points with extra points so consecutive ones are <= ``step_m`` apart: each
    segment a-b gives a + (k / n) (b - a), k = 0..n-1, with n = ceil(|b - a| / step_m); then
    the last vertex. (So a polyline's points are the union of its segments' points.)"""
    if len(poly) < 2:
        return poly.copy()
    d = np.diff(poly, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / step_m).astype(np.int64))
    seg = np.repeat(np.arange(len(d)), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    pts = poly[:-1][seg] + (k / n[seg])[:, None] * d[seg]
    return np.concatenate([pts, poly[-1:]])
