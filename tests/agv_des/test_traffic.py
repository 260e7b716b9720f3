"""Route planning inside the simulation: batching, failure and deadlock resolution
(SimPy only; the SUMO side is covered by test_simulation.py)."""

from __future__ import annotations

import simpy

from agv_des.sim.traffic import DEADLOCK_AFTER, RESOLVE_BACKOFF_MAX, Traffic
from planner.grid import Grid
from planner.reservations import Plan
from planner.validate import validate

# a one-cell corridor (row 1) between two open ends
CORRIDOR = Grid.from_strings([".@@@@@@@.", ".........", ".@@@@@@@."], pitch=1.6)


def _traffic(env, grid, conflicts, **kw):
    return Traffic(env, grid, connectivity=4, dt_steps=1, step_s=1.6, planner="sipp",
                   planner_options={}, seed=0,
                   on_conflict=lambda k, a, d: conflicts.append((env.now, k, a, d)), **kw)


def _floor(grid, cells):
    """A Traffic on ``grid`` with AGVs placed at ``cells`` (agv -> cell), its conflicts."""
    env = simpy.Environment()
    conflicts: list = []
    tr = _traffic(env, grid, conflicts)
    for agv, cell in cells.items():
        tr.place(agv, cell)
    return env, conflicts, tr


def _agv(env, tr, agv, goal, battery, results, attempts):
    while True:
        attempts[agv] = attempts.get(agv, 0) + 1
        route = yield tr.request(agv, goal, battery=battery)
        if route is not None:
            results[agv] = route
            return
        yield env.timeout(5.0)


def test_corridor_deadlock_is_detected_and_resolved():
    env, conflicts, tr = _floor(CORRIDOR, {1: (3, 1), 2: (5, 1)})
    results: dict = {}
    attempts: dict = {}
    # facing each other, each goal behind the other: revised PP cannot plan either
    env.process(_agv(env, tr, 1, (8, 0), 30.0, results, attempts))
    env.process(_agv(env, tr, 2, (0, 2), 40.0, results, attempts))
    env.run(until=60)
    assert set(results) == {1, 2}
    assert attempts == {1: DEADLOCK_AFTER, 2: DEADLOCK_AFTER}   # detected at the 2nd failure
    kinds = [(k, d.split(":")[0]) for _, k, _, d in conflicts]
    assert kinds == [("deadlock", "resolved")]
    plans = {a: Plan(a, r.start_step, r.cells) for a, r in results.items()}
    validate(CORRIDOR, plans, connectivity=4, dt_steps=1)
    assert results[1].cells[-1] == (8, 0) and results[2].cells[-1] == (0, 2)


def test_unrelated_deadlocks_found_at_one_batch_are_resolved_apart():
    # corridor A (row 1): AGVs 1 and 2 face each other (resolvable); corridor B (row 5):
    # AGV 3's goal is held for good by AGV 4, which never moves (never resolvable). Planned
    # as one resolution, the hopeless one sinks the face-off with it.
    grid = Grid.from_strings([".@@@@@@@.", ".........", ".@@@@@@@.", "@@@@@@@@@",
                              ".@@@@@@@.", ".........", ".@@@@@@@."], pitch=1.6)
    env = simpy.Environment()
    conflicts: list = []
    tr = _traffic(env, grid, conflicts)
    for agv, cell in ((1, (3, 1)), (2, (5, 1)), (3, (0, 5)), (4, (8, 5))):
        tr.place(agv, cell)
    results: dict = {}
    for agv, goal, battery in ((1, (8, 0), 30.0), (2, (0, 2), 40.0), (3, (8, 5), 50.0)):
        env.process(_agv(env, tr, agv, goal, battery, results, {}))
    env.run(until=12)
    assert set(results) == {1, 2}
    first = sorted(d for t, k, _, d in conflicts if k == "deadlock" and t == conflicts[0][0])
    assert first[0].startswith("resolved: AGVs 1, 2,")
    assert first[1].startswith("unresolved: AGVs 3: no path") and "parked agent 4" in first[1]
    plans = {a: Plan(a, r.start_step, r.cells) for a, r in results.items()}
    validate(grid, plans, connectivity=4, dt_steps=1)


def test_a_hopeless_deadlock_is_tried_again_less_and_less_often():
    # AGV 1's goal is held for good by AGV 2, which never moves: every resolution fails.
    # Its plain request goes on at every retry; resolutions back off to every RESOLVE_BACKOFF_MAX
    # failed requests. A jammed floor spent 40 % of its run retrying such groups.
    env, conflicts, tr = _floor(CORRIDOR, {1: (0, 1), 2: (8, 1)})
    attempts: dict = {}
    env.process(_agv(env, tr, 1, (8, 1), 50.0, {}, attempts))
    period = 6.4               # a 5 s retry waits for the next 1.6 s planner step
    env.run(until=60 * period + 1)
    assert attempts[1] == 61
    tried = [round(t / period) + 1 for t, k, _, d in conflicts if k == "deadlock"]
    assert all(d.startswith("unresolved") for _, k, _, d in conflicts if k == "deadlock")
    # failed request numbers at which a resolution ran: gaps 1, 2, 4, then 8 at most
    assert tried == [2, 3, 5, 9, 17, 25, 33, 41, 49, 57]
    assert RESOLVE_BACKOFF_MAX == 8


