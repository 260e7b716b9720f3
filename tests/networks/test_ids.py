import pytest
from hypothesis import given, strategies as st

from networks.errors import IdError
from networks.ids import (cells_to_edges, edge_cells, edge_id, edges_to_cells, lane_id, node_cell,
                          node_id, place_id)


def test_ids_are_readable_functions_of_cells():
    assert node_id((3, 4)) == "n3_4"
    assert edge_id((3, 4), (4, 4)) == "e3_4-4_4"
    assert lane_id("e3_4-4_4") == "e3_4-4_4_0"
    assert place_id("S1", "e8_5-9_5") == "S1@e8_5-9_5"
    assert node_cell("n12_0") == (12, 0)
    assert edge_cells("e10_2-11_3") == ((10, 2), (11, 3))


@pytest.mark.parametrize("bad", ["", "n3_4", "e3_4-4_4_0", ":n3_4_0", "e3_4", "e3_4-4_x", "E1_1-1_2"])
def test_foreign_edge_ids_raise(bad):
    with pytest.raises(IdError):
        edge_cells(bad)


def test_waits_are_skipped_and_the_inverse_restores_the_moves():
    path = [(0, 0), (0, 0), (1, 0), (1, 1), (1, 1), (1, 1), (2, 2)]
    edges = cells_to_edges(path)
    assert edges == ["e0_0-1_0", "e1_0-1_1", "e1_1-2_2"]
    assert edges_to_cells(edges) == [(0, 0), (1, 0), (1, 1), (2, 2)]
    assert cells_to_edges([(5, 5), (5, 5)]) == [] and edges_to_cells([]) == []


def test_jumps_and_broken_routes_raise():
    with pytest.raises(IdError, match=r"step 1: \(1, 0\) -> \(3, 0\)"):
        cells_to_edges([(0, 0), (1, 0), (3, 0)])
    with pytest.raises(IdError, match="does not start where"):
        edges_to_cells(["e0_0-1_0", "e2_0-3_0"])


_step = st.sampled_from([(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, -1), (1, -1)])


@given(st.lists(_step, min_size=1, max_size=40))
def test_round_trip_of_random_walks(steps):
    cells = [(50, 50)]
    for dx, dy in steps:
        cells.append((cells[-1][0] + dx, cells[-1][1] + dy))
    moved = [c for k, c in enumerate(cells) if k == 0 or c != cells[k - 1]]
    edges = cells_to_edges(cells)
    assert len(edges) == len(moved) - 1
    assert edges_to_cells(edges) == (moved if edges else [])
