"""Plane geometry written out by hand, exactly (``fractions.Fraction`` of the float
coordinates, so every predicate is the true answer for the polygon as given), for the fence
tests to check the library's float kernels against. Slow and plain on purpose; nothing here
comes from ``stealthplan.mission``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
import numpy.typing as npt

Point = tuple[Fraction, Fraction]


def exact(points: npt.ArrayLike) -> list[Point]:
    """The points as exact rationals (a float is a rational: no rounding)."""
    return [(Fraction(float(x)), Fraction(float(y))) for x, y in np.asarray(points, dtype=float)]


def orient(a: Point, b: Point, c: Point) -> int:
    """Sign of the cross product (b - a) x (c - a): 1 left turn, -1 right, 0 collinear."""
    v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return (v > 0) - (v < 0)


def _on_box(a: Point, b: Point, p: Point) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def on_segment(a: Point, b: Point, p: Point) -> bool:
    """p lies on the closed segment ab."""
    return orient(a, b, p) == 0 and _on_box(a, b, p)


def segments_meet(a: Point, b: Point, c: Point, d: Point) -> bool:
    """The closed segments ab and cd share a point (touching and overlapping count)."""
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 != o2 and o3 != o4:
        return True
    return ((o1 == 0 and _on_box(a, b, c)) or (o2 == 0 and _on_box(a, b, d))
            or (o3 == 0 and _on_box(c, d, a)) or (o4 == 0 and _on_box(c, d, b)))


def is_simple(poly: Sequence[Point]) -> bool:
    """No two non-adjacent edges of the closed polygon share a point (edge i runs from
    vertex i to vertex i + 1; edges i and i +- 1 are adjacent)."""
    n = len(poly)
    edges = [(poly[i], poly[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through vertex 0
            if segments_meet(*edges[i], *edges[j]):
                return False
    return True


def on_boundary(poly: Sequence[Point], p: Point) -> bool:
    n = len(poly)
    return any(on_segment(poly[i], poly[(i + 1) % n], p) for i in range(n))


def strictly_inside(poly: Sequence[Point], p: Point) -> bool:
    """Even-odd ray casting (a ray toward +x, the half-open rule for vertices on it); a
    point on the boundary is not strictly inside."""
    if on_boundary(poly, p):
        return False
    inside = False
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (a[1] > p[1]) != (b[1] > p[1]):
            x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if x > p[0]:
                inside = not inside
    return inside


def square_edges(lo: Point, c: Fraction) -> list[tuple[Point, Point]]:
    x, y = lo
    q = [(x, y), (x + c, y), (x + c, y + c), (x, y + c)]
    return [(q[k], q[(k + 1) % 4]) for k in range(4)]


def contains_squares(poly: Sequence[Point], los: Sequence[Point], c: float, *,
                     grow: Fraction = Fraction(0)) -> bool:
    """Every closed square [lo, lo + c]^2 lies in the open interior of ``poly`` (simple):
    no polygon edge meets the square (its sides, or a vertex inside it) and one corner is
    strictly inside. ``grow`` widens each square by that much on every side."""
    cc = Fraction(float(c)) + 2 * grow
    n = len(poly)
    for lo0 in los:
        lo = (lo0[0] - grow, lo0[1] - grow)
        sides = square_edges(lo, cc)
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            if any(segments_meet(a, b, *s) for s in sides):
                return False
            if lo[0] <= a[0] <= lo[0] + cc and lo[1] <= a[1] <= lo[1] + cc:
                return False
        if not strictly_inside(poly, lo):
            return False
    return True


def clear_of(poly: Sequence[Point], path: Sequence[Point]) -> bool:
    """The open polyline ``path`` (2 points or more) neither enters nor touches ``poly``: no
    path segment meets an edge, and no path vertex is inside."""
    n = len(poly)
    for k in range(len(path) - 1):
        for i in range(n):
            if segments_meet(path[k], path[k + 1], poly[i], poly[(i + 1) % n]):
                return False
    return not any(strictly_inside(poly, p) for p in path)


def line_distance(a: npt.ArrayLike, b: npt.ArrayLike, p: npt.ArrayLike) -> float:
    """Distance of p from the line through a and b (from a itself if a == b)."""
    ax, ay = map(float, a)
    bx, by = map(float, b)
    px, py = map(float, p)
    sx, sy = bx - ax, by - ay
    L = math.hypot(sx, sy)
    if L == 0.0:
        return math.hypot(px - ax, py - ay)
    return abs(sx * (py - ay) - sy * (px - ax)) / L


def douglas_peucker_ring(ring: npt.ArrayLike, tol: float) -> list[int]:
    """Indices kept by Douglas-Peucker on a closed ring of more than 3 points, recursively:
    the ring is split at the vertex farthest from vertex 0 (the first one at the maximum)
    into the chains 0..far and far..n-1, 0; on a chain a..b the interior vertex farthest
    from the line a-b (the first at the maximum) is kept, and both halves simplified, when
    its distance exceeds ``tol``."""
    p = np.asarray(ring, dtype=float)
    n = len(p)
    if n <= 3:
        return list(range(n))
    d0 = [math.hypot(p[i, 0] - p[0, 0], p[i, 1] - p[0, 1]) for i in range(n)]
    far = max(range(n), key=lambda i: (d0[i], -i))

    def chain(idx: list[int]) -> list[int]:
        if len(idx) <= 2:
            return idx
        a, b = p[idx[0]], p[idx[-1]]
        dist = [line_distance(a, b, p[i]) for i in idx[1:-1]]
        best = max(range(len(dist)), key=lambda k: (dist[k], -k))
        if not dist[best] > tol:
            return [idx[0], idx[-1]]
        left = chain(idx[: best + 2])
        return left + chain(idx[best + 1:])[1:]

    first = chain(list(range(far + 1)))
    second = chain([*range(far, n), 0])
    return first + second[1:-1]
