"""Distance fields (compiled BFS and Dijkstra) against networkx on random grids."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from planner.distance import distance_field
from planner.grid import Grid


def _reference(grid: Grid, source, connectivity: int, corner_cutting: bool) -> np.ndarray:
    g = nx.Graph()
    free = [(x, y) for y in range(grid.height) for x in range(grid.width)
            if not grid.blocked[y, x]]
    g.add_nodes_from(free)
    for a in free:
        for b in free:
            if a < b and max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 and grid.can_move(
                    a, b, connectivity=connectivity, corner_cutting=corner_cutting):
                g.add_edge(a, b, weight=math.hypot(a[0] - b[0], a[1] - b[1]))
    lengths = nx.single_source_dijkstra_path_length(g, source)
    out = np.full((grid.height, grid.width), math.inf)
    for (x, y), d in lengths.items():
        out[y, x] = d
    return out


@pytest.mark.parametrize("connectivity, corner_cutting", [(4, False), (8, False), (8, True)])
@pytest.mark.parametrize("seed", range(4))
def test_fields_match_networkx_shortest_paths(seed, connectivity, corner_cutting):
    rng = np.random.default_rng(seed)
    blocked = rng.random((9, 12)) < 0.3
    blocked[0, 0] = False
    grid = Grid.from_array(blocked.astype(int))
    got = distance_field(grid, (0, 0), connectivity=connectivity, corner_cutting=corner_cutting)
    want = _reference(grid, (0, 0), connectivity, corner_cutting)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    finite = np.isfinite(want)
    assert np.allclose(got[finite], want[finite])
    assert np.isinf(got[blocked]).all()
