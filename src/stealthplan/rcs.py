"""The aircraft's radar cross section sigma(lambda, phi, mu) of paper section 2.1 (eqs. 2-4).

Angles, for radar i and the aircraft at local (x, y), altitude z, heading psi (eq. 1's
heading; mathematical, from east counter-clockwise):

- aspect ``lambda = theta - psi + pi`` (eq. 2), theta the azimuth of the aircraft seen from
  the radar: 0 deg is the radar dead ahead (nose-on), 180 deg tail-on, +90 the radar on the
  aircraft's left... as eq. 2 measures it (the sign only matters for asymmetric tables);
- elevation ``phi = arctan(dz / d)`` (eq. 2), the line-of-sight elevation *from the radar to
  the aircraft*: dz the aircraft's height over the antenna, d the horizontal distance. It is
  not the pitch: a level aircraft 500 m above a radar 5 km away is seen at 5.7 deg. With
  ``curvature`` (the default) dz is the apparent height of the 4/3 effective-earth model,
  ``dz - d^2 / (2 k R)``, as the viewshed (``viewshed.py``) models the radar horizon, so an
  aircraft exactly on the horizon is at the horizon's elevation;
- bank ``mu = arctan(v^2 kappa / g)`` (eq. 3 with the lateral acceleration u = v^2 kappa),
  positive in right turns; 0 on straight legs.

Table: a CSV whose header names its columns, any order: ``rcs_m2`` and any non-empty subset
of ``aspect_deg``, ``elevation_deg``, ``bank_deg``. ``#`` comments and blank lines are
ignored. The rows must form a full grid over the values each column takes (a gap is an
error naming the missing combination). Interpolation is multilinear on that grid:

- aspect is periodic over 360 deg. A table whose aspects all lie in [0, 180] is the half of
  a left-right symmetric aircraft, mirrored: ``sigma(-lambda) = sigma(lambda)``. Otherwise
  the table is wrapped: between its last and first aspect (plus 360) it interpolates
  linearly, so ``aspect_deg = -180 .. 90`` interpolates 90 .. 180 between the rows at 90 and
  -180. Aspects 360 deg apart in one table must carry equal values.
- bank: a table whose banks are all >= 0 is mirrored too, ``sigma(lambda, phi, -mu) =
  sigma(-lambda, phi, mu)``; beyond the table's banks sigma is held at the edge.
- elevation: held at the table's edge beyond its range (a table measured at 0..30 deg says
  nothing steeper).

Reference sigma: the detection range R_max of a radar (given, or from eq. 7) is the range
against *one* reference RCS sigma_ref, so the risk of SPEC section 3 scales by
``sigma(lambda, phi, mu) / sigma_ref`` (received energy is linear in sigma, eq. 6). See
:func:`reference_rcs_m2` for how the scenario fixes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from numba import njit

from .arrays import FloatArray
from .errors import InputError

if TYPE_CHECKING:
    from .radar import RiskField


#: The angle columns a table may have, in the order of :attr:`RcsTable.rcs_m2`'s axes.
ANGLE_COLUMNS = ("aspect_deg", "elevation_deg", "bank_deg")
RCS_COLUMN = "rcs_m2"
#: Far above any ship's RCS; keeps the table's mean (the default nominal) finite.
MAX_RCS_M2 = 1e9
#: Mean earth radius (m) and the effective-earth factor of the radar horizon (viewshed.py).
EARTH_RADIUS_M = 6371000.0
K_FACTOR = 4.0 / 3.0
_LIMITS = {"aspect_deg": (-360.0, 360.0, True), "elevation_deg": (-90.0, 90.0, True),
           "bank_deg": (-90.0, 90.0, False)}


@dataclass(frozen=True, eq=False)
class RcsTable:
    """sigma(aspect, elevation, bank) in m^2 on a grid.

    ``aspect_deg``, ``elevation_deg``, ``bank_deg`` are the table's own axes (strictly
    increasing; empty for a column the table does not have); ``rcs_m2`` has shape
    (max(na, 1), max(ne, 1), max(nb, 1)). ``nominal_m2`` is sigma_ref, the divisor of
    :meth:`ratio`.
    """

    aspect_deg: FloatArray
    elevation_deg: FloatArray
    bank_deg: FloatArray
    rcs_m2: FloatArray
    nominal_m2: float
    source: str = ""
    # the grid the kernels read: aspect mirrored (if symmetric) and closed over 360 deg
    _aspect_ax: FloatArray = field(init=False, repr=False)
    _values: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ax = np.asarray(self.aspect_deg, dtype=np.float64)
        vals = np.asarray(self.rcs_m2, dtype=np.float64)
        if ax.size == 0:
            full_ax, full = np.zeros(1), vals
        else:
            if self.symmetric_aspect:
                neg = ax[::-1] * -1.0
                neg_v = vals[::-1]
                if ax[0] == 0.0:  # do not repeat the nose-on row
                    neg, neg_v = neg[:-1], neg_v[:-1]
                ax, vals = np.concatenate([neg, ax]), np.concatenate([neg_v, vals])
            if ax[-1] - ax[0] < 360.0:
                ax = np.append(ax, ax[0] + 360.0)
                vals = np.concatenate([vals, vals[:1]])
            full_ax, full = ax, vals
        object.__setattr__(self, "_aspect_ax", np.ascontiguousarray(full_ax))
        object.__setattr__(self, "_values", np.ascontiguousarray(full))

    @property
    def columns(self) -> tuple[str, ...]:
        """The angle columns this table has."""
        axes = (self.aspect_deg, self.elevation_deg, self.bank_deg)
        return tuple(c for c, a in zip(ANGLE_COLUMNS, axes, strict=True) if a.size)

    @property
    def symmetric_aspect(self) -> bool:
        """Aspects within [0, 180]: a left-right symmetric aircraft's half table."""
        a = self.aspect_deg
        return bool(a.size and a[0] >= 0.0 and a[-1] <= 180.0)

    @property
    def symmetric_bank(self) -> bool:
        """Banks all >= 0: mirrored for negative bank."""
        return bool(self.bank_deg.size and self.bank_deg[0] >= 0.0)

    @property
    def kernel_args(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, bool, float]:
        """What :func:`sigma_point` takes after the three angles (for compiled callers)."""
        return (self._aspect_ax, _axis(self.elevation_deg), _axis(self.bank_deg),
                self._values, self.symmetric_bank, float(self.nominal_m2))

    def sigma(self, aspect_deg: npt.ArrayLike, bank_deg: npt.ArrayLike = 0.0, *,
              elevation_deg: npt.ArrayLike = 0.0) -> FloatArray:
        """sigma (m^2) at aspects, banks and elevations (deg), multilinear (see the module)."""
        lam, mu, phi = np.broadcast_arrays(np.asarray(aspect_deg, dtype=np.float64),
                                           np.asarray(bank_deg, dtype=np.float64),
                                           np.asarray(elevation_deg, dtype=np.float64))
        out = np.empty(lam.shape)
        ax_a, ax_e, ax_b, vals, sym_b, _ = self.kernel_args
        _sigma_many(np.ascontiguousarray(lam).ravel(), np.ascontiguousarray(phi).ravel(),
                    np.ascontiguousarray(mu).ravel(), ax_a, ax_e, ax_b, vals, sym_b,
                    out.reshape(-1))
        return out

    def ratio(self, aspect_deg: npt.ArrayLike, bank_deg: npt.ArrayLike = 0.0, *,
              elevation_deg: npt.ArrayLike = 0.0) -> FloatArray:
        """sigma / sigma_ref: the factor on a radar's rho (received energy, eq. 6)."""
        out: FloatArray = self.sigma(aspect_deg, bank_deg,
                                     elevation_deg=elevation_deg) / self.nominal_m2
        return out

    def with_nominal(self, nominal_m2: float) -> RcsTable:
        """The same table with another sigma_ref."""
        if not (nominal_m2 > 0 and math.isfinite(nominal_m2)):
            raise ValueError(f"invalid value for 'nominal_m2'; must be > 0, got {nominal_m2}")
        return RcsTable(self.aspect_deg, self.elevation_deg, self.bank_deg, self.rcs_m2,
                        float(nominal_m2), self.source)

    @property
    def mean_m2(self) -> float:
        """Mean sigma over aspect (the table's own samples) at the elevation and bank nearest
        zero: the default sigma_ref when nothing else fixes it."""
        ie = int(np.argmin(np.abs(self.elevation_deg))) if self.elevation_deg.size else 0
        ib = int(np.argmin(np.abs(self.bank_deg))) if self.bank_deg.size else 0
        return float(np.mean(self.rcs_m2[:, ie, ib]))


