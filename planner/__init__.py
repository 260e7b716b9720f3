"""Pure path planning for AGV fleets: grids, A*, SIPP, ant colonies, prioritized planning.

This package imports only the standard library, numpy, networkx and numba. It knows
nothing of SimPy, SUMO, files other than map text, or plots.
"""

from planner.errors import GridError, MapFormatError, NoPathError, PlannerError, ParameterError
from planner.grid import Grid, parse_map, read_map

__all__ = [
    "Grid",
    "GridError",
    "MapFormatError",
    "NoPathError",
    "ParameterError",
    "PlannerError",
    "parse_map",
    "read_map",
]
