import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner.errors import GridError, NoPathError, ValidationError
from planner.grid import Grid
from planner.reservations import Plan, ReservationTable
from planner.sipp import sipp
from planner.spacetime_astar import spacetime_astar
from planner.validate import validate

PLANNERS = [sipp, spacetime_astar]
CROSS = Grid.from_strings(["@@.@@", "@@.@@", ".....", "@@.@@", "@@.@@"])


def _straight(agent, cells, t0=0):
    return Plan(agent, t0, cells)


@pytest.mark.parametrize("plan", PLANNERS)
def test_crossing_the_lower_priority_agv_waits(plan):
    # Figure 1: both AGVs would reach the centre (2, 2) at t=2; the lower one yields
    table = ReservationTable(CROSS)
    high = _straight(1, [(0, 2), (1, 2), (2, 2), (3, 2), (4, 2)])
    table.reserve(high)
    low = plan(CROSS, (2, 0), (2, 4), reservations=table, agent=2)
    assert low.cost == 5 and low.cells.count((2, 1)) == 2   # one wait before the crossing
    validate(CROSS, [high, low])


@pytest.mark.parametrize("plan", PLANNERS)
def test_corridor_the_lower_agv_steps_into_the_pocket(plan):
    # Figure 4: head-on in a corridor, the low-priority AGV gives way in the side pocket
    g = Grid.from_strings([".......", "@@@.@@@"])
    table = ReservationTable(g)
    high = _straight(1, [(x, 0) for x in range(7)])
    table.reserve(high)
    low = plan(g, (5, 0), (0, 0), reservations=table, agent=2)
    assert (3, 1) in low.cells and low.cost == 7
    validate(g, [high, low])


@pytest.mark.parametrize("plan", PLANNERS)
@pytest.mark.parametrize("dt", [0, 1, 2, 3])
def test_safety_window_the_crossing_is_just_outside(plan, dt):
    table = ReservationTable(CROSS, dt_steps=dt)
    high = _straight(1, [(0, 2), (1, 2), (2, 2), (3, 2), (4, 2)])   # centre at t=2
    table.reserve(high, park=False)
    low = plan(CROSS, (2, 0), (2, 4), reservations=table, agent=2)
    # the centre is blocked during [2 - dt, 2 + dt]: the low AGV enters it at 3 + dt, not before
    assert low.cells.index((2, 2)) == 3 + dt and low.cost == 5 + dt
    inside = Plan(2, 0, [(2, 0)] * (1 + dt) + [(2, 1), (2, 2), (2, 3), (2, 4)])   # at 2 + dt
    with pytest.raises(ValidationError, match="window"):
        validate(CROSS, [high, inside], dt_steps=dt)
    validate(CROSS, [high, low], dt_steps=dt)


@pytest.mark.parametrize("plan", PLANNERS)
def test_goal_is_taken_only_in_its_last_safe_interval(plan):
    g = Grid.from_strings([".....", "....."])
    table = ReservationTable(g)
    high = _straight(1, [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)])   # crosses (2, 0) at t=2
    table.reserve(high)
    low = plan(g, (2, 1), (2, 0), reservations=table, agent=2)
    assert low.end_time == 3   # arriving at t=1 would be run over at t=2
    validate(g, [high, low])
    # start == goal: it must step aside and come back
    back = plan(g, (3, 0), (3, 0), reservations=ReservationTable(g), agent=3)
    assert back.cells == ((3, 0),)
    table2 = ReservationTable(g)
    table2.reserve(high, park=False)
    aside = plan(g, (3, 1), (3, 1), reservations=table2, agent=3)
    assert aside.cells == ((3, 1),)
    table2.reserve(_straight(5, [(4, 1), (3, 1), (2, 1), (1, 1)]), park=False)
    moved = plan(g, (3, 0), (3, 0), reservations=table2, agent=3)
    validate(g, [high, moved, _straight(5, [(4, 1), (3, 1), (2, 1), (1, 1)])])


@pytest.mark.parametrize("plan", PLANNERS)
def test_parked_agvs_are_obstacles_and_failures_say_why(plan):
    g = Grid.from_strings([".....", "@@.@@", "....."])
    table = ReservationTable(g)
    table.park(9, (2, 1), from_time=0)
    with pytest.raises(NoPathError, match="no conflict-free path") as info:
        plan(g, (0, 0), (0, 2), reservations=table, agent=2)
    assert info.value.agent == 2
    with pytest.raises(NoPathError, match=r"goal \(2, 1\) is occupied for good by parked agent 9"):
        plan(g, (0, 0), (2, 1), reservations=table, agent=2)
    table.park(8, (0, 0), from_time=0)
    with pytest.raises(NoPathError, match=r"start \(0, 0\) is reserved at t=0 by agent 8"):
        plan(g, (0, 0), (4, 0), reservations=table, agent=2)
    # released from t=6: the way is open from then on
    table.release(9, from_time=6)
    p = plan(g, (4, 0), (4, 2), reservations=table, agent=2)
    assert p.at(6) == (2, 1) and p.end_time == 9
    with pytest.raises(NoPathError, match=r"goal \(4, 2\) is the start cell of a lower-priority"):
        plan(g, (4, 0), (4, 2), reservations=table, agent=2, avoid=[(4, 2)])
    with pytest.raises(GridError):
        plan(g, (0, 1), (4, 2))