def _axis(a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(a if a.size else np.zeros(1), dtype=np.float64)


@njit(cache=True, nogil=True, inline="always")
def _locate(ax, x):  # type: ignore[no-untyped-def]
    """(index, weight) of x on a sorted axis, held at its ends; a 1-point axis is (0, 0)."""
    n = ax.shape[0]
    if n == 1 or x <= ax[0]:
        return 0, 0.0
    if x >= ax[n - 1]:
        return n - 2, 1.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if ax[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - ax[lo]) / (ax[lo + 1] - ax[lo])


@njit(cache=True, nogil=True)
def sigma_point(lam, phi, mu, ax_a, ax_e, ax_b, vals, sym_bank):  # type: ignore[no-untyped-def]
    """sigma (m^2) at aspect ``lam``, elevation ``phi``, bank ``mu`` (deg) on a kernel grid
    (:attr:`RcsTable.kernel_args`): aspect periodic over the closed axis ``ax_a``."""
    if sym_bank and mu < 0.0:
        lam = -lam
        mu = -mu
    if ax_a.shape[0] > 1:
        a0 = ax_a[0]
        lam = a0 + (lam - a0) % 360.0
    ia, ta = _locate(ax_a, lam)
    ie, te = _locate(ax_e, phi)
    ib, tb = _locate(ax_b, mu)
    na = min(ia + 1, ax_a.shape[0] - 1)
    ne = min(ie + 1, ax_e.shape[0] - 1)
    nb = min(ib + 1, ax_b.shape[0] - 1)
    acc = 0.0
    for da in range(2):
        wa = ta if da else 1.0 - ta
        if wa == 0.0:
            continue
        ka = na if da else ia
        for de in range(2):
            we = te if de else 1.0 - te
            if we == 0.0:
                continue
            ke = ne if de else ie
            for db in range(2):
                wb = tb if db else 1.0 - tb
                if wb == 0.0:
                    continue
                acc += wa * we * wb * vals[ka, ke, nb if db else ib]
    return acc


@njit(cache=True, nogil=True)
def _sigma_many(lam, phi, mu, ax_a, ax_e, ax_b, vals, sym_bank, out):  # type: ignore[no-untyped-def]
    for k in range(lam.shape[0]):
        out[k] = sigma_point(lam[k], phi[k], mu[k], ax_a, ax_e, ax_b, vals, sym_bank)


# ---------------------------------------------------------------------------------------------
# the angles of eq. 2


def elevation_deg(horizontal_m: npt.ArrayLike, dz_m: npt.ArrayLike, *, curvature: bool = True,
                  k_factor: float = K_FACTOR) -> FloatArray:
    """Line-of-sight elevation (deg) from a radar to the aircraft (eq. 2's phi).

    ``horizontal_m`` the horizontal distance, ``dz_m`` the aircraft's altitude minus the
    antenna's; with ``curvature`` the aircraft's apparent height ``dz - d^2 / (2 k R)`` of the
    effective-earth model (as the viewshed's radar horizon).
    """
    d = np.asarray(horizontal_m, dtype=np.float64)
    dz = np.asarray(dz_m, dtype=np.float64)
    if curvature:
        dz = dz - d * d / (2.0 * k_factor * EARTH_RADIUS_M)
    out: FloatArray = np.degrees(np.arctan2(dz, d))
    return out


def aspect_deg(azimuth_rad: npt.ArrayLike, heading_rad: npt.ArrayLike) -> FloatArray:
    """Aspect lambda = theta - psi + pi (eq. 2), deg in [-180, 180): theta the azimuth of the
    aircraft from the radar, psi its heading (both mathematical, rad)."""
    lam = np.degrees(np.asarray(azimuth_rad, dtype=np.float64)
                     - np.asarray(heading_rad, dtype=np.float64)) + 180.0
    out: FloatArray = np.mod(lam + 180.0, 360.0) - 180.0
    return out


def bank_deg(curvature_per_m: npt.ArrayLike, speed_mps: float) -> FloatArray:
    """Bank mu (deg) of a coordinated turn of curvature kappa at ``speed_mps`` (eq. 3 with
    u = v^2 kappa), positive in right turns (kappa < 0: the curve turns clockwise)."""
    k = np.asarray(curvature_per_m, dtype=np.float64)
    out: FloatArray = np.degrees(np.arctan(-(speed_mps**2) * k / 9.80665))
    return out


def radar_sigma_ratio(pts: npt.ArrayLike, heading_rad: npt.ArrayLike, *, risk: RiskField,
                      rcs: RcsTable, bank_deg: npt.ArrayLike = 0.0) -> FloatArray:
    """sigma(lambda_i, phi_i, mu) / sigma_ref per radar and point (radars x N): eq. 2's
    aspect of the aircraft at ``pts`` (N, 2) flying ``heading_rad`` and the line-of-sight
    elevation from each radar's antenna to it at its flight altitude z(p), at bank
    ``bank_deg`` (:func:`bank_deg` of the curvature). The factor on each radar's rho_i (the
    exposure's and the detection SNR's, eq. 6)."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    z = risk.altitude_at(pts[:, 0], pts[:, 1])
    out = np.empty((len(risk.radars), len(pts)))
    for i, r in enumerate(risk.radars):
        dx, dy = pts[:, 0] - r.x_m, pts[:, 1] - r.y_m
        lam = aspect_deg(np.arctan2(dy, dx), heading_rad)
        phi = elevation_deg(np.hypot(dx, dy), z - risk.antenna_alt_m[i])
        out[i] = rcs.ratio(lam, bank_deg, elevation_deg=phi)
    return out


# ---------------------------------------------------------------------------------------------
# the reference sigma


def reference_rcs_m2(*, aircraft_m2: float | None, radar_m2: list[float | None],
                     table: RcsTable | None, source: str = "") -> float:
    """sigma_ref: the one RCS every radar's R_max is for.

    ``aircraft_m2`` is ``[aircraft] rcs_m2``, ``radar_m2`` each radar's eq. 7 ``rcs_m2`` (None
    for a radar given by ``detection_range_m``). Given values must agree (relative 1e-9),
    else :class:`InputError` naming the keys; with none given, a table's mean over aspect
    (:attr:`RcsTable.mean_m2`: R_max is then the range against the aircraft's average
    signature), else 1 m^2.
    """
    given = [(f"radar[{i}].rcs_m2", v) for i, v in enumerate(radar_m2) if v is not None]
    if aircraft_m2 is not None:
        given.insert(0, ("aircraft.rcs_m2", aircraft_m2))
    for key, v in given[1:]:
        k0, v0 = given[0]
        if not math.isclose(v, v0, rel_tol=1e-9):
            raise InputError(
                f"{v:g} m^2 disagrees with {k0} = {v0:g} m^2: every radar's range (eq. 7) "
                "and the RCS table must refer to one reference sigma", file=source or None,
                key=key)
    if given:
        return float(given[0][1])
    return table.mean_m2 if table is not None else 1.0


# ---------------------------------------------------------------------------------------------
# the CSV reader


def read_rcs_csv(path: str | Path, *, nominal_m2: float | None = None) -> RcsTable:
    """Read an RCS table CSV (see the module); ``nominal_m2`` (sigma_ref) defaults to
    :attr:`RcsTable.mean_m2`. Bad content raises :class:`InputError` naming the file and the
    line (and column) at fault."""
    p = Path(path)
    fname = str(p)
    try:
        text = p.read_text(encoding="utf-8-sig")  # spreadsheets write a BOM
    except OSError as exc:
        raise InputError(f"cannot read RCS table: {exc.strerror or exc}", file=fname) from exc
    except UnicodeDecodeError as exc:
        raise InputError("RCS table is not UTF-8 text", file=fname) from exc
    header: tuple[str, ...] | None = None
    rows: list[tuple[int, list[float]]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        key = f"line {lineno}"
        if header is None:
            header = _header(fields, fname, key)
            continue
        if len(fields) != len(header):
            raise InputError(f"expected {len(header)} values ({','.join(header)}), got "
                             f"{len(fields)}", file=fname, key=key)
        vals = []
        for name, f in zip(header, fields, strict=True):
            where = f"{key}, column {name}"
            try:
                v = float(f)
            except ValueError:
                raise InputError(f"not a number: {f[:40]!r}", file=fname, key=where) from None
            if not math.isfinite(v):
                raise InputError(f"must be finite, got {f[:40]!r}", file=fname, key=where)
            if name == RCS_COLUMN:
                if not 0.0 <= v <= MAX_RCS_M2:
                    raise InputError(f"must be in [0, {MAX_RCS_M2:g}], got {v:g}",
                                     file=fname, key=where)
            else:
                lo, hi, closed = _LIMITS[name]
                if not ((lo <= v <= hi) if closed else (lo < v < hi)):
                    br = "[]" if closed else "()"
                    raise InputError(f"must be in {br[0]}{lo:g}, {hi:g}{br[1]}, got {v:g}",
                                     file=fname, key=where)
            vals.append(v)
        rows.append((lineno, vals))
    if header is None:
        raise InputError("RCS table has no header line", file=fname)
    if len(rows) < 2:
        raise InputError("RCS table needs at least two data rows", file=fname)
    table = _build(rows, header, fname)
    nominal = table.mean_m2 if nominal_m2 is None else float(nominal_m2)
    if not (nominal > 0 and math.isfinite(nominal)):
        raise InputError(f"reference RCS must be > 0, got {nominal:g} (the table's mean when "
                         "no rcs_m2 is given)", file=fname)
    return table.with_nominal(nominal)


def _header(fields: list[str], fname: str, key: str) -> tuple[str, ...]:
    names = tuple(f.lower() for f in fields)
    allowed = (*ANGLE_COLUMNS, RCS_COLUMN)
    want = f"'{RCS_COLUMN}' and one or more of {', '.join(ANGLE_COLUMNS)}"
    for n in names:
        if n not in allowed:
            raise InputError(f"unknown column {n!r} in the header: want {want}", file=fname,
                             key=key)
    for n in set(names):
        if names.count(n) > 1:
            raise InputError(f"column {n!r} appears twice in the header", file=fname, key=key)
    if RCS_COLUMN not in names or len(names) < 2:
        raise InputError(f"header must name {want}, got {','.join(fields)!r}", file=fname,
                         key=key)
    return names


def _build(rows: list[tuple[int, list[float]]], header: tuple[str, ...], fname: str
           ) -> RcsTable:
    pos = {n: i for i, n in enumerate(header)}
    which = [pos.get(c) for c in ANGLE_COLUMNS]
    seen: dict[tuple[float, float, float], int] = {}
    value: dict[tuple[float, float, float], float] = {}
    for lineno, v in rows:
        k = tuple(0.0 if j is None else v[j] for j in which)
        kk = (k[0], k[1], k[2])
        if kk in seen:
            shown = ", ".join(f"{c} {v[j]:g}" for c, j in zip(ANGLE_COLUMNS, which, strict=True)
                              if j is not None)
            raise InputError(f"duplicate entry for {shown} (first on line {seen[kk]})",
                             file=fname, key=f"line {lineno}")
        seen[kk] = lineno
        value[kk] = v[pos[RCS_COLUMN]]
    axes = [np.array(sorted({k[d] for k in seen})) if which[d] is not None else np.zeros(0)
            for d in range(3)]
    for d, ax in enumerate(axes):
        if which[d] is not None and ax.size < 2:
            raise InputError(f"column {ANGLE_COLUMNS[d]} needs at least two distinct values "
                             "(drop the column if sigma does not depend on it)", file=fname,
                             key=f"column {ANGLE_COLUMNS[d]}")
    shape = tuple(max(a.size, 1) for a in axes)
    grid = np.full(shape, np.nan)
    for (a, e, b), val in value.items():
        idx = tuple(int(np.searchsorted(ax, x)) if ax.size else 0
                    for ax, x in zip(axes, (a, e, b), strict=True))
        grid[idx] = val
    if np.isnan(grid).any():
        hole = np.argwhere(np.isnan(grid))[0]
        shown = ", ".join(f"{c} {axes[d][hole[d]]:g}" for d, c in enumerate(ANGLE_COLUMNS)
                          if which[d] is not None)
        raise InputError(f"incomplete grid: no row for {shown} ({int(np.isnan(grid).sum())} "
                         "combination(s) missing)", file=fname)
    aspects = axes[0]
    if aspects.size and not (aspects[0] >= 0.0 and aspects[-1] <= 180.0):
        if aspects[-1] - aspects[0] > 360.0:
            raise InputError("aspect angles span more than 360 deg", file=fname,
                             key="column aspect_deg")
        if aspects[-1] - aspects[0] == 360.0 and not np.allclose(grid[0], grid[-1]):
            raise InputError(f"aspects {aspects[0]:g} and {aspects[-1]:g} are the same "
                             "direction but have different rcs_m2", file=fname,
                             key="column aspect_deg")
    return RcsTable(aspect_deg=aspects, elevation_deg=axes[1], bank_deg=axes[2], rcs_m2=grid,
                    nominal_m2=1.0, source=fname)
