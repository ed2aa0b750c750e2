"""Uncertain radars: seeded draws, the expected risk over them, and P_detect over the draws.

A radar's position is known to ``position_sigma_m`` (1-sigma, each horizontal axis) and its
R_max to ``detection_range_sigma_m`` (SPEC section 2). Draw d of radar i moves it by
``sigma_p * (z0, z1)`` and changes R_max by ``sigma_r * z2``, the z's standard normals from
draw d's own stream, ``SeedSequence(seed, spawn_key=(d,))`` (what ``SeedSequence(seed).spawn``
gives its d-th child): any subset of draws, computed in any process, gives the same numbers.
A drawn radar stands on the terrain at its drawn position, the antenna ``height_agl_m`` above
it; a position drawn off the grid is clamped to its edge (the viewshed needs the antenna on
the DEM) and a negative R_max to 0 (a radar that sees nothing but false alarms).

Each draw needs viewsheds of its own for the uncertain radars; the terrain, the flight
altitude and the certain radars' field do not move and are computed once. The draws are cut
into fixed pieces of ``DRAWS_PER_PIECE``; a piece returns running sums over its draws (the
risk, and counts of the draws that mark a cell high-risk or see it) plus each draw's line of
sight, packed and compressed (~1 MB for 20 radars on 13 M cells), so that the route planned
afterwards gets its P_detect in every draw without a second round of viewsheds. Pieces are
reduced in piece order, whatever ran them (distributed.py): the sums are bitwise the same on
one machine or a cluster.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .detection import (
    Looks,
    Sensor,
    cumulative_probability,
    flat_cells,
    look_pd,
    look_schedule,
    packed_bits_at,
    route_detection,
)
from .radar import Radar, RiskField, risk_field
from .terrain import Terrain

if TYPE_CHECKING:
    from .distributed import Runner
    from .rcs import RcsTable

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Draws per piece of work: fixed, so that the sums do not depend on the cluster's size.
DRAWS_PER_PIECE = 4
DEFAULT_SAMPLES = 32
#: uint16 counters hold the number of draws that mark or see a cell.
MAX_SAMPLES = 65535
#: Threads per risk field in a draw: fixed too (risk_field's float32 sums follow its split).
RISK_THREADS = 2
#: A cell is high-risk under uncertainty where it is in at least this share of the draws.
HIGH_RISK_SHARE = 0.5


@dataclass(frozen=True)
class RadarUncertainty:
    """1-sigma errors of a radar's horizontal position (each axis) and of its R_max (m)."""

    position_sigma_m: float = 0.0
    detection_range_sigma_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_sigma_m", "detection_range_sigma_m"):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"invalid value for {name!r}; must be >= 0, got {v}")

    @property
    def uncertain(self) -> bool:
        return self.position_sigma_m > 0.0 or self.detection_range_sigma_m > 0.0


def draw_stream(seed: int, index: int) -> np.random.Generator:
    """Draw ``index``'s own random stream under ``seed`` (the index-th spawned child)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def draw_radars(radars: Sequence[Radar], uncertainties: Sequence[RadarUncertainty], *,
                seed: int, index: int, extent_m: tuple[float, float]) -> tuple[Radar, ...]:
    """The radars of draw ``index``: each uncertain one moved and re-ranged by its sigmas,
    clamped to the grid's ``extent_m`` (width, height); certain ones as given."""
    z = draw_stream(seed, index).standard_normal((len(radars), 3))
    out = []
    for r, u, (zx, zy, zr) in zip(radars, uncertainties, z, strict=True):
        if not u.uncertain:
            out.append(r)
            continue
        x = min(max(r.x_m + u.position_sigma_m * zx, 0.0), extent_m[0])
        y = min(max(r.y_m + u.position_sigma_m * zy, 0.0), extent_m[1])
        rng = max(r.range_m + u.detection_range_sigma_m * zr, 0.0)
        out.append(Radar(x_m=x, y_m=y, range_m=rng, height_agl_m=r.height_agl_m,
                         weight=r.weight, masking=r.masking, name=r.name))
    return tuple(out)


@dataclass(frozen=True)
class DrawPlan:
    """What the draws need besides the terrain: small, sent with every piece."""

    radars: tuple[Radar, ...]
    uncertainties: tuple[RadarUncertainty, ...]
    seed: int = 0
    samples: int = DEFAULT_SAMPLES
    high_risk_ratio: float = 1.0

    def __post_init__(self) -> None:
        if len(self.radars) != len(self.uncertainties):
            raise ValueError(f"{len(self.uncertainties)} uncertainties for "
                             f"{len(self.radars)} radars")
        if not 1 <= self.samples <= MAX_SAMPLES:
            raise ValueError(f"invalid value for 'samples'; must be in 1..{MAX_SAMPLES}, "
                             f"got {self.samples}")

    @property
    def uncertain_indices(self) -> tuple[int, ...]:
        return tuple(i for i, u in enumerate(self.uncertainties) if u.uncertain)

    def pieces(self) -> list[tuple[int, ...]]:
        """Draw indices cut into the fixed pieces of DRAWS_PER_PIECE."""
        n = self.samples
        return [tuple(range(a, min(a + DRAWS_PER_PIECE, n))) for a in
                range(0, n, DRAWS_PER_PIECE)]


