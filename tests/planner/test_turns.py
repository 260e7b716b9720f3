"""Turning in place (issue 13): headings, the turn cost, and the planners that wait for turns.

The oracle of optimality is a breadth-first search over (cell, heading, steps waited, t)
written here from the public table queries only: it shares no code with the kernels.
"""

import math

import numpy as np
import pytest

from planner import (Agent, Grid, Plan, ReservationTable, end_heading, heading, prioritized_plan,
                     sipp, spacetime_astar, turn_cost, validate)
from planner.errors import NoPathError, ParameterError, ValidationError
from planner.grid import moves
from planner.lns import improve
from planner.reservations import FOREVER
from planner.validate import violations

PLANNERS = [sipp, spacetime_astar]
OPEN = Grid.from_strings(["......"] * 5)


# -- headings and the cost ----------------------------------------------------------------
def _angle(h):
    dx, dy = moves(8)[h]
    return math.degrees(math.atan2(-dy, dx))     # y grows downwards on the map


@pytest.mark.parametrize("turn_steps", [0, 1, 2, 3, 5])
def test_turn_cost_is_ceil_of_the_angle_over_90_times_turn_steps(turn_steps):
    for a in range(8):
        for b in range(8):
            angle = abs(_angle(a) - _angle(b)) % 360
            angle = min(angle, 360 - angle)
            want = math.ceil(round(angle / 90 * turn_steps, 9))
            assert turn_cost(a, b, turn_steps) == want, (a, b)
        assert turn_cost(None, a, turn_steps) == 0
    assert turn_cost(0, 2, 2) == 4 and turn_cost(0, 1, 2) == 2 and turn_cost(0, 4, 3) == 2
    assert turn_cost(0, 5, 3) == 5     # 135 degrees: ceil(4.5)


def test_heading_numbers_the_moves_in_the_order_of_moves_8():
    for h, (dx, dy) in enumerate(moves(8)):
        assert heading((3, 3), (3 + dx, 3 + dy)) == h
    assert [heading((1, 1), c) for c in [(2, 1), (1, 2), (0, 1), (1, 0)]] == [0, 1, 2, 3]
    with pytest.raises(ParameterError, match="not one move"):
        heading((0, 0), (2, 0))
    with pytest.raises(ParameterError, match="not one move"):
        heading((0, 0), (0, 0))


def test_end_heading_is_the_last_real_move_or_the_start_heading():
    assert end_heading([(0, 0), (1, 0), (1, 1), (1, 1)], 3) == 1
    assert end_heading([(0, 0), (0, 0), (0, 0)], 3) == 3
    assert end_heading([(0, 0)], None) is None
    assert end_heading([(1, 1), (0, 0)], None) == 6
    with pytest.raises(ParameterError, match="heading"):
        end_heading([(0, 0)], 8)


@pytest.mark.parametrize("bad", [-1, 8, 1.0, True, "e"])
def test_bad_headings_and_turn_steps_are_refused(bad):
    with pytest.raises(ParameterError, match="heading"):
        Agent(1, (0, 0), (1, 0), heading=bad)
    with pytest.raises(ParameterError, match="h_from"):
        turn_cost(bad, 0, 1)
    with pytest.raises(ParameterError, match="heading"):
        sipp(OPEN, (0, 0), (1, 0), heading=bad, turn_steps=1)
    with pytest.raises(ParameterError, match="heading"):
        spacetime_astar(OPEN, (0, 0), (1, 0), heading=bad, turn_steps=1)
    for turn_steps in (-1, 1.5, True, None):
        with pytest.raises(ParameterError, match="turn_steps"):
            sipp(OPEN, (0, 0), (1, 0), turn_steps=turn_steps)
        with pytest.raises(ParameterError, match="turn_steps"):
            prioritized_plan(OPEN, [Agent(1, (0, 0), (1, 0))], turn_steps=turn_steps)
        with pytest.raises(ParameterError, match="turn_steps"):
            validate(OPEN, [], turn_steps=turn_steps)
    assert Agent(1, (0, 0), (1, 0), heading=np.int64(3)).heading == 3


