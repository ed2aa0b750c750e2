"""The clamped cubic B-spline of section 5.2: the eq. 12 knot vector, Cox-de Boor's basis
(Piegl & Tiller A2.3) and Listing 2's uniform blending matrix, evaluated by one compiled
kernel (:class:`Trajectory`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import BoolArray, FloatArray

#: The uniform cubic B-spline blending matrix of Listing 2 (rows: t^3, t^2, t, 1).
BLENDING = np.array(
    [[-1.0, 3.0, -3.0, 1.0], [3.0, -6.0, 3.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [1.0, 4.0, 1.0, 0.0]]
) / 6.0

DEGREE = 3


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


def find_span(knots: FloatArray, n_ctrl: int, u: FloatArray) -> npt.NDArray[np.intp]:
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
def _bisect_right(a: FloatArray, x: float) -> int:
    """``np.searchsorted(a, x, side="right")`` for sorted ``a`` (a NaN ``x`` goes last, as
    there); a loop, because numba's searchsorted compiles its complex and NaN-aware
    comparisons too (~0.3 s of a first run)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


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
        ui = float(min(max(float(u[i]), lo), hi))
        s = _bisect_right(knots, ui) - 1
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
