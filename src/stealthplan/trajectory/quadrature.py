"""Exposure J = integral of rho ds (eq. 9) by composite Simpson quadrature, along polylines
and trajectories, and its RCS-weighted form (eqs. 2-6).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..arrays import FloatArray
from ..radar import RiskField
from .bspline import DEGREE, Trajectory

if TYPE_CHECKING:
    from ..rcs import RcsTable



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
    """Exposure with each radar's term scaled by sigma(lambda_i, phi_i, mu) / sigma_ref (m).

    Eqs. 2-4 (:func:`stealthplan.rcs.radar_sigma_ratio`): aspect ``lambda_i = theta_i - psi +
    pi`` (theta_i the azimuth of the aircraft from radar i, psi the heading), so 0 deg is the
    radar dead ahead; elevation phi_i the line of sight from the antenna to the aircraft at
    its flight altitude (not the pitch: nonzero in level flight); bank ``tan(mu) = v^2 kappa
    / g`` (eq. 3), positive in right turns. Received energy is linear in sigma (eq. 6), hence
    the linear scaling of rho_i.
    """
    from ..rcs import bank_deg, radar_sigma_ratio

    step = risk.terrain.cell_size_m / 8.0 if step_m is None else float(step_m)
    u, w = _trajectory_quadrature(traj, step)
    pts = traj.evaluate(u)
    v = traj.derivative(u, 1)
    speed = np.hypot(v[:, 0], v[:, 1])
    if not risk.radars:
        return 0.0
    mu = bank_deg(traj.curvature(u), speed_mps)
    ratio = radar_sigma_ratio(pts, np.arctan2(v[:, 1], v[:, 0]), risk=risk, rcs=rcs,
                              bank_deg=mu)
    total = np.sum(risk.per_radar_at(pts[:, 0], pts[:, 1]) * ratio, axis=0)
    return float(np.dot(w * speed, total))
