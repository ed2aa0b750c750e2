"""Deterministic synthetic DEMs for tests, benchmarks and the ``synthetic`` terrain kind."""

from __future__ import annotations

import numpy as np

from ..geodesy import LocalFrame
from .grid import FloatArray, Terrain


def synthetic_terrain(
    kind: str, *, seed: int, size: tuple[int, int], cell_size_m: float, frame: LocalFrame,
    base_m: float = 200.0, relief_m: float = 500.0,
) -> Terrain:
    """Deterministic synthetic DEM: ``hills`` (Gaussian bumps), ``ridges`` (folded ridges
    across the area) or ``valley`` (a winding valley between high ground). Same seed, same grid.
    """
    rows, cols = size
    rng = np.random.default_rng(seed)
    v = np.linspace(0.0, 1.0, rows)[:, None] * (rows / max(rows, cols))
    u = np.linspace(0.0, 1.0, cols)[None, :] * (cols / max(rows, cols))
    if kind == "hills":
        z = np.zeros((rows, cols))
        for _ in range(14):
            cu, cv = rng.uniform(0.0, u.max()), rng.uniform(0.0, v.max())
            s = rng.uniform(0.04, 0.14)
            z += rng.uniform(0.3, 1.0) * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * s * s))
    elif kind == "ridges":
        angle = rng.uniform(0.0, np.pi)
        t = u * np.cos(angle) + v * np.sin(angle)
        n = u * -np.sin(angle) + v * np.cos(angle)
        phase = rng.uniform(0.0, 2 * np.pi)
        z = np.abs(np.sin(3.0 * np.pi * t + 0.6 * np.sin(4.0 * np.pi * n + phase)))
        z = z**2
    elif kind == "valley":
        phase = rng.uniform(0.0, 2 * np.pi)
        centre = 0.5 * v.max() + 0.18 * np.sin(2.5 * np.pi * u + phase)
        z = np.clip(np.abs(v - centre) / 0.35, 0.0, 1.0) ** 1.5
    else:
        raise ValueError(f"unknown synthetic terrain kind {kind!r}")
    z = z + 0.06 * _smooth_noise(rng, rows, cols)
    z = (z - z.min()) / max(float(np.ptp(z)), 1e-12)
    return Terrain(elevation_m=base_m + relief_m * z, cell_size_m=float(cell_size_m), frame=frame)


def _smooth_noise(rng: np.random.Generator, rows: int, cols: int) -> FloatArray:
    """Band-limited noise in [-1, 1] (a few octaves of upsampled random grids)."""
    from scipy.ndimage import zoom

    out = np.zeros((rows, cols))
    for octave, amp in ((4, 1.0), (8, 0.5), (16, 0.25)):
        coarse = rng.uniform(-1.0, 1.0, (octave + 1, octave + 1))
        out += amp * zoom(coarse, (rows / (octave + 1), cols / (octave + 1)), order=1)[:rows, :cols]
    m = float(np.max(np.abs(out))) or 1.0
    return out / m