# -- single agent on an empty floor -------------------------------------------------------
@pytest.mark.parametrize("plan", PLANNERS)
def test_an_l_shaped_route_costs_one_quarter_turn(plan):
    p = plan(OPEN, (0, 0), (3, 2), turn_steps=2)
    assert p.cost == 5 + 2
    validate(OPEN, [p], turn_steps=2)
    corner = [c for c in p.cells if p.cells.count(c) > 1]
    assert len(corner) == 3 and corner[0] in ((3, 0), (0, 2))   # the wait is at the corner
    assert plan(OPEN, (0, 0), (3, 2), turn_steps=2, heading=1).cost == 5 + 2
    assert plan(OPEN, (0, 0), (3, 2), turn_steps=3).cost == 5 + 3


@pytest.mark.parametrize("plan", PLANNERS)
def test_a_u_turn_costs_two_quarter_turns(plan):
    corridor = Grid.from_strings(["....."])
    p = plan(corridor, (2, 0), (0, 0), heading=0, turn_steps=2)
    assert p.cells == ((2, 0),) * 5 + ((1, 0), (0, 0))       # 180 degrees: 4 steps
    assert plan(corridor, (2, 0), (0, 0), heading=0, turn_steps=2, connectivity=8).cost == 6
    # head-on in a corridor: the low AGV ducks into the pocket (1, 1) and turns round there
    # (south, north, then west again: 2 + 4 + 2 steps of turning)
    pocket = Grid.from_strings(["....", "@.@@"])
    high = Plan(1, 0, [(0, 0)] * 6 + [(1, 0), (2, 0), (3, 0)])
    table = ReservationTable(pocket)
    table.reserve(high, park=False)
    low = plan(pocket, (3, 0), (0, 0), reservations=table, agent=2, heading=2, turn_steps=2)
    assert (1, 1) in low.cells and low.cost == 5 + 2 + 4 + 2
    assert low.cost == _brute_force(pocket, table, (3, 0), (0, 0), agent=2, t0=0, conn=4,
                                    start_heading=2, turn_steps=2)
    validate(pocket, [high, low], agents=[Agent(2, (3, 0), (0, 0), heading=2)],
             turn_steps=2)
    assert plan(corridor, (0, 0), (4, 0), heading=0, turn_steps=2).cost == 4
    assert plan(corridor, (0, 0), (4, 0), heading=2, turn_steps=2).cost == 4 + 4


@pytest.mark.parametrize("plan", PLANNERS)
def test_a_straight_route_costs_nothing_extra_and_the_start_heading_matters(plan):
    assert plan(OPEN, (0, 2), (5, 2), turn_steps=3).cost == 5
    assert plan(OPEN, (0, 2), (5, 2), turn_steps=3, heading=0).cost == 5
    assert plan(OPEN, (0, 2), (5, 2), turn_steps=3, heading=3).cost == 5 + 3      # north
    assert plan(OPEN, (0, 2), (5, 2), turn_steps=3, heading=2).cost == 5 + 6      # west
    assert plan(OPEN, (0, 2), (5, 2), turn_steps=3, heading=None).cost == 5
    # no final turn: arriving in any heading is fine
    assert plan(OPEN, (0, 0), (0, 3), turn_steps=2, heading=1).cost == 3
    # standing on the goal: no move, no turn
    assert plan(OPEN, (1, 1), (1, 1), turn_steps=2, heading=2).cells == ((1, 1),)


@pytest.mark.parametrize("plan", PLANNERS)
def test_eight_connected_turns_cost_by_the_same_formula(plan):
    # heading east, goal one diagonal away: 45 degrees (1 step at turn_steps=2) and a move
    assert plan(OPEN, (0, 0), (1, 1), connectivity=8, heading=0, turn_steps=2).cost == 2
    assert plan(OPEN, (0, 0), (1, 1), connectivity=8, heading=0, turn_steps=3).cost == 3
    # heading west: 135 degrees to south-east costs ceil(1.5 * 3) = 5, one step less than
    # turning south, moving, turning east and moving (3 + 1 + 3 + 1)
    p = plan(OPEN, (0, 0), (1, 1), connectivity=8, heading=2, turn_steps=3)
    assert p.cost == 1 + 5
    assert not _turn_faults(OPEN, p, 2, 3, 8)
    # heading along the diagonal: no turn at all
    q = plan(OPEN, (0, 0), (4, 4), connectivity=8, heading=4, turn_steps=2)
    assert q.cost == 4


