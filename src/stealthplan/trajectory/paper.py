"""The paper's own trajectory (section 5.2, eqs. 11-12, Listing 2), under each of its
readings: method "paper".

Section 5.2, step by step, and where the text leaves a choice:

1. *"We begin by splitting each edge of the path into three segments, each one described by
   a different B-spline curve."* Which path's edges: the grid path has an edge per cell,
   which would put two knots in every cell (thousands of control points), against *"only a
   few control points"* and Figure 10's few long strokes. We take the edges of the
   line-of-sight (string-pulled) path, ``shortcut_path``: the straight segments the grid path
   reduces to (Figure 9: *"straight line segments"* between the nodes). Each edge a -> b
   gets two *middle knots*, at its thirds.
2. *"The goal now is to find the (x, y) locations which minimize the exposure to the enemy
   radar for the middle knots. We apply the graph search algorithm to look for the middle
   knots with minimal risk cost for each edge of the path."* The graph: layers of
   candidates, one layer per knot in route order; the path's vertices are one fixed
   candidate each (the start and the goal are fixed, *"An initial spline knot is fixed at
   the UAV starting location"*), a middle knot's candidates lie on the normal through its
   third point. How many candidates: the paper is silent; we offer the grid's own
   resolution, ``k`` whole cells either side for ``k = 0 .. MAX_OFFSET_CELLS`` but never
   more than L/6 (a knot stays nearer its own third than the next), so at most 9 per knot.
   An arc of the graph joins candidates of consecutive layers whose straight segment stays
   over passable cells; its cost is eq. 11 on that segment, ``L (1 + lambda mean rho(L/6,
   L/2, 5L/6))`` (the edge cost the search used, SPEC section 3; with an RCS table each
   radar's rho is scaled by sigma at the segment's heading, mu = 0). The least-cost path
   through the layers (a DP over a layered DAG: Dijkstra's answer on this graph) gives the
   knots.
3. The curve, by the reading (:class:`PaperReading`, the ``paper_*`` keys of
   ``[trajectory]``; every option below cites the sentence it reads):

   - ``paper_fit = "interpolate"``: *"We determine the interpolating curve ... The
     interpolation problem is solved by assuming p = 3, which produces the C^2 cubic spline"*
     and *"the unknown variables p_j are n + 3"*: the points Q_0..Q_n get parameters
     u_hat_j, the eq. 12 knot vector (end multiplicity four, n + 7 knots), and the n + 3
     control points solve the n + 1 interpolation conditions plus two end tangents
     (*"based on tangent vectors"*): C'(u_hat_0) = (Q_1 - Q_0) / (u_hat_1 - u_hat_0) and
     C'(u_hat_n) = (Q_n - Q_{n-1}) / (u_hat_n - u_hat_{n-1}). This is exactly scipy's
     ``make_interp_spline(u_hat, Q, k=3, bc_type=([(1, D_0)], [(1, D_n)]))`` (the tests
     compare). ``paper_fit = "approximate"``: the abstract's *"the generated path is
     represented with a set of low-radar risk waypoints being the coordinates of its control
     points"* and *"The radar-aware path planner is then approximated using cubic
     B-splines"*, and Listing 2, which keeps the located points in ``m_points`` *"to store
     control points"* and blends them with its uniform matrix: the located points are the
     control points of the clamped cubic B-spline on the eq. 12 knots with u_hat_j = j.
   - ``paper_parametrization`` (interpolation): eq. 12 takes *"The parameters u_hat_k"*
     without saying how they are chosen. ``"uniform"``: u_hat_j = j, the spans Listing 2's
     matrix evaluates (``t in [0, 1]`` per span). ``"chord"``: u_hat_j - u_hat_{j-1} =
     |Q_j - Q_{j-1}| (m), the usual choice for interpolation (Piegl & Tiller,
     *The NURBS Book*, eq. 9.5). ``"centripetal"``: the square root of that (Lee 1989).
     With ``"approximate"`` the parameter plays no part (the row says null).
   - ``paper_vertices``: *"We begin by splitting each edge of the path into three segments,
     each one described by a different B-spline curve"* and *"look for the middle knots"*:
     true, the curve is fitted to the vertices and the middle knots; false, to *"An initial
     spline knot ... at the UAV starting location"*, the middle knots and the goal only
     (the vertices are where the three segments of consecutive edges meet; the knots that
     were searched for are the middle ones). The search is the same either way.
   - ``paper_smoothing_knots``: *"Note that some experimentally defined knots are added by
     the algorithm in order to smoothen the spline curve."* The paper does not say which;
     our rule (:func:`smoothing_rounds`): while the check fails, for each violation take the
     parameter span that holds it and its two neighbours (spans between consecutive fitted
     points for interpolation, control legs of the span for approximation), and add the
     midpoint of the longest of them as a new point; at most ``SMOOTHING_ROUNDS`` rounds.
     Halving the longest neighbour evens out the spacing, which is what the near-cusps of a
     uniform parameter over unequal spacing need (docs/paper-readings.md).
   - The start tangent: *"An initial spline knot is fixed at the UAV starting location"*;
     where the aircraft's heading is known (a re-plan), ``start_heading_rad`` turns the
     start tangent onto it (interpolation: D_0 along the heading with the same length;
     approximation: a control point added a third of the first leg along the heading).
   - *"the final spline knot is fixed at the first edge of the path"*: read literally it
     would end the curve on the first edge, short of the goal; we read "first" as the
     path's first (the goal) end as the graph search returns it, i.e. the last knot is
     the goal. Listed as a departure.

   The curve is evaluated by :class:`Trajectory`: Listing 2's matrix on uniform spans, Cox-de
   Boor elsewhere.
4. *"it is not possible to obtain a path with sharp corners that is not flyable"*: C^2 is
   not a turn-radius bound, so the curve is checked like the default method's
   (``check_flyable``: turn radius, terrain, high risk, track margin) and reported as it
   is; the pipeline refuses to export an unflyable one (exit 3 with the violation).

Where this departs from the paper: eq. 11's ``alpha_j / d^4`` is our normalised rho (SPEC
section 3: terrain-masked, ``(R_max / R)^4``), plus the length term of the search's edge cost
so that the knots do not run off sideways for free; the smoothing-knot rule is ours. The
default reading (:class:`PaperReading`: interpolation, chord-length u_hat, start, middle
knots and goal, no smoothing knots) is the one that flies most often on the random set of
docs/paper-readings.md, which lists every departure and every reading's figures.

Why one module past 500 lines: it is the paper's section 5 as one method, Listing 2 from the
contour's vertices to the fitted curve (eqs. 11-12, the knot search, the readings); each
step is a short function a reader follows in the paper's order, and it is the comparison
baseline that must stay recognisable as the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy.linalg import solve_banded

from ..arrays import BoolArray, FloatArray
from ..envelope import FlightEnvelope
from ..errors import NoPathError
from ..radar import RiskField
from ..rcs import RcsTable, radar_sigma_ratio
from ..scenario.spec import PAPER_PARAMETRIZATIONS, PaperParametrization, PaperReading
from ..terrain import Terrain
from .bspline import Trajectory, basis_derivatives, clamped_knots
from .fair import TrajectoryReport, trajectory_report
from .flyability import Violation, check_flyable, default_step_m
from .shortcut import shortcut_path

#: Candidates either side of a third point, in whole cells (never beyond L/6).
MAX_OFFSET_CELLS = 4
METHOD = "paper"


@dataclass(frozen=True, eq=False)
class PaperTrajectory:
    """The section 5.2 curve and what it was made from.

    ``edges_xy_m`` the string-pulled path's vertices, ``knots_xy_m`` the located knots
    (vertex, two middle knots, vertex, ...: the graph search's result), ``violations`` what
    check_flyable found (empty when flyable), ``knot_cost`` the eq. 11 cost of the knot
    polyline (m), ``reading`` the reading, ``fit_points_xy_m`` the points the curve
    interpolates (or its control points, for ``"approximate"``, less a heading point),
    smoothing knots included, ``fit_params`` their u_hat, ``smoothing_knots`` how many were
    added.
    """

    trajectory: Trajectory
    report: TrajectoryReport
    edges_xy_m: FloatArray
    knots_xy_m: FloatArray
    violations: list[Violation]
    knot_cost: float
    reading: PaperReading = PaperReading()
    fit_points_xy_m: FloatArray | None = None
    fit_params: FloatArray | None = None
    smoothing_knots: int = 0

    @property
    def flyable(self) -> bool:
        return not self.violations


# ---------------------------------------------------------------------------------------------
# the graph search of the middle knots


@njit(cache=True, nogil=True)
def _segments_clear(passable, ax, ay, bx, by, cell, out):  # type: ignore[no-untyped-def]
    """out[k]: every cell within 1/16 cell of segment k is passable (1/8-cell steps)."""
    rows, cols = passable.shape
    h = cell / 16.0
    for k in range(ax.shape[0]):
        length = math.hypot(bx[k] - ax[k], by[k] - ay[k])
        n = max(1, int(math.ceil(length / (cell / 8.0))))
        ok = True
        for i in range(n + 1):
            t = i / n
            x = ax[k] + t * (bx[k] - ax[k])
            y = ay[k] + t * (by[k] - ay[k])
            for ox in (-h, h):
                for oy in (-h, h):
                    r = int(math.floor(rows - (y + oy) / cell))
                    c = int(math.floor((x + ox) / cell))
                    if r < 0 or r >= rows or c < 0 or c >= cols or not passable[r, c]:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        out[k] = ok


def eq11_costs(a: FloatArray, b: FloatArray, *, risk: RiskField, risk_weight: float,
               rcs: RcsTable | None = None) -> FloatArray:
    """Eq. 11 cost (m) of segments a[k] -> b[k]: ``L (1 + lambda mean rho(L/6, L/2, 5L/6))``.

    rho is bilinear on the risk grid, as the search reads it; with ``rcs`` each radar's exact
    rho_i is scaled by sigma(aspect, elevation, 0) / sigma_ref at the segment's heading.
    """
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    pts = np.concatenate([a + t * d for t in (1.0 / 6.0, 0.5, 5.0 / 6.0)])
    if rcs is None or not risk.radars:
        rho = risk.sample(pts[:, 0], pts[:, 1])
    else:
        heading = np.tile(np.arctan2(d[:, 1], d[:, 0]), 3)
        rho = np.sum(risk.per_radar_at(pts[:, 0], pts[:, 1])
                     * radar_sigma_ratio(pts, heading, risk=risk, rcs=rcs), axis=0)
    mean = rho.reshape(3, -1).mean(axis=0)
    out: FloatArray = length * (1.0 + risk_weight * mean)
    return out


def merge_collinear(vertices: FloatArray, *, tol_m: float = 1e-6) -> FloatArray:
    """The polyline without vertices that lie on the straight line through their neighbours
    (within ``tol_m``, and going on in the same direction): a straight run is one edge."""
    keep = [0]
    for i in range(1, len(vertices) - 1):
        a, b, c = vertices[keep[-1]], vertices[i], vertices[i + 1]
        u, v = b - a, c - b
        cross = abs(u[0] * v[1] - u[1] * v[0])
        if not (cross <= tol_m * float(np.hypot(*(c - a))) and float(u @ v) > 0):
            keep.append(i)
    keep.append(len(vertices) - 1)
    out: FloatArray = vertices[keep]
    return out


def middle_knot_layers(edges: FloatArray, cell_m: float) -> list[FloatArray]:
    """Candidate layers in route order: a vertex is one candidate, each third point of an
    edge ``2 k + 1`` on its normal (``k`` cells either side, ``k <= MAX_OFFSET_CELLS``,
    ``k cell <= L / 6``), the unmoved third point first."""
    layers = [edges[:1]]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        n = np.array([-d[1], d[0]]) / length if length > 0 else np.zeros(2)
        k_max = min(MAX_OFFSET_CELLS, int(math.floor(length / 6.0 / cell_m + 1e-9)))
        ks = np.array([0] + [s * k for k in range(1, k_max + 1) for s in (1, -1)], dtype=float)
        for frac in (1.0 / 3.0, 2.0 / 3.0):
            layers.append(a + frac * d + ks[:, None] * cell_m * n)
        layers.append(b[None, :])
    return layers


def search_knots(layers: list[FloatArray], *, risk: RiskField, passable: BoolArray,
                 risk_weight: float, rcs: RcsTable | None = None) -> tuple[FloatArray, float]:
    """Least eq. 11 cost path through the candidate layers (DP over the layered graph).

    Returns the chosen knot per layer (n + 1, 2) and the path's cost (m); inf if no chain of
    passable segments exists (then the unmoved third points are returned).
    """
    cell = float(risk.terrain.cell_size_m)
    pas = np.ascontiguousarray(passable)
    cost = np.zeros(1)
    back: list[npt.NDArray[np.intp]] = []
    for prev, cur in zip(layers[:-1], layers[1:], strict=True):
        a = np.repeat(prev, len(cur), axis=0)
        b = np.tile(cur, (len(prev), 1))
        ok = np.empty(len(a), dtype=np.bool_)
        _segments_clear(pas, a[:, 0].copy(), a[:, 1].copy(), b[:, 0].copy(), b[:, 1].copy(),
                        cell, ok)
        c = np.full(len(a), np.inf)
        if ok.any():
            c[ok] = eq11_costs(a[ok], b[ok], risk=risk, risk_weight=risk_weight, rcs=rcs)
        total = cost[:, None] + c.reshape(len(prev), len(cur))
        arg = np.argmin(total, axis=0)
        back.append(arg)
        cost = total[arg, np.arange(len(cur))]
    best = float(cost[0])
    if not math.isfinite(best):
        return np.array([layer[0] for layer in layers]), math.inf
    idx = [0]
    for arg in reversed(back):
        idx.append(int(arg[idx[-1]]))
    idx.reverse()
    return np.array([layer[i] for layer, i in zip(layers, idx, strict=True)]), best


# ---------------------------------------------------------------------------------------------
# the curve: interpolating (eq. 12, chosen u_hat) or approximating (control points)


def parameters(q: npt.ArrayLike, parametrization: PaperParametrization) -> FloatArray:
    """The u_hat_j of eq. 12 for points Q_0..Q_n: ``j`` (uniform), the cumulative chord
    length (m), or the cumulative square root of it (centripetal); u_hat_0 = 0."""
    pts = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    if parametrization == "uniform":
        return np.arange(len(pts), dtype=np.float64)
    d = np.hypot(*np.diff(pts, axis=0).T)
    if parametrization == "centripetal":
        d = np.sqrt(d)
    elif parametrization != "chord":
        raise ValueError(f"unknown parametrization {parametrization!r}")
    out: FloatArray = np.concatenate([[0.0], np.cumsum(d)])
    return out


def eq12_knots(u_hat: FloatArray) -> FloatArray:
    """Eq. 12: ``u_0 = u_1 = u_2 = u_hat_0``, ``u_{j+3} = u_hat_j``, ``u_{n+4..n+6} =
    u_hat_n`` (n + 7 knots)."""
    out: FloatArray = np.concatenate([np.full(3, u_hat[0]), u_hat, np.full(3, u_hat[-1])])
    return out


def interpolate_knots(q: npt.ArrayLike, u_hat: npt.ArrayLike | None = None, *,
                      start_tangent: npt.ArrayLike | None = None) -> Trajectory:
    """The C^2 cubic B-spline through Q_0..Q_n at ``u_hat`` (default u_hat_j = j) on the eq. 12
    knot vector, with end tangents C'(u_hat_0) = (Q_1 - Q_0) / (u_hat_1 - u_hat_0) (or
    ``start_tangent``), C'(u_hat_n) = (Q_n - Q_{n-1}) / (u_hat_n - u_hat_{n-1}): n + 3
    control points.

    At each interior u_hat_j (a simple knot) the cubic basis is nonzero on three neighbours,
    so the n - 1 interior conditions are a tridiagonal system (solved banded).
    """
    pts = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    n = len(pts) - 1
    if n < 1:
        raise ValueError("interpolation needs at least two knots")
    m = n + 3
    if u_hat is None:
        knots = clamped_knots(m)
        d0 = pts[1] - pts[0]
        dn = pts[n] - pts[n - 1]
    else:
        uh = np.asarray(u_hat, dtype=np.float64).ravel()
        if uh.shape != (n + 1,) or not np.all(np.diff(uh) > 0):
            raise ValueError("u_hat must be strictly increasing, one per point")
        knots = eq12_knots(uh)
        d0 = (pts[1] - pts[0]) / (uh[1] - uh[0])
        dn = (pts[n] - pts[n - 1]) / (uh[n] - uh[n - 1])
    if start_tangent is not None:
        d0 = np.asarray(start_tangent, dtype=np.float64).reshape(2)
    ctrl = np.empty((m, 2))
    ctrl[0], ctrl[-1] = pts[0], pts[n]
    # clamped end: C'(u_3) = 3 (P_1 - P_0) / (u_4 - u_1) (eq. 12: u_4 - u_1 = u_hat_1 - u_hat_0)
    ctrl[1] = pts[0] + d0 * (knots[4] - knots[1]) / 3.0
    ctrl[-2] = pts[n] - dn * (knots[m + 2] - knots[m - 1]) / 3.0
    if n >= 2:
        u = knots[4:n + 3].copy()  # u_hat_1 .. u_hat_{n-1}
        span = np.clip(np.searchsorted(knots, u, side="right") - 1, 3, m - 1).astype(np.intp)
        basis = basis_derivatives(knots, span, u, 0)[0]  # (4, n - 1): P_{span-3+r}
        # unknowns P_2..P_n (index j -> column j - 2); row i is the condition at u_hat_{i+1}
        ab = np.zeros((3, n - 1))
        rhs = pts[1:n].copy()
        for i in range(n - 1):
            for r in range(4):
                j = int(span[i]) - 3 + r
                w = float(basis[r, i])
                if w == 0.0:
                    continue
                if j < 2 or j > n:
                    rhs[i] -= w * ctrl[j]
                else:
                    ab[1 + i - (j - 2), j - 2] = w
        ctrl[2:n + 1] = solve_banded((1, 1), ab, rhs)
    return Trajectory(ctrl, knots)


def approximate_points(p: npt.ArrayLike, *, start_heading_rad: float | None = None
                       ) -> Trajectory:
    """The clamped cubic B-spline whose control points are ``p`` (the abstract's
    "coordinates of its control points", Listing 2's ``m_points``), on the eq. 12 knots with
    u_hat_j = j; with ``start_heading_rad`` a control point a third of the first leg along
    the heading is added after the start (the clamped curve leaves along P_0 -> P_1)."""
    ctrl = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    if start_heading_rad is not None and len(ctrl) >= 2:
        leg = float(np.hypot(*(ctrl[1] - ctrl[0])))
        h = np.array([math.cos(start_heading_rad), math.sin(start_heading_rad)])
        ctrl = np.vstack([ctrl[:1], ctrl[:1] + leg / 3.0 * h, ctrl[1:]])
    if len(ctrl) < 4:
        # a cubic needs four: the straight legs' thirds (the curve stays on the polyline)
        ctrl = densify_to_four(ctrl)
    return Trajectory.from_control_points(ctrl)


def densify_to_four(p: FloatArray) -> FloatArray:
    """At least four points on the polyline ``p``: each leg split at its midpoint, in turn."""
    out = p
    while len(out) < 4:
        legs = np.hypot(*np.diff(out, axis=0).T)
        k = int(np.argmax(legs))
        out = np.vstack([out[:k + 1], 0.5 * (out[k] + out[k + 1]), out[k + 1:]])
    return out


def all_readings(*, smoothing_knots: bool = False) -> list[PaperReading]:
    """Every reading of section 5.2 (``stealthplan compare`` lists each): interpolation under
    each parametrization, then approximation, each with and without the vertices."""
    out = [PaperReading(fit="interpolate", parametrization=par, vertices=v,
                        smoothing_knots=smoothing_knots)
           for par in PAPER_PARAMETRIZATIONS for v in (True, False)]
    # the parametrization plays no part in approximation: the default's, so that the
    # default reading is one of these
    par = PaperReading().parametrization
    out += [PaperReading(fit="approximate", parametrization=par, vertices=v,
                         smoothing_knots=smoothing_knots) for v in (True, False)]
    return out


#: The reading as first coded (issue 13): uniform u_hat, every vertex interpolated.
AS_CODED = PaperReading(fit="interpolate", parametrization="uniform", vertices=True,
                        smoothing_knots=False)
#: Rounds of smoothing knots at most (``paper_smoothing_knots``).
SMOOTHING_ROUNDS = 8


def fit_points(located: FloatArray, reading: PaperReading) -> FloatArray:
    """The points the curve is fitted to: every located knot (vertices and middle knots, in
    route order: vertex, two middle knots, vertex, ...), or without the interior vertices."""
    pts = located if reading.vertices else np.vstack(
        [located[:1], np.delete(located, np.arange(0, len(located), 3), axis=0), located[-1:]])
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
    out: FloatArray = pts[keep]
    return out


def fit_curve(points: FloatArray, reading: PaperReading, *,
              start_heading_rad: float | None = None) -> tuple[Trajectory, FloatArray]:
    """The reading's curve on ``points`` and its parameters u_hat (interpolation; the knot
    values of the control points' spans for approximation)."""
    if reading.fit == "approximate":
        traj = approximate_points(points, start_heading_rad=start_heading_rad)
        return traj, traj.knots[3:traj.n_ctrl + 1].copy()
    u_hat = parameters(points, reading.parametrization)
    tangent = None
    if start_heading_rad is not None:
        speed = float(np.hypot(*(points[1] - points[0]))) / float(u_hat[1] - u_hat[0])
        tangent = speed * np.array([math.cos(start_heading_rad), math.sin(start_heading_rad)])
    if reading.parametrization == "uniform":
        # u_hat = j: the same arithmetic as the reading first coded
        return interpolate_knots(points, start_tangent=tangent), u_hat
    return interpolate_knots(points, u_hat, start_tangent=tangent), u_hat


def smoothing_insertions(traj: Trajectory, points: FloatArray, reading: PaperReading,
                         violations: list[Violation]) -> FloatArray | None:
    """One round of the smoothing-knot rule: ``points`` with the midpoint of the longest of
    the three intervals around each violation added (None: nothing to add).

    Interpolation: the intervals are between consecutive fitted points (the parameter span
    u_hat_j..u_hat_{j+1} holding the violation and its two neighbours); approximation: the
    three control legs of the span holding it (P_{s-3}..P_s)."""
    u = traj.sample_params(max(traj.length_m / 4000.0, 1.0))
    pts = traj.evaluate(u)
    legs = np.hypot(*np.diff(points, axis=0).T)
    chosen: set[int] = set()
    for v in violations:
        i = int(np.argmin(np.hypot(pts[:, 0] - v.x_m, pts[:, 1] - v.y_m)))
        span = int(np.clip(np.searchsorted(traj.knots, u[i], side="right") - 1, 3,
                           traj.n_ctrl - 1))
        if reading.fit == "approximate":
            offset = 1 if len(points) < traj.n_ctrl else 0  # a heading point was added
            cand = [j - offset for j in range(span - 3, span) if 0 <= j - offset < len(legs)]
        else:
            j = span - 3  # the interval u_hat_j .. u_hat_{j+1}
            cand = [k for k in (j - 1, j, j + 1) if 0 <= k < len(legs)]
        if cand:
            chosen.add(max(cand, key=lambda k: legs[k]))
    if not chosen:
        return None
    order = sorted(chosen)
    mids = 0.5 * (points[order] + points[[k + 1 for k in order]])
    out: FloatArray = np.insert(points, [k + 1 for k in order], mids, axis=0)
    return out


# ---------------------------------------------------------------------------------------------
# the method


def plan_paper_trajectory(
    grid_path_xy_m: npt.ArrayLike,
    *,
    terrain: Terrain,
    risk: RiskField,
    passable: BoolArray,
    limits: FlightEnvelope,
    rcs: RcsTable | None = None,
    risk_weight: float = 50.0,
    track_margin_m: float = 0.0,
    reading: PaperReading | None = None,
    start_heading_rad: float | None = None,
) -> PaperTrajectory:
    """Section 5.2 on a grid path: the edges' thirds, the middle knots by graph search on
    eq. 11, the cubic B-spline of the ``reading`` (eq. 12, Listing 2; default
    :class:`PaperReading`'s), checked like ``"fair"``.

    Never raises for an unflyable curve: it is returned with its ``violations`` (the
    pipeline decides). ``track_margin_m`` is the lateral margin the check keeps;
    ``start_heading_rad`` (math angle, local x east) the aircraft's heading at the start.
    """
    rd = PaperReading() if reading is None else reading
    xy = np.asarray(grid_path_xy_m, dtype=np.float64).reshape(-1, 2)
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])
    xy = xy[keep]
    if len(xy) < 2:
        raise NoPathError("start and goal coincide: nothing to fly")
    passable = np.asarray(passable, dtype=bool)
    edges = merge_collinear(shortcut_path(xy, risk=risk, passable=passable,
                                          risk_weight=risk_weight))
    layers = middle_knot_layers(edges, float(terrain.cell_size_m))
    knots, cost = search_knots(layers, risk=risk, passable=passable, risk_weight=risk_weight,
                               rcs=rcs)
    step = default_step_m(terrain, limits)
    # the default method's acceptance: one check step more than the margin, so that the
    # export's own samples of the curve pass the margin too
    check_m = track_margin_m + step if track_margin_m > 0 else 0.0

    def check(t: Trajectory) -> list[Violation]:
        return check_flyable(t, terrain=terrain, risk=risk, passable=passable, limits=limits,
                             step_m=step, margin_m=check_m)

    points = fit_points(knots, rd)
    traj, u_hat = fit_curve(points, rd, start_heading_rad=start_heading_rad)
    viol = check(traj)
    added = 0
    if rd.smoothing_knots:
        for _ in range(SMOOTHING_ROUNDS):
            if not viol:
                break
            more = smoothing_insertions(traj, points, rd, viol)
            if more is None:
                break
            added += len(more) - len(points)
            points = more
            traj, u_hat = fit_curve(points, rd, start_heading_rad=start_heading_rad)
            viol = check(traj)
    rep = trajectory_report(traj, xy, terrain=terrain, risk=risk, limits=limits, rcs=rcs,
                            edges=len(edges) - 1)
    return PaperTrajectory(trajectory=traj, report=rep, edges_xy_m=edges, knots_xy_m=knots,
                           violations=viol, knot_cost=cost, reading=rd,
                           fit_points_xy_m=points, fit_params=u_hat, smoothing_knots=added)
