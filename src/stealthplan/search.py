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
is closed and never reopened (Listing 1); ties in f are broken by insertion order, so the
queue's behaviour depends only on the order of f values: with ``w = 0.5`` every f is exactly
half the plain-A* f, and the two explore the same nodes.

The queue loop is compiled with numba: a 4-ary min-heap with lazy deletion, edge costs computed
on the fly from rho (no per-edge arrays), int32 parents, float64 g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from .errors import NoPathError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IndexArray = npt.NDArray[np.intp]

#: Forward edge directions of :func:`edge_costs`: east, south, south-east, south-west.
#: Edges are symmetric, so these four cover each undirected edge exactly once.
EDGE_OFFSETS: tuple[tuple[int, int], ...] = ((0, 1), (1, 0), (1, 1), (1, -1))

_SQRT2 = math.sqrt(2.0)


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


@njit(cache=True, nogil=True)
def _sift_up(hk, hs, hn, i, k, s, v):  # type: ignore[no-untyped-def]
    while i > 0:
        p = (i - 1) >> 2
        pk = hk[p]
        if k < pk or (k == pk and s < hs[p]):
            hk[i] = pk
            hs[i] = hs[p]
            hn[i] = hn[p]
            i = p
        else:
            break
    hk[i] = k
    hs[i] = s
    hn[i] = v


@njit(cache=True, nogil=True)
def _sift_down(hk, hs, hn, size, k, s, v):  # type: ignore[no-untyped-def]
    # Place (k, s, v) starting from the root hole of a heap of `size` entries.
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        m = c
        mk = hk[c]
        ms = hs[c]
        end = min(c + 4, size)
        for j in range(c + 1, end):
            jk = hk[j]
            if jk < mk or (jk == mk and hs[j] < ms):
                m = j
                mk = jk
                ms = hs[j]
        if mk < k or (mk == k and ms < s):
            hk[i] = mk
            hs[i] = ms
            hn[i] = hn[m]
            i = m
        else:
            break
    hk[i] = k
    hs[i] = s
    hn[i] = v


@njit(cache=True, nogil=True)
def _astar_kernel(  # type: ignore[no-untyped-def]
    passable, rho, rows, cols, cell, start, goal, wg, wh, node_c, lam
):
    """Listing 1 on the flat grid. Returns (found, explored, g_goal, path as flat indices)."""
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int32)
    closed = np.zeros(n, dtype=np.uint8)
    cap = 4096
    hk = np.empty(cap, dtype=np.float64)
    hs = np.empty(cap, dtype=np.int64)
    hn = np.empty(cap, dtype=np.int32)
    gr = goal // cols
    gc = goal - gr * cols
    diag = cell * 1.4142135623730951
    # Neighbour order: the four axis steps, then the diagonals (fixed: reproducible searches).
    dr_ = np.array([-1, 0, 1, 0, -1, -1, 1, 1], dtype=np.int64)
    dc_ = np.array([0, 1, 0, -1, -1, 1, -1, 1], dtype=np.int64)

    g[start] = 0.0
    sr = start // cols
    f0 = 0.0
    if wh != 0.0:
        f0 += wh * (cell * math.sqrt(float((sr - gr) ** 2 + (start - sr * cols - gc) ** 2)))
    if node_c != 0.0:
        f0 += node_c * np.float64(rho[start])
    hk[0] = f0
    hs[0] = 0
    hn[0] = start
    size = 1
    seq = 1
    explored = 0
    found = False
    while size > 0:
        u = np.int64(hn[0])
        size -= 1
        if size > 0:
            _sift_down(hk, hs, hn, size, hk[size], hs[size], hn[size])
        if closed[u]:
            continue  # a stale entry: u was closed through a better one
        closed[u] = 1
        explored += 1
        if u == goal:
            found = True
            break
        ur = u // cols
        uc = u - ur * cols
        gu = g[u]
        ru = np.float64(rho[u])
        for k in range(8):
            vr = ur + dr_[k]
            vc = uc + dc_[k]
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                continue
            v = vr * cols + vc
            if not passable[v] or closed[v]:
                continue
            if k >= 4:
                s1 = ur * cols + vc
                s2 = vr * cols + uc
                if not passable[s1] or not passable[s2]:
                    continue  # no corner cutting
                rv = np.float64(rho[v])
                mean = 35.0 * (ru + rv) + 19.0 * (np.float64(rho[s1]) + np.float64(rho[s2]))
                cost = diag * (1.0 + lam * (mean / 108.0))
            else:
                cost = cell * (1.0 + lam * (0.5 * (ru + np.float64(rho[v]))))
            t = gu + cost
            if t < g[v]:
                g[v] = t
                parent[v] = u
                f = wg * t
                if wh != 0.0:
                    f += wh * (cell * math.sqrt(float((vr - gr) ** 2 + (vc - gc) ** 2)))
                if node_c != 0.0:
                    f += node_c * np.float64(rho[v])
                if size == cap:
                    cap *= 2
                    nk = np.empty(cap, dtype=np.float64)
                    ns = np.empty(cap, dtype=np.int64)
                    nn = np.empty(cap, dtype=np.int32)
                    nk[:size] = hk[:size]
                    ns[:size] = hs[:size]
                    nn[:size] = hn[:size]
                    hk = nk
                    hs = ns
                    hn = nn
                _sift_up(hk, hs, hn, size, f, seq, np.int32(v))
                size += 1
                seq += 1
    if not found:
        return False, explored, np.inf, np.empty(0, dtype=np.int64)
    m = 1
    p = goal
    while p != start:
        p = np.int64(parent[p])
        m += 1
    path = np.empty(m, dtype=np.int64)
    p = goal
    for i in range(m - 1, -1, -1):
        path[i] = p
        p = np.int64(parent[p])
    return True, explored, g[goal], path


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
) -> GridPath:
    """Weighted A* of eq. 10 from ``start`` to ``goal`` (row, col) over the passable cells.

    Edge costs are eq. 11 (m); ``w`` in [0, 1] weighs g against h; ``node_risk_weight`` (beta)
    adds ``beta * cell_size_m * rho(n)`` to f. ``plain_astar`` uses ``f = g + h`` (Table 1's
    "w is not used" row; beta ignored). Raises :class:`NoPathError` when start or goal is
    outside the grid or not passable, or the goal is unreachable.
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
    if rows * cols >= 2**31:
        raise ValueError(f"grid of {rows}x{cols} cells exceeds the int32 parent index range")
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
    found, explored, cost, flat_path = _astar_kernel(
        flat_pass, flat_rho, rows, cols, float(cell_size_m), s_flat, g_flat,
        wg, wh, node_c, float(risk_weight),
    )
    if not found:
        # The search exhausted the start's component, so `explored` is its exact size.
        raise NoPathError(
            f"goal ({gr}, {gc}) unreachable from start ({sr}, {sc}): the start's connected "
            f"region of {int(explored)} passable cells does not contain it"
        )
    r_idx, c_idx = np.divmod(flat_path, cols)
    cells = np.stack([r_idx, c_idx], axis=1).astype(np.intp)
    xy = np.stack(
        [(c_idx + 0.5) * cell_size_m, (rows - r_idx - 0.5) * cell_size_m], axis=1
    ).astype(np.float64)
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
