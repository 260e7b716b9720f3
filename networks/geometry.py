"""Workshop coordinates in metres, and SUMO lane positions mapped back onto the grid.

The workshop frame
    Origin at the outer bottom-left corner of the map (the corner of cell ``(0, height-1)``),
    x east (growing with the column), y north (growing *up*, against the MovingAI row index),
    in metres. The centre of cell ``(x, y)`` is ``((x + 0.5) * pitch, (height - y - 0.5) * pitch)``.
    This is also SUMO's frame: nodes are written at these coordinates and netconvert runs with
    ``--offset.disable-normalization``, so sumo-gui shows the map the right way up and its
    cursor position is the workshop position.

Why SUMO's own coordinates are not used
    SUMO draws each direction of an aisle as a lane offset to the right of the cell axis by
    half a lane width, and cuts each lane short where the junction shape begins, while the
    edge keeps its forced length (pitch, or sqrt(2) * pitch). ``vehicle.getPosition`` is
    therefore up to about half a pitch off the cell axis. The grid meaning of a vehicle is its
    *(edge, lane position)*: the edge ``a -> b`` is the straight axis from the centre of ``a``
    to the centre of ``b``, and lane position ``s`` (the vehicle's front, 0 <= s <= length)
    is the point at distance ``s`` along it. :func:`lane_point` and :func:`lane_cell` apply
    exactly that. Positions outside ``[0, length]`` (e.g. a vehicle's back, ``s - length_m``)
    extrapolate along the same axis.

Stopping at a cell
    A vehicle is *at* cell ``c`` when its front is at the end of an edge into ``c``
    (lane position = edge length, :func:`edge_length`): stops for planned waits go there.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

from networks.ids import edge_cells
from planner.grid import Cell, Grid

__all__ = [
    "CellPosition",
    "cell_center",
    "point_cell",
    "edge_length",
    "lane_point",
    "lane_cell",
]

SQRT2 = math.sqrt(2.0)


class CellPosition(NamedTuple):
    """A point on the grid: the nearest cell along the edge and the signed offset in metres.

    ``offset_m`` is measured along the direction of travel from the cell's centre: negative
    before the centre (the vehicle is still arriving), positive past it (leaving).
    """

    cell: Cell
    offset_m: float


def cell_center(cell: Cell, pitch: float, grid: Grid) -> tuple[float, float]:
    """Workshop coordinates (m) of the centre of ``cell``."""
    return ((cell[0] + 0.5) * pitch, (grid.height - cell[1] - 0.5) * pitch)


def point_cell(x_m: float, y_m: float, pitch: float, grid: Grid) -> Cell:
    """The cell containing the workshop point ``(x_m, y_m)`` (inverse of :func:`cell_center`).

    Points outside the map give cells outside it; check with ``grid.in_bounds``.
    """
    return (math.floor(x_m / pitch), grid.height - 1 - math.floor(y_m / pitch))


@lru_cache(maxsize=65536)
def _parsed(edge: str) -> tuple[Cell, Cell, bool]:
    a, b = edge_cells(edge)
    return a, b, (a[0] != b[0] and a[1] != b[1])


def edge_length(edge: str, pitch: float) -> float:
    """The length of ``edge`` in metres: ``pitch``, or ``sqrt(2) * pitch`` for a diagonal."""
    return pitch * (SQRT2 if _parsed(edge)[2] else 1.0)


def lane_point(edge: str, lane_pos_m: float, pitch: float, grid: Grid) -> tuple[float, float]:
    """Workshop coordinates (m) of lane position ``lane_pos_m`` on ``edge``.

    ``pitch`` must be the pitch the network was built with (``grid.pitch`` for
    :func:`networks.build_network`). Raises :class:`networks.errors.IdError` for a foreign id.
    """
    a, b, diagonal = _parsed(edge)
    f = lane_pos_m / (pitch * (SQRT2 if diagonal else 1.0))
    h = grid.height
    x = (a[0] + 0.5 + f * (b[0] - a[0])) * pitch
    y = (h - a[1] - 0.5 - f * (b[1] - a[1])) * pitch
    return (x, y)


def lane_cell(edge: str, lane_pos_m: float, pitch: float) -> CellPosition:
    """The cell nearest to lane position ``lane_pos_m`` along ``edge``, and the offset from it.

    The first half of the edge belongs to its start cell, the second half (from the midpoint
    inclusive) to its end cell: at ``lane_pos_m == edge_length`` the result is
    ``(end cell, 0.0)``, at ``0`` it is ``(start cell, 0.0)``. Unlike :func:`lane_point` it
    needs no grid: cells and offsets do not depend on the map's height.
    """
    a, b, diagonal = _parsed(edge)
    length = pitch * (SQRT2 if diagonal else 1.0)
    if lane_pos_m < 0.5 * length:
        return CellPosition(a, float(lane_pos_m))
    return CellPosition(b, float(lane_pos_m - length))