@pytest.mark.parametrize("plan", PLANNERS)
def test_own_reservations_do_not_block_and_diagonals_do_not_cross(plan):
    g = Grid.from_strings(["...", "...", "..."])
    table = ReservationTable(g, dt_steps=2)
    table.park(1, (0, 0), from_time=0)
    table.release(1, from_time=5)            # parked until t=4, leaves at t=5
    p = plan(g, (0, 0), (2, 2), reservations=table, agent=1, start_time=5, connectivity=8)
    assert p.cost == 2
    table8 = ReservationTable(g)
    high = _straight(1, [(0, 0), (1, 1), (2, 2)])
    table8.reserve(high)
    low = plan(g, (1, 0), (0, 1), reservations=table8, agent=2, connectivity=8)
    assert low.cost == 2 and low.cells[1] != (0, 1)   # not across the diagonal at t=0
    validate(g, [high, low], connectivity=8)


def _random_world(seed, h, w, density, conn, dt, n_other):
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    g = Grid.from_array(blocked)
    free = g.free_cells()
    table = ReservationTable(g, dt_steps=dt)
    plans = []
    if len(free) < 2:
        return g, table, plans, free, rng
    picks = rng.permutation(len(free))
    for k in range(min(n_other, (len(free) - 2) // 2)):
        s, goal = free[picks[2 * k]], free[picks[2 * k + 1]]
        try:
            p = sipp(g, s, goal, reservations=table, agent=k, start_time=int(rng.integers(0, 4)),
                     connectivity=conn)
        except NoPathError:
            continue
        table.reserve(p)
        plans.append(p)
    return g, table, plans, free, rng


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 10**6), h=st.integers(2, 7), w=st.integers(2, 7),
       density=st.floats(0.0, 0.3), conn=st.sampled_from([4, 8]), dt=st.sampled_from([0, 0, 1, 2]),
       n_other=st.integers(0, 5))
def test_sipp_is_optimal_and_valid_against_spacetime_astar(seed, h, w, density, conn, dt, n_other):
    g, table, plans, free, rng = _random_world(seed, h, w, density, conn, dt, n_other)
    if len(free) < 2:
        return
    s, goal = free[int(rng.integers(len(free)))], free[int(rng.integers(len(free)))]
    t0 = int(rng.integers(0, 4))
    outcome = []
    for plan in PLANNERS:
        try:
            outcome.append(plan(g, s, goal, reservations=table, agent=99, start_time=t0,
                                connectivity=conn))
        except NoPathError:
            outcome.append(None)
    a, b = outcome
    assert (a is None) == (b is None)
    if a is not None:
        assert a.cost == b.cost and a.start == s and a.goal == goal and a.start_time == t0
        validate(g, plans + [a], connectivity=conn, dt_steps=dt)
        validate(g, plans + [b], connectivity=conn, dt_steps=dt)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), dt=st.sampled_from([0, 1]), conn=st.sampled_from([4, 8]))
def test_sipp_matches_spacetime_astar_under_arbitrary_traffic(seed, dt, conn):
    # random walks that ignore each other, some released early: only the optimum is compared
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((5, 6)) < 0.15)
    free = g.free_cells()
    if len(free) < 3:
        return
    table = ReservationTable(g, dt_steps=dt)
    for k in range(4):
        cell = free[int(rng.integers(len(free)))]
        cells = [cell]
        for _ in range(int(rng.integers(1, 12))):
            nb = [c for c, _ in g.neighbors(cells[-1], connectivity=conn)] + [cells[-1]]
            cells.append(nb[int(rng.integers(len(nb)))])
        table.reserve(Plan(k, int(rng.integers(0, 5)), cells), park=bool(rng.random() < 0.3))
    s, goal = free[int(rng.integers(len(free)))], free[int(rng.integers(len(free)))]
    costs = []
    for plan in PLANNERS:
        try:
            costs.append(plan(g, s, goal, reservations=table, agent=99, connectivity=conn).cost)
        except NoPathError:
            costs.append(None)
    assert costs[0] == costs[1]
