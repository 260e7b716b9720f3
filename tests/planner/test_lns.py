import pathlib
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner.errors import (NoPathError, ParameterError, PlannerError, PlanningFailed,
                            PlanningInterrupted)
from planner.grid import Grid, read_map
from planner.lns import NEIGHBOURHOODS, LnsResult, improve, lns_plan, warm_up
from planner.prioritized import Agent, Plan, prioritized_plan
from planner.reservations import ReservationTable
from planner.validate import validate

BENCH = pathlib.Path(__file__).resolve().parents[1] / "fixtures" / "movingai"

# agent 1 (planned first) runs up column 2 and along the top row through agent 2's start;
# agent 2 ducks into the pocket (4, 1) and waits there until agent 1 has passed: 6 + 8 = 14.
# The other way round agent 2 walks left first and agent 1 waits one step: 7 + 3 = 10.
POCKET = Grid.from_strings([".......",
                            "...@.@.",
                            ".@.@..@"])
POCKET_AGENTS = [Agent(1, (2, 2), (6, 0)), Agent(2, (4, 0), (1, 0))]


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warm_up()    # load the kernels before anything is timed


def _movingai(name, k):
    g = read_map(BENCH / "maps" / f"{name}.map")
    rows = (BENCH / "scen" / f"{name}-random-1.scen").read_text().splitlines()[1:k + 1]
    agents = []
    for i, row in enumerate(rows):
        f = row.split("\t")
        agents.append(Agent(i, (int(f[4]), int(f[5])), (int(f[6]), int(f[7]))))
    return g, agents


def _pp(grid, agents, dt=0, **kw):
    res = prioritized_plan(grid, agents, reservations=ReservationTable(grid, dt_steps=dt),
                           commit=False, **kw)
    assert res.solved
    return res


def test_the_first_planned_agent_blocks_and_lns_swaps_the_order():
    pp = _pp(POCKET, POCKET_AGENTS, priority="given", avoid_starts=False)
    assert pp.sum_of_costs == 14 and pp.plans[2].cost == 8
    r = improve(POCKET, POCKET_AGENTS, pp.plans, time_limit=5, max_iterations=30, seed=1)
    assert isinstance(r, LnsResult)
    assert r.initial_sum_of_costs == 14 and r.sum_of_costs == 10 and r.lower_bound == 9
    assert r.plans[2].cost == 3 and r.plans[1].cost == 7 and r.improvements >= 1
    assert r.history[0][1] == 14 and r.history[-1][1] == 10
    validate(POCKET, r.plans, agents=POCKET_AGENTS)


def test_revised_pp_detour_around_a_start_is_undone():
    # revised PP sends agent 1 around the start cell of agent 2; LNS lets it follow agent 2
    g = Grid.from_strings(["...", "...", "..."])
    agents = [Agent(1, (0, 1), (2, 1), battery=1), Agent(2, (1, 1), (1, 0), battery=2)]
    pp = _pp(g, agents)
    assert pp.sum_of_costs == 5
    r = improve(g, agents, pp.plans, time_limit=5, seed=0)
    assert r.sum_of_costs == r.lower_bound == 3
    assert r.iterations <= 10       # it stops at the lower bound, long before the clock
    validate(g, r.plans, agents=agents)


def test_unchanged_plans_are_the_given_objects():
    g = Grid.from_strings(["....", "...."])
    agents = [Agent(1, (0, 0), (3, 0)), Agent(2, (0, 1), (3, 1))]
    pp = _pp(g, agents, priority="given")
    r = improve(g, agents, pp.plans, time_limit=1)
    assert r.iterations == 0 and r.sum_of_costs == r.initial_sum_of_costs == 6
    assert all(r.plans[a.id] is pp.plans[a.id] for a in agents)


@pytest.mark.parametrize("name,k,dt", [("random-32-32-10", 120, 0), ("room-32-32-4", 50, 0),
                                       ("warehouse-10-20-10-2-1", 60, 0),
                                       ("random-32-32-10", 40, 1), ("maze-32-32-2", 20, 2)])
def test_movingai_solutions_are_valid_and_never_worse(name, k, dt):
    g, agents = _movingai(name, k)
    pp = _pp(g, agents, dt=dt, priority="distance", restarts=100, seed=0)
    r = improve(g, agents, pp.plans, time_limit=20, max_iterations=150, seed=3, dt_steps=dt)
    validate(g, r.plans, agents=agents, dt_steps=dt)
    assert r.sum_of_costs == sum(p.cost for p in r.plans.values())
    assert r.lower_bound <= r.sum_of_costs <= r.initial_sum_of_costs == pp.sum_of_costs
    socs = [c for _, c in r.history]
    assert all(a > b for a, b in zip(socs, socs[1:])) and len(socs) == r.improvements + 1
    assert sum(r.uses.values()) == r.iterations
    assert sum(r.gains.values()) == pp.sum_of_costs - r.sum_of_costs


