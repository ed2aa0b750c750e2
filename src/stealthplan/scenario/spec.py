"""The scenario's spec types (SPEC section 2): frozen, validated dataclasses.

The mission side imports these types, never the TOML reader (:mod:`.reader`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

from ..envelope import FlightEnvelope
from ..rcs import RcsTable
from ..wind import Wind

#: The choices of the scenario's string keys (SPEC section 2), each named once: the mission
#: side (``stealthplan.mission``) imports them from here.
AltitudeFrame = Literal["amsl", "relative", "terrain"]
EndAction = Literal["rtl", "loiter", "land", "none"]
Autopilot = Literal["ardupilot", "px4"]
SYNTHETIC_KINDS = ("hills", "ridges", "valley")
TrajectoryMethod = Literal["fair", "paper"]
ALTITUDE_FRAMES: tuple[AltitudeFrame, ...] = get_args(AltitudeFrame)
END_ACTIONS: tuple[EndAction, ...] = get_args(EndAction)
AUTOPILOTS: tuple[Autopilot, ...] = get_args(Autopilot)
TRAJECTORY_METHODS: tuple[TrajectoryMethod, ...] = get_args(TrajectoryMethod)
PaperFit = Literal["interpolate", "approximate"]
PaperParametrization = Literal["uniform", "chord", "centripetal"]
PAPER_FITS: tuple[PaperFit, ...] = get_args(PaperFit)
PAPER_PARAMETRIZATIONS: tuple[PaperParametrization, ...] = get_args(PaperParametrization)
EQ7_KEYS = ("power_w", "gain", "aperture_m2", "dwell_s", "min_signal_j", "rcs_m2")
# Generous physical bounds: they keep every later product (R_max^4 / R^4 * weight * lambda, a
# float32 rho, a MAVLink float32 altitude) finite and message numbers short.
MAX_DISTANCE_M = 2.0e7  # half the Earth's circumference
MAX_HEIGHT_M = 1.0e5  # altitudes, clearances, heights: 100 km
MAX_CELL_M = 1.0e5
MAX_WEIGHT = 1.0e6  # alpha_i, lambda, beta
MIN_TOLERANCE_M = 0.01  # about one degE7 step (1.1 cm): finer cannot be written
ROBUST_MODES = ("nominal", "mean")
OBJECTIVES = ("exposure", "detection")
#: Default mu (m per unit of -ln(1 - P)): a route pays 1 km of length per 0.001 of
#: -ln(1 - P_detect), so 0.05 of P_detect weighs about 51 km (docs/detection.md).
DEFAULT_MU_M = 1.0e6
MAX_SAMPLES = 65535  # uncertainty.MAX_SAMPLES: draws are counted in uint16
MAX_SCAN_PERIOD_S = 86400.0


def unsupported_altitude_frame(autopilot: str, altitude_frame: str) -> str | None:
    """Why ``autopilot`` cannot fly mission altitudes in ``altitude_frame``, or None."""
    if autopilot == "px4" and altitude_frame == "terrain":
        return ("PX4 does not support terrain-relative mission altitudes "
                "(MAV_FRAME_GLOBAL_TERRAIN_ALT) with autopilot = \"px4\"; use \"amsl\" or "
                "\"relative\"")
    return None


@dataclass(frozen=True)
class Position:
    """A point given either as WGS84 ``lat_deg``/``lon_deg`` or local ``x_m``/``y_m``."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    x_m: float | None = None
    y_m: float | None = None

    @property
    def is_geographic(self) -> bool:
        return self.lat_deg is not None


@dataclass(frozen=True)
class TerrainSpec:
    """Where the elevation model comes from: a file, or a seeded synthetic generator."""

    file: Path | None = None
    synthetic: str | None = None
    seed: int = 0
    size: tuple[int, int] = (200, 200)
    cell_size_m: float = 30.0
    origin: Position | None = None
    base_m: float = 200.0
    relief_m: float = 500.0
    #: every file of a mosaic (``file`` is the first), empty for one file
    files: tuple[Path, ...] = ()