@dataclass(frozen=True, eq=False)
class GridContext:
    """What does not move between draws: the terrain and the flight altitude z(p) per cell."""

    terrain: Terrain
    altitude_m: FloatArray


@dataclass(frozen=True, eq=False)
class DrawRecord:
    """One draw's uncertain radars (in DrawPlan.uncertain_indices order): where they stood,
    their antenna altitudes and their lines of sight (zlib-compressed packbits rows)."""

    index: int
    radars: tuple[Radar, ...]
    antenna_alt_m: tuple[float, ...]
    visible_z: tuple[bytes, ...]

    def visible_bits(self, k: int) -> npt.NDArray[np.uint8]:
        """The k-th uncertain radar's packed V bits (as RiskField.visible_bits rows)."""
        return np.frombuffer(zlib.decompress(self.visible_z[k]), dtype=np.uint8)


@dataclass(frozen=True, eq=False)
class DrawChunk:
    """A piece's result: sums over its draws and their records (``worker``: where it ran)."""

    indices: tuple[int, ...]
    rho_sum: FloatArray  # sum over the draws of the uncertain radars' rho
    high_count: npt.NDArray[np.uint16]  # draws in which the uncertain radars mark the cell
    seen_count: npt.NDArray[np.uint16]  # draws in which an uncertain radar sees the cell
    records: tuple[DrawRecord, ...]
    worker: str = "local"


def compute_draws(grid: GridContext, piece: tuple[DrawPlan, tuple[int, ...]]) -> DrawChunk:
    """Run the draws ``piece = (plan, indices)`` in index order on ``grid``."""
    from .distributed import where

    plan, indices = piece
    terrain = grid.terrain
    rows, cols = terrain.shape
    unc = plan.uncertain_indices
    rho_sum = np.zeros((rows, cols), dtype=np.float64)
    high = np.zeros((rows, cols), dtype=np.uint16)
    seen = np.zeros((rows, cols), dtype=np.uint16)
    records = []
    for d in indices:
        drawn = draw_radars(plan.radars, plan.uncertainties, seed=plan.seed, index=d,
                            extent_m=(terrain.width_m, terrain.height_m))
        subset = [drawn[i] for i in unc]
        rf = risk_field(terrain, subset, grid.altitude_m, high_risk_ratio=plan.high_risk_ratio,
                        workers=RISK_THREADS)
        rho_sum += rf.rho
        high += rf.high_risk
        if len(subset):
            any_bits = np.bitwise_or.reduce(rf.visible_bits, axis=0)
            seen += np.unpackbits(any_bits, count=rows * cols).reshape(rows, cols)
        records.append(DrawRecord(
            index=d, radars=tuple(subset), antenna_alt_m=rf.antenna_alt_m,
            visible_z=tuple(zlib.compress(b.tobytes(), 1) for b in rf.visible_bits)))
    return DrawChunk(indices=tuple(indices), rho_sum=rho_sum, high_count=high, seen_count=seen,
                     records=tuple(records), worker=where())


def load_grid(scenario_path: str) -> GridContext:
    """The terrain and flight altitude of a scenario file: what a worker loads for itself."""
    from .pipeline import flight_altitude, load_terrain
    from .scenario import load_scenario

    scenario = load_scenario(scenario_path)
    terrain = load_terrain(scenario)
    return GridContext(terrain=terrain, altitude_m=flight_altitude(scenario, terrain))


