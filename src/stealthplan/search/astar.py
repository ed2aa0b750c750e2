"""The weighted A* search of eq. 10 over the flyable grid (paper section 5.1, Listing 1).

Graph (SPEC section 3): nodes are the passable cells (the caller passes flyable & not
high-risk), 8-connected, with no corner cutting (a diagonal step needs both cells it passes
between). Edge cost, eq. 11 made precise::

    c(a, b) = L * (1 + risk_weight * mean(rho at L/6, L/2, 5L/6))

with rho bilinear between cell centres. On an axis edge the three samples average exactly to
``(rho_a + rho_b) / 2``; on a diagonal edge a -> b with side cells s1, s2 the bilinear weights
along the diagonal are ``(1-t)^2, t(1-t), t(1-t), t^2``, which averaged over t = 1/6, 1/2, 5/6
give ``(35 (rho_a + rho_b) + 19 (rho_s1 + rho_s2)) / 108``. Priority (eq. 10)::

    f(n) = w g(n) + (1 - w) h(n) + node_risk_weight * cell_size_m * rho(n)

with h the straight-line distance to the goal; ``plain_astar`` uses ``f = g + h``. A popped node
is closed and never reopened (Listing 1). The open queue compares f alone, so its behaviour
(ties included) depends only on the outcomes of f comparisons: with ``w = 0.5`` every f is
exactly half the plain-A* f, and the two explore the same nodes in the same order.

The queue loop is compiled with numba: a 4-ary min-heap with lazy deletion, edge costs computed
on the fly from rho (no per-edge arrays), float64 g, and the parent of a cell stored as the
uint8 number of the step that reached it: 13 bytes per cell in all for float32 rho (17 for
float64: the padded working copy of rho keeps its dtype).

Aspect-aware costs (an RCS table, eqs. 2-4): an edge a -> b in step direction k reads, in
place of rho, ``rho_k = sum_i rho_i * sigma(lambda_i, phi_i, 0) / sigma_ref`` at the same
nodes with the same weights, lambda_i the aspect of heading k seen from radar i, phi_i the
line-of-sight elevation (bank 0 on a straight edge). rho_k is computed lazily, once per node
the search touches, eight float32 values (32 bytes) in an array whose untouched pages never
become resident; a node costs one atan2 (two with an elevation column) and eight table
look-ups per visible radar.

One kernel for every edge-cost model (issue 28, issue 23 item 2): rho at the nodes (eq. 11),
the detection hazard at the nodes (the same loop on the hazard grid, mu for lambda), or either
at each edge's heading (an RCS table: ``_node_dirs``). The per-heading arrays are passed as
None for the uniform models and numba prunes those branches before typing, so the uniform
search compiles to the plain loop: bench_one_kernel.py measures it against the two copies it
replaced at a CPU-time ratio of 0.98-1.03 (noise) on 10^6 and 4 x 10^6 cells.

Why one long module: the queue, the kernel and the per-heading pricing are one concept, the
eq. 10 search. The compiled parts are one loop (the heap's sift helpers are inlined into it, and
``_node_dirs`` is the branch numba prunes for the uniform costs); ``search`` and
``aspect_field`` build exactly that loop's argument list; ``edge_costs`` is the vectorised
twin of its eq. 11 costs, kept beside it so that the two are read and changed together; and
``cli/compile_ahead.py`` and numba's on-disk cache name the kernels by this module. The
result type ``GridPath`` is the kernel's path and counts, made typed. A split would put one
argument list or one formula on two sides of a module boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy import ndimage

from ..arrays import BoolArray, FloatArray, lazy_zeros
from ..errors import NoPathError

if TYPE_CHECKING:
    from ..hazard import HazardModel
    from ..radar import RiskField
    from ..rcs import RcsTable

IndexArray = npt.NDArray[np.intp]

#: Forward edge directions of :func:`edge_costs`: east, south, south-east, south-west.
#: Edges are symmetric, so these four cover each undirected edge exactly once.
EDGE_OFFSETS: tuple[tuple[int, int], ...] = ((0, 1), (1, 0), (1, 1), (1, -1))

_SQRT2 = math.sqrt(2.0)
#: Initial open-queue capacity (entries); it doubles as needed. A Dijkstra frontier on a
#: 4000 x 4000 grid peaks near 10^4 entries, so growth is rare.
_HEAP_CAPACITY = 4096


@dataclass(frozen=True, eq=False)
class GridPath:
    """A cell path from start to goal (inclusive) and the search figures (Table 1).

    ``cells`` is (n, 2) row, col; ``xy_m`` the local metres of the cell centres;
    ``explored_nodes`` the nodes removed from the open queue and closed (goal included);
    ``path_cost`` g(goal), the sum of eq. 11 edge costs (m); ``length_m`` the polyline length.
    """

    cells: IndexArray
    xy_m: FloatArray
    explored_nodes: int
    path_cost: float
    length_m: float


# ---------------------------------------------------------------------------------------------
# compiled kernel


# The open queue is a 4-ary min-heap of (f, node) in two arrays, compared on f alone: an
# explicit tie-break key (an insertion counter) made every comparison two-level and cost ~40 %
# of the search time. Ties are still broken deterministically: a heap's layout is a pure
# function of the sequence of operations and of the outcomes of its f comparisons, so equal
# inputs give equal searches, and w = 0.5 (every f exactly half the plain-A* f: scaling by 0.5
# is exact in binary floating point) reproduces plain A* comparison for comparison.


@njit(cache=True, nogil=True, inline="always")
def _sift_up(hk, ht, i, k, t):  # type: ignore[no-untyped-def]
    while i > 0:
        p = (i - 1) >> 2
        pk = hk[p]
        if k < pk:
            hk[i] = pk
            ht[i] = ht[p]
            i = p
        else:
            break
    hk[i] = k
    ht[i] = t


@njit(cache=True, nogil=True, inline="always")
def _pop_root(hk, ht, size):  # type: ignore[no-untyped-def]
    # Remove the root of a 4-ary heap that now holds `size` entries plus the last one at
    # index `size`: walk the hole down to a leaf along the smallest children, then sift the
    # last entry up from there (Floyd's bottom-up variant: fewer comparisons, as the last
    # entry almost always belongs near the bottom).
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        m = c
        mk = hk[c]
        if c + 3 < size:  # the common case: four children, a fixed-trip loop LLVM unrolls
            for j in range(c + 1, c + 4):
                jk = hk[j]
                if jk < mk:
                    m = j
                    mk = jk
        else:
            for j in range(c + 1, size):
                jk = hk[j]
                if jk < mk:
                    m = j
                    mk = jk
        hk[i] = mk
        ht[i] = ht[m]
        i = m
    _sift_up(hk, ht, i, hk[size], ht[size])


@njit(cache=True, nogil=True)
def _grow(hk, ht, size):  # type: ignore[no-untyped-def]
    """The heap's keys and nodes in arrays of twice the capacity (its first ``size``
    entries copied by a loop: a slice copy compiles numba's shape-error message, 1.7 s of a
    first run)."""
    nk = np.empty(2 * hk.shape[0], dtype=np.float64)
    nt = np.empty(2 * ht.shape[0], dtype=np.int32)
    for q in range(size):
        nk[q] = hk[q]
        nt[q] = ht[q]
    return nk, nt


# ---------------------------------------------------------------------------------------------
# aspect-aware edge costs (an RCS table given): the same loop, rho per edge direction

#: Aspect samples per degree of the search's sigma lookup table.
LUT_PER_DEG = 4
_LUT_N = 360 * LUT_PER_DEG
#: Heading of each neighbour step of the kernels, in multiples of 45 deg (math: from east,
#: counter-clockwise): N, E, S, W, NW, NE, SW, SE.
_HEADING_45 = (2, 0, -2, 4, 3, 1, -3, -1)


@njit(cache=True, nogil=True)
def _node_dirs(  # type: ignore[no-untyped-def]
    q, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut, elev_ax, curv, det, dirs, done
):
    """Fill dirs[q, k] = sum_i rho_i(q) sigma(lambda_i, phi_i, 0) / sigma_ref for the eight
    step headings k, once per padded node q (rho_i as radar.accumulate_rho computes it); with
    ``det`` rows (ln pfa, S0, 1 / (v T)) per radar, the detection hazard per metre instead,
    ``sum_i -ln(1 - pfa^(1 / (1 + S0 (R_max / R)^4 sigma / sigma_ref))) / (v T)``."""
    if done[q]:
        return
    done[q] = 1
    r = q // pc - 1
    c = q - (r + 1) * pc - 1
    flat = r * cols + c
    byte = flat >> 3
    bit = 7 - (flat & 7)
    x = (c + 0.5) * cell
    y = (rows - r - 0.5) * cell
    z = alt_scalar if alt.shape[0] == 1 and alt.shape[1] == 1 else alt[r, c]
    acc = np.zeros(8)
    ne = elev_ax.shape[0]
    hazard = det.shape[0] > 0
    for i in range(par.shape[0]):
        if par[i, 5] != 0.0 and ((bits[i, byte] >> bit) & 1) == 0:
            continue
        dx = x - par[i, 0]
        dy = y - par[i, 1]
        dz = z - par[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < 1.0:
            d2 = 1.0
        qq = par[i, 3] * par[i, 3] / d2
        rho_i = par[i, 4] * qq * qq
        # aspect lambda = theta - heading + 180 (eq. 2), on the table's fine aspect samples
        f = (math.degrees(math.atan2(dy, dx)) + 180.0) * LUT_PER_DEG  # in [0, _LUT_N]
        i0 = int(f)
        t = f - i0
        if i0 >= _LUT_N:
            i0 -= _LUT_N
        ie = 0
        we = 0.0
        if ne > 1:
            dh2 = dx * dx + dy * dy
            app = dz - dh2 / curv if curv > 0.0 else dz
            phi = math.degrees(math.atan2(app, math.sqrt(dh2)))
            if phi >= elev_ax[ne - 1]:
                ie = ne - 2
                we = 1.0
            elif phi > elev_ax[0]:
                while elev_ax[ie + 1] < phi:
                    ie += 1
                we = (phi - elev_ax[ie]) / (elev_ax[ie + 1] - elev_ax[ie])
        for k in range(8):
            j = i0 - _HEADING_45[k] * 45 * LUT_PER_DEG  # within one turn of [0, _LUT_N)
            if j < 0:
                j += _LUT_N
            elif j >= _LUT_N:
                j -= _LUT_N
            v = lut[ie, j] * (1.0 - t) + lut[ie, j + 1] * t
            if we != 0.0:
                v = v * (1.0 - we) + (lut[ie + 1, j] * (1.0 - t) + lut[ie + 1, j + 1] * t) * we
            if hazard:
                snr = det[i, 1] * qq * qq * v
                acc[k] += -math.log1p(-math.exp(det[i, 0] / (1.0 + snr))) * det[i, 2]
            else:
                acc[k] += rho_i * v
    for k in range(8):
        dirs[q, k] = acc[k]


@njit(cache=True, nogil=True)
def _expand(  # type: ignore[no-untyped-def]
    g, rp, parent, hk, ht, size, pc, goal, gr, gc, cell, wg, wh, node_c, lam,
    cols, rows, par, bits, alt, alt_scalar, lut, elev_ax, curv, det, dirs, done
):
    """The Listing 1 loop over prepared state, until the goal is closed, the queue runs dry, or
    the heap has no room for another node's eight pushes (the caller then grows it and calls
    again: the heap arrays are never reassigned in here, which keeps the loop lean). An edge
    reads rp at its nodes, or where ``dirs`` is an array, its own heading's value of each
    node (filled lazily by _node_dirs: rho or the detection hazard at that heading). With
    ``dirs`` None, numba prunes the ``dirs is not None`` branches before typing: the uniform
    search compiles to the loop without them (a runtime flag cost it 8-11 %).

    Returns (status, size, explored here, g_goal): status 1 found, 0 exhausted, 2 full.
    """
    cap = hk.shape[0]
    diag = cell * 1.4142135623730951
    # Neighbour order: the four axis steps, then the diagonals (fixed: reproducible searches).
    dr_ = np.array([-1, 0, 1, 0, -1, -1, 1, 1], dtype=np.int64)
    dc_ = np.array([0, 1, 0, -1, -1, 1, -1, 1], dtype=np.int64)
    off = dr_ * pc + dc_
    explored = 0
    ur = 0
    uc = 0
    while size > 0:
        if size + 8 > cap:
            return 2, size, explored, np.inf
        u = np.int64(ht[0])
        size -= 1
        if size > 0:
            _pop_root(hk, ht, size)
        gu = g[u]
        if gu == -np.inf:
            continue  # a stale entry: u was closed through a better one
        g[u] = -np.inf
        explored += 1
        if u == goal:
            return 1, size, explored, gu
        if wh != 0.0:
            ur = u // pc
            uc = u - ur * pc
        ru = np.float64(rp[u])
        if dirs is not None:
            _node_dirs(u, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut, elev_ax,
                       curv, det, dirs, done)
        for k in range(8):
            v = u + off[k]
            gv = g[v]
            if not gv > gu:
                continue  # impassable (0.0), closed (-inf), or no cheaper via u (costs > 0)
            if k >= 4:
                s1 = u + dc_[k]
                s2 = u + dr_[k] * pc
                g1 = g[s1]
                g2 = g[s2]
                if g1 == 0.0 or g2 == 0.0:
                    continue  # a side cell is impassable: no corner cutting
                if dirs is not None:
                    _node_dirs(v, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut,
                               elev_ax, curv, det, dirs, done)
                    _node_dirs(s1, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut,
                               elev_ax, curv, det, dirs, done)
                    _node_dirs(s2, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut,
                               elev_ax, curv, det, dirs, done)
                    mean = 35.0 * (np.float64(dirs[u, k]) + np.float64(dirs[v, k])) + 19.0 * (
                        np.float64(dirs[s1, k]) + np.float64(dirs[s2, k]))
                else:
                    mean = 35.0 * (ru + np.float64(rp[v])) + 19.0 * (
                        np.float64(rp[s1]) + np.float64(rp[s2]))
                cost = diag * (1.0 + lam * (mean / 108.0))
            else:
                if dirs is not None:
                    _node_dirs(v, pc, cols, cell, rows, par, bits, alt, alt_scalar, lut,
                               elev_ax, curv, det, dirs, done)
                    cost = cell * (1.0 + lam * (0.5 * (np.float64(dirs[u, k])
                                                       + np.float64(dirs[v, k]))))
                else:
                    cost = cell * (1.0 + lam * (0.5 * (ru + np.float64(rp[v]))))
            t = gu + cost
            if t < gv:
                g[v] = t
                parent[v] = k  # the step taken; the parent is v - off[k]
                f = wg * t
                if wh != 0.0:
                    dr = ur + dr_[k] - gr
                    dc = uc + dc_[k] - gc
                    f += wh * (cell * math.sqrt(float(dr * dr + dc * dc)))
                if node_c != 0.0:
                    f += node_c * np.float64(rp[v])
                _sift_up(hk, ht, size, f, np.int32(v))
                size += 1
    return 0, size, explored, np.inf


@njit(cache=True, nogil=True)
def _astar_kernel(  # type: ignore[no-untyped-def]
    passable, rho, g, rp, rows, cols, cell, start, goal, wg, wh, node_c, lam, cap,
    par, bits, alt, alt_scalar, lut, elev_ax, curv, det, dirs, done
):
    """Listing 1 on the flat grid, one kernel for every edge-cost model: rho (or the hazard)
    at the nodes (``dirs``, ``done`` None), or each edge at its heading (par ... det: an
    AspectField; ``dirs`` (padded nodes x 8, float32) and ``done`` (uint8) its per-node
    cache, allocated by the caller and touched lazily). ``g`` (float64) and ``rp`` (rho's
    dtype) are the padded grid's zeros, allocated by the caller (``arrays.lazy_zeros``:
    resident only where written; numba's zeros write every page).
    Returns (found, explored, g_goal, path as flat indices, nodes whose headings were priced).

    ``cap`` is the heap's initial capacity; it doubles whenever it runs short.
    """
    # Work on a grid padded by one impassable cell all round: no bounds checks per neighbour.
    pc = cols + 2
    n = (rows + 2) * pc
    # One array holds g and the node state, so the inner loop needs a single load per
    # neighbour: 0.0 = impassable (no tentative g is 0: every edge costs > 0, and the start,
    # the one node at 0, is closed before any node expands), +inf = not reached yet, -inf =
    # closed (never improvable), else the tentative g of an open node. Zeros, not a NaN
    # fill: lazily resident zeros, so on a corridor's bounding box (search/levels.py) only
    # the pages of its passable cells become resident.
    for r in range(rows):
        for c in range(cols):
            if passable[r * cols + c]:
                q = (r + 1) * pc + c + 1
                g[q] = np.inf
                rp[q] = rho[r * cols + c]
    parent = np.empty(n, dtype=np.uint8)
    gr = goal // cols + 1
    gc = goal % cols + 1
    s0 = (start // cols + 1) * pc + start % cols + 1
    g0 = gr * pc + gc

    hk = np.empty(cap, dtype=np.float64)
    ht = np.empty(cap, dtype=np.int32)
    g[s0] = 0.0
    f0 = 0.0
    if wh != 0.0:
        sr = s0 // pc
        f0 += wh * (cell * math.sqrt(float((sr - gr) ** 2 + (s0 - sr * pc - gc) ** 2)))
    if node_c != 0.0:
        f0 += node_c * np.float64(rp[s0])
    hk[0] = f0
    ht[0] = s0
    size = np.int64(1)  # not a literal 1: _expand compiles once, not once more for it
    explored = 0
    while True:
        status, size, done_n, g_goal = _expand(
            g, rp, parent, hk, ht, size, pc, g0, gr, gc, cell, wg, wh, node_c, lam,
            cols, rows, par, bits, alt, alt_scalar, lut, elev_ax, curv, det, dirs, done
        )
        explored += done_n
        if status != 2:
            break
        hk, ht = _grow(hk, ht, size)
    evaluated = 0
    if done is not None:
        for q in range(n):
            evaluated += done[q]
    if status == 0:
        return False, explored, np.inf, np.empty(0, dtype=np.int64), evaluated
    off = np.array([-1, 0, 1, 0, -1, -1, 1, 1], dtype=np.int64) * pc + np.array(
        [0, 1, 0, -1, -1, 1, -1, 1], dtype=np.int64
    )
    m = 1
    p = g0
    while p != s0:
        p -= off[parent[p]]
        m += 1
    path = np.empty(m, dtype=np.int64)
    p = g0
    for i in range(m - 1, -1, -1):
        # back to the caller's unpadded flat index
        path[i] = (p // pc - 1) * cols + (p % pc - 1)
        if i > 0:
            p -= off[parent[p]]
    return True, explored, g_goal, path, evaluated


@njit(cache=True, nogil=True)
def _first_bad_rho(passable, rho):  # type: ignore[no-untyped-def]
    # -1 if rho is finite and >= 0 on every passable cell, else the first offending index.
    for i in range(passable.size):
        if passable[i]:
            r = np.float64(rho[i])
            if not (r >= 0.0 and r < np.inf):
                return i
    return -1


# ---------------------------------------------------------------------------------------------
# public API


@dataclass(frozen=True, eq=False)
class AspectField:
    """What the aspect-aware search reads to price an edge at its heading (eqs. 2-4).

    Per radar (rows of ``radar_par``: x, y, antenna altitude, R_max, alpha, masking) rho_i is
    computed at the node as ``radar.risk_field`` does (with its V_i bits) and scaled by
    ``lut[ie, j] = sigma(j / LUT_PER_DEG deg, elevation_deg[ie], 0) / sigma_ref``: aspects on
    a quarter-degree grid (linear between, exact for tables on quarter degrees), the table's
    own elevation rows (linear between, as the table interpolates). Bank is 0: every edge
    is straight. ``curvature_m`` is 2 k R of the 4/3-earth elevation (0: flat).
    ``detection_par`` (radars x 3: ln pfa, S0, 1 / (v T); empty for the exposure objective)
    prices the edge by the detection hazard per metre at its heading instead (hazard.py).
    """

    radar_par: FloatArray
    visible_bits: npt.NDArray[np.uint8]
    altitude_m: FloatArray
    altitude_scalar_m: float
    lut: FloatArray
    elevation_deg: FloatArray
    curvature_m: float
    detection_par: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))


def aspect_field(risk: RiskField, rcs: RcsTable, *, curvature: bool = True,
                 hazard: HazardModel | None = None) -> AspectField:
    """The :class:`AspectField` of a risk field's radars for an RCS table (with ``hazard``:
    edges priced by the detection hazard, the detection objective)."""
    from ..rcs import EARTH_RADIUS_M, K_FACTOR

    par = np.array([[r.x_m, r.y_m, risk.antenna_alt_m[i], r.range_m, r.weight,
                     float(r.masking)] for i, r in enumerate(risk.radars)],
                   dtype=np.float64).reshape(-1, 6)
    elev = rcs.elevation_deg if rcs.elevation_deg.size else np.zeros(1)
    aspects = np.arange(_LUT_N + 1, dtype=np.float64) / LUT_PER_DEG
    lut = np.stack([rcs.ratio(aspects, 0.0, elevation_deg=e) for e in elev])
    from ..radar import altitude_grid, flight_target

    _, alt_grid, alt_scalar = flight_target(altitude_grid(risk.altitude_m))
    return AspectField(
        radar_par=par, visible_bits=risk.whole_visible_bits(),
        altitude_m=alt_grid, altitude_scalar_m=alt_scalar,
        lut=np.ascontiguousarray(lut), elevation_deg=np.ascontiguousarray(elev, dtype=float),
        curvature_m=2.0 * K_FACTOR * EARTH_RADIUS_M if curvature else 0.0,
        detection_par=hazard.columns() if hazard is not None else np.zeros((0, 3)))


#: The arrays the one kernel reads for aspect-aware costs, empty: the uniform edge cost (rho,
#: or the hazard, at the nodes) passes these, so both models share one compiled kernel.
_UNIFORM = AspectField(
    radar_par=np.zeros((0, 6)), visible_bits=np.zeros((0, 1), dtype=np.uint8),
    altitude_m=np.zeros((1, 1)), altitude_scalar_m=0.0, lut=np.zeros((1, 2)),
    elevation_deg=np.zeros(1), curvature_m=0.0, detection_par=np.zeros((0, 3)))


def _check_cell(name: str, cell: tuple[int, int], passable: BoolArray) -> tuple[int, int]:
    rows, cols = passable.shape
    r, c = int(cell[0]), int(cell[1])
    if not (0 <= r < rows and 0 <= c < cols):
        raise NoPathError(f"{name} cell ({r}, {c}) lies outside the {rows}x{cols} grid")
    if not passable[r, c]:
        raise NoPathError(
            f"{name} cell ({r}, {c}) is not passable (unflyable terrain or high radar risk)"
        )
    return r, c


def cell_centres_m(cells: npt.NDArray[np.integer], rows: int, cell_size_m: float) -> FloatArray:
    """Local x (east) and y (north) of the centres of ``cells`` (row, col) of a grid of
    ``rows`` rows, row 0 the north edge (m), float64."""
    return np.stack([(cells[:, 1] + 0.5) * cell_size_m,
                     (rows - cells[:, 0] - 0.5) * cell_size_m], axis=1).astype(np.float64)


def search(
    passable: BoolArray,
    rho: npt.NDArray[np.floating],
    cell_size_m: float,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    w: float,
    risk_weight: float,
    node_risk_weight: float,
    plain_astar: bool = False,
    aspect: AspectField | None = None,
    goal_region: bool = True,
) -> GridPath:
    """Weighted A* of eq. 10 from ``start`` to ``goal`` (row, col) over the passable cells.

    Edge costs are eq. 11 (m); ``w`` in [0, 1] weighs g against h; ``node_risk_weight`` (beta)
    adds ``beta * cell_size_m * rho(n)`` to f. ``plain_astar`` uses ``f = g + h`` (Table 1's
    "w is not used" row; beta ignored). With ``aspect`` (an RCS table given) each edge's
    rho is each visible radar's rho_i times sigma at the edge's heading relative to that
    radar (mu = 0 on a straight edge), the eq. 11 mean as above; beta's node term keeps the
    field's rho (sigma_ref). Raises :class:`NoPathError` when start or goal is
    outside the grid or not passable, or the goal is unreachable; that message counts the
    goal's region (a label of the whole grid) unless ``goal_region`` is False (the corridor
    search, which widens its corridor and tries again: 0.5 GB and a second on the mosaic).
    """
    passable = np.asarray(passable)
    rho = np.asarray(rho)
    if passable.ndim != 2 or passable.dtype != np.bool_:
        raise ValueError(
            f"passable must be a 2-D bool array, got {passable.dtype} {passable.shape}"
        )
    if rho.shape != passable.shape:
        raise ValueError(f"rho shape {rho.shape} differs from passable shape {passable.shape}")
    if rho.dtype not in (np.float32, np.float64):
        rho = rho.astype(np.float64)
    if not (cell_size_m > 0 and math.isfinite(cell_size_m)):
        raise ValueError(f"invalid value for 'cell_size_m'; must be > 0, got {cell_size_m}")
    if not (0.0 <= w <= 1.0):
        raise ValueError(f"invalid value for 'w'; must be in [0, 1], got {w}")
    if not (risk_weight >= 0 and math.isfinite(risk_weight)):
        raise ValueError(f"invalid value for 'risk_weight'; must be >= 0, got {risk_weight}")
    if not (node_risk_weight >= 0 and math.isfinite(node_risk_weight)):
        raise ValueError(
            f"invalid value for 'node_risk_weight'; must be >= 0, got {node_risk_weight}"
        )
    rows, cols = passable.shape
    if (rows + 2) * (cols + 2) >= 2**31:
        raise ValueError(f"grid of {rows}x{cols} cells exceeds the int32 node index range")
    sr, sc = _check_cell("start", start, passable)
    gr, gc = _check_cell("goal", goal, passable)

    flat_pass = np.ascontiguousarray(passable).reshape(-1).view(np.uint8)
    flat_rho = np.ascontiguousarray(rho).reshape(-1)
    bad = int(_first_bad_rho(flat_pass, flat_rho))
    if bad >= 0:
        raise ValueError(
            f"rho must be finite and >= 0 on passable cells; cell {divmod(bad, cols)} "
            f"has {flat_rho[bad]}"
        )

    if plain_astar:
        wg, wh, node_c = 1.0, 1.0, 0.0
    else:
        wg, wh, node_c = float(w), 1.0 - float(w), float(node_risk_weight) * float(cell_size_m)
    s_flat = sr * cols + sc
    g_flat = gr * cols + gc
    model = aspect if aspect is not None else _UNIFORM
    dirs = done = None
    n_pad = (rows + 2) * (cols + 2)
    if aspect is not None:
        if aspect.visible_bits.shape[1] * 8 < rows * cols:
            raise ValueError("aspect field's visibility bits do not cover the grid")
        # touched lazily: only the pages of nodes the search reaches become resident
        dirs = lazy_zeros((n_pad, 8), dtype=np.float32)
        done = lazy_zeros(n_pad, dtype=np.uint8)
    found, explored, cost, flat_path, _ = _astar_kernel(
        flat_pass, flat_rho, lazy_zeros(n_pad), lazy_zeros(n_pad, dtype=flat_rho.dtype), rows,
        cols, float(cell_size_m), s_flat, g_flat, wg, wh, node_c, float(risk_weight),
        _HEAP_CAPACITY,
        model.radar_par, model.visible_bits, model.altitude_m, model.altitude_scalar_m,
        model.lut, model.elevation_deg, model.curvature_m, model.detection_par, dirs, done,
    )
    if not found:
        # The search exhausted the start's component, so `explored` is its exact size. Without
        # corner cutting a diagonal step joins cells already joined through its two side cells,
        # so the graph's components are exactly the 4-connected ones that ndimage labels.
        if not goal_region:
            raise NoPathError(f"goal ({gr}, {gc}) unreachable from start ({sr}, {sc}): the "
                              f"start's connected region of {int(explored)} passable cells "
                              "does not contain it")
        labels, _ = ndimage.label(passable)
        size = int(np.count_nonzero(labels == labels[gr, gc]))
        raise NoPathError(
            f"goal ({gr}, {gc}) unreachable from start ({sr}, {sc}): the start's connected "
            f"region of {int(explored)} passable cells does not contain it (the goal's region "
            f"has {size})"
        )
    r_idx, c_idx = np.divmod(flat_path, cols)
    cells = np.stack([r_idx, c_idx], axis=1).astype(np.intp)
    xy = cell_centres_m(cells, rows, cell_size_m)
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    return GridPath(
        cells=cells, xy_m=xy, explored_nodes=int(explored), path_cost=float(cost),
        length_m=length,
    )


def edge_costs(
    rho: npt.NDArray[np.floating],
    passable: BoolArray,
    cell_size_m: float,
    *,
    risk_weight: float,
) -> FloatArray:
    """Eq. 11 edge costs (m) of every forward edge, vectorised (for tests and checks).

    Returns a (4, rows, cols) float64 array: entry [k, i, j] is the cost of the edge from
    (i, j) to (i, j) + ``EDGE_OFFSETS[k]``, inf where that edge does not exist (an endpoint
    off-grid or impassable, or a diagonal that would cut a corner).
    """
    r = np.asarray(rho, dtype=np.float64)
    p = np.asarray(passable, dtype=np.bool_)
    if r.shape != p.shape or r.ndim != 2:
        raise ValueError(f"rho shape {r.shape} differs from passable shape {p.shape}")
    rows, cols = p.shape
    out = np.full((4, rows, cols), np.inf)
    c = float(cell_size_m)
    lam = float(risk_weight)
    # east: (i, j) -> (i, j+1)
    ok = p[:, :-1] & p[:, 1:]
    cost = c * (1.0 + lam * (0.5 * (r[:, :-1] + r[:, 1:])))
    out[0, :, :-1] = np.where(ok, cost, np.inf)
    # south: (i, j) -> (i+1, j)
    ok = p[:-1, :] & p[1:, :]
    cost = c * (1.0 + lam * (0.5 * (r[:-1, :] + r[1:, :])))
    out[1, :-1, :] = np.where(ok, cost, np.inf)
    d = c * _SQRT2
    # south-east: (i, j) -> (i+1, j+1); sides (i, j+1), (i+1, j)
    a, b, s1, s2 = r[:-1, :-1], r[1:, 1:], r[:-1, 1:], r[1:, :-1]
    ok = p[:-1, :-1] & p[1:, 1:] & p[:-1, 1:] & p[1:, :-1]
    cost = d * (1.0 + lam * ((35.0 * (a + b) + 19.0 * (s1 + s2)) / 108.0))
    out[2, :-1, :-1] = np.where(ok, cost, np.inf)
    # south-west: (i, j) -> (i+1, j-1); sides (i, j-1), (i+1, j)
    a, b, s1, s2 = r[:-1, 1:], r[1:, :-1], r[:-1, :-1], r[1:, 1:]
    ok = p[:-1, 1:] & p[1:, :-1] & p[:-1, :-1] & p[1:, 1:]
    cost = d * (1.0 + lam * ((35.0 * (a + b) + 19.0 * (s1 + s2)) / 108.0))
    out[3, :-1, 1:] = np.where(ok, cost, np.inf)
    return out