@dataclass(frozen=True, kw_only=True)
class FlightSpec(FlightEnvelope):
    """``[flight]``: the flight envelope (eq. 1, the user threshold of section 4; required
    here) and the altitude frame the mission is flown in."""

    threshold_altitude_m: float = field()  # no default: a scenario must set it
    altitude_frame: AltitudeFrame = "amsl"
    terrain_agl_m: float | None = None
    wind_mps: float = 0.0
    wind_from_deg: float = 0.0
    gust_mps: float = 0.0

    @property
    def wind(self) -> Wind:
        """The forecast wind the plan allows for (issue 17)."""
        return Wind(self.wind_mps, self.wind_from_deg, self.gust_mps)

    @property
    def ground_speed_mps(self) -> float:
        """The fastest ground speed the turns must allow for: a tailwind of the steady wind
        plus the gusts, at any heading (issue 17)."""
        return self.speed_mps + self.wind.worst_mps


@dataclass(frozen=True)
class RadarSpec:
    """One radar site (section 2.2); ``detection_range_m`` is R_max (eq. 7)."""

    position: Position
    detection_range_m: float
    height_agl_m: float = 10.0
    weight: float = 1.0
    masking: bool = True
    name: str = ""
    #: 1-sigma errors of the site (each horizontal axis) and of R_max (SPEC section 2)
    position_sigma_m: float = 0.0
    detection_range_sigma_m: float = 0.0
    #: the detection model's scan period and false-alarm probability per look (section 3)
    scan_period_s: float = 10.0
    pfa: float = 1e-6
    #: where it was read: "" for a [[radar]] table, "file#feature" from [threats] files;
    #: not compared, so the same radar inline or from a file is the same spec
    source: str = field(default="", compare=False)

    @property
    def uncertain(self) -> bool:
        return self.position_sigma_m > 0.0 or self.detection_range_sigma_m > 0.0
    #: The eq. 7 ``rcs_m2`` R_max was computed for (None when ``detection_range_m`` is given).
    rcs_m2: float | None = None


@dataclass(frozen=True)
class SearchSpec:
    """Weights of eq. 10 and eq. 11; ``robust`` plans on the nominal radars or on the
    expected risk over ``samples`` draws of the uncertain ones, seeded by ``seed``."""

    w: float = 0.2
    risk_weight: float = 50.0
    node_risk_weight: float = 1.0
    high_risk_ratio: float = 1.0
    robust: Literal["nominal", "mean"] = "nominal"
    samples: int = 32
    seed: int = 0
    #: "exposure" (eqs. 10-11) or "detection" (edge cost L (1 + mu mean h), hazard.py);
    #: ``mu`` in m per unit of -ln(1 - P); ``p_detect_max`` the budget (None: off)
    objective: Literal["exposure", "detection"] = "exposure"
    mu: float = DEFAULT_MU_M
    p_detect_max: float | None = None


@dataclass(frozen=True)
class MissionSpec:
    """Waypoint sampling and the mission's shape."""

    tolerance_m: float = 5.0
    max_spacing_m: float = 1000.0
    end: EndAction = "rtl"
    autopilot: Autopilot = "ardupilot"
    fence: bool = False
    takeoff_alt_m: float = 30.0
    #: Lateral clearance (m) kept between the route and unflyable or high-risk cells, for the
    #: autopilot's cross-track error; dropped (and reported) where the terrain is too tight.
    track_margin_m: float = 25.0


@dataclass(frozen=True)
class AircraftSpec:
    """The radar signature (eqs. 2-4): ``rcs_m2`` as given (None if not), the RCS table's
    path and the table itself, and sigma_ref, the one reference RCS of every radar's R_max
    (:func:`stealthplan.rcs.reference_rcs_m2`); the table's ratios are to sigma_ref."""

    rcs_m2: float | None = None
    rcs_table: Path | None = None
    table: RcsTable | None = None
    reference_rcs_m2: float = 1.0


