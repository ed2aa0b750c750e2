"""The risk-aware cubic B-spline trajectory of paper section 5.2, made flyable by check and repair.

Pipeline (SPEC section 3): the grid path is string-pulled into straight edges that stay over
passable cells (flyable and not high-risk) and never cost more (length + lambda * exposure)
than the grid steps they replace; each edge gets a risk-minimising middle knot (eq. 11); a
clamped cubic B-spline (eq. 12 knot vector, Listing 2 blending on its uniform spans) is laid
over that polyline and faired by a penalty optimisation (turn radius, cell clearance, exposure);
the result is checked densely and returned only if flyable, else :class:`NoPathError`.

Flyability of a point means: its cell, and every cell within a small box around it, is
passable (so a densely sampled curve never crosses an impassable cell between samples), and
the curvature ``kappa = |x'y'' - y'x''| / |v|^3`` is at most ``1 / R_min`` with
``R_min = v^2 / (g tan(max_bank))`` (eq. 1: lateral acceleration ``|u| <= U = g tan(max_bank)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from numba import njit, prange
from scipy import sparse
from scipy.ndimage import distance_transform_edt

from .errors import NoPathError
from .radar import RiskField
from .terrain import Terrain

if TYPE_CHECKING:
    from .rcs import RcsTable

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Standard gravity (m/s^2).
G_MPS2 = 9.80665

#: The uniform cubic B-spline blending matrix of Listing 2 (rows: t^3, t^2, t, 1).
BLENDING = np.array(
    [[-1.0, 3.0, -3.0, 1.0], [3.0, -6.0, 3.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [1.0, 4.0, 1.0, 0.0]]
) / 6.0

DEGREE = 3

#: The fairing lowers the path cost where radar risk adds more than this share to it per
#: metre (lambda * rho > EXPOSED_SHARE); elsewhere the string-pulled polyline is kept.
EXPOSED_SHARE = 0.01

#: A faired curve from the coarse levels costing more than this times the safe polyline is
#: a detour round obstacles the finer path threads; the fairing from the safe path is tried.
DETOUR = 1.05


@dataclass(frozen=True)
class FlightLimits:
    """The aircraft's flight envelope for planning (scenario ``[flight]``)."""

    speed_mps: float
    max_bank_deg: float
    threshold_m: float
    clearance_m: float

    def __post_init__(self) -> None:
        if not (self.speed_mps > 0 and math.isfinite(self.speed_mps)):
            raise ValueError(f"invalid value for 'speed_mps'; must be > 0, got {self.speed_mps}")
        if not 0.0 < self.max_bank_deg < 90.0:
            raise ValueError(
                f"invalid value for 'max_bank_deg'; must be in (0, 90), got {self.max_bank_deg}"
            )

    @property
    def max_lateral_accel_mps2(self) -> float:
        """U = g tan(max_bank) (eq. 1), m/s^2."""
        return G_MPS2 * math.tan(math.radians(self.max_bank_deg))

    @property
    def min_turn_radius_m(self) -> float:
        """v^2 / U (m): the tightest turn the aircraft can fly (eq. 1)."""
        return self.speed_mps**2 / self.max_lateral_accel_mps2


# --------------------------------------------------------------------------------------------
# B-spline machinery
# --------------------------------------------------------------------------------------------


def clamped_knots(n_ctrl: int) -> FloatArray:
    """Eq. 12 knot vector for ``n_ctrl`` control points and parameters u_hat_j = j, j = 0..n.

    ``u_0 = u_1 = u_2 = u_hat_0``, ``u_{j+3} = u_hat_j``, ``u_{n+4..n+6} = u_hat_n`` with
    ``n = n_ctrl - 3``: end knots of multiplicity four, so the curve starts and ends exactly
    at the first and last control points; interior spans are uniform (Listing 2 applies).
    """
    if n_ctrl < 4:
        raise ValueError(f"a cubic B-spline needs >= 4 control points, got {n_ctrl}")
    n = n_ctrl - 3
    u_hat = np.arange(n + 1, dtype=np.float64)
    return np.concatenate([np.full(3, u_hat[0]), u_hat, np.full(3, u_hat[-1])])


def _find_span(knots: FloatArray, n_ctrl: int, u: FloatArray) -> npt.NDArray[np.intp]:
    span = np.searchsorted(knots, u, side="right") - 1
    return np.clip(span, DEGREE, n_ctrl - 1).astype(np.intp)


def basis_derivatives(
    knots: FloatArray, span: npt.NDArray[np.intp], u: FloatArray, nders: int
) -> FloatArray:
    """Non-zero cubic basis functions and derivatives: (nders+1, 4, len(u)).

    Cox-de Boor (Piegl & Tiller, algorithm A2.3) at each parameter; entry [k, r] multiplies
    control point ``span - 3 + r`` in the k-th derivative.
    """
    out = np.empty((nders + 1, DEGREE + 1, u.shape[0]))
    _basis_all(np.ascontiguousarray(knots, dtype=np.float64),
               np.ascontiguousarray(span, dtype=np.int64),
               np.ascontiguousarray(u, dtype=np.float64), nders, out)
    return out


def _uniform_spans(knots: FloatArray, n_ctrl: int) -> BoolArray:
    """Per span index (0..n_ctrl-1): True where the six knots around it are equally spaced."""
    out = np.zeros(n_ctrl, dtype=bool)
    if n_ctrl <= DEGREE:
        return out
    # window s holds knots[s-2 : s+4]; np.allclose(h, h0, rtol=0, atol) is |h - h0| <= atol
    h = np.diff(np.lib.stride_tricks.sliding_window_view(knots, 6)[DEGREE - 2: n_ctrl - 2], axis=1)
    h0 = h[:, :1]
    atol = 1e-12 * np.maximum(1.0, h0)
    out[DEGREE:] = (h0[:, 0] > 0) & np.all(np.abs(h - h0) <= atol, axis=1)
    return out


