import numpy as np
import pytest

from planner.distance import distance_field
from planner.errors import GridError, ParameterError
from planner.grid import Grid
from planner.reservations import FOREVER, Plan, ReservationTable

OPEN = Grid.from_strings(["....", "....", "...."])


def test_plan_basics():
    p = Plan(3, 10, [(0, 0), (1, 0), (1, 0), (2, 0)])
    assert p.end_time == 13 and p.cost == 3 and p.start == (0, 0) and p.goal == (2, 0)
    assert p.at(9) is None and p.at(10) == (0, 0) and p.at(12) == (1, 0) and p.at(99) == (2, 0)
    assert list(p.runs()) == [((0, 0), 10, 10), ((1, 0), 11, 12), ((2, 0), 13, 13)]
    with pytest.raises(ParameterError):
        Plan(1, 0, [])


def test_reserve_parks_the_agent_on_its_goal():
    t = ReservationTable(OPEN)
    t.reserve(Plan(1, 0, [(0, 0), (1, 0), (2, 0)]))
    assert t.runs((2, 0)) == [(1, 2, FOREVER)]
    assert t.is_blocked((2, 0), 10**9) and t.blockers((1, 0), 1) == (1,)
    assert not t.is_blocked((1, 0), 2)
    # an agent's own reservations never block it
    assert not t.is_blocked((1, 0), 1, agent=1) and t.is_blocked((1, 0), 1, agent=2)
    assert t.free_from((2, 0)) == FOREVER and t.free_from((1, 0)) == 2
    t.reserve(Plan(2, 0, [(3, 2), (3, 1)]), park=False)
    assert t.runs((3, 1)) == [(2, 1, 1)] and t.agents() == {1, 2}


def test_safety_window_blocks_dt_steps_either_side():
    t = ReservationTable(OPEN, dt_steps=2)
    t.reserve(Plan(1, 5, [(1, 1), (2, 1)]), park=False)   # (1,1) at t=5, (2,1) at t=6
    assert [s for s in range(0, 12) if t.is_blocked((1, 1), s)] == [3, 4, 5, 6, 7]
    assert t.safe_intervals((1, 1), after=0) == [(0, 2), (8, FOREVER)]
    assert t.safe_intervals((2, 1), after=0) == [(0, 3), (9, FOREVER)]
    assert t.free_from((2, 1)) == 9


def test_park_release_and_prune():
    t = ReservationTable(OPEN, dt_steps=1)
    t.park(7, (0, 2), from_time=0)
    assert t.free_from((0, 2)) == FOREVER
    assert t.release(7, from_time=5) == 1
    assert t.runs((0, 2)) == [(7, 0, 4)] and t.free_from((0, 2)) == 6
    t.reserve(Plan(7, 5, [(0, 2), (0, 1), (0, 0)]))          # supersedes from t=5 on
    t.park(7, (0, 0), from_time=20)                          # idle there from t=20
    assert t.runs((0, 0)) == [(7, 7, 19), (7, 20, FOREVER)]
    assert t.release(7, from_time=0) == 5 and len(t) == 0
    t.reserve(Plan(1, 0, [(0, 0), (1, 0), (2, 0), (3, 0)]))
    t.reserve(Plan(2, 0, [(0, 1), (1, 1)]))
    assert t.prune(before=3) == 3   # runs ending before t=2 cannot block t >= 3 (dt=1)
    assert t.runs((2, 0)) == [(1, 2, 2)] and t.pruned_before == 3
    with pytest.raises(ParameterError, match="before the pruned horizon"):
        t.reserve(Plan(3, 1, [(3, 2)]))


def test_occupy_adds_a_second_cell_and_snapshot_restore_undo_changes():
    t = ReservationTable(OPEN, dt_steps=1)
    t.reserve(Plan(1, 5, [(1, 0), (1, 0), (2, 0)]))
    snap = t.snapshot()
    t.occupy(1, (0, 0), from_time=5, to_time=6)      # a body between (0, 0) and (1, 0)
    assert t.runs((0, 0)) == [(1, 5, 6)]
    assert t.is_blocked((0, 0), 7) and not t.is_blocked((0, 0), 8)   # + dt
    assert not t.is_blocked((0, 0), 6, agent=1)       # never blocks its own agent
    t.release(1, from_time=6)
    assert t.runs((0, 0)) == [(1, 5, 5)]               # released like any reservation
    t.park(2, (3, 2), from_time=5)
    t.restore(snap)
    assert t.runs((0, 0)) == [] and t.runs((3, 2)) == [] and t.runs((2, 0)) == [(1, 7, FOREVER)]
    with pytest.raises(ParameterError):
        t.occupy(1, (0, 0), from_time=6, to_time=5)


def test_a_snapshot_of_some_agents_restores_exactly_what_planning_them_changes():
    rng = np.random.default_rng(3)
    t = ReservationTable(OPEN, dt_steps=1, capacity=2)
    for a in range(6):
        cells = [(int(rng.integers(4)), int(rng.integers(3)))]
        for _ in range(5):
            x, y = cells[-1]
            cells.append(min(((x + 1, y), (x, y + 1), (x, y)), key=lambda c: rng.random())
                         if x < 3 and y < 2 else (x, y))
        t.reserve(Plan(a, int(rng.integers(5)), cells))
    before = {c: sorted(t.runs(c)) for c in OPEN.free_cells()}
    snap = t.snapshot([1, 4])
    t.release(1, from_time=0)
    t.reserve(Plan(4, 2, [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2)]))
    for k in range(20):                               # grow the capacity on the way
        t.occupy(4, (1, 1), from_time=100 + 2 * k, to_time=100 + 2 * k)
    t.restore(snap)
    assert {c: sorted(t.runs(c)) for c in OPEN.free_cells()} == before
    t.park(1, (2, 2), from_time=0)
    t.restore(snap)                                    # more than once
    assert {c: sorted(t.runs(c)) for c in OPEN.free_cells()} == before


