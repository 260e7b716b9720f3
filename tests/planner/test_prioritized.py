import pathlib
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner.errors import NoPathError, ParameterError, PlanningFailed, PlanningInterrupted
from planner.grid import Grid, read_map
from planner.prioritized import HOPELESS_COLONY, Agent, Plan, prioritized_plan
from planner.reservations import ReservationTable
from planner.validate import validate

BENCH = pathlib.Path(__file__).resolve().parents[1] / "fixtures" / "movingai"
CROSS = Grid.from_strings(["@@.@@", "@@.@@", ".....", "@@.@@", "@@.@@"])


def _state(table):
    return [table.runs(c) for c in table.grid.free_cells()]


def test_battery_order_of_the_paper():
    g = Grid.from_strings(["......", "......", "......", "......"])
    agents = [Agent(1, (0, 0), (5, 0), battery=35), Agent(2, (0, 1), (5, 1), battery=50),
              Agent(3, (0, 2), (5, 2), battery=28), Agent(4, (0, 3), (5, 3), battery=47)]
    res = prioritized_plan(g, agents)
    assert res.solved and res.order == (3, 1, 4, 2) and res.restarts == 0
    assert res.sum_of_costs == 20 and res.makespan == 5 and res.failed_agent is None
    validate(g, res.plans, agents=agents)
    with pytest.raises(ParameterError, match="agent 1: battery"):
        prioritized_plan(g, [Agent(1, (0, 0), (5, 0))])


@pytest.mark.parametrize("planner", ["sipp", "astar"])
def test_urgent_agv_goes_first_and_the_other_gives_way(planner):
    # Figure 4: AGV 1 has the higher battery but a material shortage makes it urgent;
    # AGV 2 avoids it in the centre of the map
    agents = [Agent(1, (0, 2), (4, 2), battery=90), Agent(2, (2, 0), (2, 4), battery=10)]
    normal = prioritized_plan(CROSS, agents, planner=planner)
    assert normal.order == (2, 1) and normal.plans[2].cost == 4 and normal.plans[1].cost == 5
    res = prioritized_plan(CROSS, agents, planner=planner, urgent=(1,))
    assert res.order == (1, 2) and res.plans[1].cost == 4 and res.plans[2].cost == 5
    validate(CROSS, res.plans, agents=agents)


def test_start_cells_of_lower_priority_agents_are_avoided():
    g = Grid.from_strings(["...", "...", "..."])
    agents = [Agent(1, (0, 1), (2, 1), battery=1), Agent(2, (1, 1), (1, 0), battery=2)]
    res = prioritized_plan(g, agents)
    assert (1, 1) not in res.plans[1].cells and res.plans[1].cost == 4
    validate(g, res.plans, agents=agents)
    plain = prioritized_plan(g, agents, avoid_starts=False)   # classic PP goes straight through
    assert plain.plans[1].cost == 2
    validate(g, plain.plans, agents=agents)


def test_failure_names_the_agent_and_leaves_the_table_alone():
    g = Grid.from_strings(["......"])
    table = ReservationTable(g)
    table.park(9, (5, 0), from_time=0)
    before = _state(table)
    agents = [Agent(1, (0, 0), (3, 0), battery=1), Agent(2, (2, 0), (4, 0), battery=2)]
    res = prioritized_plan(g, agents, reservations=table)
    assert not res.solved and res.failed_agent == 1 and res.plans == {}
    assert "start cells of lower-priority agents 2 cut it off" in res.reason
    assert _state(table) == before
    with pytest.raises(PlanningFailed, match="agent 1: the start cells"):
        res.raise_for_failure()
    # a retry with another order: agent 2 first, it steps out of the way
    again = prioritized_plan(g, agents, reservations=table, restarts=3)
    assert again.solved and again.restarts == 1 and again.order == (2, 1)
    validate(g, again.plans, agents=agents)
    assert table.runs((3, 0))[-1][0] == 1      # committed: agent 1 parked on its goal
    # the goal of a third agent is taken for good
    res = prioritized_plan(g, [Agent(5, (1, 0), (5, 0), battery=0)], reservations=table,
                           commit=False)
    assert not res.solved and "occupied for good by parked agent 9" in res.reason


