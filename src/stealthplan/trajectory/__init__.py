"""The risk-aware cubic B-spline trajectory of paper section 5.2, made flyable by check and repair.

Pipeline (SPEC section 3): the grid path is string-pulled into straight edges that stay over
passable cells (flyable and not high-risk) and never cost more (length + lambda * exposure)
than the grid steps they replace; each edge gets a risk-minimising middle knot (eq. 11); a
clamped cubic B-spline (eq. 12 knot vector, Listing 2 blending on its uniform spans) is laid
over that polyline and faired by a penalty optimisation (turn radius, cell clearance, exposure);
the result is checked densely and returned only if flyable, else :class:`NoPathError`.

One concept per module, the compiled kernels beside the concept they serve:

- :mod:`.bspline`: eq. 12 knots, A2.3 basis, Listing 2 blending, :class:`Trajectory`
- :mod:`.flyability`: the dense check (:func:`check_flyable`, :class:`Violation`)
- :mod:`.quadrature`: exposure (eq. 9) and its RCS-weighted form
- :mod:`.raster`: compiled segment tests and costs on the cell grid (shared with ``mission``)
- :mod:`.shortcut`: string pulling, eq. 11 middle knots, polyline resampling
- :mod:`.fields`: bilinear grid fields with gradients; :mod:`.clearance`: the clearance field
- :mod:`.objective`, :mod:`.lbfgs`, :mod:`.fairing`: the penalty optimisation
- :mod:`.fair`: :func:`plan_trajectory`, the thin layer chaining the above
- :mod:`.paper`: the paper's own section 5.2 method as written (``[trajectory] method =
  "paper"``): thirds of each edge, middle knots by graph search on eq. 11, the interpolating
  cubic on the eq. 12 knots; checked by :func:`check_flyable`, never repaired
- :mod:`.method`: one method on a route with the mission's track margin
  (:func:`~.method.run_method`, what ``plan``, ``compare`` and the re-planner run)
"""

from .bspline import BLENDING, DEGREE, Trajectory, basis_derivatives, clamped_knots
from .fair import (
    DETOUR,
    EXPOSED_SHARE,
    TrajectoryReport,
    fit_spline,
    plan_trajectory,
    trajectory_report,
)
from .flyability import Violation, check_flyable, circumradius, default_step_m, densify
from .paper import PaperTrajectory, plan_paper_trajectory
from .quadrature import exposure, exposure_rcs
from .raster import (
    all_in_blocks,
    cell_ok,
    clear_blocks,
    segment_clear,
    segment_clear_fast,
    segment_cost,
)
from .shortcut import edge_risk_cost, middle_knots, resample_polyline, shortcut_path

__all__ = [
    "BLENDING",
    "DEGREE",
    "DETOUR",
    "EXPOSED_SHARE",
    "PaperTrajectory",
    "Trajectory",
    "TrajectoryReport",
    "Violation",
    "all_in_blocks",
    "basis_derivatives",
    "cell_ok",
    "check_flyable",
    "circumradius",
    "clamped_knots",
    "clear_blocks",
    "default_step_m",
    "densify",
    "edge_risk_cost",
    "exposure",
    "exposure_rcs",
    "fit_spline",
    "middle_knots",
    "plan_paper_trajectory",
    "plan_trajectory",
    "resample_polyline",
    "segment_clear",
    "segment_clear_fast",
    "segment_cost",
    "shortcut_path",
    "trajectory_report",
]
