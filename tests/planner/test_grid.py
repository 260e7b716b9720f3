import math

import numpy as np
import pytest

from planner import Grid, MapFormatError, parse_map, read_map
from planner.errors import GridError, ParameterError

TINY = "type octile\nheight 3\nwidth 4\nmap\n.@..\n....\nT.G.\n"


def test_parse_map_orientation_x_is_column_y_is_row():
    g = parse_map(TINY)
    assert (g.width, g.height) == (4, 3)
    assert not g.is_free((1, 0)) and g.is_free((0, 0))
    assert not g.is_free((0, 2)) and g.is_free((2, 2))  # 'G' is free, 'T' blocked
    assert g.free_count == 10


@pytest.mark.parametrize("text, line, words", [
    ("type octile\nheigth 3\nwidth 4\nmap\n....\n", 2, "header line"),
    ("type octile\nheight x\nwidth 4\nmap\n....\n", 2, "positive integer"),
    ("type octile\nheight 2\nwidth 4\nmap\n....\n...\n", 6, "expected 4 characters"),
    ("type octile\nheight 2\nwidth 4\nmap\n....\n..x.\n", 6, "unknown character 'x'"),
    ("type octile\nheight 3\nwidth 4\nmap\n....\n....\n", 7, "expected 3 grid rows"),
    ("type octile\nheight 3\nwidth 4\n", 3, "missing 'map'"),
])
def test_malformed_maps_name_file_and_line(text, line, words):
    with pytest.raises(MapFormatError) as info:
        parse_map(text, source="m.map")
    assert info.value.line == line
    assert str(info.value).startswith(f"m.map:{line}: ")
    assert words in str(info.value)


def test_read_map_missing_file(tmp_path):
    with pytest.raises(MapFormatError, match="cannot read map"):
        read_map(tmp_path / "none.map")


def test_from_array_and_pitch_validation():
    g = Grid.from_array([[0, 1], [0, 0]], pitch=2.5)
    assert g.pitch == 2.5 and g.blocked[0, 1]
    with pytest.raises(ParameterError):
        Grid.from_array([[0]], pitch=0)
    with pytest.raises(GridError):
        Grid.from_array(np.zeros((0, 3)))


def test_diagonal_never_cuts_a_blocked_corner_unless_asked():
    g = Grid.from_strings(["..", "@."])
    assert not g.can_move((0, 0), (1, 1))  # passes the corner (0, 1)
    assert g.can_move((0, 0), (1, 1), corner_cutting=True)
    assert not g.can_move((0, 0), (1, 1), connectivity=4)
    nbrs = dict(g.neighbors((0, 0)))
    assert nbrs == {(1, 0): 1.0}
    nbrs = dict(g.neighbors((0, 0), corner_cutting=True))
    assert nbrs == {(1, 0): 1.0, (1, 1): math.sqrt(2)}


def test_neighbor_table_matches_can_move_everywhere():
    rng = np.random.default_rng(3)
    g = Grid.from_array(rng.random((7, 9)) < 0.3)
    for conn in (4, 8):
        for cut in (False, True):
            nbr, cost = g.neighbor_table(conn, corner_cutting=cut)
            for i in range(g.width * g.height):
                a = g.cell(i)
                got = {g.cell(j) for j in nbr[i] if j >= 0}
                want = {(a[0] + dx, a[1] + dy) for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1),
                                                               (1, 1), (-1, 1), (-1, -1), (1, -1))
                        if g.can_move(a, (a[0] + dx, a[1] + dy), connectivity=conn,
                                      corner_cutting=cut)}
                assert got == want


def test_require_free_messages():
    g = Grid.from_strings([".@"], name="t")
    with pytest.raises(GridError, match=r"start \(5, 0\) is outside the 2x1 map t"):
        g.require_free((5, 0), "start")
    with pytest.raises(GridError, match=r"goal \(1, 0\) is on an obstacle"):
        g.require_free((1, 0), "goal")


def test_maps_beyond_the_size_limit_are_refused_at_the_header():
    from planner.grid import MAX_MAP_CELLS, parse_map

    assert MAX_MAP_CELLS == 1024 * 1024
    text = "type octile\nheight 2000\nwidth 2000\nmap\n"  # the rows are never read
    with pytest.raises(MapFormatError) as info:
        parse_map(text, source="huge.map")
    assert str(info.value) == ("huge.map:2: 2000 x 2000 = 4000000 cells: at most 1048576 cells "
                               "(1024 x 1024) are supported")
    parse_map("type octile\nheight 1\nwidth 1024\nmap\n" + "." * 1024 + "\n")  # inside
