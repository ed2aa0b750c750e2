"""Uncertain radars: seeded draws and the expected risk."""

from .draws import DEFAULT_SAMPLES as DEFAULT_SAMPLES
from .draws import DEFAULT_WINDOW_RANGES as DEFAULT_WINDOW_RANGES
from .draws import DRAWS_PER_PIECE as DRAWS_PER_PIECE
from .draws import HIGH_RISK_SHARE as HIGH_RISK_SHARE
from .draws import MAX_SAMPLES as MAX_SAMPLES
from .draws import RISK_THREADS as RISK_THREADS
from .draws import DrawChunk as DrawChunk
from .draws import DrawPlan as DrawPlan
from .draws import DrawRecord as DrawRecord
from .draws import Ensemble as Ensemble
from .draws import ExpectedRiskField as ExpectedRiskField
from .draws import GridContext as GridContext
from .draws import RadarUncertainty as RadarUncertainty
from .draws import Window as Window
from .draws import compute_draws as compute_draws
from .draws import draw_radars as draw_radars
from .draws import draw_stream as draw_stream
from .draws import p95 as p95
from .draws import run_draws as run_draws