def _turn_faults(grid, plan, start_heading, turn_steps, conn):
    a = Agent(1, plan.start, plan.goal, start_time=plan.start_time, heading=start_heading)
    p = Plan(1, plan.start_time, plan.cells)
    return [v for v in violations(grid, [p], agents=[a], connectivity=conn,
                                  turn_steps=turn_steps) if v.kind == "turn"]


# -- the brute force oracle -----------------------------------------------------------------
def _cost_of_turn(h, d, turn_steps):
    """Independent of planner.grid: the angle from the move vectors, then the ceiling."""
    if h is None:
        return 0
    angle = abs(_angle(h) - _angle(d)) % 360
    angle = min(angle, 360 - angle)
    return math.ceil(round(angle / 90 * turn_steps, 9))


def _brute_force(grid, table, start, goal, *, agent, t0, conn, start_heading, turn_steps):
    """Earliest arrival by breadth-first search over (cell, heading, steps waited) per step t;
    None when there is none. ``waited`` is capped at the largest turn (more changes nothing)."""
    if table.is_blocked(start, t0, agent=agent):
        return None
    goal_from = table.free_from(goal, agent=agent)
    if goal_from >= FOREVER:
        return None
    cap = _cost_of_turn(0, 2, turn_steps)
    still = max(t0, table.horizon()) + 1
    layer = {(start, start_heading, 0)}
    t = t0
    seen_after_still = set()
    while layer:
        if t >= goal_from and any(c == goal for c, _, _ in layer):
            return t
        if t >= still:
            key = frozenset(layer)
            if key in seen_after_still:
                return None        # the world is static and the layers cycle: never
            seen_after_still.add(key)
        nxt = set()
        for u, h, w in layer:
            if not table.is_blocked(u, t + 1, agent=agent):
                nxt.add((u, h, min(w + 1, cap)))
            for d, (dx, dy) in enumerate(moves(conn)):
                v = (u[0] + dx, u[1] + dy)
                if not grid.can_move(u, v, connectivity=conn):
                    continue
                if w < _cost_of_turn(h, d, turn_steps):
                    continue
                if table.is_blocked(v, t + 1, agent=agent) or table.move_blocked(u, v, t,
                                                                                  agent=agent):
                    continue
                nxt.add((v, d, 0))
        layer = nxt
        t += 1
    return None


def _random_instance(seed, conn, dt, turn_steps):
    """The first instance of seed ``seed`` (tried with sub-seeds) that prioritized planning
    solves: a small map, four agents' plans as reservations (two released later), a query."""
    for k in range(30):
        inst = _try_instance(np.random.default_rng([seed, k]), conn, dt, turn_steps)
        if inst is not None:
            return inst
    return None


def _try_instance(rng, conn, dt, turn_steps):
    g = Grid.from_array(rng.random((5, 6)) < 0.2)
    free = g.free_cells()
    if len(free) < 10:
        return None
    cells = [free[i] for i in rng.permutation(len(free))[:10]]
    table = ReservationTable(g, dt_steps=dt)
    others = [Agent(i, cells[2 * i], cells[2 * i + 1], start_time=int(rng.integers(0, 3)),
                    heading=int(rng.integers(conn)) if rng.random() < 0.7 else None)
              for i in range(4)]
    try:
        res = prioritized_plan(g, others, reservations=table, connectivity=conn,
                               turn_steps=turn_steps, priority="given", avoid_starts=False)
    except NoPathError:
        return None
    if not res.solved:
        return None
    for a in others:   # leave the last two parked for a while, then gone: arbitrary traffic
        if a.id >= 2:
            table.release(a.id, from_time=res.plans[a.id].end_time + int(rng.integers(1, 6)))
    start, goal = cells[8], cells[9]
    h0 = int(rng.integers(conn)) if rng.random() < 0.8 else None
    return g, table, res, others, start, goal, h0, int(rng.integers(0, 4))