@njit(cache=True, nogil=True)
def _basis_point(knots: FloatArray, span: int, u: float, nders: int, ndu: FloatArray,
                 a: FloatArray, left: FloatArray, right: FloatArray, ders: FloatArray) -> None:
    """:func:`basis_derivatives` at one parameter, into ``ders`` (nders+1, 4)."""
    p = DEGREE
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = u - knots[span + 1 - j]
        right[j] = knots[span + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(p + 1):
        ders[0, j] = ndu[j, p]
    for r in range(p + 1):
        a[0, 0] = 1.0
        s1, s2 = 0, 1
        for k in range(1, nders + 1):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d = d + a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d = d + a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    factor = float(p)
    for k in range(1, nders + 1):
        for j in range(p + 1):
            ders[k, j] *= factor
        factor *= p - k


@njit(cache=True, nogil=True)
def _basis_all(knots: FloatArray, span: npt.NDArray[np.int64], u: FloatArray, nders: int,
               out: FloatArray) -> None:
    """:func:`_basis_point` at every parameter, into ``out`` (nders+1, 4, len(u))."""
    ndu = np.zeros((DEGREE + 1, DEGREE + 1))
    a = np.zeros((2, DEGREE + 1))
    left = np.zeros(DEGREE + 1)
    right = np.zeros(DEGREE + 1)
    ders = np.zeros((nders + 1, DEGREE + 1))
    for i in range(u.shape[0]):
        _basis_point(knots, span[i], u[i], nders, ndu, a, left, right, ders)
        for k in range(nders + 1):
            for j in range(DEGREE + 1):
                out[k, j, i] = ders[k, j]


@njit(cache=True, nogil=True)
def _spline_eval(ctrl: FloatArray, knots: FloatArray, uniform: BoolArray, u: FloatArray,
                 order: int, blending: FloatArray, out: FloatArray) -> None:
    """d^order C/du^order at each ``u`` (clamped into the domain) into ``out`` (k, 2): the
    Listing 2 matrix form on uniform spans (``S(t) = [t^3 t^2 t 1] M [p_{i-1} .. p_{i+2}]``,
    t in [0, 1], differentiated in t and divided by the span's width per order), Cox-de Boor
    (A2.3) on the clamped end spans."""
    n_ctrl = ctrl.shape[0]
    lo, hi = knots[DEGREE], knots[n_ctrl]
    ndu = np.zeros((DEGREE + 1, DEGREE + 1))
    a = np.zeros((2, DEGREE + 1))
    left = np.zeros(DEGREE + 1)
    right = np.zeros(DEGREE + 1)
    ders = np.zeros((order + 1, DEGREE + 1))
    tv = np.zeros(DEGREE + 1)
    for i in range(u.shape[0]):
        ui = min(max(u[i], lo), hi)
        s = np.searchsorted(knots, ui, side="right") - 1
        s = min(max(s, DEGREE), n_ctrl - 1)
        x = 0.0
        y = 0.0
        if uniform[s]:
            h = knots[s + 1] - knots[s]
            t = (ui - knots[s]) / h
            if order == 0:
                tv[0], tv[1], tv[2], tv[3] = t * t * t, t * t, t, 1.0
                scale = 1.0
            elif order == 1:
                tv[0], tv[1], tv[2], tv[3] = 3.0 * t * t, 2.0 * t, 1.0, 0.0
                scale = h
            else:
                tv[0], tv[1], tv[2], tv[3] = 6.0 * t, 2.0, 0.0, 0.0
                scale = h * h
            for j in range(DEGREE + 1):
                w = (tv[0] * blending[0, j] + tv[1] * blending[1, j] + tv[2] * blending[2, j]
                     + tv[3] * blending[3, j])
                x += w * ctrl[s - DEGREE + j, 0]
                y += w * ctrl[s - DEGREE + j, 1]
            x /= scale
            y /= scale
        else:
            _basis_point(knots, s, ui, order, ndu, a, left, right, ders)
            for j in range(DEGREE + 1):
                x += ders[order, j] * ctrl[s - DEGREE + j, 0]
                y += ders[order, j] * ctrl[s - DEGREE + j, 1]
        out[i, 0] = x
        out[i, 1] = y


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A clamped cubic B-spline in local metres; parameter u runs over [u_min, u_max]."""

    control_points_xy_m: FloatArray  # (m+1, 2)
    knots: FloatArray  # (m+5,)
    degree: int = DEGREE

    def __post_init__(self) -> None:
        n = self.control_points_xy_m.shape[0]
        if self.degree != DEGREE:
            raise ValueError("only cubic B-splines are supported")
        if self.knots.shape != (n + DEGREE + 1,):
            raise ValueError(f"{n} control points need {n + DEGREE + 1} knots")

    @classmethod
    def from_control_points(cls, ctrl: npt.ArrayLike) -> Trajectory:
        """Spline on the eq. 12 knot vector (uniform interior, clamped ends)."""
        p = np.array(ctrl, dtype=np.float64)
        return cls(p, clamped_knots(p.shape[0]))

    @property
    def n_ctrl(self) -> int:
        return int(self.control_points_xy_m.shape[0])

    @property
    def u_min(self) -> float:
        return float(self.knots[DEGREE])

    @property
    def u_max(self) -> float:
        return float(self.knots[self.n_ctrl])

    @property
    def start_xy_m(self) -> FloatArray:
        return self.control_points_xy_m[0].copy()

    @property
    def goal_xy_m(self) -> FloatArray:
        return self.control_points_xy_m[-1].copy()

    @cached_property
    def _uniform(self) -> BoolArray:
        return _uniform_spans(self.knots, self.n_ctrl)

    def _eval(self, u: npt.ArrayLike, order: int) -> FloatArray:
        uu = np.atleast_1d(np.asarray(u, dtype=np.float64))
        if np.any((uu < self.u_min - 1e-12) | (uu > self.u_max + 1e-12)):
            raise ValueError(f"u outside [{self.u_min}, {self.u_max}]")
        out = np.empty((uu.size, 2))
        _spline_eval(np.ascontiguousarray(self.control_points_xy_m), self.knots, self._uniform,
                     np.ascontiguousarray(uu.ravel()), order, BLENDING, out)
        return out

    def evaluate(self, u: npt.ArrayLike) -> FloatArray:
        """Curve points (k, 2) in local metres at parameters ``u``."""
        return self._eval(u, 0)

    def derivative(self, u: npt.ArrayLike, order: int = 1) -> FloatArray:
        """d^order C / du^order (k, 2) at ``u`` (order 1 or 2)."""
        if order not in (1, 2):
            raise ValueError("order must be 1 or 2")
        return self._eval(u, order)

    def curvature(self, u: npt.ArrayLike) -> FloatArray:
        """Signed curvature (1/m, positive turning left): (x'y'' - y'x'') / |v|^3."""
        v = self.derivative(u, 1)
        a = self.derivative(u, 2)
        sp = np.hypot(v[:, 0], v[:, 1])
        out: FloatArray = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.maximum(sp, 1e-300) ** 3
        return out

    def heading_rad(self, u: npt.ArrayLike) -> FloatArray:
        """Heading phi (rad, mathematical: from east, counter-clockwise) at ``u``."""
        v = self.derivative(u, 1)
        out: FloatArray = np.arctan2(v[:, 1], v[:, 0])
        return out

    def sample_params(self, step_m: float) -> FloatArray:
        """Parameters whose curve points are at most ``step_m`` apart, ends included."""
        if not step_m > 0:
            raise ValueError(f"step_m must be > 0, got {step_m}")
        p = self.control_points_xy_m
        seg = np.hypot(*np.diff(p, axis=0).T)
        s = np.arange(DEGREE, self.n_ctrl)
        a, b = self.knots[s], self.knots[s + 1]
        keep = b > a
        # A span is about as long as its mean local control leg (never longer than their
        # sum); gaps left over are halved below until none is longer than step_m.
        csum = np.concatenate([[0.0], np.cumsum(seg)])
        bound = (csum[s] - csum[s - DEGREE])[keep] / DEGREE
        k = np.maximum(2, np.ceil(bound / step_m)).astype(np.int64)
        a, b = a[keep], b[keep]
        # k points per span, as np.linspace(a, b, k + 1)[:-1] would give them
        first = np.repeat(a, k)
        step = np.repeat((b - a) / k, k)
        i = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
        u = np.concatenate([i * step + first, [self.u_max]])
        # Uniform parameter steps are not uniform in length where the speed varies within a
        # span: halve the parameter steps of any gap still longer than step_m.
        for _ in range(12):
            gaps = np.hypot(*np.diff(self.evaluate(u), axis=0).T)
            long = np.flatnonzero(gaps > step_m)
            if long.size == 0:
                break
            u = np.sort(np.concatenate([u, 0.5 * (u[long] + u[long + 1])]))
        return u

    def sample(self, step_m: float) -> FloatArray:
        """Dense curve points (N, 2), consecutive points at most ``step_m`` apart."""
        return self.evaluate(self.sample_params(step_m))

    @cached_property
    def length_m(self) -> float:
        """Arc length (m), 8-point Gauss-Legendre per span."""
        xg, wg = np.polynomial.legendre.leggauss(8)
        a = self.knots[DEGREE: self.n_ctrl]
        b = self.knots[DEGREE + 1: self.n_ctrl + 1]
        keep = b > a
        a, b = a[keep], b[keep]
        u = (0.5 * (b - a)[:, None] * xg[None, :] + 0.5 * (a + b)[:, None]).ravel()
        v = self.derivative(u, 1)
        sp = np.hypot(v[:, 0], v[:, 1]).reshape(-1, len(xg))
        total = float(np.sum(0.5 * (b - a) * (sp @ wg)))
        return float(total)


# --------------------------------------------------------------------------------------------
# Cell-level flyability
# --------------------------------------------------------------------------------------------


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
    rows, cols = terrain.shape
    ok = np.ones(x.shape, dtype=bool)
    bad_r, bad_c = terrain.cell_of(x, y)
    # the box's corners, and for boxes wider than a cell the points between them at most a
    # cell apart, so that every cell the box meets is looked at
    n_off = max(1, int(math.ceil(2.0 * half_m / terrain.cell_size_m)))
    offsets = np.linspace(-half_m, half_m, n_off + 1)
    for dx in offsets:
        for dy in offsets:
            r, k = terrain.cell_of(x + dx, y + dy)
            inside = (r >= 0) & (r < rows) & (k >= 0) & (k < cols)
            good = np.zeros(x.shape, dtype=bool)
            good[inside] = passable[r[inside], k[inside]]
            newly = ok & ~good
            bad_r = np.where(newly, r, bad_r)
            bad_c = np.where(newly, k, bad_c)
            ok &= good
    return ok, bad_r, bad_c


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """[start, stop) index runs where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def _cell_violations(
    x: FloatArray, y: FloatArray, ok: BoolArray, br: npt.NDArray[np.intp],
    bc: npt.NDArray[np.intp], *, terrain: Terrain, risk: RiskField, limits: FlightLimits,
) -> list[Violation]:
    """One violation per run of failing points (``ok``, ``br``, ``bc`` from _box_cells_ok)."""
    out: list[Violation] = []
    rows, cols = terrain.shape
    ceiling = limits.threshold_m - limits.clearance_m
    for a, b in _runs(~ok):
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
class _SampleChecks:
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


def _sample_checks(
    path: Trajectory, *, terrain: Terrain, passable: BoolArray, step_m: float,
    margin_m: float, check_turn: bool,
) -> _SampleChecks:
    u = path.sample_params(step_m)
    pts = path.evaluate(u)
    gap = float(np.max(np.hypot(*np.diff(pts, axis=0).T))) if len(pts) > 1 else 0.0
    ok, br, bc = _box_cells_ok(passable, terrain, pts[:, 0], pts[:, 1],
                               max(0.5 * gap, margin_m) + 1e-6)
    kappa = np.abs(path.curvature(u)) if check_turn else None
    return _SampleChecks(u, pts, ok, br, bc, kappa)


def default_step_m(terrain: Terrain, limits: FlightLimits) -> float:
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
    limits: FlightLimits,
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
        sc = _sample_checks(path, terrain=terrain, passable=passable, step_m=step,
                            margin_m=margin_m, check_turn=check_turn is None or check_turn)
        pts = sc.pts
        out += _cell_violations(pts[:, 0], pts[:, 1], sc.cells_ok, sc.bad_row, sc.bad_col,
                                terrain=terrain, risk=risk, limits=limits)
        if sc.kappa is not None:
            kappa = sc.kappa
            bad = kappa * r_min > 1.0
            for a, b in _runs(bad):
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
        for a, b in _runs(rad < r_min):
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


# --------------------------------------------------------------------------------------------
# Exposure (eq. 9)
# --------------------------------------------------------------------------------------------


def _simpson_weights(n: int) -> FloatArray:
    """Composite Simpson weights for n (even) intervals of unit width."""
    w = np.ones(n + 1)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    out: FloatArray = w / 3.0
    return out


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
    ``_simpson_weights(n_k) * h_k``, all intervals concatenated."""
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


# --------------------------------------------------------------------------------------------
# Edges: line-of-sight shortcutting and the eq. 11 middle-knot search
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _bilinear1(grid: np.ndarray, fr: float, fc: float) -> float:
    rows, cols = grid.shape
    fr = min(max(fr, 0.0), rows - 1.0)
    fc = min(max(fc, 0.0), cols - 1.0)
    r0 = min(int(math.floor(fr)), max(rows - 2, 0))
    c0 = min(int(math.floor(fc)), max(cols - 2, 0))
    r1 = min(r0 + 1, rows - 1)
    c1 = min(c0 + 1, cols - 1)
    tr = fr - r0
    tc = fc - c0
    top = grid[r0, c0] * (1.0 - tc) + grid[r0, c1] * tc
    bot = grid[r1, c0] * (1.0 - tc) + grid[r1, c1] * tc
    return float(top * (1.0 - tr) + bot * tr)


@njit(cache=True)
def _cell_ok(passable: np.ndarray, x: float, y: float, cell: float) -> bool:
    rows, cols = passable.shape
    r = int(math.floor(rows - y / cell))
    c = int(math.floor(x / cell))
    if r < 0 or r >= rows or c < 0 or c >= cols:
        return False
    return bool(passable[r, c])


@njit(cache=True)
def _segment_clear(passable: np.ndarray, x0: float, y0: float, x1: float, y1: float,
                   cell: float, margin: float = 0.0) -> bool:
    """Every cell within 1/16 cell (or ``margin`` m, if larger) of the segment is passable
    (box test at 1/8-cell steps)."""
    return _segment_clear_fast(passable, np.zeros((0, 0), dtype=np.bool_), 1, x0, y0, x1, y1,
                               cell, margin)


def _all_in_blocks(passable: BoolArray, b: int, *, from_south: bool) -> BoolArray:
    """Per block of b x b cells: all its cells passable (cells beyond the grid are not).

    Blocks start at the north-west corner, or with ``from_south`` at the south-west one, so
    that the block grid keeps the cell grid's origin (y = 0 at the south edge)."""
    rows, cols = passable.shape
    nr, nc = -(-rows // b), -(-cols // b)
    out = np.ones((nr, nc), dtype=bool)
    pad_r = nr * b - rows
    _blocks_all(np.ascontiguousarray(passable, dtype=np.bool_), b, pad_r if from_south else 0,
                out)
    if pad_r:  # the blocks holding the rows beyond the grid
        out[0 if from_south else nr - 1] = False
    if nc * b > cols:
        out[:, nc - 1] = False
    return out


@njit(cache=True, nogil=True)
def _blocks_all(passable: BoolArray, b: int, row_offset: int, out: BoolArray) -> None:
    """Clear the block (row + row_offset) // b, col // b of every impassable cell."""
    rows, cols = passable.shape
    for r in range(rows):
        br = (r + row_offset) // b
        for c in range(cols):
            if not passable[r, c]:
                out[br, c // b] = False


def clear_blocks(passable: BoolArray, cell_m: float, margin_m: float = 0.0
                 ) -> tuple[BoolArray, int]:
    """Blocks of B x B cells that :func:`_segment_clear_fast` may cross in one step: the
    block and its eight neighbours are passable and on the grid, and B cells are more than
    the widest box the segment test looks at (1/16 cell or ``margin_m``)."""
    b = max(8, int(math.ceil(max(margin_m, cell_m / 16.0) / cell_m)) + 1)
    free = _all_in_blocks(passable, b, from_south=False)
    nr, nc = free.shape
    ext = np.zeros((nr + 2, nc + 2), dtype=bool)
    ext[1:-1, 1:-1] = free
    safe = np.ones((nr, nc), dtype=bool)
    for dr in range(3):
        for dc in range(3):
            safe &= ext[dr: dr + nr, dc: dc + nc]
    return np.ascontiguousarray(safe), b


@njit(cache=True)
def _segment_clear_fast(passable: np.ndarray, safe: np.ndarray, b: int, x0: float, y0: float,
                        x1: float, y1: float, cell: float, margin: float = 0.0) -> bool:
    """:func:`_segment_clear` with the blocks of :func:`clear_blocks` (``safe``, B = ``b``):
    the probes inside a safe block are skipped (each would pass: its box lies within the
    block's passable neighbours), so the answer is the same, in far fewer steps."""
    rows, cols = passable.shape
    length = math.hypot(x1 - x0, y1 - y0)
    h = cell / 8.0
    n = max(1, int(math.ceil(length / h)))
    hw = max(0.5 * length / n, margin) + 1e-6
    # box corners suffice while the box is at most a cell wide; wider boxes need the cells
    # between its corners too, at most a cell apart
    k = max(1, int(math.ceil(2.0 * hw / cell)))
    use = safe.shape[0] > 0
    bs = b * cell
    dx = x1 - x0
    dy = y1 - y0
    i = 0
    while i <= n:
        t = i / n
        x = x0 + t * dx
        y = y0 + t * dy
        if use:
            r = int(math.floor(rows - y / cell))
            c = int(math.floor(x / cell))
            if 0 <= r < rows and 0 <= c < cols and safe[r // b, c // b]:
                # where the segment leaves this block's square (x east, y north)
                bx0 = (c // b) * bs
                ytop = (rows - (r // b) * b) * cell
                te = 1.0
                if dx > 0.0:
                    te = min(te, (bx0 + bs - x0) / dx)
                elif dx < 0.0:
                    te = min(te, (bx0 - x0) / dx)
                if dy > 0.0:
                    te = min(te, (ytop - y0) / dy)
                elif dy < 0.0:
                    te = min(te, (ytop - bs - y0) / dy)
                j = int(math.floor(te * n))
                i = j if j > i else i + 1
                continue
        for a in range(k + 1):
            ox = -hw + 2.0 * hw * a / k
            for bb in range(k + 1):
                oy = -hw + 2.0 * hw * bb / k
                if not _cell_ok(passable, x + ox, y + oy, cell):
                    return False
        i += 1
    return True


@njit(cache=True)
def _segment_cost(rho: np.ndarray, x0: float, y0: float, x1: float, y1: float,
                  cell: float, lam: float) -> float:
    """length + lam * integral of bilinear rho ds (trapezoid at 1/4-cell steps)."""
    rows = rho.shape[0]
    length = math.hypot(x1 - x0, y1 - y0)
    n = max(1, int(math.ceil(length / (cell / 4.0))))
    acc = 0.0
    for i in range(n + 1):
        t = i / n
        x = x0 + t * (x1 - x0)
        y = y0 + t * (y1 - y0)
        v = _bilinear1(rho, rows - 0.5 - y / cell, x / cell - 0.5)
        acc += v * (0.5 if (i == 0 or i == n) else 1.0)
    return length * (1.0 + lam * acc / n)


#: Candidate edges whose costs the string pulling computes at once.
_SHORTCUT_BATCH = 8


@njit(cache=True, parallel=True)
def _shortcut(xy: np.ndarray, passable: np.ndarray, safe: np.ndarray, b: int,
              rho: np.ndarray, cell: float, lam: float) -> np.ndarray:
    """Greedy string pulling: from each kept vertex, the farthest later vertex reachable by a
    clear segment whose cost is no more than the grid steps it replaces."""
    n = xy.shape[0]
    prefix = np.zeros(n)
    for i in range(1, n):
        prefix[i] = prefix[i - 1] + _segment_cost(rho, xy[i - 1, 0], xy[i - 1, 1], xy[i, 0],
                                                  xy[i, 1], cell, lam)
    keep = np.zeros(n, dtype=np.int64)
    m = 0
    keep[m] = 0
    i = 0
    while i < n - 1:
        # The farthest j before the first blocked segment whose cost passes: find the
        # block, then test costs backwards from it (the first pass is the answer).
        stop = n
        for j in range(i + 2, n):
            if not _segment_clear_fast(passable, safe, b, xy[i, 0], xy[i, 1], xy[j, 0],
                                       xy[j, 1], cell):
                stop = j
                break
        # the costs of a batch of candidates at a time, on all cores; the first that
        # passes, in the serial (descending) order, is kept
        best = i + 1
        hi = stop - 1
        ok = np.zeros(_SHORTCUT_BATCH, dtype=np.bool_)
        while hi > i + 1 and best == i + 1:
            k_n = min(_SHORTCUT_BATCH, hi - i - 1)
            for k in prange(k_n):
                j = hi - k
                c = _segment_cost(rho, xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1], cell, lam)
                ok[k] = c <= (prefix[j] - prefix[i]) * (1.0 + 1e-9) + 1e-9
            for k in range(k_n):
                if ok[k]:
                    best = hi - k
                    break
            hi -= k_n
        m += 1
        keep[m] = best
        i = best
    return keep[: m + 1]


def shortcut_path(
    grid_path_xy_m: FloatArray, *, risk: RiskField, passable: BoolArray, risk_weight: float
) -> FloatArray:
    """Line-of-sight reduction of a grid path to straight edges (vertices (k, 2)).

    An edge replaces grid steps only if every cell it touches is passable and its cost
    ``L + lambda * integral rho ds`` does not exceed theirs.
    """
    xy = np.ascontiguousarray(grid_path_xy_m, dtype=np.float64)
    rho = np.ascontiguousarray(risk.rho)  # float32 is read exactly: no 8 B/cell copy
    cell = float(risk.terrain.cell_size_m)
    pas = np.ascontiguousarray(passable)
    safe, b = clear_blocks(pas, cell)
    keep = _shortcut(xy, pas, safe, b, rho, cell, float(risk_weight))
    out: FloatArray = xy[keep]
    return out


def edge_risk_cost(
    a: npt.ArrayLike, b: npt.ArrayLike, risk: RiskField, *, risk_weight: float
) -> float:
    """Eq. 11 edge cost ``L * (1 + lambda * mean(rho at L/6, L/2, 5L/6))`` (m).

    rho at a point is ``sum_j alpha_j (R_max_j / d_j)^4`` (eq. 11's ``alpha_j / d^4`` in the
    normalised units of SPEC section 3), taken bilinear from the risk grid as the search does.
    """
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    length = float(np.hypot(*(pb - pa)))
    t = np.array([1.0 / 6.0, 0.5, 5.0 / 6.0])[:, None]
    pts = pa + t * (pb - pa)
    rho = risk.sample(pts[:, 0], pts[:, 1])
    return length * (1.0 + risk_weight * float(np.mean(rho)))


def middle_knots(
    vertices: FloatArray, *, risk: RiskField, passable: BoolArray, risk_weight: float,
    max_offset_cells: int = 6,
) -> FloatArray:
    """Section 5.2's middle-knot search: per edge, the point near it minimising eq. 11.

    Candidates lie at a third, half and two thirds of the edge, offset perpendicular by
    whole cells; a candidate must keep both half-edges clear, and is taken only if it lowers
    the edge's dense cost (length + lambda * exposure) too. Returns the polyline with the
    chosen middle knots inserted (edges without a better candidate stay straight).
    """
    cell = float(risk.terrain.cell_size_m)
    rho = np.ascontiguousarray(risk.rho)  # float32 is read exactly: no 8 B/cell copy
    pas = np.ascontiguousarray(passable)
    out = [vertices[0]]
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        if length < 3.0 * cell or not risk.radars:
            out.append(b)
            continue
        n = np.array([-d[1], d[0]]) / length
        best = edge_risk_cost(a, b, risk, risk_weight=risk_weight)
        best_pt = None
        for frac in (1.0 / 3.0, 0.5, 2.0 / 3.0):
            for k in range(-max_offset_cells, max_offset_cells + 1):
                if k == 0:
                    continue
                m = a + frac * d + k * cell * n
                c = (edge_risk_cost(a, m, risk, risk_weight=risk_weight)
                     + edge_risk_cost(m, b, risk, risk_weight=risk_weight))
                if c < best and _segment_clear(pas, a[0], a[1], m[0], m[1], cell) and \
                        _segment_clear(pas, m[0], m[1], b[0], b[1], cell):
                    best, best_pt = c, m
        if best_pt is not None:
            dense_old = _segment_cost(rho, a[0], a[1], b[0], b[1], cell, risk_weight)
            dense_new = (_segment_cost(rho, a[0], a[1], best_pt[0], best_pt[1], cell, risk_weight)
                         + _segment_cost(rho, best_pt[0], best_pt[1], b[0], b[1], cell,
                                         risk_weight))
            if dense_new < dense_old:
                out.append(best_pt)
        out.append(b)
    return np.array(out)


# --------------------------------------------------------------------------------------------
# Fairing: penalty optimisation of the control points
# --------------------------------------------------------------------------------------------


def resample_polyline(poly: FloatArray, spacing_m: float) -> FloatArray:
    """Points along ``poly`` at equal arc-length spacing close to ``spacing_m``, ends exact;
    at least four points."""
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    n = max(3, int(math.ceil(total / spacing_m)))
    q = np.linspace(0.0, total, n + 1)
    out = np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])
    out[0], out[-1] = poly[0], poly[-1]
    return out


class _Grid:
    """A grid field in local metres with bilinear value and gradient; ``x0_m``/``ytop_m`` are
    the west and north edges of the grid, ``h_m`` its cell size; clamped beyond the edge.
    With ``pad`` > 0 the field is ``values`` padded by ``pad`` cells of its edge values (and
    x0_m/ytop_m are the padded grid's edges), without the padded copy."""

    def __init__(self, values: npt.NDArray[np.floating], h_m: float, x0_m: float,
                 ytop_m: float, pad: int = 0) -> None:
        self.v = values
        self.h = h_m
        self.x0 = x0_m
        self.ytop = ytop_m
        self.pad = pad

    def __call__(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        v = np.ascontiguousarray(self.v)
        val = np.empty(x.shape)
        dx = np.empty(x.shape)
        dy = np.empty(x.shape)
        _grid_eval(v.ravel(), v.shape[0] + 2 * self.pad, v.shape[1] + 2 * self.pad, self.pad,
                   self.h, self.x0, self.ytop, np.ascontiguousarray(x, dtype=np.float64),
                   np.ascontiguousarray(y, dtype=np.float64), val, dx, dy)
        return val, dx, dy


@njit(cache=True, nogil=True)
def _grid_eval(flat: np.ndarray, gr: int, gc: int, pad: int, h: float, x0: float,
               ytop: float, x: FloatArray, y: FloatArray, val: FloatArray, dx: FloatArray,
               dy: FloatArray) -> None:
    """:func:`_bilinear_grad` of one field at every point."""
    for i in range(x.shape[0]):
        val[i], dx[i], dy[i] = _bilinear_grad(flat, 0, gr, gc, pad, h, x0, ytop, x[i], y[i])


class _Grids:
    """Several _Grid fields, each read by one run of sample rows, evaluated in one pass."""

    def __init__(self, runs: list[tuple[int, int, _Grid]]) -> None:
        # a field shared by several runs is stored once
        offset: dict[int, int] = {}
        parts: list[FloatArray] = []
        size = 0
        for _, _, g in runs:
            assert g.pad == 0, "packed fields are stored as they are read"
            if id(g) not in offset:
                offset[id(g)] = size
                parts.append(np.asarray(g.v, dtype=np.float64).ravel())
                size += g.v.size
        self.flat = np.concatenate(parts) if parts else np.zeros(0)
        self.meta_i = np.array([[offset[id(g)], g.v.shape[0], g.v.shape[1], r0, r1]
                                for r0, r1, g in runs], dtype=np.int64).reshape(-1, 5)
        self.meta_f = np.array([[g.h, g.x0, g.ytop] for _, _, g in runs],
                               dtype=np.float64).reshape(-1, 3)

    def __call__(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        val = np.empty(x.shape)
        dx = np.empty(x.shape)
        dy = np.empty(x.shape)
        _grids_eval(self.flat, self.meta_i, self.meta_f, np.ascontiguousarray(x),
                    np.ascontiguousarray(y), val, dx, dy)
        return val, dx, dy


@njit(cache=True, nogil=True, inline="always")
def _bilinear_grad(flat: np.ndarray, off: int, gr: int, gc: int, pad: int, h: float,
                   x0: float, ytop: float, x: float, y: float) -> tuple[float, float, float]:
    """Bilinear value and gradient at (x, y) of the (gr, gc) field at ``flat[off:]`` whose
    west and north edges are x0 and ytop, cell h; clamped beyond the edge. With ``pad`` > 0
    the field is the stored (gr - 2 pad, gc - 2 pad) grid padded by ``pad`` cells of its edge
    values (numpy's "edge" mode), read without making the padded copy."""
    fr = min(max((ytop - y) / h - 0.5, 0.0), gr - 1.000001)
    fc = min(max((x - x0) / h - 0.5, 0.0), gc - 1.000001)
    r0 = int(math.floor(fr))
    c0 = int(math.floor(fc))
    tr = fr - r0
    tc = fc - c0
    nr, nc = gr - 2 * pad, gc - 2 * pad
    ra = off + min(max(r0 - pad, 0), nr - 1) * nc
    rb = off + min(max(r0 + 1 - pad, 0), nr - 1) * nc
    ca = min(max(c0 - pad, 0), nc - 1)
    cb = min(max(c0 + 1 - pad, 0), nc - 1)
    # float64 before any arithmetic: a float32 grid (rho) then gives what its float64
    # copy would, without the copy
    v00 = np.float64(flat[ra + ca])
    v01 = np.float64(flat[ra + cb])
    v10 = np.float64(flat[rb + ca])
    v11 = np.float64(flat[rb + cb])
    top = v00 * (1 - tc) + v01 * tc
    bot = v10 * (1 - tc) + v11 * tc
    d_fc = (v01 - v00) * (1 - tr) + (v11 - v10) * tr
    d_fr = bot - top
    return top * (1 - tr) + bot * tr, d_fc / h, -d_fr / h


@njit(cache=True, nogil=True)
def _grids_eval(flat: FloatArray, meta_i: npt.NDArray[np.int64], meta_f: FloatArray,
                x: FloatArray, y: FloatArray, val: FloatArray, dx: FloatArray,
                dy: FloatArray) -> None:
    """Bilinear value and gradient of each (offset, rows, cols, first, stop) field of
    ``flat`` at the points first..stop-1, point by point (a vectorised gather over a large
    grid is cache-bound: ~20x slower on 10^4 points)."""
    for g in range(meta_i.shape[0]):
        off, gr, gc, i0, i1 = meta_i[g, 0], meta_i[g, 1], meta_i[g, 2], meta_i[g, 3], meta_i[g, 4]
        h, x0, ytop = meta_f[g, 0], meta_f[g, 1], meta_f[g, 2]
        for i in range(i0, i1):
            val[i], dx[i], dy[i] = _bilinear_grad(flat, off, gr, gc, 0, h, x0, ytop, x[i],
                                                  y[i])


@njit(cache=True, nogil=True)
def _edt_1d(f: FloatArray, d: FloatArray, v: npt.NDArray[np.int64], z: FloatArray) -> None:
    """Felzenszwalb & Huttenlocher's lower envelope: d[q] = min_p (q - p)^2 + f[p], exact
    for integer f (intersections are rationals far from the integers they are compared to)."""
    n = f.shape[0]
    k = 0
    while k < n and f[k] == np.inf:
        k += 1
    if k == n:
        d[:] = np.inf
        return
    v[0] = k
    z[0] = -np.inf
    z[1] = np.inf
    top = 0
    for q in range(k + 1, n):
        if f[q] == np.inf:
            continue
        while True:
            p = v[top]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
            if s <= z[top] and top > 0:
                top -= 1
            else:
                break
        if s <= z[top]:  # top == 0: q's parabola is lower everywhere
            v[0] = q
            z[1] = np.inf
            continue
        top += 1
        v[top] = q
        z[top] = s
        z[top + 1] = np.inf
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        p = v[j]
        d[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, nogil=True)
def _edt(mask: BoolArray, background: bool) -> FloatArray:
    """Euclidean distance (cells) from each cell to the nearest cell where ``mask`` equals
    ``background`` (0 there): the exact transform scipy.ndimage.distance_transform_edt gives
    for ``mask != background``, in O(cells)."""
    rows, cols = mask.shape
    n = max(rows, cols)
    d = np.empty(n)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1)
    sq = np.empty((rows, cols))
    # columns a block at a time, read and written row by row (a strided column walk over a
    # large grid misses the cache on every cell)
    blk = 16
    fb = np.empty((blk, rows))
    for c0 in range(0, cols, blk):
        nb = min(blk, cols - c0)
        for r in range(rows):
            for j in range(nb):
                fb[j, r] = 0.0 if mask[r, c0 + j] == background else np.inf
        for j in range(nb):
            _edt_1d(fb[j], d[:rows], v, z)
            fb[j, :] = d[:rows]
        for r in range(rows):
            for j in range(nb):
                sq[r, c0 + j] = fb[j, r]
    out = np.empty((rows, cols))
    for r in range(rows):
        _edt_1d(sq[r], d[:cols], v, z)
        for c in range(cols):
            out[r, c] = math.sqrt(d[c])
    return out


@njit(cache=True, nogil=True)
def _signed(fine: BoolArray, d_free: FloatArray, d_obst: FloatArray, h: float) -> FloatArray:
    """The clearance field from the two transforms, in place of ``d_free`` (m)."""
    rows, cols = fine.shape
    for r in range(rows):
        for c in range(cols):
            if fine[r, c]:
                d_free[r, c] = (d_free[r, c] - 0.5) * h
            else:
                d_free[r, c] = -(d_obst[r, c] - 0.5) * h
    return d_free


#: Sub-cells a clearance field may hold (it is refined k x k, k <= 4, within this).
_SUBCELLS = 3_000_000


def _clearance_field(
    passable: BoolArray, cell: float, xy_m: FloatArray, buffer_m: float,
    max_subcells: int = _SUBCELLS, max_k: int = 4,
) -> _Grid:
    """Signed distance (m) to the impassable cells around a polyline's bounding box.

    > 0 inside passable cells, 0 on their boundary; beyond the grid counts as impassable.
    Computed on cells split k x k (k <= 4) so convex obstacle corners are not rounded off
    by more than a fraction of a sub-cell, as a cell-centre distance transform would.
    """
    rows, cols = passable.shape
    lo = np.min(xy_m, axis=0) - buffer_m
    hi = np.max(xy_m, axis=0) + buffer_m
    c0 = int(math.floor(lo[0] / cell)) - 1
    c1 = int(math.ceil(hi[0] / cell)) + 1
    r0 = int(math.floor(rows - hi[1] / cell)) - 1
    r1 = int(math.ceil(rows - lo[1] / cell)) + 1
    # beyond the grid is impassable: a huge buffer (a huge turn radius) needs no more than a
    # two-cell rim of it
    c0, r0 = max(c0, -2), max(r0, -2)
    c1, r1 = min(c1, cols + 2), min(r1, rows + 2)
    win = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    ra, rb = max(r0, 0), min(r1, rows)
    ca, cb = max(c0, 0), min(c1, cols)
    if ra < rb and ca < cb:
        win[ra - r0: rb - r0, ca - c0: cb - c0] = passable[ra:rb, ca:cb]
    if win.all():
        # no obstacle in sight: a constant clearance (the window's size) with no gradient;
        # the polyline's samples stay buffer_m inside the window, so farther ones are moot
        return _Grid(np.full((2, 2), float(max(win.shape)) * cell), cell, c0 * cell,
                     (rows - r0) * cell)
    k = max_k
    while k > 1 and win.size * k * k > max_subcells:
        k -= 1
    fine = np.repeat(np.repeat(win, k, axis=0), k, axis=1) if k > 1 else win
    if fine.all() or not fine.any():  # no feature to measure from: scipy's conventions
        d_free = distance_transform_edt(fine)
        d_obst = distance_transform_edt(~fine)
    else:
        # the two transforms are independent and the kernel releases the GIL
        with ThreadPoolExecutor(max_workers=2) as pool:
            f_free = pool.submit(_edt, fine, False)
            d_obst = _edt(fine, True)
            d_free = f_free.result()
    h = cell / k
    return _Grid(_signed(fine, d_free, d_obst, h), h, c0 * cell, (rows - r0) * cell)


@dataclass
class _Fairing:
    """Objective of the control-point optimisation (all terms dimensionless).

    Only the control points ``free`` move; the design matrices hold the samples of the spans
    they influence, and ``sdf`` the clearance field of each run of those samples."""

    b0: sparse.csr_matrix
    b1: sparse.csr_matrix
    b2: sparse.csr_matrix
    du: FloatArray
    p0: FloatArray
    free: npt.NDArray[np.intp]
    sdf: _Grids
    rho: _Grid
    kappa_t: float
    margin_m: float
    spacing_m: float
    risk_weight: float
    length_ref_m: float
    per_span: int
    w_con: float = 1.0
    # B^T (the design matrices' shared pattern by column, rows in order), the clearance
    # field of each sample row, the rho grid as (flat, (rows, cols), (h, x0, ytop))
    _t_ptr: npt.NDArray[np.int64] = field(init=False, repr=False)
    _t_row: npt.NDArray[np.int64] = field(init=False, repr=False)
    _t_data: FloatArray = field(init=False, repr=False)
    _fid: npt.NDArray[np.int64] = field(init=False, repr=False)
    _rho_flat: npt.NDArray[np.floating] = field(init=False, repr=False)
    _rho_i: npt.NDArray[np.int64] = field(init=False, repr=False)
    _rho_f: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b0 = self.b0
        n, m = b0.shape
        order = np.argsort(b0.indices, kind="stable")  # by column, rows kept in order
        self._t_ptr = np.concatenate([[0], np.cumsum(np.bincount(b0.indices, minlength=m))])
        self._t_row = np.repeat(np.arange(n), np.diff(b0.indptr))[order]
        self._t_data = np.ascontiguousarray(
            np.stack([b0.data[order], self.b1.data[order], self.b2.data[order]]))
        self._fid = np.full(n, -1, dtype=np.int64)
        for g, (r0, r1) in enumerate(self.sdf.meta_i[:, 3:5].tolist()):
            self._fid[r0:r1] = g
        v = np.ascontiguousarray(self.rho.v)
        self._rho_flat = v.ravel()
        pad = self.rho.pad
        self._rho_i = np.array([v.shape[0] + 2 * pad, v.shape[1] + 2 * pad, pad],
                               dtype=np.int64)
        self._rho_f = np.array([self.rho.h, self.rho.x0, self.rho.ytop])

    def __call__(self, z: FloatArray) -> tuple[float, FloatArray]:
        p = self.p0.copy()
        p[self.free] = z.reshape(-1, 2)
        b0, b1, b2 = self.b0, self.b1, self.b2
        n = b0.shape[0]
        x = np.empty((n, 2))
        v = np.empty((n, 2))
        a = np.empty((n, 2))
        sp = np.empty(n)
        # Compiled passes replace ~40 numpy temporaries per call on ~10^4 samples; they keep
        # numpy's order of operations (and numpy keeps the powers and the sums), so the
        # objective and its gradient are bitwise what the vectorised formulas give. Long
        # windows run their rows on all cores (each row, and each control point's gradient,
        # is summed by one thread in the serial order).
        par = n >= PARALLEL_ROWS
        (_fair_forward_par if par else _fair_forward)(
            b0.indptr, b0.indices, b0.data, b1.data, b2.data, p, x, v, a, sp)
        sp3 = sp**3
        sp5 = sp**5
        # Path cost (length + lambda * exposure), the search's objective, relative to L0;
        # turn radius: squared hinge on |kappa| above the target; parametric speed kept away
        # from zero (cusps have unbounded curvature); clearance from impassable cells.
        wc = self.w_con / self.per_span  # sums per span
        vmin = 0.3 * self.spacing_m
        prm = np.array([self.risk_weight, self.length_ref_m, self.kappa_t, self.kappa_t**2,
                        2.0 * wc, vmin, vmin**2, self.margin_m, self.margin_m**2, -2.0 * wc])
        gx = np.empty((n, 2))
        gv = np.empty((n, 2))
        ga = np.empty((n, 2))
        terms = np.empty((4, n))
        sdf = self.sdf
        (_fair_terms_par if par else _fair_terms)(
            x, v, a, sp, sp3, sp5, self.du, self._rho_flat, self._rho_i, self._rho_f,
            sdf.flat, sdf.meta_i, sdf.meta_f, self._fid, prm, gx, gv, ga, terms)
        f = float(np.sum(terms[0])) / self.length_ref_m
        f += wc * float(np.sum(terms[1]))
        f += wc * float(np.sum(terms[2]))
        f += wc * float(np.sum(terms[3]))
        # Mild fairness (second differences of the control polygon).
        d2 = p[:-2] - 2.0 * p[1:-1] + p[2:]
        ws = 1e-3 / self.spacing_m**2
        f += ws * float(np.sum(d2**2))
        gp = np.empty((p.shape[0], 2))
        (_fair_backward_par if par else _fair_backward)(
            self._t_ptr, self._t_row, self._t_data, gx, gv, ga, gp)
        gd = 2.0 * ws * d2
        gp[:-2] += gd
        gp[1:-1] -= 2.0 * gd
        gp[2:] += gd
        return f, np.asarray(gp[self.free]).ravel()


#: Sample rows from which the objective's passes run in parallel (below, threads cost more
#: than they save).
PARALLEL_ROWS = 512


@njit(cache=True, nogil=True)
def _pos(q: float) -> float:
    """np.maximum(q, 0.0): NaN stays NaN, -0.0 becomes 0.0."""
    return q if q > 0.0 else (q if q != q else 0.0)


@njit(cache=True, nogil=True, inline="always")
def _forward_row(i: int, indptr: npt.NDArray[np.int32], indices: npt.NDArray[np.int32],
                 d0: FloatArray, d1: FloatArray, d2: FloatArray, p: FloatArray,
                 x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray) -> None:
    """Row i of x, v, a = B0 p, B1 p, B2 p (one sparsity pattern; scipy's summation order)
    and sp = max(hypot(v), 1e-9)."""
    x0 = x1 = v0 = v1 = a0 = a1 = 0.0
    for jj in range(indptr[i], indptr[i + 1]):
        j = indices[jj]
        p0, p1 = p[j, 0], p[j, 1]
        x0 += d0[jj] * p0
        x1 += d0[jj] * p1
        v0 += d1[jj] * p0
        v1 += d1[jj] * p1
        a0 += d2[jj] * p0
        a1 += d2[jj] * p1
    x[i, 0], x[i, 1], v[i, 0], v[i, 1], a[i, 0], a[i, 1] = x0, x1, v0, v1, a0, a1
    h = math.hypot(v0, v1)
    sp[i] = h if not h < 1e-9 else 1e-9


@njit(cache=True, nogil=True)
def _fair_forward(indptr: npt.NDArray[np.int32], indices: npt.NDArray[np.int32],
                  d0: FloatArray, d1: FloatArray, d2: FloatArray, p: FloatArray,
                  x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray) -> None:
    """:func:`_forward_row` for every row."""
    for i in range(x.shape[0]):
        _forward_row(i, indptr, indices, d0, d1, d2, p, x, v, a, sp)


@njit(cache=True, nogil=True, parallel=True)
def _fair_forward_par(indptr: npt.NDArray[np.int32], indices: npt.NDArray[np.int32],
                      d0: FloatArray, d1: FloatArray, d2: FloatArray, p: FloatArray,
                      x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray) -> None:
    """:func:`_fair_forward` on all cores."""
    for i in prange(x.shape[0]):
        _forward_row(i, indptr, indices, d0, d1, d2, p, x, v, a, sp)


@njit(cache=True, nogil=True, inline="always")
def _terms_row(i: int, x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray,
               sp3: FloatArray, sp5: FloatArray, w: FloatArray, rho_flat: np.ndarray,
               rho_i: npt.NDArray[np.int64], rho_f: FloatArray, sdf_flat: FloatArray,
               sdf_i: npt.NDArray[np.int64], sdf_f: FloatArray, fid: npt.NDArray[np.int64],
               prm: FloatArray, gx: FloatArray, gv: FloatArray, ga: FloatArray,
               terms: FloatArray) -> None:
    """_Fairing's terms of row i (rows of ``terms``: cost, turn, speed and clearance
    summands) and gradients with respect to x, v, a, each formula in numpy's order; rho and
    the row's clearance field are read bilinear at x."""
    lam, length_ref, kt, kt2, wc2 = prm[0], prm[1], prm[2], prm[3], prm[4]
    vmin, vmin2, margin, margin2, wcm2 = prm[5], prm[6], prm[7], prm[8], prm[9]
    rho, rdx, rdy = _bilinear_grad(rho_flat, 0, rho_i[0], rho_i[1], rho_i[2], rho_f[0],
                                   rho_f[1], rho_f[2], x[i, 0], x[i, 1])
    g = fid[i]
    sd, sdx, sdy = _bilinear_grad(sdf_flat, sdf_i[g, 0], sdf_i[g, 1], sdf_i[g, 2], 0,
                                  sdf_f[g, 0], sdf_f[g, 1], sdf_f[g, 2], x[i, 0], x[i, 1])
    r = _pos(rho)
    c = 1.0 + lam * r
    terms[0, i] = c * sp[i] * w[i]
    gx0 = 0.0 + lam * rdx * sp[i] * w[i] / length_ref
    gx1 = 0.0 + lam * rdy * sp[i] * w[i] / length_ref
    cv = c * w[i] / sp[i]
    gv0 = 0.0 + cv * v[i, 0] / length_ref
    gv1 = 0.0 + cv * v[i, 1] / length_ref
    cr = v[i, 0] * a[i, 1] - v[i, 1] * a[i, 0]
    kap = cr / sp3[i]
    hk = _pos(abs(kap) - kt)
    q = hk / kt
    terms[1, i] = q * q
    sgn = 1.0 if kap > 0.0 else (-1.0 if kap < 0.0 else (kap if kap != kap else 0.0))
    dk = wc2 * hk / kt2 * sgn
    gv0 = gv0 + dk * (a[i, 1] / sp3[i] - 3.0 * cr * v[i, 0] / sp5[i])
    gv1 = gv1 + dk * (-a[i, 0] / sp3[i] - 3.0 * cr * v[i, 1] / sp5[i])
    ga[i, 0] = 0.0 + dk * (-v[i, 1] / sp3[i])
    ga[i, 1] = 0.0 + dk * (v[i, 0] / sp3[i])
    hv = _pos(vmin - sp[i])
    q = hv / vmin
    terms[2, i] = q * q
    cs = wc2 * hv / vmin2 / sp[i]
    gv[i, 0] = gv0 - cs * v[i, 0]
    gv[i, 1] = gv1 - cs * v[i, 1]
    ho = _pos(margin - sd)
    q = ho / margin
    terms[3, i] = q * q
    go = wcm2 * ho / margin2
    gx[i, 0] = gx0 + go * sdx
    gx[i, 1] = gx1 + go * sdy


@njit(cache=True, nogil=True)
def _fair_terms(x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray,
                sp3: FloatArray, sp5: FloatArray, w: FloatArray, rho_flat: np.ndarray,
                rho_i: npt.NDArray[np.int64], rho_f: FloatArray, sdf_flat: FloatArray,
                sdf_i: npt.NDArray[np.int64], sdf_f: FloatArray, fid: npt.NDArray[np.int64],
                prm: FloatArray, gx: FloatArray, gv: FloatArray, ga: FloatArray,
                terms: FloatArray) -> None:
    """:func:`_terms_row` for every row."""
    for i in range(x.shape[0]):
        _terms_row(i, x, v, a, sp, sp3, sp5, w, rho_flat, rho_i, rho_f, sdf_flat, sdf_i,
                   sdf_f, fid, prm, gx, gv, ga, terms)


@njit(cache=True, nogil=True, parallel=True)
def _fair_terms_par(x: FloatArray, v: FloatArray, a: FloatArray, sp: FloatArray,
                    sp3: FloatArray, sp5: FloatArray, w: FloatArray, rho_flat: np.ndarray,
                    rho_i: npt.NDArray[np.int64], rho_f: FloatArray, sdf_flat: FloatArray,
                    sdf_i: npt.NDArray[np.int64], sdf_f: FloatArray,
                    fid: npt.NDArray[np.int64], prm: FloatArray, gx: FloatArray,
                    gv: FloatArray, ga: FloatArray, terms: FloatArray) -> None:
    """:func:`_fair_terms` on all cores."""
    for i in prange(x.shape[0]):
        _terms_row(i, x, v, a, sp, sp3, sp5, w, rho_flat, rho_i, rho_f, sdf_flat, sdf_i,
                   sdf_f, fid, prm, gx, gv, ga, terms)


@njit(cache=True, nogil=True, inline="always")
def _backward_point(j: int, t_ptr: npt.NDArray[np.int64], t_row: npt.NDArray[np.int64],
                    t_data: FloatArray, gx: FloatArray, gv: FloatArray, ga: FloatArray,
                    gp: FloatArray) -> None:
    """Control point j of gp = B0^T gx + B1^T gv + B2^T ga, each product summed over the
    rows in order (as a scatter in row order would), then added in that order."""
    for k in range(2):
        s0 = s1 = s2 = 0.0
        for jj in range(t_ptr[j], t_ptr[j + 1]):
            r = t_row[jj]
            s0 += t_data[0, jj] * gx[r, k]
            s1 += t_data[1, jj] * gv[r, k]
            s2 += t_data[2, jj] * ga[r, k]
        gp[j, k] = s0 + s1 + s2


@njit(cache=True, nogil=True)
def _fair_backward(t_ptr: npt.NDArray[np.int64], t_row: npt.NDArray[np.int64],
                   t_data: FloatArray, gx: FloatArray, gv: FloatArray, ga: FloatArray,
                   gp: FloatArray) -> None:
    """:func:`_backward_point` for every control point."""
    for j in range(gp.shape[0]):
        _backward_point(j, t_ptr, t_row, t_data, gx, gv, ga, gp)


@njit(cache=True, nogil=True, parallel=True)
def _fair_backward_par(t_ptr: npt.NDArray[np.int64], t_row: npt.NDArray[np.int64],
                       t_data: FloatArray, gx: FloatArray, gv: FloatArray, ga: FloatArray,
                       gp: FloatArray) -> None:
    """:func:`_fair_backward` on all cores."""
    for j in prange(gp.shape[0]):
        _backward_point(j, t_ptr, t_row, t_data, gx, gv, ga, gp)


def _lbfgs(
    fun: Callable[[FloatArray], tuple[float, FloatArray]], x: FloatArray, *, maxiter: int,
    first_step: float, memory: int = 12, ftol: float = 1e-9,
) -> FloatArray:
    """Limited-memory BFGS with Armijo backtracking (Nocedal & Wright, algorithm 7.4).

    Own loop rather than scipy's L-BFGS-B, whose per-iteration BLAS calls are slowed ~25x by
    thread oversubscription on small problems (measured: 11 ms vs 0.4 ms per step at n=1000).
    """
    f, g = fun(x)
    hist: list[tuple[FloatArray, FloatArray, float]] = []
    for it in range(maxiter):
        q = g.copy()
        alphas = []
        for s_, y_, r_ in reversed(hist):
            a_ = r_ * float(s_ @ q)
            q -= a_ * y_
            alphas.append(a_)
        if hist:
            s_, y_, _ = hist[-1]
            q *= float(s_ @ y_) / float(y_ @ y_)
            t = 1.0
        else:
            t = first_step / max(float(np.max(np.abs(g))), 1e-300)
        for (s_, y_, r_), a_ in zip(hist, reversed(alphas), strict=True):
            q += s_ * (a_ - r_ * float(y_ @ q))
        d = -q
        gd = float(g @ d)
        if gd >= 0.0:  # not a descent direction: restart from steepest descent
            hist.clear()
            d = -g
            gd = -float(g @ g)
            t = first_step / max(float(np.max(np.abs(g))), 1e-300)
        while True:
            xn = x + t * d
            fn, gn = fun(xn)
            if fn <= f + 1e-4 * t * gd or t < 1e-14:
                break
            t *= 0.5
        if t < 1e-14:
            return x
        s_ = xn - x
        y_ = gn - g
        sy = float(s_ @ y_)
        if sy > 1e-12 * float(y_ @ y_):
            hist.append((s_, y_, 1.0 / sy))
            if len(hist) > memory:
                hist.pop(0)
        done = abs(f - fn) <= ftol * max(1.0, abs(fn)) and it > 0
        x, f, g = xn, fn, gn
        if done:
            break
    return x


def _design_matrices(
    knots: FloatArray, n_ctrl: int, per_span: int
) -> tuple[sparse.csr_matrix, sparse.csr_matrix, sparse.csr_matrix, FloatArray]:
    us, dus = [], []
    for s in range(DEGREE, n_ctrl):
        a, b = knots[s], knots[s + 1]
        if b > a:
            us.append(a + (np.arange(per_span) + 0.5) * (b - a) / per_span)
            dus.append(np.full(per_span, (b - a) / per_span))
    u = np.concatenate(us)
    span = _find_span(knots, n_ctrl, u)
    ders = basis_derivatives(knots, span, u, 2)  # (3, 4, N)
    rows = np.repeat(np.arange(u.size), 4)
    cols = (span[:, None] - DEGREE + np.arange(4)[None, :]).ravel()
    mats = [sparse.csr_matrix((ders[k].T.ravel(), (rows, cols)), shape=(u.size, n_ctrl))
            for k in range(3)]
    return mats[0], mats[1], mats[2], np.concatenate(dus)


def _fault_windows(
    u_bad: FloatArray, n_ctrl: int, half: int
) -> list[tuple[int, int]]:
    """Runs [a, b] of interior control points within ``half`` of the spans holding the
    parameters ``u_bad``; runs whose spans would touch are merged."""
    span = np.clip(np.floor(u_bad).astype(np.intp) + DEGREE, DEGREE, n_ctrl - 1)
    out: list[tuple[int, int]] = []
    for s in np.unique(span).tolist():
        a = max(1, s - DEGREE - half)
        b = min(n_ctrl - 2, s + half)
        if out and a <= out[-1][1] + DEGREE + 1:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _fair(
    ctrl0: FloatArray, *, field: Callable[[FloatArray, bool], _Grid], rho: _Grid, kappa_t: float,
    margin_m: float, spacing_m: float, risk_weight: float,
    faults: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]] | None,
    exposed: FloatArray, half: int,
    rounds: int = 6, per_span: int = 8, ftol: float = 1e-7,
    maxiter: int = 400, safe: FloatArray | None = None, chunk_spans: int = 0,
) -> tuple[FloatArray, bool]:
    """Optimise the control points around the faults (``faults(p)``: parameters u of the
    failing samples) with rising constraint weights and widening windows until none is left;
    the first round also takes the stretches ``exposed`` (parameters u) to lower their cost.
    Without ``faults``, one round over all interior points (a coarse level: never "done").

    Control points away from every fault and exposure keep their place, so the work follows
    the number of problem spots, not the length of the route. ``field(box, long)`` is the
    clearance field for the control points ``box`` of a window (or, in windows longer than
    ``chunk_spans`` spans, of a chunk of that many spans); ``faults`` also gives the
    parameters and points of cell faults. A cell fault still in place after a round at a
    raised weight means the curve is caught across an obstacle (a thin ridge pulls it both
    ways): its window is laid back on the ``safe`` polyline, once, and the rounds go on."""
    n = ctrl0.shape[0]
    p = ctrl0.copy()
    if faults is None:
        u_bad = np.arange(n - DEGREE, dtype=np.float64)
        rounds = 1
    else:
        u_bad, cells_u, cells = faults(p)
        if u_bad.size == 0 and exposed.size == 0:
            return p, True
        u_bad = np.concatenate([u_bad, exposed])
    b0, b1, b2, du = _design_matrices(clamped_knots(n), n, per_span)
    length0 = float(np.sum(np.hypot(*np.diff(ctrl0, axis=0).T)))
    w = 1.0
    relaid = False
    for _ in range(rounds):
        windows = _fault_windows(u_bad, n, half)
        free = np.concatenate([np.arange(a, b + 1) for a, b in windows])
        rows: list[npt.NDArray[np.intp]] = []
        sdf: list[tuple[int, int, _Grid]] = []
        r = 0
        for a, b in windows:
            # span s (knots s..s+1) is moved by control points s-3..s: the samples of
            # spans a..b+3 (the clamped ends included) are those the window changes
            s0, s1 = max(a, DEGREE), min(b + DEGREE, n - 1)
            rows.append(np.arange((s0 - DEGREE) * per_span, (s1 - DEGREE + 1) * per_span))
            # B-spline samples stay in their control points' convex hull: the box of the
            # points of the spans (plus how far they may move) bounds where a field is read
            step = chunk_spans if 0 < chunk_spans < s1 - s0 + 1 else s1 - s0 + 1
            for c0 in range(s0, s1 + 1, step):
                c1 = min(c0 + step - 1, s1)
                m = (c1 - c0 + 1) * per_span
                sdf.append((r, r + m, field(p[c0 - DEGREE: c1 + 1], step < s1 - s0 + 1)))
                r += m
        idx = np.concatenate(rows)
        obj = _Fairing(b0[idx], b1[idx], b2[idx], du[idx], p.copy(), free, _Grids(sdf), rho,
                       kappa_t,
                       margin_m, spacing_m, risk_weight, max(length0, 1.0), per_span, w)
        z = _lbfgs(obj, p[free].ravel().copy(), maxiter=maxiter, first_step=0.05 * spacing_m,
                   ftol=ftol)
        p[free] = z.reshape(-1, 2)
        if faults is None:
            return p, False
        prev = cells
        u_bad, cells_u, cells = faults(p)
        if u_bad.size == 0:
            return p, True
        if safe is not None and not relaid and w > 1.0 and cells.size and prev.size:
            near = np.min(np.hypot(cells[:, None, 0] - prev[None, :, 0],
                                   cells[:, None, 1] - prev[None, :, 1]), axis=1) < spacing_m
            spans = np.floor(cells_u[near]).astype(np.intp) + DEGREE
            for a, b in windows:
                if np.any((spans >= a) & (spans <= b + DEGREE)):
                    p[a: b + 1] = _along(safe, p[a - 1], p[b + 1], b - a + 1)
                    relaid = True
            if relaid:
                u_bad, cells_u, cells = faults(p)
                if u_bad.size == 0:  # laid back, the windows are already flyable
                    return p, True
                w = 0.1  # the relaid windows start again at weight 1
        w *= 10.0
        half = int(math.ceil(1.5 * half))
    return p, False


def _along(poly: FloatArray, a: FloatArray, b: FloatArray, k: int) -> FloatArray:
    """``k`` points evenly along ``poly`` strictly between its points nearest ``a`` and ``b``
    (by arc length; the chord a-b if they project in the wrong order)."""
    d = poly[1:] - poly[:-1]
    seg = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(seg)])

    def project(q: FloatArray) -> float:
        t = np.clip(np.einsum("ij,ij->i", q - poly[:-1], d) / np.maximum(seg**2, 1e-300), 0, 1)
        e = poly[:-1] + t[:, None] * d - q
        i = int(np.argmin(np.hypot(e[:, 0], e[:, 1])))
        return float(s[i] + t[i] * seg[i])

    sa, sb = project(a), project(b)
    if not sb > sa:
        f = np.linspace(0.0, 1.0, k + 2)[1:-1, None]
        out: FloatArray = a + f * (b - a)
        return out
    q = np.linspace(sa, sb, k + 2)[1:-1]
    return np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])


