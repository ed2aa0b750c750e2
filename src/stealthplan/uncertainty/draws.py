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
afterwards gets its P_detect in every draw without a second round of viewsheds.

A departure, for speed: a drawn radar's viewshed covers only its window, the square within
``window_ranges`` (5) R_max + 3 sigma of its nominal site (a window viewshed is bitwise the
whole grid's inside it, viewshed.py); beyond it, where the radar's risk is below alpha / 5^4,
the draw keeps the radar's nominal field (site and R_max as given), rho and line of sight,
for the risk and for the looks of P_detect. ``window_ranges = None`` drops the
approximation. Tiny sigmas give back the nominal figures exactly either way. Pieces are
reduced in piece order, whatever ran them (distributed.py): the sums are bitwise the same on
one machine or a cluster.

Why one long module: the draws, their compiled risk accumulation, the expected field and
P_detect over the draws share the draw records; split, each part would need the others'
internals.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..arrays import BoolArray, FloatArray
from ..detection import (
    Looks,
    Sensor,
    cumulative_probability,
    flat_cells,
    look_pd,
    look_schedule,
    route_detection,
)
from ..radar import Radar, RiskField, accumulate_rho, risk_field
from ..terrain import Terrain
from ..viewshed import viewshed
from ..wind import Wind

if TYPE_CHECKING:
    from ..distributed import Runner
    from ..rcs import RcsTable


#: Draws per piece of work: fixed, so that the sums do not depend on the cluster's size.
DRAWS_PER_PIECE = 4
DEFAULT_SAMPLES = 32
#: uint16 counters hold the number of draws that mark or see a cell.
MAX_SAMPLES = 65535
#: Threads per risk field in a draw: fixed too (risk_field's float32 sums follow its split).
RISK_THREADS = 2
#: A cell is high-risk under uncertainty where it is in at least this share of the draws.
HIGH_RISK_SHARE = 0.5
#: Draw windows reach this many R_max (plus 3 sigma) from the nominal site: beyond, a radar's
#: risk is below 1/5^4 = 0.16 % of its level at R_max and its nominal field stands in.
DEFAULT_WINDOW_RANGES = 5.0


#: no V_i bits kept by a draw's accumulation (its line of sight is kept compressed apart)
NO_BITS = np.zeros(0, dtype=np.uint8)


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
    """What the draws need besides the terrain: small, sent with every piece.

    ``window_ranges`` k: a drawn radar's own viewshed covers the square within
    ``k R_max + 3 position_sigma_m`` of its nominal site; beyond it, where its risk is below
    ``alpha / k^4`` of its level at R_max, it keeps its nominal field (site and R_max as given),
    the same in every draw. ``None``: every draw's viewshed covers the whole grid.
    """

    radars: tuple[Radar, ...]
    uncertainties: tuple[RadarUncertainty, ...]
    seed: int = 0
    samples: int = DEFAULT_SAMPLES
    high_risk_ratio: float = 1.0
    window_ranges: float | None = DEFAULT_WINDOW_RANGES

    def __post_init__(self) -> None:
        if len(self.radars) != len(self.uncertainties):
            raise ValueError(f"{len(self.uncertainties)} uncertainties for "
                             f"{len(self.radars)} radars")
        if not 1 <= self.samples <= MAX_SAMPLES:
            raise ValueError(f"invalid value for 'samples'; must be in 1..{MAX_SAMPLES}, "
                             f"got {self.samples}")
        if self.window_ranges is not None and not self.window_ranges >= 1.0:
            raise ValueError(f"invalid value for 'window_ranges'; must be >= 1, got "
                             f"{self.window_ranges}")

    @property
    def uncertain_indices(self) -> tuple[int, ...]:
        return tuple(i for i, u in enumerate(self.uncertainties) if u.uncertain)

    def pieces(self) -> list[tuple[int, ...]]:
        """Draw indices cut into the fixed pieces of DRAWS_PER_PIECE."""
        n = self.samples
        return [tuple(range(a, min(a + DRAWS_PER_PIECE, n))) for a in
                range(0, n, DRAWS_PER_PIECE)]

    def window(self, i: int, terrain: Terrain) -> Window:
        """Radar i's draw window (row0, row1, col0, col1), inclusive, on ``terrain``."""
        rows, cols = terrain.shape
        if self.window_ranges is None:
            return (0, rows - 1, 0, cols - 1)
        r, u = self.radars[i], self.uncertainties[i]
        half = math.ceil((self.window_ranges * r.range_m + 3.0 * u.position_sigma_m)
                         / terrain.cell_size_m)
        fr, fc = terrain.fractional_index(r.x_m, r.y_m)
        own_r = min(max(int(math.floor(float(fr) + 0.5)), 0), rows - 1)
        own_c = min(max(int(math.floor(float(fc) + 0.5)), 0), cols - 1)
        return (max(own_r - half, 0), min(own_r + half, rows - 1),
                max(own_c - half, 0), min(own_c + half, cols - 1))

    def drawn(self, index: int, terrain: Terrain) -> tuple[Radar, ...]:
        """Draw ``index``'s radars, each uncertain one kept on its window's cells (a draw
        beyond it, k R_max + 3 sigma away, is vanishingly rare) and on the grid."""
        out = list(draw_radars(self.radars, self.uncertainties, seed=self.seed, index=index,
                               extent_m=(terrain.width_m, terrain.height_m)))
        c = terrain.cell_size_m
        rows = terrain.shape[0]
        eps = 1e-3 * c
        for i in self.uncertain_indices:
            r0, r1, c0, c1 = self.window(i, terrain)
            r = out[i]
            x = min(max(r.x_m, c0 * c + eps), (c1 + 1) * c - eps)
            y = min(max(r.y_m, (rows - r1 - 1) * c + eps), (rows - r0) * c - eps)
            if (x, y) != (r.x_m, r.y_m):
                out[i] = replace(r, x_m=x, y_m=y)
        return tuple(out)


Window = tuple[int, int, int, int]


@dataclass(frozen=True, eq=False)
class GridContext:
    """What does not move between draws: the terrain and the flight altitude z(p) per cell
    (``memo`` keeps what is derived from them once per process: float32 terrain copies, the
    nominal far fields)."""

    terrain: Terrain
    altitude_m: FloatArray
    memo: dict[object, object] = field(default_factory=dict, repr=False)


@dataclass(frozen=True, eq=False)
class DrawRecord:
    """One draw's uncertain radars (in DrawPlan.uncertain_indices order): where they stood,
    their antenna altitudes, their windows and their lines of sight in them (zlib-compressed
    packbits of the window, b"" for a radar without masking)."""

    index: int
    radars: tuple[Radar, ...]
    antenna_alt_m: tuple[float, ...]
    windows: tuple[Window, ...]
    visible_z: tuple[bytes, ...]

    def visible_window(self, k: int) -> BoolArray:
        """The k-th uncertain radar's V on its window (rows x cols of the window)."""
        r0, r1, c0, c1 = self.windows[k]
        shape = (r1 - r0 + 1, c1 - c0 + 1)
        if not self.radars[k].masking:
            return np.ones(shape, dtype=bool)
        bits = np.frombuffer(zlib.decompress(self.visible_z[k]), dtype=np.uint8)
        out: BoolArray = np.unpackbits(bits, count=shape[0] * shape[1]).reshape(shape
                                                                                ).astype(bool)
        return out


@dataclass(frozen=True, eq=False)
class DrawChunk:
    """A piece's result: sums over its draws and their records (``worker``: where it ran)."""

    indices: tuple[int, ...]
    rho_sum: FloatArray  # sum over the draws of the uncertain radars' rho
    high_count: npt.NDArray[np.uint16]  # draws in which the uncertain radars mark the cell
    seen_count: npt.NDArray[np.uint16]  # draws in which an uncertain radar sees the cell
    records: tuple[DrawRecord, ...]
    worker: str = "local"


@dataclass(frozen=True, eq=False)
class _PlanContext:
    elev32: npt.NDArray[np.float32]
    elev32_t: npt.NDArray[np.float32]
    windows: dict[int, Window]
    far_rho: npt.NDArray[np.float32]  # uncertain radars' nominal rho outside their windows
    far_high: BoolArray
    far_seen: BoolArray


def _plan_context(grid: GridContext, plan: DrawPlan) -> _PlanContext:
    """Per process and plan, once: float32 terrain (and transpose) and the nominal far field."""
    key = ("plan", plan.radars, plan.uncertainties, plan.window_ranges, plan.high_risk_ratio)
    hit = grid.memo.get(key)
    if isinstance(hit, _PlanContext):
        return hit
    terrain = grid.terrain
    rows, cols = terrain.shape
    e32 = grid.memo.get("elev32")
    if not isinstance(e32, np.ndarray):
        e32 = np.ascontiguousarray(terrain.elevation_m, dtype=np.float32)
        grid.memo["elev32"] = e32
        grid.memo["elev32_t"] = np.ascontiguousarray(e32.T)
    e32_t = grid.memo["elev32_t"]
    assert isinstance(e32_t, np.ndarray)
    windows = {i: plan.window(i, terrain) for i in plan.uncertain_indices}
    far = np.zeros((rows, cols), dtype=np.float32)
    far_high = np.zeros((rows, cols), dtype=bool)
    far_seen = np.zeros((rows, cols), dtype=bool)
    for i, (r0, r1, c0, c1) in windows.items():
        if (r0, r1, c0, c1) == (0, rows - 1, 0, cols - 1):
            continue
        rf = risk_field(terrain, [plan.radars[i]], grid.altitude_m,
                        high_risk_ratio=plan.high_risk_ratio, workers=1)
        rho, high, vis = rf.rho.copy(), rf.high_risk.copy(), rf.visible(0)
        for a in (rho, high, vis):
            a[r0:r1 + 1, c0:c1 + 1] = 0
        far += rho
        far_high |= high
        far_seen |= vis
    ctx = _PlanContext(elev32=e32, elev32_t=e32_t, windows=windows, far_rho=far,
                       far_high=far_high, far_seen=far_seen)
    grid.memo[key] = ctx
    return ctx


def compute_draws(grid: GridContext, piece: tuple[DrawPlan, tuple[int, ...]]) -> DrawChunk:
    """Run the draws ``piece = (plan, indices)`` in index order on ``grid``."""
    from ..distributed import where

    plan, indices = piece
    terrain = grid.terrain
    rows, cols = terrain.shape
    ctx = _plan_context(grid, plan)
    unc = plan.uncertain_indices
    alt = np.ascontiguousarray(grid.altitude_m, dtype=np.float64)
    constant = alt.size > 0 and bool(alt.min() == alt.max())
    target: FloatArray | float = float(alt.flat[0]) if constant else alt
    alt_grid = np.zeros((1, 1)) if constant else alt
    alt_scalar = float(alt.flat[0]) if constant else 0.0
    n_threads = max(1, min(RISK_THREADS, len(unc)))
    rho_sum = np.zeros((rows, cols), dtype=np.float64)
    high = np.zeros((rows, cols), dtype=np.uint16)
    seen = np.zeros((rows, cols), dtype=np.uint16)
    records = []
    for d in indices:
        drawn = plan.drawn(d, terrain)
        ant = [_antenna_alt(terrain, drawn[i]) for i in unc]
        vis_z: list[bytes] = [b""] * len(unc)

        def run(ks: list[int], drawn: tuple[Radar, ...] = drawn, ant: list[float] = ant,
                vis_z: list[bytes] = vis_z
                ) -> tuple[npt.NDArray[np.float32], BoolArray, BoolArray]:
            rho_t = np.zeros((rows, cols), dtype=np.float32)
            high_t = np.zeros((rows, cols), dtype=bool)
            seen_t = np.zeros((rows, cols), dtype=bool)
            for k in ks:
                r = drawn[unc[k]]
                r0, r1, c0, c1 = win = ctx.windows[unc[k]]
                if r.masking:
                    fr, fc = terrain.fractional_index(r.x_m, r.y_m)
                    vis = viewshed(ctx.elev32, terrain.cell_size_m, float(fr), float(fc),
                                   ant[k], target, elevation_t_m=ctx.elev32_t, window=win)
                    part = np.ascontiguousarray(vis[r0:r1 + 1, c0:c1 + 1])
                    vis_z[k] = zlib.compress(np.packbits(part).tobytes(), 1)
                else:
                    vis = np.ones((1, 1), dtype=np.bool_)
                    part = np.ones((r1 - r0 + 1, c1 - c0 + 1), dtype=bool)
                accumulate_rho(rho_t, high_t, NO_BITS, vis, alt_grid, alt_scalar,
                            terrain.cell_size_m, r.x_m, r.y_m, ant[k], r.range_m,
                            r.weight, plan.high_risk_ratio, r.masking,
                            np.array(win, dtype=np.int64), 0, 0)
                seen_t[r0:r1 + 1, c0:c1 + 1] |= part
            return rho_t, high_t, seen_t

        chunks = [list(range(k, len(unc), n_threads)) for k in range(n_threads)]
        if n_threads == 1:
            parts = [run(chunks[0])]
        else:
            parts = list(_pool().map(run, chunks))
        rho, high_d, seen_d = parts[0]
        for extra_rho, extra_high, extra_seen in parts[1:]:
            rho += extra_rho
            high_d |= extra_high
            seen_d |= extra_seen
        rho += ctx.far_rho
        rho_sum += rho
        high += high_d | ctx.far_high
        seen += seen_d | ctx.far_seen
        records.append(DrawRecord(
            index=d, radars=tuple(drawn[i] for i in unc), antenna_alt_m=tuple(ant),
            windows=tuple(ctx.windows[i] for i in unc), visible_z=tuple(vis_z)))
    return DrawChunk(indices=tuple(indices), rho_sum=rho_sum, high_count=high, seen_count=seen,
                     records=tuple(records), worker=where())


_pool_lock = threading.Lock()
_pools: list[ThreadPoolExecutor] = []


def _pool() -> ThreadPoolExecutor:
    """One pool of RISK_THREADS threads per process, reused by every draw: fresh threads per
    draw made the allocator open arenas that kept their freed grids (a worker grew to 4 GiB)."""
    with _pool_lock:
        if not _pools:
            _pools.append(ThreadPoolExecutor(max_workers=RISK_THREADS,
                                             thread_name_prefix="stealthplan-draws"))
        return _pools[0]


def _antenna_alt(terrain: Terrain, r: Radar) -> float:
    """The antenna's altitude (m AMSL): the terrain at the site plus height_agl_m, as
    radar.risk_field puts it."""
    ground = float(terrain.sample(r.x_m, r.y_m))
    return (ground if math.isfinite(ground) else 0.0) + r.height_agl_m


@dataclass(frozen=True, eq=False)
class ExpectedRiskField(RiskField):
    """The expected risk over the draws, planned on with ``robust = "mean"``. Its exact
    per-point rho (``rho_at``, the exposure integrals) is the expected grid, bilinear, as
    there is no closed form for the mean; per-radar figures stay the nominal radars'."""

    def rho_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        return self.sample(x_m, y_m)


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

    def expected_risk(self, fixed: RiskField, nominal: RiskField) -> ExpectedRiskField:
        """The risk field to plan on: E[rho] = rho of the certain radars (``fixed``) plus the
        mean over the draws of the uncertain ones' (their far fields included); high-risk
        where ``fixed`` is or where the draws are in at least HIGH_RISK_SHARE of them. The
        line of sight, antennas and radars are ``nominal``'s (its exact per-point rho serves
        the nominal exposure figures)."""
        n = self.samples
        rho = (fixed.rho.astype(np.float64) + self.rho_sum / n).astype(np.float32)
        high = fixed.high_risk | (self.high_count >= math.ceil(HIGH_RISK_SHARE * n))
        return ExpectedRiskField(terrain=nominal.terrain, radars=nominal.radars,
                                 altitude_m=nominal.altitude_m, rho=rho, high_risk=high,
                                 visible_bits=nominal.visible_bits,
                                 los_windows=nominal.los_windows,
                                 antenna_alt_m=nominal.antenna_alt_m,
                                 high_risk_ratio=nominal.high_risk_ratio)

    def seen_share(self, nominal: RiskField) -> npt.NDArray[np.float32]:
        """Share of the draws in which any radar sees each cell (certain radars always do
        where they see it)."""
        rows, cols = self.shape
        fixed_seen = np.zeros(rows * cols, dtype=bool)
        unc = set(self.plan.uncertain_indices)
        for i in range(len(nominal.radars)):
            if i not in unc:
                fixed_seen |= nominal.visible(i).reshape(-1)
        share = self.seen_count.astype(np.float32) / np.float32(max(self.samples, 1))
        out: npt.NDArray[np.float32] = np.where(fixed_seen.reshape(rows, cols),
                                                np.float32(1.0), share)
        return out

    def route_p_detect(self, polyline_xy_m: npt.ArrayLike, nominal: RiskField, *,
                       speed_mps: float, sensors: Sequence[Sensor] | None = None,
                       rcs: RcsTable | None = None, wind: Wind | None = None) -> FloatArray:
        """P_detect of the route in each draw (draw order): the certain radars as in
        ``nominal``, the uncertain ones where the draw put them, seeing what they saw."""
        radars = nominal.radars
        sens = tuple(sensors) if sensors is not None else tuple(Sensor() for _ in radars)
        base = route_detection(polyline_xy_m, nominal, speed_mps=speed_mps, sensors=sens,
                               rcs=rcs, wind=wind)
        unc = self.plan.uncertain_indices
        log_fixed = sum(math.log1p(-p) if p < 1.0 else -math.inf
                        for i, p in enumerate(base.per_radar) if i not in unc)
        rows, cols = self.shape
        cache: dict[float, tuple[Looks, FloatArray, npt.NDArray[np.int64],
                                 npt.NDArray[np.int64]]] = {}
        far: dict[int, FloatArray] = {}
        out = np.empty(self.samples, dtype=np.float64)
        for d, rec in enumerate(self.records):
            log_miss = log_fixed
            for k, i in enumerate(unc):
                s = sens[i]
                if s.scan_period_s not in cache:
                    lk = look_schedule(polyline_xy_m, speed_mps=speed_mps,
                                       scan_period_s=s.scan_period_s, wind=wind)
                    flat = flat_cells(nominal, lk.xy_m)
                    cache[s.scan_period_s] = (lk, nominal.altitude_at(lk.xy_m[:, 0],
                                                                      lk.xy_m[:, 1]),
                                              flat // cols, flat % cols)
                lk, z, row, col = cache[s.scan_period_s]
                if i not in far:  # looks beyond the window: the nominal radar (constant)
                    n = nominal.radars[i]
                    vis_n = (nominal.visible_at(i, row * cols + col)
                             if n.masking else np.ones(len(row), dtype=bool))
                    far[i] = look_pd(lk, z, vis_n, radar_xy_m=(n.x_m, n.y_m),
                                     antenna_alt_m=nominal.antenna_alt_m[i],
                                     range_m=n.range_m, pfa=s.pfa, rcs=rcs)
                r0, r1, c0, c1 = rec.windows[k]
                inside = (row >= r0) & (row <= r1) & (col >= c0) & (col <= c1)
                r = rec.radars[k]
                vis = np.zeros(len(row), dtype=bool)
                vis[inside] = rec.visible_window(k)[row[inside] - r0, col[inside] - c0]
                pd = look_pd(lk, z, vis, radar_xy_m=(r.x_m, r.y_m),
                             antenna_alt_m=rec.antenna_alt_m[k], range_m=r.range_m, pfa=s.pfa,
                             rcs=rcs)
                p = cumulative_probability(np.where(inside, pd, far[i]))
                log_miss += math.log1p(-p) if p < 1.0 else -math.inf
            out[d] = -math.expm1(log_miss)
        return out


def run_draws(plan: DrawPlan, *, grid_key: str, loader: Callable[[str], GridContext],
              runner: Runner | None = None, shape: tuple[int, int],
              on_progress: Callable[[int, int], None] | None = None) -> Ensemble:
    """All ``plan.samples`` draws through ``runner`` (default: this process), each piece on a
    GridContext loaded by ``loader`` (a module-level function, e.g.
    :func:`stealthplan.uncertainty.stage.load_grid`) from ``grid_key`` (a scenario path) where
    it runs, reduced in piece order."""
    from ..distributed import LocalRunner

    run = runner if runner is not None else LocalRunner()
    ens = Ensemble.empty(plan, shape)
    pieces = [(plan, idx) for idx in plan.pieces()]
    for chunk in run.map(compute_draws, pieces, loader=loader, key=grid_key):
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