CASES = [(seed, conn, dt, ts) for seed in range(12) for conn, dt, ts in
         [(4, 0, 2), (4, 1, 1), (8, 0, 3), (8, 1, 2), (4, 0, 0), (8, 0, 1)]]


@pytest.mark.parametrize("seed, conn, dt, turn_steps", CASES)
def test_sipp_and_spacetime_astar_with_turns_match_the_brute_force(seed, conn, dt, turn_steps):
    inst = _random_instance(seed, conn, dt, turn_steps)
    if inst is None:
        pytest.skip("no instance for this seed")
    g, table, res, others, start, goal, h0, t0 = inst
    want = _brute_force(g, table, start, goal, agent=99, t0=t0, conn=conn, start_heading=h0,
                        turn_steps=turn_steps)
    for plan in PLANNERS:
        try:
            p = plan(g, start, goal, reservations=table, agent=99, start_time=t0,
                     connectivity=conn, heading=h0, turn_steps=turn_steps)
        except NoPathError:
            assert want is None, plan.__name__
            continue
        assert p.end_time == want, plan.__name__
        assert p.start == start and p.goal == goal and p.start_time == t0
        assert not _turn_faults(g, p, h0, turn_steps, conn)
        # against the reservations the table really holds: every run it checks is safe
        for k, c in enumerate(p.cells):
            assert not table.is_blocked(c, t0 + k, agent=99)
        for k in range(len(p.cells) - 1):
            if p.cells[k] != p.cells[k + 1]:
                assert not table.move_blocked(p.cells[k], p.cells[k + 1], t0 + k, agent=99)
        assert not table.is_blocked(goal, FOREVER - 1, agent=99)


def test_the_brute_force_oracle_sees_the_turns():
    # the oracle itself, on the L and the U of above
    empty = ReservationTable(OPEN)
    kw = dict(agent=1, t0=0, conn=4)
    assert _brute_force(OPEN, empty, (0, 0), (3, 2), start_heading=None, turn_steps=2, **kw) == 7
    assert _brute_force(OPEN, empty, (0, 2), (5, 2), start_heading=2, turn_steps=3, **kw) == 11
    assert _brute_force(OPEN, empty, (0, 2), (5, 2), start_heading=2, turn_steps=0, **kw) == 5


# -- turn_steps = 0 is today's planner --------------------------------------------------------
@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("conn", [4, 8])
def test_turn_steps_zero_plans_exactly_as_without_the_parameter(seed, conn):
    inst = _random_instance(seed, conn, seed % 2, 0)
    if inst is None:
        pytest.skip("no instance for this seed")
    g, table, res, others, start, goal, h0, t0 = inst
    for plan in PLANNERS:
        try:
            base = plan(g, start, goal, reservations=table, agent=99, start_time=t0,
                        connectivity=conn)
        except NoPathError as exc:
            with pytest.raises(NoPathError) as info:
                plan(g, start, goal, reservations=table, agent=99, start_time=t0,
                     connectivity=conn, heading=h0, turn_steps=0)
            assert str(info.value) == str(exc)
            continue
        for h in (None, h0, 0):
            assert plan(g, start, goal, reservations=table, agent=99, start_time=t0,
                        connectivity=conn, heading=h, turn_steps=0) == base
    # the fleet: headings are ignored without turning
    agents = [Agent(a.id, a.start, a.goal, start_time=a.start_time) for a in others]
    for planner_name in ("sipp", "astar"):
        a = prioritized_plan(g, others, connectivity=conn, planner=planner_name, turn_steps=0,
                             priority="given")
        b = prioritized_plan(g, agents, connectivity=conn, planner=planner_name,
                             priority="given")
        assert (a.solved, a.order, a.plans, a.reason) == (b.solved, b.order, b.plans, b.reason)


