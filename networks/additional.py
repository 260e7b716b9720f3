"""The additional file: the AGV type, stopping places for the sites, obstacles as polygons.

Each site cell gets one stopping place on *every* edge into it, because an AGV may reach the
cell from any side. The place covers the half of the edge inside the cell (``length / 2`` to
``length``; for a diagonal that is exactly the part inside the cell) and ends at the cell
centre, where a stopped AGV's front is (:mod:`networks.geometry`). Ids are
``{site}@{edge}`` (:func:`networks.ids.place_id`); the ``name`` attribute is the site name.

- stations: ``busStop`` (the generic stopping place, queryable through ``libsumo.busstop``;
  TraCI has no container-stop domain),
- chargers: ``chargingStation`` with ``power`` in W and ``efficiency`` (one per cell),
- depots: ``parkingArea`` with room for one AGV (a parked AGV leaves the lane).

Blocked cells are drawn as grey ``poly`` elements (one per horizontal run of blocked cells),
so that sumo-gui and netedit show the machines and walls of the workshop.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from networks.errors import SitesError
from networks.geometry import edge_length
from networks.ids import edge_id, lane_id, place_id
from networks.plainxml import GridGraph
from networks.sites import Sites
from networks.vtype import AgvType, vtype_element
from planner.grid import Cell, Grid

__all__ = ["StoppingPlace", "stopping_places", "additional_tree", "write_additional"]

OBSTACLE_COLOR = "128,128,128"


def _fmt(value: float) -> str:
    return format(float(value), ".12g")


@dataclass(frozen=True)
class StoppingPlace:
    """One SUMO stopping place: ``kind`` is the XML element (``busStop``, ...)."""

    id: str
    kind: str
    site: str
    cell: Cell
    edge: str
    start_pos: float
    end_pos: float


def stopping_places(graph: GridGraph, grid: Grid, sites: Sites) -> tuple[StoppingPlace, ...]:
    """The stopping places of ``sites``, in file order, each cell's edges in move order."""
    sites.check(grid)
    into = graph.incoming()
    places: list[StoppingPlace] = []

    def add(kind: str, site: str, cell: Cell, key: str) -> None:
        edges = into.get(cell)
        if not edges:
            raise SitesError(f"cell {cell} has no free neighbour, so no edge leads into it",
                             key=key)
        for a, b in edges:
            e = edge_id(a, b)
            length = edge_length(e, grid.pitch)
            places.append(StoppingPlace(place_id(site, e), kind, site, cell, e,
                                        0.5 * length, length))

    for name, cell in sites.stations.items():
        add("busStop", name, cell, f"stations.{name}")
    for name, charger in sites.chargers.items():
        for i, cell in enumerate(charger.cells):
            add("chargingStation", name, cell, f"chargers.{name}[{i}]")
    for name, cell in sites.depots.items():
        add("parkingArea", name, cell, f"depots.{name}")
    return tuple(places)


def _obstacle_runs(grid: Grid) -> list[tuple[int, int, int]]:
    """``(y, x0, x1)`` for each maximal run ``x0..x1-1`` of blocked cells in row ``y``."""
    runs = []
    for y in range(grid.height):
        row = np.concatenate(([False], grid.blocked[y], [False])).astype(np.int8)
        d = np.diff(row)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        runs += [(y, int(s), int(e)) for s, e in zip(starts, ends)]
    return runs


def additional_tree(grid: Grid, places: tuple[StoppingPlace, ...], sites: Sites,
                    vtype: AgvType) -> ET.ElementTree:
    root = ET.Element("additional")
    root.append(vtype_element(vtype))
    for pl in places:
        attrs = {"id": pl.id, "lane": lane_id(pl.edge), "startPos": _fmt(pl.start_pos),
                 "endPos": _fmt(pl.end_pos), "name": pl.site}
        if pl.kind == "chargingStation":
            ch = sites.chargers[pl.site]
            attrs |= {"power": _fmt(ch.power_kw * 1000.0), "efficiency": _fmt(ch.efficiency)}
        elif pl.kind == "parkingArea":
            attrs |= {"roadsideCapacity": "1"}
        ET.SubElement(root, pl.kind, attrs)
    p, h = grid.pitch, grid.height
    for y, x0, x1 in _obstacle_runs(grid):
        top, bottom = (h - y) * p, (h - y - 1) * p
        shape = " ".join(f"{_fmt(x)},{_fmt(yy)}" for x, yy in
                         ((x0 * p, bottom), (x1 * p, bottom), (x1 * p, top), (x0 * p, top)))
        ET.SubElement(root, "poly", {"id": f"obstacle{x0}_{y}", "type": "obstacle",
                                     "color": OBSTACLE_COLOR, "fill": "1", "layer": "-1",
                                     "shape": shape})
    return ET.ElementTree(root)


def write_additional(tree: ET.ElementTree, path: str | os.PathLike[str]) -> None:
    ET.indent(tree, space="  ")
    tree.write(os.fspath(path), encoding="UTF-8", xml_declaration=True)
