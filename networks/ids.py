"""Deterministic SUMO ids from grid cells, and cell path <-> edge list, both ways.

A cell ``(x, y)`` (x = column, y = row from the top, as in :mod:`planner.grid`) is the node
``n{x}_{y}``; the move from cell ``a`` to cell ``b`` is the edge ``e{ax}_{ay}-{bx}_{by}``, and
its only lane is ``{edge}_0``. The ids need no lookup table and no map: they are pure
functions of the cells, so a planned path is a SUMO route and a SUMO edge is a move.

Stopping places (stations, chargers, depots) sit on every edge into their cell and are named
``{site}@{edge}``, e.g. ``S1@e8_5-9_5``.
"""

from __future__ import annotations

import re
from typing import Iterable, Sequence

from networks.errors import IdError

__all__ = [
    "node_id",
    "edge_id",
    "lane_id",
    "place_id",
    "node_cell",
    "edge_cells",
    "cells_to_edges",
    "edges_to_cells",
]

Cell = tuple[int, int]

_NODE = re.compile(r"n(\d+)_(\d+)\Z")
_EDGE = re.compile(r"e(\d+)_(\d+)-(\d+)_(\d+)\Z")


def node_id(cell: Cell) -> str:
    """``(3, 4)`` -> ``"n3_4"``."""
    return f"n{int(cell[0])}_{int(cell[1])}"


def edge_id(a: Cell, b: Cell) -> str:
    """The edge of the move ``a -> b``: ``(3, 4), (4, 4)`` -> ``"e3_4-4_4"``."""
    return f"e{int(a[0])}_{int(a[1])}-{int(b[0])}_{int(b[1])}"


def lane_id(edge: str) -> str:
    """The single lane of ``edge`` (SUMO names lanes ``{edge}_{index}``)."""
    return f"{edge}_0"


def place_id(site: str, edge: str) -> str:
    """The stopping place of ``site`` on ``edge``: ``"S1", "e8_5-9_5"`` -> ``"S1@e8_5-9_5"``."""
    return f"{site}@{edge}"


def node_cell(node: str) -> Cell:
    """Inverse of :func:`node_id`; raises :class:`IdError` for other strings."""
    m = _NODE.match(node)
    if m is None:
        raise IdError(f"not a node id of a grid network: {node!r}")
    return (int(m[1]), int(m[2]))


def edge_cells(edge: str) -> tuple[Cell, Cell]:
    """Inverse of :func:`edge_id`: ``"e3_4-4_4"`` -> ``((3, 4), (4, 4))``.

    A lane id (``"e3_4-4_4_0"``) is not an edge id and raises :class:`IdError`, as does any
    internal (``:``) or foreign id.
    """
    m = _EDGE.match(edge)
    if m is None:
        raise IdError(f"not an edge id of a grid network: {edge!r}")
    return ((int(m[1]), int(m[2])), (int(m[3]), int(m[4])))


def cells_to_edges(cells: Iterable[Cell]) -> list[str]:
    """The SUMO route of a cell path: one edge per move.

    Consecutive repeated cells (planned waits) are skipped, so ``[(0,0), (0,0), (1,0)]`` is
    ``["e0_0-1_0"]``. A path that never moves gives ``[]``. Each remaining step must be one
    grid move (``|dx| <= 1`` and ``|dy| <= 1``); whether the move is legal on a given map is
    for the network (or :func:`planner.grid.Grid.can_move`) to say.
    """
    edges: list[str] = []
    prev: Cell | None = None
    for k, raw in enumerate(cells):
        cell = (int(raw[0]), int(raw[1]))
        if prev is not None and cell != prev:
            if abs(cell[0] - prev[0]) > 1 or abs(cell[1] - prev[1]) > 1:
                raise IdError(f"step {k - 1}: {prev} -> {cell} is not a single grid move")
            edges.append(edge_id(prev, cell))
        prev = cell
    return edges


def edges_to_cells(edges: Sequence[str]) -> list[Cell]:
    """The cell path of a SUMO route: the inverse of :func:`cells_to_edges` (without waits).

    ``[]`` gives ``[]``. Raises :class:`IdError` if an id is foreign or two edges do not join.
    """
    cells: list[Cell] = []
    for k, edge in enumerate(edges):
        a, b = edge_cells(edge)
        if not cells:
            cells.append(a)
        elif cells[-1] != a:
            raise IdError(f"edge {k} ({edge}) does not start where edge {k - 1} ends, "
                          f"at {cells[-1]}")
        cells.append(b)
    return cells