# -- the validator's turn check ---------------------------------------------------------------
def test_validate_checks_the_wait_of_every_turn():
    g = Grid.from_strings(["...", "..."])
    quick = Plan(1, 0, [(0, 0), (1, 0), (1, 1)])            # turns at (1, 0) without waiting
    slow = Plan(1, 0, [(0, 0), (1, 0), (1, 0), (1, 0), (1, 1)])
    validate(g, [quick])                                    # not checked by default
    with pytest.raises(ValidationError, match="needs 2") as info:
        validate(g, [quick], turn_steps=2)
    assert info.value.t == 1
    validate(g, [slow], turn_steps=2)
    with pytest.raises(ValidationError, match="after waiting 2 step\\(s\\), needs 3"):
        validate(g, [slow], turn_steps=3)
    validate(g, [Plan(1, 0, [(0, 0)] + list(slow.cells))], turn_steps=2)   # longer is fine
    # the start heading: unknown allows any first move, the agent's counts
    first = Plan(1, 0, [(0, 0), (0, 1)])
    validate(g, [first], turn_steps=2)
    validate(g, [first], agents=[Agent(1, (0, 0), (0, 1))], turn_steps=2)
    with pytest.raises(ValidationError, match="turns from heading 0 to 1"):
        validate(g, [first], agents=[Agent(1, (0, 0), (0, 1), heading=0)], turn_steps=2)
    validate(g, [Plan(1, 0, [(0, 0)] * 3 + [(0, 1)])],
             agents=[Agent(1, (0, 0), (0, 1), heading=0)], turn_steps=2)
    # a U-turn needs twice a quarter; waits on another cell do not count
    back = Plan(1, 0, [(0, 0), (0, 0), (0, 0), (1, 0), (1, 0), (1, 0), (0, 0)])
    kinds = [v.kind for v in violations(g, [back], turn_steps=2)]
    assert kinds == ["turn"]
    validate(g, [Plan(1, 0, [(0, 0), (1, 0)] + [(1, 0)] * 4 + [(0, 0)])], turn_steps=2)


# -- the fleet ------------------------------------------------------------------------------------
FLOOR = Grid.from_strings([".........",
                           ".@@...@@.",
                           ".........",
                           "...@.@...",
                           ".........",
                           ".@@...@@.",
                           "........."])
FLEET = [Agent(1, (0, 0), (8, 4), 10.0, heading=0), Agent(2, (8, 0), (0, 4), 20.0, heading=2),
         Agent(3, (0, 6), (6, 0), 30.0, heading=3), Agent(4, (8, 6), (2, 0), 40.0),
         Agent(5, (4, 2), (4, 6), 50.0, heading=1), Agent(6, (4, 4), (4, 0), 60.0, heading=1)]


@pytest.mark.parametrize("planner_name", ["sipp", "astar"])
@pytest.mark.parametrize("conn, dt, turn_steps", [(4, 0, 2), (4, 1, 1), (8, 0, 2), (8, 1, 3)])
def test_prioritized_plan_with_turns_is_valid_and_collision_free(planner_name, conn, dt,
                                                                  turn_steps):
    table = ReservationTable(FLOOR, dt_steps=dt)
    res = prioritized_plan(FLOOR, FLEET, reservations=table, connectivity=conn,
                           planner=planner_name, turn_steps=turn_steps, restarts=5, seed=0)
    assert res.solved, res.reason
    validate(FLOOR, res.plans, agents=FLEET, connectivity=conn, dt_steps=dt,
             turn_steps=turn_steps)
    plain = prioritized_plan(FLOOR, FLEET, connectivity=conn, planner=planner_name,
                             reservations=ReservationTable(FLOOR, dt_steps=dt), restarts=5,
                             seed=0)
    with pytest.raises(ValidationError, match="turn"):
        validate(FLOOR, plain.plans, agents=FLEET, connectivity=conn, dt_steps=dt,
                 turn_steps=turn_steps)
    assert res.sum_of_costs > plain.sum_of_costs


def test_lns_improves_with_turns_and_stays_valid():
    plans = prioritized_plan(FLOOR, FLEET, turn_steps=2, priority="given").plans
    r = improve(FLOOR, FLEET, plans, time_limit=5, max_iterations=30, seed=0, turn_steps=2,
                neighbourhood_size=3)
    assert r.sum_of_costs <= r.initial_sum_of_costs
    validate(FLOOR, r.plans, agents=FLEET, turn_steps=2)