def test_a_backing_off_deadlock_is_tried_at_once_when_its_surroundings_change():
    # as above, and at 60 s AGV 3 leaves its pocket for a corridor cell on AGV 1's path:
    # AGV 1's next failed request (its 11th) tries a resolution although not due until 17th
    grid = Grid.from_strings([".@@@.@@@.", ".........", ".@@@@@@@."], pitch=1.6)
    env, conflicts, tr = _floor(grid, {1: (0, 1), 2: (8, 1), 3: (4, 0)})

    def agv3():
        yield env.timeout(60.0)
        assert (yield tr.request(3, (4, 1), battery=90.0)) is not None

    env.process(agv3())
    env.process(_agv(env, tr, 1, (8, 1), 50.0, {}, {}))
    env.run(until=30 * 6.4 + 1)
    tried = [round(t / 6.4) + 1 for t, k, a, d in conflicts if k == "deadlock" and a == 1]
    assert tried == [2, 3, 5, 9, 11, 19, 27]


def test_an_agv_that_gets_a_route_starts_its_back_off_again():
    # AGV 2 holds AGV 1's goal and moves on to (8, 0) at 100 s, where it stays for good;
    # AGV 1 drives to its goal and then asks for (8, 0): a new hopeless deadlock, tried at
    # the 2nd, 3rd and 5th failed request of its new streak, not where the old one stopped
    env, conflicts, tr = _floor(CORRIDOR, {1: (0, 1), 2: (8, 1)})
    attempts: dict = {}
    first: dict = {}
    second: dict = {}
    starts: list = []

    def agv2():
        yield env.timeout(100.0)
        assert (yield tr.request(2, (8, 0), battery=90.0)) is not None

    def agv1():
        yield env.process(_agv(env, tr, 1, (8, 1), 50.0, first, attempts))
        yield env.timeout(first[1].arrival_s - env.now)
        starts.append(env.now)
        yield env.process(_agv(env, tr, 1, (8, 0), 50.0, second, attempts))

    env.process(agv2())
    env.process(agv1())
    env.run(until=300)
    assert first[1].cells[-1] == (8, 1) and 1 not in second
    t1 = starts[0]
    before = [t for t, k, _, _ in conflicts if k == "deadlock" and t < t1]
    after = [t for t, k, _, d in conflicts if k == "deadlock" and t >= t1]
    assert len(before) == 4        # failed requests 2, 3, 5 and 9 (every 6.4 s) before 100 s
    t0 = min(t for t in after)
    assert [round((t - t0) / 6.4) for t in after[:4]] == [0, 1, 3, 7]


def test_idle_agv_in_the_way_steps_aside_and_comes_back():
    env = simpy.Environment()
    conflicts: list = []
    aside: dict = {}
    # AGV 2 idles in the corridor; AGV 1 must pass through its cell to (8, 0), so AGV 2
    # leaves the corridor ahead of it, waits at the far end and returns (no free place to
    # send it to): planned at AGV 1's first failed request, no deadlock needed
    tr = _traffic(env, CORRIDOR, conflicts, blockers=lambda ids, cells: [(2, (4, 1))],
                  on_aside=lambda agv, route: aside.setdefault(agv, route))
    tr.place(1, (0, 1))
    tr.place(2, (4, 1))
    results: dict = {}
    env.process(_agv(env, tr, 1, (8, 0), 30.0, results, {}))
    env.run(until=60)
    assert 1 in results and 2 in aside
    assert aside[2].cells[0] == aside[2].cells[-1] == (4, 1) and len(set(aside[2].cells)) > 1
    plans = {1: Plan(1, results[1].start_step, results[1].cells),
             2: Plan(2, aside[2].start_step, aside[2].cells)}
    validate(CORRIDOR, plans, connectivity=4, dt_steps=1)
    assert [k for _, k, _, _ in conflicts] == []
    assert results[1].start_step <= 2  # at once, not after the deadlock's retry