# --------------------------------------------------------------------------------------------
# The planner
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryReport:
    """SPEC section 5 ``trajectory`` figures (m; exposure in m per eq. 9)."""

    length_m: float
    exposure: float
    straight_line_exposure: float
    grid_path_exposure: float
    min_turn_radius_m: float  # the aircraft's limit, v^2 / (g tan(max_bank))
    required_turn_radius_m: float  # tightest turn along the trajectory (inf if straight)
    max_terrain_under_path_m: float  # highest terrain cell the trajectory passes over
    intrudes_high_risk: bool
    grid_path_length_m: float
    edges: int
    control_points: int
    exposure_rcs: float | None = None

    def as_dict(self) -> dict[str, float | int | bool | None]:
        """JSON-safe mapping (non-finite numbers become None)."""
        out: dict[str, float | int | bool | None] = {}
        for k, v in self.__dict__.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out


def plan_trajectory(
    grid_path_xy_m: npt.ArrayLike,
    *,
    terrain: Terrain,
    risk: RiskField,
    passable: BoolArray,
    limits: FlightLimits,
    rcs: RcsTable | None = None,
    risk_weight: float = 50.0,
    track_margin_m: float = 0.0,
) -> tuple[Trajectory, TrajectoryReport]:
    """Flyable risk-aware cubic B-spline along a grid path (section 5.2), with its report.

    ``track_margin_m`` is kept between the curve and any unflyable or high-risk cell, for the
    autopilot's cross-track error.

    Raises :class:`NoPathError` naming the place and the reason if no flyable spline is found.
    """
    xy = np.asarray(grid_path_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        raise ValueError("a grid path needs at least a start and a goal")
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])
    xy = xy[keep]
    if len(xy) < 2:
        raise NoPathError("start and goal coincide: nothing to fly")
    passable = np.asarray(passable, dtype=bool)
    bad = check_flyable(xy, terrain=terrain, risk=risk, passable=passable, limits=limits,
                        check_turn=False)
    if bad:
        v = bad[0]
        raise NoPathError(f"grid path not flyable at ({v.x_m:.0f}, {v.y_m:.0f}) m: {v.detail}")

    edges = shortcut_path(xy, risk=risk, passable=passable, risk_weight=risk_weight)
    safe = middle_knots(edges, risk=risk, passable=passable, risk_weight=risk_weight)

    ctrl, viol = fit_spline(safe, terrain=terrain, risk=risk, passable=passable, limits=limits,
                            risk_weight=risk_weight, margin_m=track_margin_m)
    if viol:
        worst = viol[0]
        kinds = sorted({v.kind for v in viol})
        raise NoPathError(
            f"no flyable trajectory near ({worst.x_m:.0f}, {worst.y_m:.0f}) m: {worst.detail}"
            f" ({len(viol)} problem spot(s): {', '.join(kinds)}); min turn radius "
            f"{limits.min_turn_radius_m:.0f} m, cell {terrain.cell_size_m:.0f} m"
        )
    traj = Trajectory.from_control_points(ctrl)
    return traj, trajectory_report(traj, xy, terrain=terrain, risk=risk, limits=limits,
                                   rcs=rcs, edges=len(edges) - 1)


