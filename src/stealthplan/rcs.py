"""Aspect- and bank-dependent radar cross section tables (paper section 2.1, eqs. 2-4).

CSV with a header line, ``#`` comments and blank lines ignored::

    aspect_deg,rcs_m2               # sigma(aspect)
    aspect_deg,bank_deg,rcs_m2      # sigma(aspect, bank): a full aspect x bank grid

Aspect 0 deg is the radar dead ahead (nose-on), 180 deg tail-on, measured like eq. 2's
``lambda = theta - phi + pi``. A table whose aspects lie within [0, 180] is taken as the
half of a left-right symmetric aircraft (sigma(-lambda) = sigma(lambda)); otherwise it is
periodic over 360 deg. A table whose banks are all >= 0 is mirrored the same way:
``sigma(lambda, -mu) = sigma(-lambda, mu)``. Banks beyond the table clamp to its edge.
The elevation angle of eq. 4 is not modelled (the UAV flies level, section 2.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from .errors import InputError

FloatArray = npt.NDArray[np.float64]

HEADERS = (("aspect_deg", "rcs_m2"), ("aspect_deg", "bank_deg", "rcs_m2"))
#: Far above any ship's RCS; keeps the table's mean (the default nominal) finite.
MAX_RCS_M2 = 1e9


@dataclass(frozen=True, eq=False)
class RcsTable:
    """sigma(aspect, bank) in m^2 on a grid; ``bank_deg`` is empty for aspect-only tables."""

    aspect_deg: FloatArray  # (na,), strictly increasing
    bank_deg: FloatArray  # (nb,), strictly increasing; (0,) if aspect only
    rcs_m2: FloatArray  # (na, max(nb, 1))
    nominal_m2: float
    symmetric_aspect: bool
    symmetric_bank: bool

    def sigma(self, aspect_deg: npt.ArrayLike, bank_deg: npt.ArrayLike = 0.0) -> FloatArray:
        """sigma (m^2) at aspects and banks (deg), bilinear; periodic or mirrored in aspect."""
        lam = np.asarray(aspect_deg, dtype=np.float64)
        mu = np.asarray(bank_deg, dtype=np.float64)
        lam, mu = np.broadcast_arrays(lam, mu)
        lam = lam.copy()
        mu = mu.copy()
        if self.bank_deg.size and self.symmetric_bank:
            neg = mu < 0
            lam[neg] = -lam[neg]
            mu[neg] = -mu[neg]
        lam = np.mod(lam + 180.0, 360.0) - 180.0  # (-180, 180]
        if self.symmetric_aspect:
            lam = np.abs(lam)
            ax, vals = self.aspect_deg, self.rcs_m2
        else:
            ax, vals = _periodic(self.aspect_deg, self.rcs_m2)
            lam = ax[0] + np.mod(lam - ax[0], 360.0)
        lam = np.clip(lam, ax[0], ax[-1])
        ia = np.clip(np.searchsorted(ax, lam, side="right") - 1, 0, len(ax) - 2)
        ta = (lam - ax[ia]) / (ax[ia + 1] - ax[ia])
        if not self.bank_deg.size or self.bank_deg.size == 1:
            col = vals[:, 0]
            out: FloatArray = col[ia] * (1 - ta) + col[ia + 1] * ta
            return out
        bx = self.bank_deg
        mu = np.clip(mu, bx[0], bx[-1])
        ib = np.clip(np.searchsorted(bx, mu, side="right") - 1, 0, len(bx) - 2)
        tb = (mu - bx[ib]) / (bx[ib + 1] - bx[ib])
        lo = vals[ia, ib] * (1 - ta) + vals[ia + 1, ib] * ta
        hi = vals[ia, ib + 1] * (1 - ta) + vals[ia + 1, ib + 1] * ta
        out = lo * (1 - tb) + hi * tb
        return out

    def ratio(self, aspect_deg: npt.ArrayLike, bank_deg: npt.ArrayLike = 0.0) -> FloatArray:
        """sigma / sigma_nominal: the factor on a radar's rho (received energy, eq. 6)."""
        out: FloatArray = self.sigma(aspect_deg, bank_deg) / self.nominal_m2
        return out