@dataclass(frozen=True)
class PaperReading:
    """One reading of section 5.2 where the paper leaves a choice (``method = "paper"``; the
    sentences each option reads are in ``trajectory.paper`` and docs/paper-readings.md):
    ``fit`` interpolate the located points or take them as control points,
    ``parametrization`` the u_hat_j of eq. 12 (interpolation only), ``vertices`` whether the
    string-pulled vertices are interpolated too, ``smoothing_knots`` whether the paper's
    "experimentally defined knots" are added where the check fails (by our rule: the paper
    gives none). The defaults are the reading that flies most often on the random set
    (docs/paper-readings.md: the located points as control points, every vertex, with the
    smoothing knots: 13 of 21; without smoothing knots the best is chord-length
    interpolation of start, middle knots and goal, 8 of 21)."""

    fit: PaperFit = "approximate"
    parametrization: PaperParametrization = "chord"
    vertices: bool = True
    smoothing_knots: bool = True

    def as_fields(self) -> dict[str, str | bool | None]:
        """The reading as compare's and report.json's ``paper_*`` fields (the parametrization
        is None where it plays no part: ``fit = "approximate"``)."""
        return {"paper_fit": self.fit,
                "paper_parametrization": (None if self.fit == "approximate"
                                          else self.parametrization),
                "paper_vertices": self.vertices,
                "paper_smoothing_knots": self.smoothing_knots}

    @property
    def label(self) -> str:
        """A short name: ``interpolate/chord/knots`` (``/vertices`` where they are fitted
        too, ``+smoothing`` with the smoothing knots)."""
        parts: list[str] = [self.fit]
        if self.fit != "approximate":
            parts.append(self.parametrization)
        parts.append("vertices" if self.vertices else "knots")
        return "/".join(parts) + ("+smoothing" if self.smoothing_knots else "")


@dataclass(frozen=True)
class TrajectorySpec:
    """How the trajectory is made: ``"fair"`` (the project's optimised, repaired spline) or
    ``"paper"`` (section 5.2; see ``trajectory.paper``), with the paper's reading (the
    ``paper_*`` keys; ignored by ``"fair"``)."""

    method: TrajectoryMethod = "fair"
    paper: PaperReading = PaperReading()


@dataclass(frozen=True)
class ZoneSpec:
    """One no-fly zone (SPEC section 2, ``[[no_fly]]``): a polygon's outer ring (``vertices``,
    not closed, >= 3) or a circle (``centre`` and ``radius_m``); it binds where the flight
    altitude lies in [``floor_m``, ``ceiling_m``] (AMSL; None: unbounded). ``source`` is
    "" inline, "file#feature" from a file (not compared)."""

    name: str
    vertices: tuple[Position, ...] = ()
    centre: Position | None = None
    radius_m: float = 0.0
    floor_m: float | None = None
    ceiling_m: float | None = None
    source: str = field(default="", compare=False)
    #: the scenario key it came from, for messages: "no_fly[0]", "threats.files[1]"
    key: str = field(default="", compare=False)

    @property
    def is_circle(self) -> bool:
        return self.centre is not None

    def binds_at(self, altitude_m: float) -> bool:
        """Whether the zone applies to flight at ``altitude_m`` (AMSL)."""
        return ((self.floor_m is None or altitude_m >= self.floor_m)
                and (self.ceiling_m is None or altitude_m <= self.ceiling_m))


@dataclass(frozen=True)
class Scenario:
    """One mission, as described by one scenario file."""

    name: str
    source: str
    terrain: TerrainSpec
    flight: FlightSpec
    start: Position
    goal: Position
    radars: tuple[RadarSpec, ...] = ()
    search: SearchSpec = SearchSpec()
    mission: MissionSpec = MissionSpec()
    aircraft: AircraftSpec = AircraftSpec()
    trajectory: TrajectorySpec = TrajectorySpec()
    #: ``[[no_fly]]`` zones, then the polygons of ``[threats] files`` (SPEC section 2)
    zones: tuple[ZoneSpec, ...] = ()
    #: what the threat files held that is neither a radar nor a zone, left out (report.json)
    threat_notes: tuple[str, ...] = ()