# -- the ant colony's Best-traj --------------------------------------------------------------------
pytest.importorskip("planner.aco.iac")
from planner.pp_iac import _Timer, pp_iac  # noqa: E402

FAST = dict(ants=10, iterations=10)


@pytest.mark.parametrize("conn, dt, turn_steps", [(4, 0, 2), (4, 1, 1), (8, 0, 2)])
def test_pp_iac_with_turns_is_valid(conn, dt, turn_steps):
    table = ReservationTable(FLOOR, dt_steps=dt)
    res = prioritized_plan(FLOOR, FLEET, reservations=table, connectivity=conn, planner="iac",
                           turn_steps=turn_steps, seed=3, restarts=5, **FAST)
    assert res.solved, res.reason
    validate(FLOOR, res.plans, agents=FLEET, connectivity=conn, dt_steps=dt,
             turn_steps=turn_steps)
    p = pp_iac(FLOOR, (0, 0), (7, 4), connectivity=conn, heading=2, turn_steps=turn_steps,
               seed=1, **FAST)
    assert not _turn_faults(FLOOR, p, 2, turn_steps, conn)


def test_pp_iac_counts_turns_as_the_routes_own_schedule_not_as_waiting():
    # an empty floor: nothing to wait for, so max_wait=0 must accept the first route even
    # though its corners cost turn waits (one colony run, no re-route)
    from planner.pp_iac import ColonyCache

    cache = ColonyCache(OPEN)
    p = pp_iac(OPEN, (0, 0), (5, 4), heading=0, turn_steps=2, seed=0, attempts=3,
               max_wait=0, colony_cache=cache, **FAST)
    assert not _turn_faults(OPEN, p, 0, 2, 4)
    assert p.cost >= 9 + 2
    assert cache.stats["colonies"] + cache.stats["reused"] == 1


def test_pp_iac_turn_steps_zero_plans_as_without_it():
    for seed in range(3):
        a = prioritized_plan(FLOOR, FLEET, planner="iac", seed=seed, **FAST)
        b = prioritized_plan(FLOOR, [Agent(x.id, x.start, x.goal, x.battery) for x in FLEET],
                             planner="iac", seed=seed, turn_steps=0, **FAST)
        assert a.plans == b.plans and a.order == b.order


def _conflict_with_turns(timer, route, goal_from, start_heading, turn_steps):
    """The greedy follower one step at a time, turning: the reference for the compiled one."""
    t, i = timer.t0, 0
    arrived, h = t, start_heading
    while i < len(route) - 1:
        u, v = route[i], route[i + 1]
        into_goal = i + 1 == len(route) - 1
        d = heading(u, v)
        if t < arrived + _cost_of_turn(h, d, turn_steps):
            if timer.free(u, t + 1):
                t += 1
                continue
            return u if into_goal else v
        if (timer.free(v, t + 1) and not timer.table.move_blocked(u, v, t, agent=timer.agent)
                and (not into_goal or t + 1 >= goal_from)):
            t, i = t + 1, i + 1
            arrived, h = t, d
        elif timer.free(u, t + 1) and t < timer.still:
            t += 1
        else:
            return u if into_goal else v
    return route[-1]


@pytest.mark.parametrize("seed", range(40))
def test_compiled_follower_turns_as_the_step_by_step_one(seed):
    from planner.astar import astar

    rng = np.random.default_rng(seed)
    conn = 4 if seed % 2 else 8
    turn_steps = int(rng.integers(0, 4))
    dt = int(rng.integers(0, 2))
    g = Grid.from_array(rng.random((6, 7)) < 0.15)
    free = g.free_cells()
    if len(free) < 8:
        pytest.skip("map too full")
    cells = [free[i] for i in rng.permutation(len(free))[:8]]
    table = ReservationTable(g, dt_steps=dt)
    others = [Agent(i, cells[2 * i], cells[2 * i + 1], battery=float(i)) for i in range(3)]
    try:
        if not prioritized_plan(g, others, reservations=table, connectivity=conn).solved:
            pytest.skip("no traffic")
    except NoPathError:
        pytest.skip("no traffic")
    start, goal = cells[6], cells[7]
    try:
        route = tuple(astar(g, start, goal, connectivity=conn).cells)
    except NoPathError:
        pytest.skip("no route")
    t0 = int(rng.integers(0, 4))
    h0 = int(rng.integers(conn)) if seed % 3 else None
    goal_from = table.free_from(goal, agent=9)
    got = _Timer(table, 9, t0, heading=h0, turn_steps=turn_steps).conflict(route, goal_from)
    want = _conflict_with_turns(_Timer(table, 9, t0), route, goal_from, h0, turn_steps)
    assert got == want


