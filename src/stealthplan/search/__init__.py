"""The weighted A* over the risk grid (eq. 10, Listing 1)."""

from .astar import EDGE_OFFSETS as EDGE_OFFSETS
from .astar import LUT_PER_DEG as LUT_PER_DEG
from .astar import AspectField as AspectField
from .astar import GridPath as GridPath
from .astar import IndexArray as IndexArray
from .astar import aspect_field as aspect_field
from .astar import edge_costs as edge_costs
from .astar import search as search