@pytest.mark.parametrize("planner", ["sipp", "iac"])
def test_classic_pp_stops_restarting_when_the_first_planned_agent_fails(planner):
    # agent 5's goal is held for good by parked agent 9: planned second it fails, moved to
    # the top it fails again with nothing of the batch in its way, so no order can help
    # (a jammed 1000-AGV floor spent most of its resolution time in such restarts)
    g = Grid.from_strings(["......", "......"])
    table = ReservationTable(g)
    table.park(9, (5, 0), from_time=0)
    agents = [Agent(4, (0, 1), (3, 1), battery=1), Agent(5, (1, 0), (5, 0), battery=2)]
    res = prioritized_plan(g, agents, reservations=table, restarts=20, avoid_starts=False,
                           planner=planner, seed=0)
    assert not res.solved and res.failed_agent == 5 and res.order[0] == 5
    if planner == "sipp":
        assert res.restarts == 1 and "after 1 restart" in res.reason
    else:   # the colony may fail by chance: it gets HOPELESS_COLONY tries at the top
        assert HOPELESS_COLONY <= res.restarts < 20
    # revised PP goes on: there an agent planned first avoids the others' start cells
    res = prioritized_plan(g, agents, reservations=table, restarts=20, planner=planner, seed=0)
    assert not res.solved and res.restarts == 20


def test_commit_false_and_time_limit():
    g = Grid.from_strings(["....", "...."])
    agents = [Agent(1, (0, 0), (3, 0), battery=1), Agent(2, (0, 1), (3, 1), battery=2)]
    table = ReservationTable(g)
    res = prioritized_plan(g, agents, reservations=table, commit=False)
    assert res.solved and len(table) == 0
    res = prioritized_plan(g, agents, reservations=table, time_limit=1e-9)
    assert not res.solved and "time limit" in res.reason and res.failed_agent == 1


def test_input_errors_raise():
    g = Grid.from_strings(["..@.", "..@."])
    with pytest.raises(ParameterError, match="share the start cell"):
        prioritized_plan(g, [Agent(1, (0, 0), (1, 0), 1), Agent(2, (0, 0), (1, 1), 1)])
    with pytest.raises(ParameterError, match="share the goal cell"):
        prioritized_plan(g, [Agent(1, (0, 0), (1, 0), 1), Agent(2, (0, 1), (1, 0), 1)])
    with pytest.raises(NoPathError, match=r"agent 1: no path from \(0, 0\) to \(3, 0\)"):
        prioritized_plan(g, [Agent(1, (0, 0), (3, 0), 1)])
    with pytest.raises(ParameterError, match="planner: expected one of"):
        prioritized_plan(g, [], planner="cbs")
    with pytest.raises(ParameterError, match="unknown option"):
        prioritized_plan(g, [], planner="sipp", ants=3)
    with pytest.raises(ParameterError, match="agent 1 is listed twice"):
        prioritized_plan(g, [Agent(1, (0, 0), (1, 0), 1), Agent(1, (0, 1), (1, 1), 1)])
    assert prioritized_plan(g, []).solved


def _join(old: Plan, new: Plan) -> Plan:
    """One plan for an agent re-planned at ``new.start_time`` (en route or parked)."""
    assert old.at(new.start_time) == new.start
    k = new.start_time - old.start_time
    cells = old.cells + (old.goal,) * max(0, k - len(old.cells))
    return Plan(old.agent_id, old.start_time, cells[:k] + new.cells)


