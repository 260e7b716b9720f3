import pathlib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("planner.aco.iac")

from planner.errors import NoPathError, ParameterError  # noqa: E402
from planner.grid import Grid, read_map  # noqa: E402
from planner.path import path_length  # noqa: E402
from planner.pp_iac import ColonyCache, pp_iac  # noqa: E402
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


def test_when_the_loop_gives_up_the_fallback_takes_sipps_plan_on_the_whole_map():
    """corridor=0: the colony's route alone leaves no room to give way, so the paper's loop
    fails; with fallback=True SIPP on the whole map steps aside into the pocket, the plan
    is valid and counted; where SIPP finds nothing either the call still fails."""
    g = Grid.from_strings([".......", "@@@.@@@"])
    table = ReservationTable(g)
    high = Plan(1, 0, [(x, 0) for x in range(7)])
    table.reserve(high)
    cache = ColonyCache(g)
    with pytest.raises(NoPathError):
        pp_iac(g, (5, 0), (0, 0), reservations=table, agent=2, seed=1, corridor=0,
               colony_cache=cache, **FAST)
    assert cache.stats["fallbacks"] == 0
    low = pp_iac(g, (5, 0), (0, 0), reservations=table, agent=2, seed=1, corridor=0,
                 colony_cache=cache, fallback=True, **FAST)
    assert (3, 1) in low.cells and cache.stats["fallbacks"] == 1
    validate(g, [high, low])
    pocketless = Grid.from_strings([".......", "@@@@@@@"])
    table = ReservationTable(pocketless)
    table.reserve(high)
    with pytest.raises(NoPathError, match="SIPP on the whole map found none either"):
        pp_iac(pocketless, (5, 0), (0, 0), reservations=table, agent=2, seed=1,
               fallback=True, **FAST)
    with pytest.raises(ParameterError, match="fallback"):
        pp_iac(g, (5, 0), (0, 0), fallback=1, **FAST)


def test_the_obstacle_is_where_the_route_waits_longest_not_its_first_wait():
    """The AGV starts in a pocket whose only exit is (1, 2). AGV 1 passes that exit at step
    1 (a one-step wait), AGV 3 comes head-on down the lane from step 2. Timed on the direct
    lane, the plan waits in the pocket until AGV 3 has passed (cost 23). The conflicting
    point is where the greedy follower meets AGV 3, in the lane; the re-route takes the
    upper lane (16, SIPP's cost on the whole map). The first deviation from the route's own
    schedule would be the pocket's exit: as an obstacle it cuts the start off and the loop
    ends with the 23-step plan."""
    g = Grid.from_strings(["@...........", "..@@@@@@@@@.", "............", "@.@@@@@@@@@@"])
    table = ReservationTable(g)
    a = Plan(1, 0, [(2, 2), (1, 2), (0, 2), (0, 1)])
    b = Plan(3, 2, [(x, 2) for x in range(11, -1, -1)])
    table.reserve(a)
    table.reserve(b)
    p = pp_iac(g, (1, 3), (11, 2), reservations=table, agent=2, seed=1, **FAST)
    assert p.cost == 16 and (1, 0) in p.cells
    validate(g, [a, b, p])


def test_the_follower_names_the_cell_it_waited_longest_for():
    """Along a lane AGV 1 crosses at x=3 first (the follower waits a step or two), AGV 3
    stands on the crossing at x=7 until step 14 (a long wait): the longest wait is for
    (7, 1), the first for (3, 1). A wait only to enter the goal gives None."""
    from planner.pp_iac import _Timer

    g = Grid.from_strings(["@@@.@@@.@@", "..........", "@@@.@@@.@@"])
    table = ReservationTable(g)
    table.reserve(Plan(1, 2, [(3, 0), (3, 1), (3, 2)]))
    table.reserve(Plan(3, 0, [(7, 0)] + [(7, 1)] * 14 + [(7, 2)]))
    lane = tuple((x, 1) for x in range(10))
    timer = _Timer(table, 2, 0)
    goal_from = table.free_from(lane[-1], agent=2)
    assert timer.conflict(lane, goal_from, longest=True) == (7, 1)
    assert timer.conflict(lane[:3], goal_from) == (2, 1)          # no wait: the goal
    assert timer.conflict(lane[:3], 5, longest=True) is None       # waits for the goal only
    assert timer.conflict(lane[:1], 9, longest=True) is None       # start is the goal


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


