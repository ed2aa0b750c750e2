"""The fairing's objective (section 5.2's penalty form): path cost (length + lambda *
exposure, eq. 9), turn-radius, speed and clearance penalties, and its gradient in the
control points, computed by compiled forward/terms/backward passes over the samples.

Long because the objective is one formula split over its three compiled passes (each with a
serial and a parallel variant of the same row kernel); the passes only make sense together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numba import njit, prange
from scipy import sparse

from ..arrays import FloatArray
from .fields import Grid, Grids, bilinear_grad


@dataclass
class FairingObjective:
    """Objective of the control-point optimisation (all terms dimensionless).

    Only the control points ``free`` move; the design matrices hold the samples of the spans
    they influence, and ``sdf`` the clearance field of each run of those samples."""

    b0: sparse.csr_matrix
    b1: sparse.csr_matrix
    b2: sparse.csr_matrix
    du: FloatArray
    p0: FloatArray
    free: npt.NDArray[np.intp]
    sdf: Grids
    rho: Grid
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
        par = n >= PARALLEL_ROWS and self._rho_flat.size >= PARALLEL_CELLS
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
#: Grid cells from which the parallel variants are used at all: on smaller grids the whole
#: trajectory takes about a second serially, and a parallel kernel costs 2-3x the compile time
#: of its serial twin on a first run (the variants give bitwise the same results).
PARALLEL_CELLS = 1_000_000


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
    """FairingObjective's terms of row i (rows of ``terms``: cost, turn, speed and clearance
    summands) and gradients with respect to x, v, a, each formula in numpy's order; rho and
    the row's clearance field are read bilinear at x."""
    lam, length_ref, kt, kt2, wc2 = prm[0], prm[1], prm[2], prm[3], prm[4]
    vmin, vmin2, margin, margin2, wcm2 = prm[5], prm[6], prm[7], prm[8], prm[9]
    rho, rdx, rdy = bilinear_grad(rho_flat, 0, rho_i[0], rho_i[1], rho_i[2], rho_f[0],
                                  rho_f[1], rho_f[2], x[i, 0], x[i, 1])
    g = fid[i]
    sd, sdx, sdy = bilinear_grad(sdf_flat, sdf_i[g, 0], sdf_i[g, 1], sdf_i[g, 2], 0,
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