def _periodic(ax: FloatArray, vals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Axis and values extended by one wrap-around sample for periodic interpolation."""
    if ax[-1] - ax[0] >= 360.0 - 1e-9:  # table already closes the circle
        return ax, vals
    return np.append(ax, ax[0] + 360.0), np.vstack([vals, vals[:1]])


def read_rcs_csv(path: str | Path, *, nominal_m2: float | None = None) -> RcsTable:
    """Read an RCS table CSV; ``nominal_m2`` defaults to the mean of sigma over aspect at
    the bank nearest zero. Bad content raises :class:`InputError` naming file and line."""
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
            names = tuple(f.lower() for f in fields)
            if names not in HEADERS:
                raise InputError(
                    f"header must be 'aspect_deg,rcs_m2' or 'aspect_deg,bank_deg,rcs_m2', "
                    f"got {line!r}", file=fname, key=key)
            header = names
            continue
        if len(fields) != len(header):
            raise InputError(f"expected {len(header)} values, got {len(fields)}",
                             file=fname, key=key)
        shown = line if len(line) <= 60 else line[:57] + "..."
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            raise InputError(f"not a number in {shown!r}", file=fname, key=key) from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"non-finite value in {shown!r}", file=fname, key=key)
        if not -360.0 <= vals[0] <= 360.0:
            raise InputError(f"aspect_deg must be in [-360, 360], got {vals[0]}",
                             file=fname, key=key)
        if len(vals) == 3 and not -90.0 < vals[1] < 90.0:
            raise InputError(f"bank_deg must be in (-90, 90), got {vals[1]}", file=fname,
                             key=key)
        if not 0.0 <= vals[-1] <= MAX_RCS_M2:
            raise InputError(f"rcs_m2 must be in [0, {MAX_RCS_M2:g}], got {vals[-1]:g}",
                             file=fname, key=key)
        rows.append((lineno, vals))
    if header is None:
        raise InputError("RCS table has no header line", file=fname)
    if len(rows) < 2:
        raise InputError("RCS table needs at least two data rows", file=fname)
    return _build(rows, two_d=len(header) == 3, fname=fname, nominal_m2=nominal_m2)


def _build(
    rows: list[tuple[int, list[float]]], *, two_d: bool, fname: str, nominal_m2: float | None
) -> RcsTable:
    seen: dict[tuple[float, float], tuple[int, float]] = {}
    for lineno, v in rows:
        k = (v[0], v[1] if two_d else 0.0)
        if k in seen:
            raise InputError(f"duplicate entry for {'(aspect, bank)' if two_d else 'aspect'} "
                             f"{k if two_d else k[0]} (first on line {seen[k][0]})",
                             file=fname, key=f"line {lineno}")
        seen[k] = (lineno, v[-1])
    aspects = np.array(sorted({k[0] for k in seen}))
    banks = np.array(sorted({k[1] for k in seen})) if two_d else np.zeros(0)
    if len(aspects) < 2:
        raise InputError("RCS table needs at least two distinct aspect angles", file=fname)
    grid = np.full((len(aspects), max(len(banks), 1)), np.nan)
    for (a, b), (_, value) in seen.items():
        ia = int(np.searchsorted(aspects, a))
        ib = int(np.searchsorted(banks, b)) if two_d else 0
        grid[ia, ib] = value
    if np.isnan(grid).any():
        ia, ib = np.argwhere(np.isnan(grid))[0]
        raise InputError(
            f"incomplete aspect x bank grid: no row for aspect {aspects[ia]:g}, bank "
            f"{banks[ib]:g}", file=fname)
    symmetric_aspect = bool(aspects[0] >= 0.0 and aspects[-1] <= 180.0)
    if not symmetric_aspect:
        if aspects[-1] - aspects[0] > 360.0:
            raise InputError("aspect angles span more than 360 deg", file=fname)
        if aspects[-1] - aspects[0] == 360.0 and not np.allclose(grid[0], grid[-1]):
            raise InputError(f"aspects {aspects[0]:g} and {aspects[-1]:g} are the same "
                             "direction but have different rcs_m2", file=fname)
    if nominal_m2 is None:
        col = int(np.argmin(np.abs(banks))) if two_d else 0
        nominal = float(np.mean(grid[:, col]))
    else:
        nominal = float(nominal_m2)
    if not (nominal > 0 and math.isfinite(nominal)):
        raise InputError(f"nominal RCS must be > 0, got {nominal}", file=fname)
    return RcsTable(aspect_deg=aspects, bank_deg=banks, rcs_m2=grid, nominal_m2=nominal,
                    symmetric_aspect=symmetric_aspect,
                    symmetric_bank=bool(two_d and banks[0] >= 0.0))