@pytest.mark.parametrize("conn", [4, 8])
@pytest.mark.parametrize("turn_steps", [0, 1, 2, 3])
def test_a_colony_routes_own_schedule_waits_each_turn_on_its_turn_cell(conn, turn_steps):
    """pp-iac's traffic-free schedule of a route (``_with_turns``) against the rule written
    out move by move with the public ``heading`` and ``turn_cost``."""
    from planner.pp_iac import _with_turns

    rng = np.random.default_rng(turn_steps + 10 * conn)
    for _ in range(40):
        route = [(10, 10)]
        for _ in range(int(rng.integers(1, 25))):
            dx, dy = moves(conn)[int(rng.integers(conn))]
            route.append((route[-1][0] + dx, route[-1][1] + dy))
        start = None if rng.random() < 0.3 else int(rng.integers(8))
        want, h = [route[0]], start
        for u, v in zip(route, route[1:]):
            d = heading(u, v)
            want += [u] * turn_cost(h, d, turn_steps) + [v]
            h = d
        assert _with_turns(tuple(route), start, turn_steps) == tuple(want)
    if turn_steps:
        with pytest.raises(ParameterError):
            _with_turns(((0, 0), (2, 0)), 0, turn_steps)   # not one move


# -- straightening a colony route (pp_iac, module docstring) ----------------------------------
def _stretch_ends(route):
    """Indexes where a route's maximal x- and y-monotone stretches meet, first and last
    cell included: written here move by move, not from the kernel."""
    ends, sx, sy = [0], 0, 0
    for k in range(1, len(route)):
        dx, dy = route[k][0] - route[k - 1][0], route[k][1] - route[k - 1][1]
        if dx and sx and dx != sx or dy and sy and dy != sy:
            ends.append(k - 1)
            sx, sy = (dx, 0) if dx else (0, dy)
        else:
            sx, sy = (dx or sx), (dy or sy)
    return ends + [len(route) - 1]


def _box_paths(p, q, blocked):
    """Every monotone path of free cells from ``p`` to ``q`` (brute force)."""
    sx = (q[0] > p[0]) - (q[0] < p[0])
    sy = (q[1] > p[1]) - (q[1] < p[1])

    def walk(c):
        if c == q:
            yield (c,)
            return
        for m in ((sx, 0), (0, sy)):
            n = (c[0] + m[0], c[1] + m[1])
            if m != (0, 0) and abs(n[0] - p[0]) <= abs(q[0] - p[0]) \
                    and abs(n[1] - p[1]) <= abs(q[1] - p[1]) and not blocked[n[1], n[0]]:
                for rest in walk(n):
                    yield (c,) + rest
    yield from walk(p)


def _turn_steps_of(path, h, turn_steps):
    total = 0
    for u, v in zip(path, path[1:]):
        d = heading(u, v)
        total += turn_cost(h, d, turn_steps)
        h = d
    return total, h


def _fewest_turns(route, blocked, h0, turn_steps):
    """The oracle: the fewest turn steps over every chain of monotone box paths between the
    route's stretch ends, by enumeration."""
    ends = _stretch_ends(route)
    best = {h0: 0}
    for a, b in zip(ends, ends[1:]):
        nxt = {}
        for path in _box_paths(route[a], route[b], blocked):
            for h, c in best.items():
                t, h_end = _turn_steps_of(path, h, turn_steps)
                nxt[h_end] = min(nxt.get(h_end, math.inf), c + t)
        best = nxt
    return min(best.values())