def test_release_many_is_release_of_each():
    rng = np.random.default_rng(5)
    a = ReservationTable(OPEN, capacity=2)
    for agent in range(8):
        for k in range(6):
            c = (int(rng.integers(4)), int(rng.integers(3)))
            t0 = int(rng.integers(40))
            a.occupy(agent, c, from_time=t0, to_time=t0 + int(rng.integers(5)))
    b = a.copy()
    times = {1: 10, 3: 0, 4: 25, 7: 39}
    changed = a.release_many(times)
    assert changed == sum(b.release(agent, from_time=t) for agent, t in times.items()) > 0
    assert {c: sorted(a.runs(c)) for c in OPEN.free_cells()} == \
        {c: sorted(b.runs(c)) for c in OPEN.free_cells()}
    assert a.release_many({}) == 0


def test_capacity_grows_and_copy_is_independent():
    t = ReservationTable(OPEN, capacity=1)
    for a in range(6):
        t.reserve(Plan(a, 2 * a, [(1, 1), (1, 2)]), park=False)
    assert [r[1] for r in t.runs((1, 1))] == [0, 2, 4, 6, 8, 10]
    c = t.copy()
    c.release(0, from_time=0)
    assert len(c) == len(t) - 2


def test_swap_and_diagonal_crossing_queries():
    t = ReservationTable(OPEN)
    t.reserve(Plan(1, 0, [(0, 0), (1, 0)]), park=False)
    assert t.move_blocker((1, 0), (0, 0), 0, agent=2) == 1          # swap
    assert not t.move_blocked((1, 0), (0, 0), 1, agent=2)
    assert not t.move_blocked((1, 0), (0, 0), 0, agent=1)
    t.reserve(Plan(3, 4, [(1, 1), (2, 2)]), park=False)             # diagonal at t=4
    assert t.move_blocker((2, 1), (1, 2), 4) == 3
    assert t.move_blocked((1, 2), (2, 1), 4)
    assert not t.move_blocked((1, 2), (2, 1), 5)
    wide = ReservationTable(OPEN, dt_steps=1)
    wide.reserve(Plan(3, 4, [(1, 1), (2, 2)]), park=False)
    assert [s for s in range(8) if wide.move_blocked((2, 1), (1, 2), s)] == [3, 4, 5]


def test_step_distances_equal_the_bfs_distance_field():
    g = Grid.from_strings(["..@..", ".@@..", "....."])
    t = ReservationTable(g)
    d = t.step_distances((4, 0), 4)
    ref = distance_field(g, (4, 0), connectivity=4).ravel()
    assert np.array_equal(np.where(d < 0, np.inf, d), ref)
    assert t.step_distances((4, 0), 8)[g.index((0, 0))] == 7   # no corner cutting
    d8 = ReservationTable(OPEN).step_distances((3, 2), 8)
    assert d8[OPEN.index((0, 0))] == 3   # a diagonal is one step, not sqrt 2
    assert t.step_distances((4, 0), 4) is d


def test_bad_input():
    with pytest.raises(ParameterError, match="dt_steps"):
        ReservationTable(OPEN, dt_steps=-1)
    t = ReservationTable(OPEN)
    with pytest.raises(GridError):
        t.park(1, (9, 9), from_time=0)
    with pytest.raises(ParameterError, match="agent id"):
        t.park("a", (0, 0), from_time=0)
    with pytest.raises(ParameterError, match="jumps"):
        t.reserve(Plan(1, 0, [(0, 0), (2, 0)]))


def test_reserve_without_supersede_after_a_release_builds_the_same_table():
    """prioritized_plan releases a batch once and reserves each plan with supersede=False:
    the table must be the one reserve(supersede=True) builds, run for run."""
    old = Plan(1, 0, [(0, 0), (1, 0), (2, 0), (3, 0)])
    new = Plan(1, 2, [(1, 1), (1, 1), (2, 1), (3, 1)])
    a, b = ReservationTable(OPEN, dt_steps=1), ReservationTable(OPEN, dt_steps=1)
    for t in (a, b):
        t.reserve(old)
        t.reserve(Plan(2, 0, [(0, 2), (1, 2)]))
    a.reserve(new)
    b.release(1, from_time=new.start_time)
    b.reserve(new, supersede=False)
    for x, y in zip(a.arrays(), b.arrays()):
        assert np.array_equal(x, y)
    assert a.runs((1, 0)) == [(1, 1, 1)] and a.runs((3, 0)) == []
    # without the release, the old plan's later runs stay: the caller must have released
    c = ReservationTable(OPEN, dt_steps=1)
    c.reserve(old)
    c.reserve(new, supersede=False)
    assert c.runs((3, 0)) == [(1, 3, FOREVER)]