def test_room_pp_is_improved_strictly():
    g, agents = _movingai("room-32-32-4", 50)
    pp = _pp(g, agents, priority="distance", restarts=100, seed=0)
    r = improve(g, agents, pp.plans, time_limit=20, max_iterations=300, seed=0)
    assert r.sum_of_costs < pp.sum_of_costs and r.improvements > 0
    validate(g, r.plans, agents=agents)


@pytest.mark.parametrize("h", NEIGHBOURHOODS)
def test_each_neighbourhood_alone_improves(h):
    g, agents = _movingai("random-32-32-10", 150)
    pp = _pp(g, agents, priority="distance", restarts=100, seed=0)
    r = improve(g, agents, pp.plans, time_limit=20, max_iterations=100, seed=0, neighbourhoods=(h,))
    assert r.uses == {h: 100} and r.gains[h] > 0 and r.sum_of_costs < pp.sum_of_costs
    validate(g, r.plans, agents=agents)


def test_eight_connected_with_later_start_times():
    g, agents = _movingai("random-32-32-10", 60)
    agents = [Agent(a.id, a.start, a.goal, start_time=a.id % 3) for a in agents]
    pp = _pp(g, agents, dt=1, connectivity=8, priority="distance", restarts=100, seed=0)
    r = improve(g, agents, pp.plans, time_limit=20, max_iterations=100, seed=0, dt_steps=1,
                connectivity=8)
    assert r.sum_of_costs <= pp.sum_of_costs
    validate(g, r.plans, agents=agents, connectivity=8, dt_steps=1)


def test_time_limit_is_honoured_within_ten_percent():
    g, agents = _movingai("random-32-32-10", 200)
    pp = _pp(g, agents, priority="distance", restarts=100, seed=0)
    for limit in (0.3, 1.0):
        t, c = time.perf_counter(), time.process_time()
        r = improve(g, agents, pp.plans, time_limit=limit, seed=0)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        assert r.sum_of_costs > r.lower_bound            # the clock, not the optimum, stopped it
        assert r.seconds <= wall and r.seconds >= 0.9 * limit
        # the overrun is bounded on the CPU time the call used: on this shared machine the
        # wall time also holds time the process did not run (a clean-clone run once took
        # 0.98 s of wall for a 0.3 s limit); a call that works past its deadline fails here
        assert cpu <= 1.1 * limit
        validate(g, r.plans, agents=agents)
    # lns_plan on 100 agents, which prioritized planning solves without restarts (200 need
    # several, and on a loaded machine they can eat the whole second)
    g, agents = _movingai("random-32-32-10", 100)
    t = time.perf_counter()
    r = lns_plan(g, agents, time_limit=1.0, seed=0)
    assert time.perf_counter() - t <= 1.1 and 0 < r.pp_seconds < r.seconds
    assert r.sum_of_costs < r.initial_sum_of_costs


def test_same_seed_same_result():
    g, agents = _movingai("random-32-32-10", 100)
    pp = _pp(g, agents, priority="distance", restarts=100, seed=0)
    runs = [improve(g, agents, pp.plans, time_limit=30, max_iterations=120, seed=7)
            for _ in range(2)]
    assert runs[0].plans == runs[1].plans and runs[0].uses == runs[1].uses
    assert runs[0].sum_of_costs == runs[1].sum_of_costs
    a = lns_plan(g, agents, time_limit=30, seed=5, max_iterations=60)
    b = lns_plan(g, agents, time_limit=30, seed=5, max_iterations=60)
    assert a.plans == b.plans and a.iterations == b.iterations == 60


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), h=st.integers(2, 6), w=st.integers(2, 7),
       density=st.floats(0.0, 0.3), k=st.integers(1, 6), conn=st.sampled_from([4, 8]),
       dt=st.sampled_from([0, 1, 2]), size=st.integers(1, 4))