def _random_route(rng, g, n):
    """A random self-avoiding 4-connected walk of free cells (at most ``n`` moves)."""
    free = g.free_cells()
    route = [free[int(rng.integers(len(free)))]]
    for _ in range(n):
        options = [(route[-1][0] + dx, route[-1][1] + dy) for dx, dy in moves(4)]
        options = [c for c in options if 0 <= c[0] < g.width and 0 <= c[1] < g.height
                   and not g.blocked[c[1], c[0]] and c not in route]
        if not options:
            break
        route.append(options[int(rng.integers(len(options)))])
    return tuple(route)


@pytest.mark.parametrize("seed", range(60))
def test_straightening_keeps_length_and_stretch_ends_and_turns_least(seed):
    from planner.pp_iac import _straightened

    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((6, 7)) < 0.2)
    if len(g.free_cells()) < 4:
        pytest.skip("map too full")
    route = _random_route(rng, g, int(rng.integers(2, 14)))
    if len(route) < 3:
        pytest.skip("walk too short")
    turn_steps = int(rng.integers(1, 4))
    h0 = None if seed % 4 == 0 else int(rng.integers(4))
    blocked = g.blocked.copy()
    if seed % 3 == 0:   # cells this AGV must avoid besides the map's (not on its route)
        extra = [c for c in g.free_cells() if c not in route][:3]
        for x, y in extra:
            blocked[y, x] = True
    got = _straightened(g, route, blocked, h0, turn_steps)
    assert len(got) == len(route) and got[0] == route[0] and got[-1] == route[-1]
    assert all(abs(u[0] - v[0]) + abs(u[1] - v[1]) == 1 for u, v in zip(got, got[1:]))
    assert not any(blocked[y, x] for x, y in got)
    ends = _stretch_ends(route)
    assert [got[k] for k in ends] == [route[k] for k in ends]
    mine, _ = _turn_steps_of(got, h0, turn_steps)
    theirs, _ = _turn_steps_of(route, h0, turn_steps)
    assert mine == _fewest_turns(route, blocked, h0, turn_steps) <= theirs


def test_a_staircase_on_open_floor_becomes_one_corner_from_the_start_heading():
    from planner.pp_iac import _straightened

    g = Grid.from_strings(["." * 8] * 6)
    stair = ((0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2), (3, 3), (4, 3), (4, 4), (5, 4),
             (5, 5), (6, 5), (7, 5))
    east = _straightened(g, stair, g.blocked, 0, 2)      # facing east: along x first
    assert east[:8] == tuple((x, 0) for x in range(8)) and east[-1] == (7, 5)
    south = _straightened(g, stair, g.blocked, 1, 2)     # facing +y: along y first
    assert south[:6] == tuple((0, y) for y in range(6))
    # a wall across the first row: the corner moves, the count stays least
    walled = g.blocked.copy()
    walled[0, 3] = True
    got = _straightened(g, stair, walled, 0, 2)
    assert (3, 0) not in got and _turn_steps_of(got, 0, 2)[0] == 4


def test_pp_iac_straightens_its_routes_only_with_turns():
    open_floor = Grid.from_strings(["." * 12] * 9)
    turns = {True: 0, False: 0}
    for seed in range(6):
        for straighten in (True, False):
            p = pp_iac(open_floor, (0, 0), (11, 8), heading=0, turn_steps=2, seed=seed,
                       straighten=straighten, **FAST)
            assert not _turn_faults(open_floor, p, 0, 2, 4)
            turns[straighten] += p.cost - 19   # 19 moves; the rest is turning
        assert p.cost >= 19
    assert turns[True] == 6 * 2 < turns[False]     # one corner each, and the colony zig-zags
    for seed in range(3):   # no turning: nothing to straighten, the same plans
        a = pp_iac(open_floor, (0, 0), (11, 8), seed=seed, straighten=True, **FAST)
        b = pp_iac(open_floor, (0, 0), (11, 8), seed=seed, straighten=False, **FAST)
        assert a.cells == b.cells
    with pytest.raises(ParameterError, match="straighten"):
        pp_iac(open_floor, (0, 0), (1, 1), straighten="yes")