# -- the colony cache kept across calls (ColonyCache) ---------------------------------------
MAPS = pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "maps"
FACTORY = dict(ants=20, iterations=30, alpha=1.0, beta=7.0, rho=0.3, attempts=5)  # factory_20


def _factory_sites():
    import tomllib

    with open(MAPS / "factory_large.sites.toml", "rb") as fh:
        sites = tomllib.load(fh)
    # few destinations, as on a shop floor: trips between the same sites repeat
    cells = [tuple(s["cell"]) for s in sites["stations"].values()]
    cells += [tuple(sites["chargers"]["C1"]["cells"][0]), tuple(sites["waiting"]["W09"])]
    return cells, [tuple(c) for c in sites["depots"].values()]


def _dispatch(grid, cache, *, n_agvs=8, batches=30, seed=5, connectivity=4, dt=1):
    """A shift in miniature: AGVs leave their depots, and every AGV that has arrived gets a
    new site as goal in the next batch, as the simulation's dispatcher does. Returns the
    plans of every batch and each AGV's whole timeline (one stitched plan per AGV)."""
    sites, depots = _factory_sites()
    rng = np.random.default_rng(seed)
    table = ReservationTable(grid, dt_steps=dt)
    where = {i: depots[i] for i in range(n_agvs)}
    free_at = {i: 0 for i in range(n_agvs)}
    timeline = {i: [depots[i]] for i in range(n_agvs)}
    for i, c in where.items():
        table.park(i, c, from_time=0)
    out = []
    k0 = 0
    for b in range(batches):
        k0 = max(k0, min(free_at.values()))              # someone has arrived
        ready = sorted(i for i in where if free_at[i] <= k0)
        taken = set(where.values())
        agents = []
        for i in ready:
            choices = [c for c in sites if c not in taken]
            goal = choices[int(rng.integers(len(choices)))]
            taken.add(goal)
            agents.append(Agent(i, where[i], goal, battery=float(rng.integers(20, 90)),
                                start_time=k0))
        res = prioritized_plan(grid, agents, reservations=table, planner="iac",
                               connectivity=connectivity, seed=seed + b, restarts=2,
                               colony_cache=cache, **FACTORY)
        out.append((k0, res.solved, dict(res.plans)))
        for i, plan in res.plans.items():
            line = timeline[i]
            line += [line[-1]] * (k0 - len(line) + 1)     # parked until the re-plan
            line[k0:] = list(plan.cells)
            where[i], free_at[i] = plan.goal, plan.end_time
        k0 += int(rng.integers(2, 8))
    whole = {i: Plan(i, 0, cells) for i, cells in timeline.items()}
    return out, whole


def test_cache_plans_are_valid_across_batches():
    g = read_map(MAPS / "factory_large.map")
    cache = ColonyCache(g)
    batches, whole = _dispatch(g, cache)
    assert sum(solved for _, solved, _ in batches) >= len(batches) - 1
    validate(g, whole, connectivity=4, dt_steps=1)      # every batch against all the others
    assert cache.stats["colonies"] > 0 and cache.stats["reused"] >= 0


def test_cache_same_seed_same_sequence_same_plans():
    g = read_map(MAPS / "factory_large.map")
    a, _ = _dispatch(g, ColonyCache(g))
    b, _ = _dispatch(g, ColonyCache(g))
    assert a == b


def test_kept_routes_are_compact_and_reused_as_shared_cells():
    """The routes kept for reuse are flat indices in the grid's smallest integer type (2
    bytes a cell here); a reused route comes back as the grid's shared (x, y) objects, equal
    to the colony's route; the plans are the same as before (above)."""
    g = read_map(MAPS / "factory_large.map")
    cache = ColonyCache(g)
    _dispatch(g, cache, batches=10)
    kept = [flat for routes in cache._routes.values() for flat in routes]
    assert len(kept) > 5 and cache.stats["reused"] > 0
    for flat in kept:
        assert flat.dtype == np.int16
        cells = cache._shared(flat)
        assert cells == tuple(g.cell(int(i)) for i in flat)
        assert all(c is cache._cells[int(i)] for c, i in zip(cells, flat))


def test_cache_with_everything_off_plans_as_without_a_cache():
    """The cache's own map (the grid's move table patched around the avoided cells) and its
    tables are exactly what a call without it builds: same plans, call for call."""
    g = read_map(MAPS / "factory_large.map")
    off = ColonyCache(g, warm_start=False, reuse=False, stop_at_optimum=False)
    assert _dispatch(g, off)[0] == _dispatch(g, None)[0]