def test_random_small_instances_stay_valid_and_never_get_worse(seed, h, w, density, k, conn, dt,
                                                               size):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((h, w)) < density)
    free = g.free_cells()
    if len(free) < 2 * k:
        return
    cells = [free[i] for i in rng.permutation(len(free))[:2 * k]]
    agents = [Agent(i, cells[2 * i], cells[2 * i + 1], start_time=int(rng.integers(0, 3)))
              for i in range(k)]
    try:
        pp = prioritized_plan(g, agents, reservations=ReservationTable(g, dt_steps=dt),
                              connectivity=conn, priority="given", avoid_starts=False,
                              restarts=5, seed=seed)
    except NoPathError:
        return
    if not pp.solved:
        return
    r = improve(g, agents, pp.plans, time_limit=10, max_iterations=25, seed=seed,
                neighbourhood_size=size, dt_steps=dt, connectivity=conn)
    assert set(r.plans) == {a.id for a in agents}
    assert r.lower_bound <= r.sum_of_costs <= pp.sum_of_costs
    validate(g, r.plans, agents=agents, connectivity=conn, dt_steps=dt)


def test_no_initial_solution_raises_planning_failed():
    g = Grid.from_strings(["......"])              # a corridor: the two cannot pass
    agents = [Agent(1, (0, 0), (5, 0)), Agent(2, (5, 0), (0, 0))]
    with pytest.raises(PlanningFailed, match="agent"):
        lns_plan(g, agents, time_limit=0.5, restarts=3)
    g = Grid.from_strings(["..@.."])
    with pytest.raises(NoPathError, match="agent 1: no path"):
        lns_plan(g, [Agent(1, (0, 0), (4, 0))], time_limit=0.5)


def test_bad_parameters_raise_parameter_error():
    pp = _pp(POCKET, POCKET_AGENTS, priority="given", avoid_starts=False)
    plans = pp.plans

    def call(**kw):
        args = {"time_limit": 1.0, **kw}
        return improve(POCKET, POCKET_AGENTS, args.pop("plans", plans), **args)

    cases = [({"time_limit": 0}, "time_limit: expected a positive number"),
             ({"time_limit": -1.0}, "time_limit"), ({"time_limit": "1"}, "time_limit"),
             ({"time_limit": float("inf")}, "time_limit"),
             ({"neighbourhood_size": 0}, "neighbourhood_size: expected a positive integer"),
             ({"neighbourhood_size": 2.5}, "neighbourhood_size"),
             ({"neighbourhoods": ("agent", "walk")}, "neighbourhoods: expected distinct names"),
             ({"neighbourhoods": ()}, "neighbourhoods"),
             ({"neighbourhoods": ("random", "random")}, "neighbourhoods"),
             ({"max_iterations": -1}, "max_iterations"),
             ({"reaction_factor": 1.5}, "reaction_factor: expected a number in"),
             ({"should_stop": 3}, "should_stop: expected a callable"),
             ({"max_expansions": 0}, "max_expansions"),
             ({"dt_steps": -1}, "dt_steps"), ({"connectivity": 6}, "connectivity"),
             ({"plans": {1: plans[1]}}, "agent 2 has no plan"),
             ({"plans": [plans[1], plans[2], Plan(9, 0, ((0, 0),))]}, "agent 9 has a plan but"),
             ({"plans": {1: plans[1], 2: Plan(2, 0, ((4, 0), (3, 0)))}}, "expected the goal"),
             ({"plans": {1: plans[1], 2: Plan(2, 1, plans[2].cells)}}, "starts at"),
             ({"plans": [plans[1], plans[1]]}, "two plans for agent 1"),
             ({"plans": {1: plans[1], 2: "x"}}, "expected planner.reservations.Plan")]
    for kw, message in cases:
        with pytest.raises(ParameterError, match=message):
            call(**kw)
    with pytest.raises(ParameterError, match="neighbourhood_size"):
        lns_plan(POCKET, POCKET_AGENTS, time_limit=1, neighbourhood_size=-2)
    assert issubclass(ParameterError, PlannerError)


def _stop_after(n):
    calls = []

    def should_stop():
        calls.append(time.perf_counter())
        return len(calls) > n

    return should_stop, calls


def test_a_stop_request_interrupts_lns_with_the_result_so_far():
    g, agents = _movingai("random-32-32-10", 150)
    pp = _pp(g, agents, priority="distance", restarts=100, seed=0)
    stop, calls = _stop_after(40)
    with pytest.raises(PlanningInterrupted, match="after 40 iterations") as err:
        improve(g, agents, pp.plans, time_limit=60, seed=0, should_stop=stop)
    assert time.perf_counter() - calls[-1] < 1.0 and len(calls) == 41
    r = err.value.result
    assert isinstance(r, LnsResult) and r.iterations == 40
    assert r.sum_of_costs <= pp.sum_of_costs
    validate(g, r.plans, agents=agents)
    stop, calls = _stop_after(10)
    with pytest.raises(PlanningInterrupted):
        lns_plan(g, agents, time_limit=60, seed=0, should_stop=stop)
