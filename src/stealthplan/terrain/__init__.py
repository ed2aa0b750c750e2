"""Terrain: the grid and bilinear sampling (`.grid`), synthetic DEMs (`.synthetic`) and the
files a DEM comes in (`.io`)."""

from .grid import MAX_EXTENT_M as MAX_EXTENT_M
from .grid import Terrain as Terrain
from .grid import bilinear as bilinear
from .grid import bilinear_at as bilinear_at
from .io import load_terrain_file as load_terrain_file
from .synthetic import synthetic_terrain as synthetic_terrain
