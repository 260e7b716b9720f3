import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner import Grid, NoPathError
from planner.astar import astar
from planner.distance import distance_field
from planner.errors import GridError
from planner.path import check_path

import networkx as nx


def test_straight_and_diagonal_by_eye():
    g = Grid.from_strings(["....", "....", "...."])
    assert astar(g, (0, 0), (3, 0)).length == 3
    assert astar(g, (0, 0), (2, 2)).length == pytest.approx(2 * math.sqrt(2))
    assert astar(g, (0, 0), (2, 2), connectivity=4).length == 4


def test_detour_around_wall():
    g = Grid.from_strings([".@.", ".@.", "..."])
    r = astar(g, (0, 0), (2, 0), connectivity=4)
    assert r.length == 6 and r.cells[0] == (0, 0) and r.cells[-1] == (2, 0)
    # (0,1)->(1,2) would pass the blocked corner (1,1): 8-connected gains nothing ...
    assert astar(g, (0, 0), (2, 0)).length == 6
    # ... unless corner cutting is asked for explicitly
    assert astar(g, (0, 0), (2, 0), corner_cutting=True).length == pytest.approx(2 + 2 * math.sqrt(2))


def test_no_path_and_bad_endpoints():
    g = Grid.from_strings([".@.", "@@.", "..."])
    with pytest.raises(NoPathError, match=r"no path from \(0, 0\) to \(2, 2\)"):
        astar(g, (0, 0), (2, 2))
    with pytest.raises(GridError, match="start"):
        astar(g, (1, 0), (2, 2))
    with pytest.raises(GridError, match="goal"):
        astar(g, (0, 0), (9, 9))


def _nx_distance(g: Grid, s, t, conn):
    G = nx.Graph()
    for c in g.free_cells():
        for d, w in g.neighbors(c, connectivity=conn):
            G.add_edge(c, d, weight=w)
    G.add_nodes_from(g.free_cells())
    try:
        return nx.dijkstra_path_length(G, s, t)
    except nx.NetworkXNoPath:
        return None


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), conn=st.sampled_from([4, 8]),
       h=st.integers(2, 9), w=st.integers(2, 9), density=st.floats(0.0, 0.4))
def test_astar_is_optimal_and_valid_on_random_grids(seed, conn, h, w, density):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((h, w)) < density)
    free = g.free_cells()
    if len(free) < 2:
        return
    s, t = free[0], free[-1]
    want = _nx_distance(g, s, t, conn)
    if want is None:
        with pytest.raises(NoPathError):
            astar(g, s, t, connectivity=conn)
        return
    r = astar(g, s, t, connectivity=conn)
    check_path(g, r.cells, s, t, connectivity=conn)
    assert r.length == pytest.approx(want)
    assert distance_field(g, s, connectivity=conn)[t[1], t[0]] == pytest.approx(want)