def fit_spline(
    safe_xy_m: FloatArray, *, terrain: Terrain, risk: RiskField, passable: BoolArray,
    limits: FlightLimits, risk_weight: float, margin_m: float = 0.0,
) -> tuple[FloatArray, list[Violation]]:
    """Control points of a faired spline over a safe polyline and its remaining violations
    (empty when flyable with a 2 % turn-radius margin and ``margin_m`` lateral clearance)."""
    safe = safe_xy_m
    cell = float(terrain.cell_size_m)
    r_min = limits.min_turn_radius_m
    pad = 2
    rho = _Grid(risk.rho, cell, -pad * cell, (terrain.shape[0] + pad) * cell, pad=pad)
    step = default_step_m(terrain, limits)
    margin = 1.02
    # The export tests the waypoint legs against the same margin on its own samples of the
    # curve: accept the curve with one check step more, so its samples always pass there.
    check_m = margin_m + step if margin_m > 0 else 0.0

    def violations(p: FloatArray) -> list[Violation]:
        return check_flyable(Trajectory.from_control_points(p), terrain=terrain, risk=risk,
                             passable=passable, limits=limits, step_m=step,
                             radius_margin=margin, margin_m=check_m)

    def faults(p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        # the samples and tests of violations(), located by curve parameter; and where
        # the cell faults are (one point per run)
        sc = _sample_checks(Trajectory.from_control_points(p), terrain=terrain,
                            passable=passable, step_m=step, margin_m=check_m, check_turn=True)
        mid = [a + (b - a) // 2 for a, b in _runs(~sc.cells_ok)]
        return sc.u[sc.faults(r_min * margin)], sc.u[mid], sc.pts[mid]

    def exposed(p: FloatArray) -> FloatArray:
        # where radar risk adds more than EXPOSED_SHARE to the path cost per metre
        traj = Trajectory.from_control_points(p)
        u = traj.sample_params(step)
        if not risk.radars:
            return u[:0]
        xy = traj.evaluate(u)
        out: FloatArray = u[risk_weight * risk.sample(xy[:, 0], xy[:, 1]) > EXPOSED_SHARE]
        return out

    buffer = 2.0 * r_min + 4.0 * cell
    # The check looks at every cell meeting a square of half-width check_m around each
    # sample; the fairing's clearance field is Euclidean, so it must keep the square's
    # corners (sqrt 2 check_m away) clear too, plus a little for the field's sub-cells.
    clear_m = 0.3 * cell + math.sqrt(2.0) * check_m

    def field(box: FloatArray, long: bool) -> _Grid:
        # a chunk of a long window is one of many: 2 x 2 sub-cells keep their sum small
        return _clearance_field(passable, cell, box, buffer, max_k=2 if long else 4)

    def level_field(spacing: float) -> Callable[[FloatArray, bool], _Grid]:
        # a coarse level cannot follow single cells: one field over the whole route on
        # blocks of about a quarter of its spacing (a block is passable if all its cells are)
        f = max(2, int(spacing // (4.0 * cell)))
        blocks = _all_in_blocks(passable, f, from_south=True)
        grid = _clearance_field(blocks, cell * f, safe, buffer, max_k=1)
        return lambda box, long: grid

    def fair(ctrl: FloatArray, spacing: float, exposed_u: FloatArray, *,
             level: bool = False, rounds: int = 6) -> tuple[FloatArray, bool]:
        return _fair(ctrl, field=level_field(spacing) if level else field, rho=rho,
                     kappa_t=0.9 / r_min, margin_m=clear_m, spacing_m=spacing,
                     risk_weight=risk_weight, faults=None if level else faults,
                     exposed=exposed_u, half=int(math.ceil(2.0 * r_min / spacing)) + DEGREE,
                     rounds=rounds, maxiter=100 if level else 150, safe=safe,
                     chunk_spans=max(4, int(math.ceil(2000.0 / spacing))))

    def path_cost(path: Trajectory | FloatArray) -> float:
        # the search's objective, length + lambda * exposure (eq. 9 at cell steps)
        length = (path.length_m if isinstance(path, Trajectory)
                  else float(np.sum(np.hypot(*np.diff(path, axis=0).T))))
        return length + risk_weight * exposure(path, risk, step_m=cell)

    def resampled(ctrl: FloatArray, spacing: float) -> FloatArray:
        dense = Trajectory.from_control_points(ctrl).sample(0.25 * spacing)
        return resample_polyline(dense, spacing)

    fine = float(np.clip(0.5 * r_min, 0.5 * cell, 3.0 * cell))
    total = float(np.sum(np.hypot(*np.diff(safe, axis=0).T)))
    # The cost optimisation moves whole exposed stretches: on long routes it runs on a
    # coarser polygon (at most ~1500 points); repairs are local and may be finer.
    coarse = max(fine, total / 1500.0)
    start = resample_polyline(safe, coarse)
    exposed_u = exposed(start)
    ok = False
    levels = [coarse * 2.0**k for k in range(5, 0, -1) if total / (coarse * 2.0**k) >= 16]
    if exposed_u.size and levels:
        # Coarse to fine (multigrid): moving a long stretch away from a radar is a few steps
        # for a few control points, and hundreds for many; each level starts the next.
        ctrl = resample_polyline(safe, levels[0])
        for spacing in levels:
            ctrl, _ = fair(resampled(ctrl, spacing), spacing, exposed_u, level=True)
        ctrl = resampled(ctrl, coarse)
        ctrl, ok = fair(ctrl, coarse, exposed(ctrl))
        cost = path_cost(Trajectory.from_control_points(ctrl)) if ok else math.inf
        if ok and cost > DETOUR * path_cost(safe):
            # the coarse levels went round what the finer path threads: a detour. The
            # fairing from the safe path is the other candidate; the cheaper one is kept.
            alt, alt_ok = fair(start, coarse, exposed_u)
            if alt_ok and path_cost(Trajectory.from_control_points(alt)) < cost:
                ctrl = alt
    if not ok:  # start again from the safe path
        ctrl, ok = fair(start, coarse, exposed_u)
    # Repairs of what is left, on finer control polygons: first resampled from the faired
    # curve (keeping what the cost optimisation gained), then restarted from the safe path.
    finest = max(0.5 * fine, total / 20_000.0)
    for spacing, restart in ((fine, False), (finest, False), (finest, True)):
        if ok:
            break
        if spacing >= coarse and not restart:
            continue
        ctrl = resample_polyline(safe, spacing) if restart else resampled(ctrl, spacing)
        ctrl, ok = fair(ctrl, spacing, ctrl[:0, 0])
    return ctrl, ([] if ok else violations(ctrl))


def trajectory_report(
    traj: Trajectory, grid_path_xy_m: FloatArray, *, terrain: Terrain, risk: RiskField,
    limits: FlightLimits, rcs: RcsTable | None = None, edges: int = 0,
) -> TrajectoryReport:
    """The SPEC section 5 figures of a trajectory, integrated independently of its planning."""
    step = default_step_m(terrain, limits)
    u = traj.sample_params(step)
    pts = traj.evaluate(u)
    kappa = float(np.max(np.abs(traj.curvature(u))))
    row, col = terrain.cell_of(pts[:, 0], pts[:, 1])
    rows, cols = terrain.shape
    row = np.clip(row, 0, rows - 1)
    col = np.clip(col, 0, cols - 1)
    grid = np.asarray(grid_path_xy_m, dtype=np.float64)
    ends = np.array([traj.start_xy_m, traj.goal_xy_m])
    return TrajectoryReport(
        length_m=traj.length_m,
        exposure=exposure(traj, risk),
        straight_line_exposure=exposure(ends, risk),
        grid_path_exposure=exposure(grid, risk),
        min_turn_radius_m=limits.min_turn_radius_m,
        required_turn_radius_m=(1.0 / kappa) if kappa > 0 else math.inf,
        max_terrain_under_path_m=float(np.max(terrain.elevation_m[row, col])),
        intrudes_high_risk=bool(np.any(risk.is_high_risk(pts[:, 0], pts[:, 1]))),
        grid_path_length_m=float(np.sum(np.hypot(*np.diff(grid, axis=0).T))),
        edges=edges,
        control_points=traj.n_ctrl,
        exposure_rcs=(exposure_rcs(traj, risk, rcs, speed_mps=limits.speed_mps)
                      if rcs is not None else None),
    )