def test_an_agv_in_the_way_is_sent_to_a_free_place_off_the_path():
    env = simpy.Environment()
    aside: dict = {}
    tr = _traffic(env, CORRIDOR, [], blockers=lambda ids, cells: [(2, (8, 2))],
                  on_aside=lambda agv, route: aside.setdefault(agv, route))
    tr.place(1, (0, 1))
    tr.place(2, (4, 1))
    results: dict = {}
    env.process(_agv(env, tr, 1, (8, 0), 30.0, results, {}))
    env.run(until=60)
    assert aside[2].cells[0] == (4, 1) and aside[2].cells[-1] == (8, 2)
    assert tr.cells[2] == (8, 2) and tr.cells[1] == (8, 0)
    plans = {1: Plan(1, results[1].start_step, results[1].cells),
             2: Plan(2, aside[2].start_step, aside[2].cells)}
    validate(CORRIDOR, plans, connectivity=4, dt_steps=1)


def test_requests_of_one_planner_step_form_one_batch_in_battery_order():
    env = simpy.Environment()
    grid = Grid.from_strings(["......", "......", "......"], pitch=1.6)
    tr = _traffic(env, grid, [])
    for i, cell in enumerate([(0, 0), (0, 1), (0, 2)], start=1):
        tr.place(i, cell)
    got: dict = {}

    def ask(agv, delay, goal, battery):
        yield env.timeout(delay)
        got[agv] = yield tr.request(agv, goal, battery=battery)

    env.process(ask(1, 0.3, (5, 0), 60.0))
    env.process(ask(2, 1.1, (5, 1), 20.0))   # same start step (ceil(t / 1.6) = 1)
    env.process(ask(3, 1.7, (5, 2), 10.0))   # the next step
    env.run(until=30)
    assert [b[2] for b in tr.batches] == [(2, 1), (3,)]
    assert got[1].start_step == got[2].start_step == 1 and got[3].start_step == 2


def test_planned_waits_counts_the_still_steps_that_are_not_turns():
    """A plan's waits for traffic, against the rule written out step by step: each
    stationary step is a wait unless the run it belongs to still owes turning before its
    next move (turns first, at the cost of ``turn_cost`` from the heading held)."""
    import numpy as np

    from planner.grid import heading, moves, turn_cost
    from agv_des.sim.traffic import planned_waits

    rng = np.random.default_rng(7)
    for turn_steps in (0, 1, 2, 3):
        for _ in range(60):
            cells = [(5, 5)]
            for _ in range(int(rng.integers(0, 20))):
                if rng.random() < 0.4:
                    cells.append(cells[-1])                        # a still step
                else:
                    dx, dy = moves(8)[int(rng.integers(8))]
                    cells.append((cells[-1][0] + dx, cells[-1][1] + dy))
            start = None if rng.random() < 0.3 else int(rng.integers(8))
            want, h, k = 0, start, 0
            while k < len(cells):
                j = k
                while j + 1 < len(cells) and cells[j + 1] == cells[k]:
                    j += 1
                still = j - k
                if j + 1 < len(cells):
                    d = heading(cells[j], cells[j + 1])
                    still -= min(still, turn_cost(h, d, turn_steps))
                    h = d
                want += still
                k = j + 1
            assert planned_waits(tuple(cells), start, turn_steps) == want, (cells, start)


def test_of_two_branches_off_one_node_in_one_batch_the_one_due_first_is_planned():
    """AGVs 2 and 1 drive east along a corridor, one behind the other, so both
    plans pass node (4, 1), AGV 2's a step earlier. Both ask in one instant to leave their
    route there (for (4, 0) and (4, 2)): the planner takes one start cell an agent, so AGV 2,
    due first, gets its branch and AGV 1 drives on as it was. Both had been handed to the
    planner, which refused the batch (two agents sharing a start cell); in a shift, that
    ended factory_20 (12 AGVs, seed 0) at 2.3 h with an internal error."""
    hall = Grid.from_strings(["@@@@.@@@@", ".........", "@@@@.@@@@"], pitch=1.6)
    env, conflicts, tr = _floor(hall, {1: (0, 1), 2: (1, 1)})
    routes: dict = {}

    def drive(agv, goal):   # (AGV 2, lower, is planned first: AGV 1 stands behind it)
        routes[agv] = yield tr.request(agv, goal, battery=60.0 - 20.0 * agv)

    env.process(drive(2, (8, 1)))
    env.process(drive(1, (7, 1)))
    env.run(until=0.1)
    assert all((4, 1) in routes[a].cells for a in (1, 2))
    node = {a: routes[a].cells.index((4, 1)) for a in (1, 2)}
    steps = {a: routes[a].start_step + node[a] for a in (1, 2)}
    assert steps[2] < steps[1]
    branches: dict = {}

    def turn(agv, goal):
        branches[agv] = yield tr.request(agv, goal, battery=60.0 - 20.0 * agv,
                                         branch=((4, 1), steps[agv], None, node[agv]))

    env.process(turn(1, (4, 2)))
    env.process(turn(2, (4, 0)))
    env.run(until=2.0)
    assert set(branches) == {1, 2}
    assert branches[1] is None and branches[2].cells[0] == (4, 1)
    assert branches[2].cells[-1] == (4, 0) and tr.shared_branch_starts == 1
