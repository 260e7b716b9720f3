"""SUMO plain XML (nodes, edges, connections) of a grid, written with ``xml.etree``.

- One node per free cell that has at least one legal move, at the cell centre in the
  workshop frame (:mod:`networks.geometry`), of junction type ``unregulated``: SUMO adds no
  right-of-way waits, because the planner already made the routes conflict-free.
- One single-lane edge per legal move (so two per pair of neighbouring free cells, one each
  way), with ``length`` forced to ``pitch`` or ``sqrt(2) * pitch``: netconvert's junction
  shapes would otherwise shorten the lanes. Diagonals only for connectivity 8 and never
  across a blocked corner (the move rule of :mod:`planner.grid`). Edges allow only the AGV
  vehicle class.
- Every incoming edge of a node connects to every outgoing edge, U-turn included: a planned
  path may reverse anywhere (out of a dead-end station, or to give way).

Lanes are :data:`LANE_WIDTH_FACTOR` * pitch wide, so that the two directions of an aisle,
drawn side by side, fit inside one cell in sumo-gui.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from networks.geometry import cell_center
from networks.ids import edge_id, node_id
from networks.vtype import VCLASS
from planner.grid import Cell, Grid, moves

__all__ = [
    "GridGraph",
    "LANE_WIDTH_FACTOR",
    "LANE_SPEED_MPS",
    "JUNCTION_TYPE",
    "grid_graph",
    "nodes_tree",
    "edges_tree",
    "connections_tree",
    "PlainFiles",
    "write_plain",
]

#: Lane width as a fraction of the pitch (two lanes side by side fill 80 % of a cell).
LANE_WIDTH_FACTOR = 0.4
#: Lane speed limit, above any AGV's top speed so that the vehicle type's maxSpeed governs.
LANE_SPEED_MPS = 10.0
#: No right-of-way logic at all: vehicles never brake for one another at a junction.
JUNCTION_TYPE = "unregulated"


def _fmt(value: float) -> str:
    return format(float(value), ".12g")


@dataclass(frozen=True)
class GridGraph:
    """The directed graph of legal moves: ``nodes`` in row-major order, ``edges`` as cell pairs.

    ``edges`` are ordered by source cell (row-major), then by the move order of
    :func:`planner.grid.moves`. ``isolated`` are free cells without any legal move (no node).
    """

    nodes: tuple[Cell, ...]
    edges: tuple[tuple[Cell, Cell], ...]
    isolated: tuple[Cell, ...]
    connectivity: int

    def incoming(self) -> dict[Cell, list[tuple[Cell, Cell]]]:
        into: dict[Cell, list[tuple[Cell, Cell]]] = {c: [] for c in self.nodes}
        for a, b in self.edges:
            into[b].append((a, b))
        return into

    def outgoing(self) -> dict[Cell, list[tuple[Cell, Cell]]]:
        out: dict[Cell, list[tuple[Cell, Cell]]] = {c: [] for c in self.nodes}
        for a, b in self.edges:
            out[a].append((a, b))
        return out

    @property
    def connection_count(self) -> int:
        into = self.incoming()
        out = self.outgoing()
        return sum(len(into[c]) * len(out[c]) for c in self.nodes)


def grid_graph(grid: Grid, connectivity: int) -> GridGraph:
    """The moves of ``grid`` under the move rule (no corner cutting)."""
    k = len(moves(connectivity))
    nbr, _ = grid.neighbor_table(connectivity)
    w = grid.width
    edges: list[tuple[Cell, Cell]] = []
    has_move = np.any(nbr >= 0, axis=1)
    nodes: list[Cell] = []
    isolated: list[Cell] = []
    for cell in grid.free_cells():
        i = cell[1] * w + cell[0]
        if not has_move[i]:
            isolated.append(cell)
            continue
        nodes.append(cell)
        for m in range(k):
            j = int(nbr[i, m])
            if j >= 0:
                edges.append((cell, (j % w, j // w)))
    return GridGraph(tuple(nodes), tuple(edges), tuple(isolated), connectivity)


def nodes_tree(graph: GridGraph, grid: Grid) -> ET.ElementTree:
    root = ET.Element("nodes")
    p = grid.pitch
    for cell in graph.nodes:
        x, y = cell_center(cell, p, grid)
        ET.SubElement(root, "node", {"id": node_id(cell), "x": _fmt(x), "y": _fmt(y),
                                     "type": JUNCTION_TYPE})
    return ET.ElementTree(root)


def edges_tree(graph: GridGraph, grid: Grid) -> ET.ElementTree:
    root = ET.Element("edges")
    p = grid.pitch
    straight, diagonal = _fmt(p), _fmt(math.sqrt(2.0) * p)
    width = _fmt(LANE_WIDTH_FACTOR * p)
    speed = _fmt(LANE_SPEED_MPS)
    for a, b in graph.edges:
        diag = a[0] != b[0] and a[1] != b[1]
        ET.SubElement(root, "edge", {
            "id": edge_id(a, b), "from": node_id(a), "to": node_id(b), "numLanes": "1",
            "speed": speed, "length": diagonal if diag else straight, "width": width,
            "allow": VCLASS,
        })
    return ET.ElementTree(root)


def connections_tree(graph: GridGraph) -> ET.ElementTree:
    root = ET.Element("connections")
    out = graph.outgoing()
    for a, b in graph.edges:
        src = edge_id(a, b)
        for c, d in out[b]:
            ET.SubElement(root, "connection", {"from": src, "to": edge_id(c, d),
                                               "fromLane": "0", "toLane": "0"})
    return ET.ElementTree(root)


@dataclass(frozen=True)
class PlainFiles:
    nodes: str
    edges: str
    connections: str


def write_plain(graph: GridGraph, grid: Grid, prefix: str | os.PathLike[str]) -> PlainFiles:
    """Write ``{prefix}.nod.xml``, ``.edg.xml`` and ``.con.xml``; return their paths."""
    prefix = os.fspath(prefix)
    files = PlainFiles(prefix + ".nod.xml", prefix + ".edg.xml", prefix + ".con.xml")
    for tree, path in ((nodes_tree(graph, grid), files.nodes),
                       (edges_tree(graph, grid), files.edges),
                       (connections_tree(graph), files.connections)):
        ET.indent(tree, space="  ")
        tree.write(path, encoding="UTF-8", xml_declaration=True)
    return files