def test_stopping_at_the_optimum_alone_changes_no_plan():
    """Without warm starts the colony's best route is the first optimal one it finds, so
    stopping there returns exactly what the full run returns, in far fewer iterations."""
    g = read_map(MAPS / "factory_large.map")
    stop = ColonyCache(g, warm_start=False, reuse=False)
    full = ColonyCache(g, warm_start=False, reuse=False, stop_at_optimum=False)
    assert _dispatch(g, stop)[0] == _dispatch(g, full)[0]
    assert stop.stats["iterations"] < full.stats["iterations"] / 5


@pytest.mark.parametrize("warm_start", [False, True])
def test_cache_routes_are_never_longer_than_the_colony_alone(warm_start):
    """On the Table 1 legs of both factory maps: the cached colony (stopping at the optimum,
    warm-started, reusing routes) never returns a longer route than a full colony run."""
    from planner.astar import astar
    from planner.aco import iac

    from tests.planner.test_aco import _table1_legs

    for leg in _table1_legs():
        grid, a, b = leg.values
        cache = ColonyCache(grid, warm_start=warm_start)
        free = np.zeros(grid.width * grid.height, dtype=bool)
        for seed in range(3):
            route = cache.route(a, b, free, connectivity=8, seed=seed, should_stop=None,
                                colony={})
            full = iac(grid, a, b, seed=seed)
            assert route[0] == a and route[-1] == b
            assert path_length(route) <= full.length + 1e-9
            assert path_length(route) == pytest.approx(astar(grid, a, b).length)
        # the first route is optimal and stays legal: the next two calls reuse it
        assert cache.stats == {"colonies": 1, "reused": 2, "iterations": cache.stats["iterations"],
                               "fallbacks": 0, "cold": 0}


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), conn=st.sampled_from([4, 8]), k=st.integers(0, 6))
def test_own_table_is_the_table_of_the_grid_with_the_cells_blocked(seed, conn, k):
    from planner.astar import astar
    from planner.grid import moves
    from planner.pp_iac import _own_table, _shortest

    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((7, 9)) < 0.2)
    free = g.free_cells()
    extra = np.zeros(g.width * g.height, dtype=bool)
    for i in rng.permutation(len(free))[:k]:
        extra[g.index(free[i])] = True
    nbr, cost = g.neighbor_table(conn)
    own = _own_table(nbr, extra, np.flatnonzero(extra).astype(np.int64),
                     np.array(moves(conn), dtype=np.int64), g.width)
    blocked = g.blocked | extra.reshape(g.height, g.width)
    want = Grid.from_array(blocked).neighbor_table(conn)[0]
    assert np.array_equal(own, want)
    cells = [c for c in free if not extra[g.index(c)]]
    if len(cells) >= 2:
        a, b = cells[0], cells[-1]
        got = _shortest(own, cost, np.int64(g.index(a)), np.int64(g.index(b)), np.int64(g.width))
        try:
            best = astar(Grid.from_array(blocked), a, b, connectivity=conn).length
        except NoPathError:
            best = np.inf
        assert got == pytest.approx(best)


def test_a_warm_colony_misled_by_a_blocked_trail_is_run_again_cold():
    """Five routes along the middle lane teach the pheromone for the goal; then a cell of that
    lane is blocked. The warm colony (5 ants, 3 iterations) ends on a route longer than the
    shortest one round the block (17 moves); the cache runs it again from the initial
    pheromone, which finds the 17, and counts the cold run."""
    g = Grid.from_strings(["..............", ".@@@@@@@@@@@@.", ".@@@@@@@@@@@@.",
                           "..............", ".@@@@@@@@@@@@.", ".............."])
    small = dict(ants=5, iterations=3)
    cache = ColonyCache(g, reuse=False)
    free = np.zeros(g.width * g.height, dtype=bool)
    for k in range(5):
        cache.route((0, 3), (13, 3), free, connectivity=4, seed=500 + k, should_stop=None,
                    colony=small)
    assert cache.stats["cold"] == 0
    blocked = free.copy()
    blocked[g.index((10, 3))] = True
    route = cache.route((0, 3), (13, 3), blocked, connectivity=4, seed=5, should_stop=None,
                        colony=small)
    assert len(route) - 1 == 17 and (10, 3) not in route
    assert cache.stats["cold"] == 1 and cache.stats["colonies"] == 7
    # a goal's first colony starts from the initial pheromone already: never run twice
    # (seed 15 with 3 ants and 2 iterations ends longer than the shortest route)
    fresh = ColonyCache(g, reuse=False)
    route = fresh.route((0, 3), (13, 3), blocked, connectivity=4, seed=15, should_stop=None,
                        colony=dict(ants=3, iterations=2))
    assert len(route) - 1 > 17
    assert fresh.stats["cold"] == 0 and fresh.stats["colonies"] == 1


