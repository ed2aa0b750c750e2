"""Shared test builders for the trajectory tests: synthetic terrain, a random scenario,
an independent grid-path search (scipy's Dijkstra) and an independent flyability test
(scipy's BSpline and an own cell test). Nothing here calls the planner."""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BSpline
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from stealthplan.envelope import FlightEnvelope
from stealthplan.geodesy import LocalFrame
from stealthplan.radar import Radar, RiskField, risk_field
from stealthplan.terrain import Terrain
from stealthplan.trajectory import Trajectory

FRAME = LocalFrame.centred(36.5, -84.4)


def hills(seed: int, n: int, cell: float, bumps: int = 10) -> Terrain:
    """Gaussian hills on a 200 m plain (m AMSL)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    z = np.full((n, n), 200.0)
    for _ in range(bumps):
        cr, cc = rng.uniform(0, n, 2)
        s = rng.uniform(0.04, 0.12) * n
        z += rng.uniform(100, 400) * np.exp(-((yy - cr) ** 2 + (xx - cc) ** 2) / (2 * s * s))
    return Terrain(elevation_m=z, cell_size_m=cell, frame=FRAME)


def flat(n: int, cell: float, elev: float = 100.0) -> Terrain:
    return Terrain(elevation_m=np.full((n, n), elev), cell_size_m=cell, frame=FRAME)


def grid_path(passable: np.ndarray, rho: np.ndarray, cell: float, start: tuple[int, int],
              goal: tuple[int, int], lam: float = 50.0) -> np.ndarray | None:
    """Shortest path (SPEC edge rule: diagonals need both side cells) by scipy's Dijkstra."""
    rows, cols = passable.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, cost = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        ok = passable[a] & passable[b]
        if dr and dc:
            ok &= passable[r0 + dr: r1 + dr, c0:c1] & passable[r0:r1, c0 + dc: c1 + dc]
        length = cell * math.hypot(dr, dc)
        w = length * (1.0 + lam * 0.5 * (rho[a] + rho[b]))
        src.append(idx[a][ok])
        dst.append(idx[b][ok])
        cost.append(w[ok])
    s, d, c = np.concatenate(src), np.concatenate(dst), np.concatenate(cost)
    g = coo_matrix((c, (s, d)), shape=(rows * cols, rows * cols)).tocsr()
    dist, pred = dijkstra(g, directed=False, indices=idx[start], return_predecessors=True)
    if not np.isfinite(dist[idx[goal]]):
        return None
    node = idx[goal]
    cells = [node]
    while node != idx[start]:
        node = pred[node]
        cells.append(node)
    rc = np.array(cells[::-1])
    r, k = rc // cols, rc % cols
    return np.column_stack([(k + 0.5) * cell, (rows - r - 0.5) * cell])


def independent_check(traj: Trajectory, passable: np.ndarray, cell: float,
                      r_min: float, step_m: float) -> list[str]:
    """Sample with scipy's BSpline at ``step_m`` and test each point's cell and curvature."""
    spl = BSpline(traj.knots, traj.control_points_xy_m, 3)
    d1, d2 = spl.derivative(1), spl.derivative(2)
    # Parameter step from a bound on the speed (|C'| <= 3 max|P_i+1 - P_i| / min knot span).
    dp = np.max(np.hypot(*np.diff(traj.control_points_xy_m, axis=0).T))
    vmax = 3.0 * dp / np.min(np.diff(np.unique(traj.knots)))
    u = np.linspace(traj.knots[0], traj.knots[-1],
                    int(math.ceil((traj.knots[-1] - traj.knots[0]) * vmax / step_m)) + 1)
    p, v, a = spl(u), d1(u), d2(u)
    rows, cols = passable.shape
    r = np.floor(rows - p[:, 1] / cell).astype(int)
    k = np.floor(p[:, 0] / cell).astype(int)
    problems = []
    inside = (r >= 0) & (r < rows) & (k >= 0) & (k < cols)
    if not inside.all():
        problems.append("off grid")
    elif not passable[r, k].all():
        i = int(np.flatnonzero(~passable[r, k])[0])
        problems.append(f"impassable cell at {p[i]}")
    kappa = np.abs(v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.hypot(v[:, 0], v[:, 1]) ** 3
    if kappa.max() * r_min > 1.0:
        problems.append(f"turn radius {1 / kappa.max():.1f} < {r_min:.1f}")
    return problems


def scenario(seed: int, n: int, cell: float, n_radars: int, masking: bool
             ) -> tuple[Terrain, RiskField, np.ndarray, FlightEnvelope]:
    rng = np.random.default_rng(seed + 1000)
    t = hills(seed, n, cell)
    thr = float(np.quantile(t.elevation_m, 0.7)) + 20.0
    lim = FlightEnvelope(speed_mps=float(rng.uniform(18, 30)),
                         max_bank_deg=float(rng.uniform(25, 45)), threshold_altitude_m=thr,
                         clearance_m=20.0)
    w = n * cell
    radars = [Radar(x_m=float(rng.uniform(0.1, 0.9) * w), y_m=float(rng.uniform(0.1, 0.9) * w),
                    range_m=float(rng.uniform(0.1, 0.25) * w), height_agl_m=10.0,
                    masking=masking) for _ in range(n_radars)]
    risk = risk_field(t, radars, np.full(t.shape, thr))
    passable = t.flyable(threshold_altitude_m=thr, clearance_m=20.0) & ~risk.high_risk
    return t, risk, passable, lim


def corners(passable: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """Passable cells nearest the south-west and north-east corners."""
    cells = np.argwhere(passable)
    if len(cells) < 2:
        return None
    n = passable.shape[0]
    s = cells[np.argmin(((cells - [n - 3, 2]) ** 2).sum(1))]
    g = cells[np.argmin(((cells - [2, n - 3]) ** 2).sum(1))]
    return (int(s[0]), int(s[1])), (int(g[0]), int(g[1]))
