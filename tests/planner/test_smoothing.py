import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner import Grid, NoPathError, ParameterError
from planner.astar import astar
from planner.smoothing import _basis, blocked_samples, bspline, smooth_path


def _check(grid, curve, start, goal, step=0.05):
    assert len(blocked_samples(grid, curve)) == 0
    assert tuple(curve[0]) == start and tuple(curve[-1]) == goal
    assert np.max(np.hypot(*np.diff(curve, axis=0).T)) <= step + 1e-12


def test_basis_is_a_partition_of_unity_and_clamped():
    u = np.linspace(0, 1, 101)
    b = _basis(7, 3, u)
    assert np.allclose(b.sum(axis=1), 1.0) and (b >= -1e-12).all()
    ctrl = np.array([[0, 0], [1, 2], [3, 3], [4, 0], [6, 1], [7, 4], [9, 4]], dtype=float)
    pts = bspline(ctrl, 3, np.array([0.0, 1.0]))
    assert np.allclose(pts, ctrl[[0, -1]])


def test_degree_one_is_the_polyline():
    ctrl = np.array([[0, 0], [2, 0], [2, 2]], dtype=float)
    pts = bspline(ctrl, 1, np.array([0.0, 0.25, 0.5, 0.75, 1.0]))
    assert np.allclose(pts, [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]])


def test_straight_route_stays_straight():
    g = Grid.from_strings(["......"])
    curve = smooth_path(g, [(x, 0) for x in range(6)])
    _check(g, curve, (0, 0), (5, 0))
    assert np.allclose(curve[:, 1], 0) and np.all(np.diff(curve[:, 0]) > 0)


def test_corner_is_rounded_where_there_is_room():
    g = Grid.from_strings(["....."] * 5)
    route = [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (4, 1), (4, 2), (4, 3), (4, 4)]
    curve = smooth_path(g, route)
    _check(g, curve, (0, 0), (4, 4))
    assert np.min(np.hypot(curve[:, 0] - 4, curve[:, 1])) > 0.5  # it cuts the corner


def test_tight_corner_around_a_block_is_refined():
    # the route hugs the block; the plain curve through (0,0) (3,0) (3,3) would cut (2,1)
    g = Grid.from_strings([
        "....",
        "@@@.",
        "@@@.",
        "@@@.",
    ])
    route = [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (3, 3)]
    plain = bspline(np.array([(0, 0), (3, 0), (3, 3)], float), 2, np.linspace(0, 1, 500))
    assert len(blocked_samples(g, plain))  # the unrefined curve enters a blocked cell
    _check(g, smooth_path(g, route), (0, 0), (3, 3))


def test_diagonal_past_a_corner_touches_but_does_not_enter():
    g = Grid.from_strings([".@", ".."])
    assert len(blocked_samples(g, np.array([[0.5, 0.5], [0.25, 0.25], [0.75, 0.75]]))) == 0
    assert list(blocked_samples(g, np.array([[0.9, 0.1], [-0.6, 0.0], [0.0, 1.6]]))) == [0, 1, 2]
    _check(g, smooth_path(g, [(0, 0), (1, 1)]), (0, 0), (1, 1))


def test_single_cell_and_errors():
    g = Grid.from_strings([".@."])
    assert smooth_path(g, [(0, 0)]).tolist() == [[0.0, 0.0]]
    with pytest.raises(ParameterError, match="degree"):
        smooth_path(g, [(0, 0)], degree=0)
    with pytest.raises(ParameterError, match="step"):
        smooth_path(g, [(0, 0)], step=0)
    with pytest.raises(ParameterError, match="blocked"):
        smooth_path(g, [(0, 0), (1, 0), (2, 0)])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), conn=st.sampled_from([4, 8]), cut=st.booleans(),
       degree=st.integers(1, 4), simplify=st.booleans(), density=st.floats(0.0, 0.4))
def test_smoothed_curve_never_enters_a_blocked_cell(seed, conn, cut, degree, simplify, density):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((9, 11)) < density)
    free = g.free_cells()
    if len(free) < 2:
        return
    s, t = free[0], free[-1]
    try:
        route = astar(g, s, t, connectivity=conn, corner_cutting=cut).cells
    except NoPathError:
        return
    curve = smooth_path(g, route, degree=degree, simplify=simplify, step=0.1)
    _check(g, curve, s, t, step=0.1)
    length = float(np.sum(np.hypot(*np.diff(curve, axis=0).T)))
    assert length <= math.sqrt(2) * len(route) + 1e-9
