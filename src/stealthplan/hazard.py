"""The detection hazard per metre: P_detect (SPEC section 3) as an additive path cost.

Per look, ``-ln(1 - P_d)`` adds up over the looks of a radar and over the radars
(``P_detect = 1 - exp(-sum)``). Radar i looks every T_i while the aircraft flies at v, so
a metre of route holds ``1 / (v T_i)`` of its looks: the hazard per metre is::

    h(p) = sum_i -ln(1 - P_d,i(p)) / (v T_i),   P_d,i = pfa_i^(1 / (1 + S_i(p)))

with ``S_i = S0_i V_i (R_max_i / R_i)^4`` (times sigma / sigma_ref at the heading where an
RCS table applies) as :mod:`.detection` has it, so ``integral h ds`` is the expected
``-ln(1 - P_detect)`` over a uniformly random scan phase (the looks' Riemann sum of the same
integrand; exact looks fall at one phase). The detection objective's edge cost is
``L (1 + mu mean h)``: ``mu`` in metres per unit of ``-ln(1 - P)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray
from .detection import Sensor, reference_snr
from .radar import MIN_RANGE_M, RiskField


@dataclass(frozen=True)
class HazardModel:
    """Per radar: ln(pfa), S0 and the looks per metre ``1 / (v T)`` (the kernels' columns)."""

    ln_pfa: tuple[float, ...]
    snr_ref: tuple[float, ...]
    looks_per_m: tuple[float, ...]

    @classmethod
    def of(cls, sensors: Sequence[Sensor], *, speed_mps: float) -> HazardModel:
        """The model of ``sensors`` flown past at ``speed_mps``."""
        if not (speed_mps > 0.0 and math.isfinite(speed_mps)):
            raise ValueError(f"invalid value for 'speed_mps'; must be > 0, got {speed_mps}")
        return cls(ln_pfa=tuple(math.log(s.pfa) for s in sensors),
                   snr_ref=tuple(reference_snr(s.pfa) for s in sensors),
                   looks_per_m=tuple(1.0 / (speed_mps * s.scan_period_s) for s in sensors))

    def columns(self) -> FloatArray:
        """(radars, 3): ln pfa, S0, 1 / (v T): what the aspect-aware kernel reads."""
        out: FloatArray = np.array([self.ln_pfa, self.snr_ref, self.looks_per_m],
                                   dtype=np.float64).T.reshape(-1, 3)
        return np.ascontiguousarray(out)


def look_hazard(snr: npt.ArrayLike, ln_pfa: float) -> FloatArray:
    """``-ln(1 - P_d)`` of one look, ``P_d = pfa^(1 / (1 + S))`` (0 where S is 0 and unseen
    is marked by the caller)."""
    s = np.asarray(snr, dtype=np.float64)
    out: FloatArray = -np.log1p(-np.exp(ln_pfa / (1.0 + s)))
    return out


def hazard_field(risk: RiskField, model: HazardModel, *, rows_per_block: int = 256
                 ) -> npt.NDArray[np.float32]:
    """h at each cell centre (1/m, float32, rows x cols): the risk field's radars, their line
    of sight V_i and the flight altitude, sigma_ref (no heading)."""
    rows, cols = risk.terrain.shape
    cell = float(risk.terrain.cell_size_m)
    out = np.zeros((rows, cols), dtype=np.float64)
    if len(model.ln_pfa) != len(risk.radars):
        raise ValueError(f"{len(model.ln_pfa)} sensors for {len(risk.radars)} radars")
    x = (np.arange(cols, dtype=np.float64) + 0.5) * cell
    for r0 in range(0, rows, rows_per_block):
        r1 = min(rows, r0 + rows_per_block)
        y = (rows - np.arange(r0, r1, dtype=np.float64) - 0.5) * cell
        z = np.asarray(risk.altitude_m[r0:r1], dtype=np.float64)
        for i, radar in enumerate(risk.radars):
            dx = x[None, :] - radar.x_m
            dy = y[:, None] - radar.y_m
            dz = z - risk.antenna_alt_m[i]
            r2 = np.maximum(dx * dx + dy * dy + dz * dz, MIN_RANGE_M * MIN_RANGE_M)
            q = radar.range_m * radar.range_m / r2
            h = look_hazard(model.snr_ref[i] * q * q, model.ln_pfa[i]) * model.looks_per_m[i]
            if radar.masking:  # only this block's bits: the whole row once per block is slow
                h = np.where(risk.visible_rows(i, r0, r1), h, 0.0)
            out[r0:r1] += h
    return out.astype(np.float32)


def hazard_at(xy_m: npt.ArrayLike, risk: RiskField, model: HazardModel) -> FloatArray:
    """Exact h at points (1/m): analytic range, V_i of the point's cell (as the looks)."""
    from .detection import flat_cells

    pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    z = risk.altitude_at(pts[:, 0], pts[:, 1])
    flat = flat_cells(risk, pts)
    out = np.zeros(len(pts))
    for i, radar in enumerate(risk.radars):
        dx = pts[:, 0] - radar.x_m
        dy = pts[:, 1] - radar.y_m
        dz = z - risk.antenna_alt_m[i]
        r2 = np.maximum(dx * dx + dy * dy + dz * dz, MIN_RANGE_M * MIN_RANGE_M)
        q = radar.range_m * radar.range_m / r2
        h = look_hazard(model.snr_ref[i] * q * q, model.ln_pfa[i]) * model.looks_per_m[i]
        if radar.masking:
            h = np.where(risk.visible_at(i, flat), h, 0.0)
        out += h
    return out


def hazard_integral(polyline_xy_m: npt.ArrayLike, risk: RiskField, model: HazardModel, *,
                    step_m: float = 10.0) -> float:
    """``integral h ds`` along a polyline (trapezoid at <= ``step_m``): the expected
    ``-ln(1 - P_detect)`` over the scan phase, so ``1 - exp(-it)`` is the phase-averaged
    P_detect of the model."""
    xy = np.asarray(polyline_xy_m, dtype=np.float64).reshape(-1, 2)
    total = 0.0
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        length = float(np.hypot(*(b - a)))
        if length == 0.0:
            continue
        n = max(2, int(math.ceil(length / step_m)) + 1)
        t = np.linspace(0.0, 1.0, n)
        h = hazard_at(a + t[:, None] * (b - a), risk, model)
        total += float(np.trapezoid(h, dx=length / (n - 1)))
    return total