def test_cache_option_errors():
    g = read_map(MAPS / "factory_large.map")
    other = Grid.from_strings(["...", "..."])
    agents = [Agent(1, (8, 11), (50, 36), battery=50.0)]
    with pytest.raises(ParameterError, match="only planner 'iac'"):
        prioritized_plan(g, agents, planner="sipp", colony_cache=ColonyCache(g))
    with pytest.raises(ParameterError, match="another grid"):
        prioritized_plan(g, agents, planner="iac", colony_cache=ColonyCache(other))
    with pytest.raises(ParameterError, match="colony_cache: expected"):
        pp_iac(g, (8, 11), (50, 36), colony_cache={})
    with pytest.raises(ParameterError, match="max_goals"):
        ColonyCache(g, max_goals=0)
    with pytest.raises(ParameterError, match="reuse"):
        ColonyCache(g, reuse=1)


def _conflict_step_by_step(timer, route, goal_from, longest=False):
    """The greedy follower one step at a time: the reference for the compiled one. With
    ``longest``, a follower that gets through gives the cell it waited longest to enter
    (the first of equals; the goal excepted), None when it waited for none."""
    from planner.grid import _HEADING, turn_rows

    rows = turn_rows(timer.turn_steps)
    t, i = timer.t0, 0
    arrived, head = t, 8 if timer.heading is None else timer.heading
    waited = [0] * len(route)
    while i < len(route) - 1:
        u, v = route[i], route[i + 1]
        into_goal = i + 1 == len(route) - 1
        d = _HEADING[(v[0] - u[0], v[1] - u[1])]
        ready = arrived + rows[head][d]           # turn on u first: u must stay free
        while t < ready:
            if not timer.free(u, t + 1):
                return u if into_goal else v
            t += 1
        if (timer.free(v, t + 1) and not timer.table.move_blocked(u, v, t, agent=timer.agent)
                and (not into_goal or t + 1 >= goal_from)):
            t, i = t + 1, i + 1
            arrived, head = t, d
        elif timer.free(u, t + 1) and t < timer.still:
            t += 1
            waited[i + 1] += 1
        else:
            return u if into_goal else v
    if not longest:
        return route[-1]
    most = max(waited[:-1])
    return route[waited.index(most)] if most > 0 else None


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 10**6), conn=st.sampled_from([4, 8]), dt=st.sampled_from([0, 1, 2]),
       turn_steps=st.sampled_from([0, 0, 2]), heading=st.sampled_from([None, 0, 1, 2, 3]))
def test_compiled_follower_finds_the_conflict_point_of_the_step_by_step_one(seed, conn, dt,
                                                                           turn_steps,
                                                                           heading):
    from planner.astar import astar
    from planner.pp_iac import _Timer

    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((6, 7)) < 0.15)
    free = g.free_cells()
    if len(free) < 8:
        return
    cells = [free[i] for i in rng.permutation(len(free))[:8]]
    table = ReservationTable(g, dt_steps=dt)
    others = [Agent(i, cells[2 * i], cells[2 * i + 1], battery=float(i)) for i in range(3)]
    try:
        prioritized_plan(g, others, reservations=table, connectivity=conn)
    except NoPathError:
        return
    start, goal = cells[6], cells[7]
    try:
        route = astar(g, start, goal, connectivity=conn).cells
    except NoPathError:
        return
    t0 = int(rng.integers(0, 4))
    goal_from = table.free_from(goal, agent=9)
    turn = dict(heading=heading, turn_steps=turn_steps)
    timer = _Timer(table, 9, t0, **turn)
    assert timer.conflict(tuple(route), goal_from) == \
        _conflict_step_by_step(_Timer(table, 9, t0, **turn), tuple(route), goal_from)
    assert timer.conflict(tuple(route), goal_from, longest=True) == \
        _conflict_step_by_step(_Timer(table, 9, t0, **turn), tuple(route), goal_from,
                               longest=True)
