import pathlib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("planner.aco.iac")

from planner.errors import NoPathError, ParameterError  # noqa: E402
from planner.grid import Grid, read_map  # noqa: E402
from planner.pp_iac import pp_iac  # noqa: E402
from planner.prioritized import Agent, prioritized_plan  # noqa: E402
from planner.reservations import Plan, ReservationTable  # noqa: E402
from planner.validate import validate  # noqa: E402

BENCH = pathlib.Path(__file__).resolve().parents[1] / "fixtures" / "movingai"
CROSS = Grid.from_strings(["@@.@@", "@@.@@", ".....", "@@.@@", "@@.@@"])
FAST = dict(ants=10, iterations=10)


def test_crossing_the_lower_agv_waits_before_the_conflict_point():
    table = ReservationTable(CROSS, dt_steps=1)
    high = Plan(1, 0, [(0, 2), (1, 2), (2, 2), (3, 2), (4, 2)])
    table.reserve(high, park=False)
    low = pp_iac(CROSS, (2, 0), (2, 4), reservations=table, agent=2, seed=1, **FAST)
    assert low.cells.index((2, 2)) == 4 and low.cost == 6       # 2 + dt + 1, then 2 more
    validate(CROSS, [high, low], dt_steps=1)


def test_corridor_the_lower_agv_steps_aside_into_the_pocket():
    g = Grid.from_strings([".......", "@@@.@@@"])
    table = ReservationTable(g)
    high = Plan(1, 0, [(x, 0) for x in range(7)])
    table.reserve(high)
    low = pp_iac(g, (5, 0), (0, 0), reservations=table, agent=2, seed=1, **FAST)
    assert (3, 1) in low.cells
    validate(g, [high, low])
    with pytest.raises(NoPathError):      # the route alone leaves no room to give way
        pp_iac(g, (5, 0), (0, 0), reservations=table, agent=2, seed=1, corridor=0, **FAST)


def test_a_conflict_point_becomes_an_obstacle_and_the_route_changes():
    g = Grid.from_strings([".....", ".....", "....."])
    table = ReservationTable(g)
    table.park(9, (2, 1), from_time=0)           # an idle AGV in the middle of the way
    p = pp_iac(g, (0, 1), (4, 1), reservations=table, agent=2, seed=3, corridor=0, **FAST)
    assert (2, 1) not in p.cells and p.cost == 6
    validate(g, [p, Plan(9, 0, [(2, 1)])])


def test_same_seed_same_plan_and_option_errors():
    g = read_map(BENCH / "maps" / "random-32-32-10.map")
    table = ReservationTable(g)
    table.reserve(Plan(1, 0, [(11, 6), (12, 6), (13, 6)]))
    a = pp_iac(g, (9, 0), (13, 21), reservations=table, agent=2, seed=7, **FAST)
    b = pp_iac(g, (9, 0), (13, 21), reservations=table, agent=2, seed=7, **FAST)
    assert a == b
    with pytest.raises(ParameterError, match="unknown option.*antz"):
        pp_iac(g, (9, 0), (13, 21), reservations=table, agent=2, antz=3)
    with pytest.raises(ParameterError, match="attempts"):
        pp_iac(g, (9, 0), (13, 21), reservations=table, agent=2, attempts=0)


def test_pp_iac_on_movingai_is_valid():
    g = read_map(BENCH / "maps" / "random-32-32-10.map")
    rows = (BENCH / "scen" / "random-32-32-10-random-1.scen").read_text().splitlines()[1:31]
    agents = []
    for i, row in enumerate(rows):
        f = row.split("\t")
        agents.append(Agent(i, (int(f[4]), int(f[5])), (int(f[6]), int(f[7])), battery=float(i % 7)))
    res = prioritized_plan(g, agents, planner="iac", seed=0, restarts=20, **FAST)
    assert res.solved
    validate(g, res.plans, agents=agents)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), k=st.integers(1, 4), conn=st.sampled_from([4, 8]),
       dt=st.sampled_from([0, 1]))
def test_random_small_instances_are_valid_or_fail_cleanly(seed, k, conn, dt):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((5, 6)) < 0.2)
    free = g.free_cells()
    if len(free) < 2 * k:
        return
    cells = [free[i] for i in rng.permutation(len(free))[:2 * k]]
    agents = [Agent(i, cells[2 * i], cells[2 * i + 1], battery=float(i)) for i in range(k)]
    table = ReservationTable(g, dt_steps=dt)
    try:
        res = prioritized_plan(g, agents, reservations=table, planner="iac", connectivity=conn,
                               seed=seed, restarts=2, **FAST)
    except NoPathError:
        return
    if res.solved:
        validate(g, res.plans, agents=agents, connectivity=conn, dt_steps=dt)
    else:
        assert res.failed_agent is not None and res.reason and len(table) == 0


def test_cheapest_timed_plan_wins_over_a_longer_detour_without_waits():
    """The avoidance crossing (paper Figure 4): waiting two steps before the centre beats
    going round the ring, so pp-iac must return the short route with its wait."""
    from planner.grid import Grid
    from planner.pp_iac import pp_iac
    from planner.reservations import Plan, ReservationTable

    rows = ["@@@@@@@.@@@@@@@", "@.............@"] + ["@.@@@@@.@@@@@.@"] * 5 + \
        ["..............@"] + ["@.@@@@@.@@@@@.@"] * 5 + ["@.............@", "@@@@@@@.@@@@@@@"]
    grid = Grid.from_strings(rows)
    table = ReservationTable(grid, dt_steps=1)
    east = tuple((x, 7) for x in range(1, 14))           # AGV 1 crosses the centre at step 6
    table.reserve(Plan(1, 0, east))
    plan = pp_iac(grid, (7, 1), (7, 13), reservations=table, agent=2, start_time=0,
                  connectivity=4, seed=0, ants=20, iterations=30)
    assert plan.cells[-1] == (7, 13)
    assert all(c[0] == 7 for c in plan.cells)             # straight down, no detour
    assert 12 < plan.cost <= 16                           # 12 moves plus a short wait


def test_a_stop_request_reaches_the_colony_and_leaves_the_table_alone():
    import time

    from planner.errors import PlanningInterrupted

    g = read_map(BENCH / "maps" / "random-32-32-10.map")
    rows = (BENCH / "scen" / "random-32-32-10-random-1.scen").read_text().splitlines()[1:11]
    agents = [Agent(i, (int(f[4]), int(f[5])), (int(f[6]), int(f[7])), battery=float(i))
              for i, f in enumerate(r.split("\t") for r in rows)]
    table = ReservationTable(g)
    calls = []

    def stop():
        calls.append(time.perf_counter())
        return len(calls) > 5

    with pytest.raises(PlanningInterrupted):
        prioritized_plan(g, agents, reservations=table, planner="iac", seed=0, ants=20,
                         iterations=100_000, should_stop=stop)
    assert len(table) == 0 and len(calls) == 6 and time.perf_counter() - calls[-1] < 1.0