@pytest.mark.parametrize("dt", [0, 2])
def test_a_long_lived_table_over_several_batches(dt):
    g = read_map(BENCH / "maps" / "random-32-32-10.map")
    rng = np.random.default_rng(5)
    free = g.free_cells()
    table = ReservationTable(g, dt_steps=dt)
    where = {}
    for a in range(8):                                    # idle AGVs parked at their depots
        where[a] = free[int(rng.integers(len(free)))]
    if len(set(where.values())) < len(where):
        pytest.skip("depots collide")
    for a, c in where.items():
        table.park(a, c, from_time=0)
    history: dict[int, Plan] = {}
    for step, now in enumerate(range(0, 200, 25)):
        table.prune(before=now - 2 * dt - 2)
        movers = sorted(rng.choice(8, size=3, replace=False).tolist())
        for a in movers:      # en route or parked: it leaves from where it is now
            where[a] = history[a].at(now) if a in history else where[a]
        taken = {history[a].goal if a in history else c for a, c in where.items()}
        agents = []
        for a in movers:
            goal = free[int(rng.integers(len(free)))]
            while goal in taken:
                goal = free[int(rng.integers(len(free)))]
            taken.add(goal)
            agents.append(Agent(a, where[a], goal, battery=float(rng.random()), start_time=now))
        res = prioritized_plan(g, agents, reservations=table)
        if not res.solved:
            continue
        for a, p in res.plans.items():
            history[a] = _join(history[a], p) if a in history else p
    assert len(history) >= 4
    # agents never planned are parked where they stand from t=0
    everyone = dict(history)
    for a, c in where.items():
        everyone.setdefault(a, Plan(a, 0, (c,)))
    validate(g, everyone, dt_steps=dt)
    assert len(table) <= 8 * 40 + 8


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), h=st.integers(2, 7), w=st.integers(2, 7),
       density=st.floats(0.0, 0.3), k=st.integers(1, 6), conn=st.sampled_from([4, 8]),
       dt=st.sampled_from([0, 1]), avoid=st.booleans(), planner=st.sampled_from(["sipp", "astar"]),
       restarts=st.sampled_from([0, 3]))
def test_random_small_instances_are_valid_or_fail_cleanly(seed, h, w, density, k, conn, dt, avoid,
                                                          planner, restarts):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((h, w)) < density)
    free = g.free_cells()
    if len(free) < 2 * k:
        return
    cells = [free[i] for i in rng.permutation(len(free))[:2 * k]]
    agents = [Agent(i, cells[2 * i], cells[2 * i + 1], battery=float(rng.integers(0, 3)),
                    start_time=int(rng.integers(0, 2))) for i in range(k)]
    table = ReservationTable(g, dt_steps=dt)
    try:
        res = prioritized_plan(g, agents, reservations=table, planner=planner, connectivity=conn,
                               avoid_starts=avoid, restarts=restarts, seed=seed)
    except NoPathError:
        return                                    # a goal walled off from its start
    if res.solved:
        assert set(res.plans) == {a.id for a in agents} and res.restarts <= restarts
        validate(g, res.plans, agents=agents, connectivity=conn, dt_steps=dt)
        assert table.agents() == {a.id for a in agents}
    else:
        assert res.failed_agent in {a.id for a in agents} and res.reason and not res.plans
        assert len(table) == 0


@pytest.mark.parametrize("name,k,planner", [("random-32-32-10", 60, "sipp"),
                                            ("room-32-32-4", 50, "sipp"),
                                            ("random-32-32-10", 15, "astar")])
def test_movingai_instances_are_solved_and_valid(name, k, planner):
    g = read_map(BENCH / "maps" / f"{name}.map")
    rows = (BENCH / "scen" / f"{name}-random-1.scen").read_text().splitlines()[1:k + 1]
    agents = []
    for i, row in enumerate(rows):
        f = row.split("\t")
        agents.append(Agent(i, (int(f[4]), int(f[5])), (int(f[6]), int(f[7]))))
    res = prioritized_plan(g, agents, planner=planner, priority="distance", restarts=50, seed=0)
    assert res.solved
    validate(g, res.plans, agents=agents)


def test_a_stop_request_interrupts_prioritized_planning_and_restores_the_table():
    g = read_map(BENCH / "maps" / "random-32-32-10.map")
    rows = (BENCH / "scen" / "random-32-32-10-random-1.scen").read_text().splitlines()[1:101]
    agents = [Agent(i, (int(f[4]), int(f[5])), (int(f[6]), int(f[7])))
              for i, f in enumerate(r.split("\t") for r in rows)]
    calls = []

    def stop():
        calls.append(time.perf_counter())
        return len(calls) > 30

    table = ReservationTable(g)
    with pytest.raises(PlanningInterrupted, match="before agent"):
        prioritized_plan(g, agents, reservations=table, priority="distance", should_stop=stop)
    assert len(calls) == 31 and len(table) == 0
    assert time.perf_counter() - calls[-1] < 1.0
    with pytest.raises(ParameterError, match="should_stop"):
        prioritized_plan(g, agents, should_stop=True)
