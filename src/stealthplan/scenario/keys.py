"""The scenario's keys, table by table (SPEC section 2), for messages in the user's terms: an
unknown key named before a missing one, the nearest valid key ("did you mean"), and the page
of the reference that documents the table (``docs/scenario.md#radar``).

The reader still learns every key it asks for (:class:`.table_reader.TableReader`); these
lists add the keys of the tables it has not reached yet when a required key is missing, so
that a misspelling is never reported as an absence.
"""

from __future__ import annotations

import difflib
import re

#: The reference page the scenario errors point at.
DOC_PAGE = "docs/scenario.md"

_POSITION = ("lat", "lon", "x_m", "y_m")

#: Every key of each table (SPEC section 2, with the keys added in later rounds). "" is the
#: top level; ``radar`` covers each ``[[radar]]`` table, ``terrain.origin`` the origin.
KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "terrain", "flight", "start", "goal", "radar", "search", "mission",
         "aircraft", "trajectory", "no_fly", "threats"),
    "terrain": ("file", "synthetic", "seed", "size", "cell_size_m", "base_m", "relief_m",
                "origin"),
    "terrain.origin": ("lat", "lon"),
    "flight": ("threshold_altitude_m", "clearance_m", "altitude_frame", "terrain_agl_m",
               "speed_mps", "max_bank_deg", "wind_mps", "wind_from_deg", "gust_mps"),
    "start": _POSITION,
    "goal": _POSITION,
    "radar": (*_POSITION, "height_agl_m", "detection_range_m", "power_w", "gain",
              "aperture_m2", "dwell_s", "min_signal_j", "rcs_m2", "weight", "masking", "name",
              "position_sigma_m", "detection_range_sigma_m", "scan_period_s", "pfa"),
    "search": ("w", "risk_weight", "node_risk_weight", "high_risk_ratio", "robust", "samples",
               "seed", "objective", "mu", "p_detect_max"),
    "mission": ("tolerance_m", "max_spacing_m", "end", "autopilot", "fence", "takeoff_alt_m",
                "track_margin_m"),
    "aircraft": ("rcs_m2", "rcs_table"),
    "trajectory": ("method", "paper_fit", "paper_parametrization", "paper_vertices",
                   "paper_smoothing_knots"),
}

_UNIT = re.compile(r"_(m|mps|deg|s|w|j|m2)$")


def table_of(prefix: str) -> str:
    """The table a dotted key prefix belongs to: ``radar[2].`` -> ``radar``."""
    return re.sub(r"\[\d+\]", "", prefix.rstrip("."))


def doc_anchor(prefix: str) -> str:
    """Where the reference documents the table of ``prefix``: ``docs/scenario.md#radar``."""
    table = table_of(prefix).split(".")[0]
    return f"{DOC_PAGE}#{table.replace('_', '-') if table else 'top-level'}"


def nearest(name: str, candidates: set[str] | tuple[str, ...]) -> str | None:
    """The valid key ``name`` most likely misspells (difflib; the unit suffix of a candidate
    may be left off), or None."""
    stems: dict[str, str] = {}
    for c in sorted(candidates):
        stems.setdefault(c, c)
        stems.setdefault(_UNIT.sub("", c), c)
    hit = difflib.get_close_matches(name, list(stems), n=1, cutoff=0.6)
    return stems[hit[0]] if hit else None
