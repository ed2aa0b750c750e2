"""Waypoint selection: the fewest samples of the trajectory that keep the tolerance (SPEC
section 6), by an exact dynamic programme over chords, and each waypoint's acceptance radius.

It takes plain arrays (local metres), so it does not depend on how the trajectory is
represented; the terrain/high-risk test of a chord is the trajectory's compiled raster kernel.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from numba import njit

from ..arrays import FloatArray
from ..errors import NoPathError
from ..trajectory.raster import clear_blocks, segment_clear_fast

IntArray = npt.NDArray[np.int64]
SegmentCheck = Callable[[FloatArray, FloatArray], bool]
#: True iff every leg of a polyline (k, 2) would pass the SegmentCheck.
PathCheck = Callable[[FloatArray], bool]

_UNREACHED = np.iinfo(np.int64).max


@njit(cache=True)
def _chord_ok_exact(xy: np.ndarray, i: int, j: int, tol: float) -> bool:
    ax, ay = xy[i, 0], xy[i, 1]
    dx, dy = xy[j, 0] - ax, xy[j, 1] - ay
    L2 = dx * dx + dy * dy
    tol2 = tol * tol
    for k in range(i + 1, j):
        px, py = xy[k, 0] - ax, xy[k, 1] - ay
        t = 0.0
        if L2 > 0.0:
            t = min(1.0, max(0.0, (px * dx + py * dy) / L2))
        ex, ey = px - t * dx, py - t * dy
        if ex * ex + ey * ey > tol2:
            return False
    return True


@njit(cache=True)
def _is_forbidden(keys: np.ndarray, key: int) -> bool:
    if keys.size == 0:
        return False
    lo, hi = 0, keys.size  # np.searchsorted(keys, key), as a loop (see bspline._bisect_right)
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return bool(lo < keys.size and keys[lo] == key)


@njit(cache=True, inline="always")
def _pseudo_angle(x: float, y: float) -> float:
    """A strictly increasing stand-in for atan2(y, x) on (-pi, pi], valued in (-2, 2]
    (the "diamond angle"): rays compare as their angles do, without trigonometry."""
    t = y / (abs(x) + abs(y))
    if x >= 0.0:
        return t
    return (2.0 - t) if y >= 0.0 else (-2.0 - t)


@njit(cache=True)
def _min_hop_dp(
    xy: np.ndarray, tol: float, max_spacing: float, forbidden: np.ndarray,
    passable: np.ndarray, cell: float, margin: float, safe: np.ndarray, b: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact fewest-hop DP over chords (i, j) within ``tol`` of points i..j, length <= spacing.

    For each i the scan keeps the wedge of ray directions from p_i that pass within ``tol``
    of every point seen so far (Chan & Chin 1996): a chord is inside the tolerance iff its
    direction lies in the wedge, as long as no point projects beyond its end; otherwise it is
    checked point by point. The scan stops when the wedge is empty or a point is farther than
    spacing + tol, after which no chord from i can qualify: O(N * reach) in all.
    Directions are measured from the first point's ray in pseudo-angles (monotone in the
    angle; a cone's edges are its axis turned by asin(tol / L), by rotation, not by angle).
    With ``cell > 0`` a chord must also stay clear of impassable cells of ``passable``
    (the compiled segment test of the trajectory), so the answer is minimal among safe chords
    without re-solving.
    """
    n = xy.shape[0]
    dist = np.full(n, _UNREACHED, dtype=np.int64)
    parent = np.full(n, -1, dtype=np.int64)
    dist[0] = 0
    for i in range(n - 1):
        if dist[i] == _UNREACHED:
            continue
        nxt = dist[i] + 1
        xi, yi = xy[i, 0], xy[i, 1]
        have = False
        # the first ray's unit vector (the frame of the pseudo-angles)
        ux = 1.0
        uy = 0.0
        lo = -math.inf
        hi = math.inf
        maxd = 0.0
        for j in range(i + 1, n):
            dx, dy = xy[j, 0] - xi, xy[j, 1] - yi
            L = math.sqrt(dx * dx + dy * dy)
            # the ray in the first ray's frame
            rx = dx * ux + dy * uy
            ry = dy * ux - dx * uy
            if L <= max_spacing and dist[j] > nxt:
                ok = maxd <= tol
                if not ok and L > 0.0:
                    psi = _pseudo_angle(rx, ry)
                    if lo <= psi <= hi:
                        ok = maxd <= L or _chord_ok_exact(xy, i, j, tol)
                if ok and not _is_forbidden(forbidden, i * n + j) and (
                        cell <= 0.0 or segment_clear_fast(passable, safe, b, xi, yi,
                                                          xy[j, 0], xy[j, 1], cell, margin)):
                    dist[j] = nxt
                    parent[j] = i
            if L > tol:
                if L > max_spacing + tol:
                    break
                if not have:
                    have = True
                    ux, uy = dx / L, dy / L
                    rx, ry = L, 0.0
                # the cone of rays within tol of p_j: the ray turned by +-asin(tol / L)
                sa = tol / L
                ca = math.sqrt(1.0 - sa * sa)
                c = _pseudo_angle(rx, ry)
                c_lo = _pseudo_angle(rx * ca + ry * sa, ry * ca - rx * sa)
                c_hi = _pseudo_angle(rx * ca - ry * sa, ry * ca + rx * sa)
                # unwrap across the cut at +-pi: the cone is narrower than a half turn
                if c_lo > c:
                    c_lo -= 4.0
                if c_hi < c:
                    c_hi += 4.0
                lo = max(lo, c_lo)
                hi = min(hi, c_hi)
                if lo > hi:
                    break
            maxd = max(maxd, L)
    return dist, parent


