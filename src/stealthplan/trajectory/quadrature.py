"""Exposure J = integral of rho ds (eq. 9) by composite Simpson quadrature, along polylines
and trajectories, and its RCS-weighted form (eqs. 2-6).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..envelope import G_MPS2
from ..radar import RiskField
from .bspline import DEGREE, Trajectory

if TYPE_CHECKING:
    from ..rcs import RcsTable

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def exposure(
    path: Trajectory | npt.ArrayLike, risk: RiskField, *, step_m: float | None = None
) -> float:
    """Exposure J = integral of rho ds along a polyline (N, 2) or a trajectory (eq. 9), m.

    Composite Simpson on every segment (polyline) or span (trajectory) with sub-steps of at
    most ``step_m`` (default an eighth of a cell), rho exact (``RiskField.rho_at``).
    """
    step = risk.terrain.cell_size_m / 8.0 if step_m is None else float(step_m)
    if isinstance(path, Trajectory):
        u, w = _trajectory_quadrature(path, step)
        pts = path.evaluate(u)
        v = path.derivative(u, 1)
        return float(np.dot(w * np.hypot(v[:, 0], v[:, 1]), risk.rho_at(pts[:, 0], pts[:, 1])))
    poly = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    a, b = poly[:-1], poly[1:]
    length = np.hypot(*(b - a).T)
    keep = length != 0.0
    if not np.any(keep):
        return 0.0
    a, b, length = a[keep], b[keep], length[keep]
    n = 2 * np.maximum(1, np.ceil(length / (2.0 * step)).astype(np.int64))
    t, w = _simpson_nodes(np.zeros(n.size), np.ones(n.size), n, length / n)
    seg = np.repeat(np.arange(n.size), n + 1)
    pts = a[seg] + t[:, None] * (b - a)[seg]
    return float(np.dot(w, risk.rho_at(pts[:, 0], pts[:, 1])))


def _simpson_nodes(a: FloatArray, b: FloatArray, n: npt.NDArray[np.int64], h: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
    """Composite Simpson on each interval [a_k, b_k] with n_k (even) steps, weights scaled
    by h_k: the nodes ``np.linspace(a_k, b_k, n_k + 1)`` and weights
    ``h_k / 3 * [1, 4, 2, 4, ..., 2, 4, 1]``, all intervals concatenated."""
    first = np.cumsum(n + 1) - (n + 1)
    i = np.arange(int(np.sum(n + 1))) - np.repeat(first, n + 1)
    step = np.repeat((b - a) / n, n + 1)
    t = i * step + np.repeat(a, n + 1)
    last = first + n
    t[last] = b
    w = np.where(i % 2 == 1, 4.0, 2.0)
    w[first] = 1.0
    w[last] = 1.0
    return t, w / 3.0 * np.repeat(h, n + 1)


def _trajectory_quadrature(traj: Trajectory, step_m: float) -> tuple[FloatArray, FloatArray]:
    """Simpson nodes and weights in u over every span, sub-steps <= ``step_m`` along the curve."""
    p = traj.control_points_xy_m
    seg = np.hypot(*np.diff(p, axis=0).T)
    s = np.arange(DEGREE, traj.n_ctrl)
    a, b = traj.knots[s], traj.knots[s + 1]
    keep = b > a
    s, a, b = s[keep], a[keep], b[keep]
    bound = seg[s - 3] + seg[s - 2] + seg[s - 1]
    n = 2 * np.maximum(1, np.ceil(bound / (2.0 * step_m)).astype(np.int64))
    return _simpson_nodes(a, b, n, (b - a) / n)


def exposure_rcs(
    traj: Trajectory, risk: RiskField, rcs: RcsTable, *, speed_mps: float,
    step_m: float | None = None,
) -> float:
    """Exposure with each radar's term scaled by sigma(aspect_i, bank) / sigma_nominal (m).

    Aspect ``lambda_i = theta_i - phi + pi`` (eq. 2: theta_i the azimuth of the aircraft from
    radar i, phi the heading), so 0 deg is radar dead ahead; bank ``tan(mu) = v^2 kappa / g``
    (eq. 3), positive in right turns. Received energy is linear in sigma (eq. 6), hence the
    linear scaling of rho_i.
    """
    step = risk.terrain.cell_size_m / 8.0 if step_m is None else float(step_m)
    u, w = _trajectory_quadrature(traj, step)
    pts = traj.evaluate(u)
    v = traj.derivative(u, 1)
    speed = np.hypot(v[:, 0], v[:, 1])
    phi = np.arctan2(v[:, 1], v[:, 0])
    bank_deg = np.degrees(np.arctan(-(speed_mps**2) * traj.curvature(u) / G_MPS2))
    if not risk.radars:
        return 0.0
    per = risk.per_radar_at(pts[:, 0], pts[:, 1])  # (radars, N)
    total = np.zeros(len(u))
    for i, r in enumerate(risk.radars):
        theta = np.arctan2(pts[:, 1] - r.y_m, pts[:, 0] - r.x_m)
        aspect_deg = np.degrees(theta - phi + math.pi)
        total += per[i] * rcs.ratio(aspect_deg, bank_deg)
    return float(np.dot(w * speed, total))