@dataclass(eq=False)
class Ensemble:
    """The draws, reduced: uncertain radars' mean risk, counts, and every draw's record."""

    plan: DrawPlan
    shape: tuple[int, int]
    rho_sum: FloatArray
    high_count: npt.NDArray[np.uint16]
    seen_count: npt.NDArray[np.uint16]
    records: list[DrawRecord] = field(default_factory=list)
    workers: list[str] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def empty(cls, plan: DrawPlan, shape: tuple[int, int]) -> Ensemble:
        return cls(plan=plan, shape=shape, rho_sum=np.zeros(shape, dtype=np.float64),
                   high_count=np.zeros(shape, dtype=np.uint16),
                   seen_count=np.zeros(shape, dtype=np.uint16))

    def add(self, chunk: DrawChunk) -> None:
        """Fold in the next piece (callers keep piece order: float sums depend on it)."""
        expected = len(self.records)
        if not chunk.indices or chunk.indices[0] != expected:
            raise ValueError(f"piece starting at draw {chunk.indices[:1]} out of order "
                             f"(expected draw {expected})")
        with self._lock:
            self.rho_sum += chunk.rho_sum
            self.high_count += chunk.high_count
            self.seen_count += chunk.seen_count
            self.records.extend(chunk.records)
            self.workers.append(chunk.worker)

    @property
    def samples(self) -> int:
        return len(self.records)

    def expected_risk(self, fixed: RiskField, nominal: RiskField) -> RiskField:
        """The risk field to plan on: E[rho] = rho of the certain radars (``fixed``) plus the
        mean over the draws of the uncertain ones'; high-risk where ``fixed`` is or where the
        draws are in at least HIGH_RISK_SHARE of them. The line of sight, antennas and radars
        are ``nominal``'s (its exact per-point rho serves the nominal exposure figures)."""
        n = self.samples
        rho = (fixed.rho.astype(np.float64) + self.rho_sum / n).astype(np.float32)
        high = fixed.high_risk | (self.high_count >= math.ceil(HIGH_RISK_SHARE * n))
        return RiskField(terrain=nominal.terrain, radars=nominal.radars,
                         altitude_m=nominal.altitude_m, rho=rho, high_risk=high,
                         visible_bits=nominal.visible_bits, antenna_alt_m=nominal.antenna_alt_m,
                         high_risk_ratio=nominal.high_risk_ratio)

    def seen_share(self, nominal: RiskField) -> npt.NDArray[np.float32]:
        """Share of the draws in which any radar sees each cell (certain radars always do
        where they see it)."""
        rows, cols = self.shape
        fixed_seen = np.zeros(rows * cols, dtype=bool)
        unc = set(self.plan.uncertain_indices)
        for i in range(len(nominal.radars)):
            if i not in unc:
                fixed_seen |= np.unpackbits(nominal.visible_bits[i], count=rows * cols
                                            ).astype(bool)
        share = self.seen_count.astype(np.float32) / np.float32(max(self.samples, 1))
        out: npt.NDArray[np.float32] = np.where(fixed_seen.reshape(rows, cols),
                                                np.float32(1.0), share)
        return out

    def route_p_detect(self, polyline_xy_m: npt.ArrayLike, nominal: RiskField, *,
                       speed_mps: float, sensors: Sequence[Sensor] | None = None,
                       rcs: RcsTable | None = None) -> FloatArray:
        """P_detect of the route in each draw (draw order): the certain radars as in
        ``nominal``, the uncertain ones where the draw put them, seeing what they saw."""
        radars = nominal.radars
        sens = tuple(sensors) if sensors is not None else tuple(Sensor() for _ in radars)
        base = route_detection(polyline_xy_m, nominal, speed_mps=speed_mps, sensors=sens,
                               rcs=rcs)
        unc = self.plan.uncertain_indices
        log_fixed = sum(math.log1p(-p) if p < 1.0 else -math.inf
                        for i, p in enumerate(base.per_radar) if i not in unc)
        cache: dict[float, tuple[Looks, FloatArray, npt.NDArray[np.int64]]] = {}
        out = np.empty(self.samples, dtype=np.float64)
        for d, rec in enumerate(self.records):
            log_miss = log_fixed
            for k, i in enumerate(unc):
                s = sens[i]
                if s.scan_period_s not in cache:
                    lk = look_schedule(polyline_xy_m, speed_mps=speed_mps,
                                       scan_period_s=s.scan_period_s)
                    cache[s.scan_period_s] = (lk, nominal.altitude_at(lk.xy_m[:, 0],
                                                                      lk.xy_m[:, 1]),
                                              flat_cells(nominal, lk.xy_m))
                lk, z, flat = cache[s.scan_period_s]
                r = rec.radars[k]
                vis = (packed_bits_at(rec.visible_bits(k), flat) if r.masking
                       else np.ones(len(flat), dtype=bool))
                pd = look_pd(lk, z, vis, radar_xy_m=(r.x_m, r.y_m),
                             antenna_alt_m=rec.antenna_alt_m[k], range_m=r.range_m, pfa=s.pfa,
                             rcs=rcs)
                p = cumulative_probability(pd)
                log_miss += math.log1p(-p) if p < 1.0 else -math.inf
            out[d] = -math.expm1(log_miss)
        return out


def run_draws(plan: DrawPlan, *, grid_key: str, runner: Runner | None = None,
              shape: tuple[int, int],
              on_progress: Callable[[int, int], None] | None = None) -> Ensemble:
    """All ``plan.samples`` draws through ``runner`` (default: this process), each piece on a
    GridContext loaded by :func:`load_grid` from ``grid_key`` (a scenario path) where it runs,
    reduced in piece order."""
    from .distributed import LocalRunner

    run = runner if runner is not None else LocalRunner()
    ens = Ensemble.empty(plan, shape)
    pieces = [(plan, idx) for idx in plan.pieces()]
    for chunk in run.map(compute_draws, pieces, loader=load_grid, key=grid_key):
        if chunk.rho_sum.shape != shape:
            raise ValueError(f"a piece ran on a {chunk.rho_sum.shape} grid, expected {shape} "
                             f"(is {grid_key} the same file where it ran?)")
        ens.add(chunk)
        if on_progress is not None:
            on_progress(ens.samples, plan.samples)
    return ens


def p95(values: npt.ArrayLike) -> float:
    """numpy's default (linear) 95th percentile, as SPEC section 3 defines p_detect_p95."""
    return float(np.percentile(np.asarray(values, dtype=np.float64), 95))
