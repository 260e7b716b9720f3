import math

import pytest

from networks.errors import IdError
from networks.geometry import cell_center, edge_length, lane_cell, lane_point, point_cell
from planner import Grid

G = Grid.from_strings(["....", "....", "...."], pitch=2.0)  # width 4, height 3
P = 2.0


def test_cell_centres_put_row_zero_at_the_top():
    assert cell_center((0, 0), P, G) == (1.0, 5.0)  # top-left cell: largest y
    assert cell_center((3, 2), P, G) == (7.0, 1.0)  # bottom-right: smallest y
    for cell in G.free_cells():
        assert point_cell(*cell_center(cell, P, G), P, G) == cell
    assert point_cell(0.01, 5.99, P, G) == (0, 0) and point_cell(7.99, 0.01, P, G) == (3, 2)


def test_lane_point_runs_along_the_cell_axis():
    assert lane_point("e0_0-1_0", 0.0, P, G) == (1.0, 5.0)
    assert lane_point("e0_0-1_0", 2.0, P, G) == (3.0, 5.0)
    assert lane_point("e0_0-1_0", 0.5, P, G) == (1.5, 5.0)
    assert lane_point("e1_1-1_2", 1.0, P, G) == (3.0, 2.0)   # south = down in the workshop
    x, y = lane_point("e0_0-1_1", math.sqrt(2.0), P, G)       # half a diagonal
    assert x == pytest.approx(2.0) and y == pytest.approx(4.0)
    x, y = lane_point("e0_0-1_1", edge_length("e0_0-1_1", P), P, G)
    assert (x, y) == pytest.approx(cell_center((1, 1), P, G))
    # a vehicle's back (front position minus its length) extrapolates behind the start cell
    assert lane_point("e1_0-2_0", -1.0, P, G) == (2.0, 5.0)


def test_lane_cell_splits_each_edge_at_its_midpoint():
    assert lane_cell("e0_0-1_0", 0.0, P) == ((0, 0), 0.0)
    assert lane_cell("e0_0-1_0", 0.9, P) == ((0, 0), 0.9)
    assert lane_cell("e0_0-1_0", 1.0, P) == ((1, 0), -1.0)
    assert lane_cell("e0_0-1_0", 2.0, P) == ((1, 0), 0.0)   # a stop at the edge end = at the cell
    cell, off = lane_cell("e1_1-0_0", 2.0, P)
    assert cell == (0, 0) and off == pytest.approx(2.0 - 2 * math.sqrt(2.0))
    assert lane_cell("e1_1-0_0", 2 * math.sqrt(2.0), P).offset_m == pytest.approx(0.0)
    with pytest.raises(IdError):
        lane_cell(":n1_1_0", 0.0, P)