def _backtrack(parent: IntArray, n: int) -> list[int]:
    idx = [n - 1]
    while idx[-1] != 0:
        idx.append(int(parent[idx[-1]]))
    return idx[::-1]


def sample_indices(
    curve_xy_m: npt.ArrayLike,
    *,
    tolerance_m: float,
    max_spacing_m: float,
    segment_ok: SegmentCheck | None = None,
    passable: npt.NDArray[np.bool_] | None = None,
    cell_size_m: float = 0.0,
    margin_m: float = 0.0,
    max_rounds: int = 40,
    path_ok: PathCheck | None = None,
) -> list[int]:
    """Indices into ``curve_xy_m`` of the fewest waypoints (see :func:`sample_waypoints`)."""
    xy = np.ascontiguousarray(np.asarray(curve_xy_m, dtype=np.float64))
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
        raise ValueError(f"curve_xy_m must be (N, 2) with N >= 1, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("curve_xy_m has non-finite coordinates")
    if not (tolerance_m > 0 and max_spacing_m > 0):
        raise ValueError(f"tolerance_m and max_spacing_m must be > 0, got {tolerance_m}, "
                         f"{max_spacing_m}")
    n = xy.shape[0]
    if n == 1:
        return [0]
    steps = np.hypot(*np.diff(xy, axis=0).T)
    if np.any(steps > max_spacing_m):
        k = int(np.argmax(steps > max_spacing_m))
        raise ValueError(f"curve samples {k} and {k + 1} are {steps[k]:.1f} m apart, more than "
                         f"max_spacing_m = {max_spacing_m}")
    forbidden: set[int] = set()
    ok_cache: dict[tuple[int, int], bool] = {}
    if passable is not None and cell_size_m > 0:
        grid = np.ascontiguousarray(passable, dtype=np.bool_)
        cell = float(cell_size_m)
        safe, b = clear_blocks(grid, cell, float(margin_m))
    else:
        grid = np.ones((1, 1), dtype=np.bool_)
        cell = 0.0
        safe, b = np.zeros((0, 0), dtype=np.bool_), 1

    def leg_ok(i: int, j: int) -> bool:
        if segment_ok is None:
            return True
        if (i, j) not in ok_cache:
            ok_cache[(i, j)] = bool(segment_ok(xy[i].copy(), xy[j].copy()))
        return ok_cache[(i, j)]

    def require_adjacent(i: int) -> None:
        if not leg_ok(i, i + 1):
            raise NoPathError(
                f"the trajectory itself fails the terrain/high-risk check between samples {i} "
                f"and {i + 1} at ({xy[i, 0]:.1f}, {xy[i, 1]:.1f}) m")

    idx: list[int] = []
    for _ in range(max_rounds):
        keys = np.array(sorted(forbidden), dtype=np.int64)
        dist, parent = _min_hop_dp(xy, float(tolerance_m), float(max_spacing_m), keys,
                                   grid, cell, float(margin_m), safe, b)
        if dist[n - 1] == _UNREACHED:  # pragma: no cover - adjacent legs are never forbidden
            raise NoPathError("no waypoint sequence passes the terrain/high-risk check")
        idx = _backtrack(parent, n)
        if path_ok is not None and path_ok(xy[np.asarray(idx, dtype=np.intp)]):
            return idx  # all legs at once: the usual case, one call instead of one per leg
        bad = [(a, b) for a, b in zip(idx[:-1], idx[1:], strict=True) if not leg_ok(a, b)]
        if not bad:
            return idx
        for a, b in bad:
            if b == a + 1:
                require_adjacent(a)
            forbidden.add(a * n + b)
    # Still failing after max_rounds re-solves (many near-identical chords clip an obstacle):
    # split the failing legs at their middle sample until every leg passes. Valid, no longer
    # provably minimal.
    out = [idx[0]]
    stack = [(a, b) for a, b in zip(idx[:-1], idx[1:], strict=True)][::-1]
    while stack:
        a, b = stack.pop()
        if leg_ok(a, b):
            out.append(b)
        elif b == a + 1:
            require_adjacent(a)
        else:
            m = (a + b) // 2
            stack.append((m, b))
            stack.append((a, m))
    return out


def sample_waypoints(
    curve_xy_m: npt.ArrayLike,
    *,
    tolerance_m: float,
    max_spacing_m: float,
    segment_ok: SegmentCheck | None = None,
    passable: npt.NDArray[np.bool_] | None = None,
    cell_size_m: float = 0.0,
    margin_m: float = 0.0,
    path_ok: PathCheck | None = None,
) -> FloatArray:
    """The fewest waypoints (a subset of the curve's samples, first and last kept), m.

    ``curve_xy_m`` is (N, 2) dense samples of the spline (local metres, step ~<= 1 m). Every
    leg between consecutive waypoints stays within ``tolerance_m`` of the samples it replaces
    (exact point-to-segment distance; since the curve is continuous from one end of the chord
    to the other, every chord point is then within ``tolerance_m`` of the curve too, up to
    half a sample step), is at most ``max_spacing_m`` long and passes ``segment_ok(a, b)``
    (the caller's terrain + high-risk check).

    Minimality: an exact dynamic programme over all chords (fewest hops in the DAG of valid
    chords; see ``_min_hop_dp``), not a greedy scan, because tolerance validity is not
    monotone (a shorter chord inside a valid one can fail). ``segment_ok`` is a Python
    callable, so it is called lazily: the DP runs, failing legs of its answer are forbidden
    and the DP re-runs, until every leg passes: the result is then minimal over all valid
    chords. After 40 rounds failing legs are bisected instead (valid, not provably minimal).
    Raises :class:`NoPathError` if even adjacent samples fail ``segment_ok``.
    With ``passable`` (the planner's grid, rows north to south) and ``cell_size_m``, chords
    crossing an impassable cell are excluded inside the compiled programme, so
    ``segment_ok`` then only confirms (re-solves become rare); ``margin_m`` widens that test
    to a lateral track margin. ``path_ok(polyline)``, if given, must be True exactly when
    every leg passes ``segment_ok``: it confirms a whole answer in one call.
    """
    xy = np.asarray(curve_xy_m, dtype=np.float64)
    idx = sample_indices(xy, tolerance_m=tolerance_m, max_spacing_m=max_spacing_m,
                         segment_ok=segment_ok, passable=passable, cell_size_m=cell_size_m,
                         margin_m=margin_m, path_ok=path_ok)
    out: FloatArray = xy[np.asarray(idx, dtype=np.intp)].copy()
    return out


def acceptance_radii(
    waypoints_xy_m: npt.ArrayLike,
    *,
    min_turn_radius_m: float,
    min_radius_m: float = 10.0,
    max_radius_m: float = 150.0,
) -> FloatArray:
    """Acceptance radius (MAV_CMD_NAV_WAYPOINT param2, m) of each waypoint for the turn ahead.

    A vehicle turning at radius R through a heading change theta flies the arc tangent to
    both legs; that arc starts R * tan(theta / 2) before the corner, so that is when the
    waypoint should count as reached. The value is clamped to [min_radius_m, max_radius_m]
    (autopilots also switch when the vehicle passes the waypoint, so a small radius on a
    straight leg is safe) and to half of each adjacent leg, so one waypoint's circle never
    swallows its neighbour. The first and last waypoints (no turn ahead) get min_radius_m.
    """
    xy = np.asarray(waypoints_xy_m, dtype=np.float64).reshape(-1, 2)
    m = xy.shape[0]
    radii = np.full(m, float(min_radius_m))
    if m < 2:
        return radii
    legs = np.diff(xy, axis=0)
    leg_len = np.hypot(legs[:, 0], legs[:, 1])
    for k in range(1, m - 1):
        a, b = legs[k - 1], legs[k]
        la, lb = leg_len[k - 1], leg_len[k]
        theta = 0.0
        if la > 0 and lb > 0:
            c = float(np.clip(np.dot(a, b) / (la * lb), -1.0, 1.0))
            theta = math.acos(c)
        lead = min_turn_radius_m * math.tan(min(theta, math.radians(179.0)) / 2.0)
        radii[k] = min(max(lead, min_radius_m), max_radius_m)
    half = 0.5 * leg_len
    radii[:-1] = np.minimum(radii[:-1], half)
    radii[1:] = np.minimum(radii[1:], half)
    out: FloatArray = radii
    return out
