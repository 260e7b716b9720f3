"""Imperfect execution (issue 13): the dependency graph, turning in place, execution delays,
breakdowns mid-route, and the contrast with plans executed by their times only."""

from __future__ import annotations

import csv
import math
import pathlib

import pytest

from agv_des.sumo.execution import Dependencies

ROOT = pathlib.Path(__file__).resolve().parents[2]
CORRIDOR = ROOT / "tests" / "agv_des" / "fixtures" / "corridor.toml"


# -- the graph, without SUMO ------------------------------------------------------------------
def test_visits_of_a_cell_are_entered_in_planned_order():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (5, 0))
    g.plan(1, [(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0])       # 1 passes (2, 0) at t = 2
    g.plan(2, [(5, 0), (4, 0), (3, 0), (2, 0)], [0.0, 4.0, 5.0, 6.0])  # 2 at t = 6
    assert g.pending((2, 0)) == [1, 2]
    assert g.may_enter(1, 2)
    assert not g.may_enter(2, 3) and g.blocker(2, 3) == 1
    g.grant(1, 1)
    g.left(1, 0)
    g.grant(1, 2)
    g.left(1, 1)
    assert not g.may_enter(2, 3)     # 1 is on (2, 0): its visit has not ended
    g.left(1, 2)
    assert g.may_enter(2, 3) and g.blocker(2, 3) is None
    assert g.inversions == 0


def test_a_later_plan_slots_in_by_planned_time_but_never_before_a_granted_visit():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (9, 9))
    g.place(3, (7, 7))
    g.plan(1, [(0, 0), (1, 0)], [0.0, 10.0])
    g.plan(2, [(9, 9), (1, 0)], [0.0, 5.0])    # planned earlier than 1 at (1, 0)
    assert g.pending((1, 0)) == [2, 1]
    g.grant(2, 1)
    g.plan(3, [(7, 7), (1, 0)], [0.0, 2.0])    # earlier still, but 2 is already let in
    assert g.pending((1, 0)) == [2, 3, 1]
    assert g.inversions == 1


def test_a_new_plan_drops_the_visits_of_the_old_one_not_made():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (3, 0))
    g.plan(1, [(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0])
    g.plan(2, [(3, 0), (2, 0)], [0.0, 5.0])
    assert not g.may_enter(2, 1)
    g.plan(1, [(0, 0), (0, 1)], [3.0, 4.0])   # re-planned from where it stands
    assert g.pending((2, 0)) == [2] and g.may_enter(2, 1)
    assert g.pending((0, 0)) == [1]            # its current visit goes on


def test_an_agv_held_for_a_late_one_overtakes_it_where_they_share_cells():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (0, 1))
    g.plan(1, [(0, 0), (1, 0), (2, 0), (3, 0)], [0.0, 1.0, 2.0, 3.0])   # 1 breaks down here
    g.plan(2, [(0, 1), (1, 1), (1, 0), (2, 0), (2, 1)], [0.0, 1.0, 4.0, 5.0, 6.0])
    assert not g.may_enter(2, 2) and g.blocker(2, 2) == 1
    assert g.overtake(2, 1) == 2                     # (1, 0) and (2, 0)
    assert g.pending((1, 0)) == [2, 1] and g.pending((2, 0)) == [2, 1]
    assert g.acyclic() and g.may_enter(2, 2) and not g.may_enter(1, 1)
    for k in (1, 2, 3):                               # 2 drives through; then 1 may go
        g.grant(2, k)
        g.left(2, k - 1)
    g.left(2, 3)
    assert g.may_enter(1, 1) and g.overtake(2, 1) == 0


def test_an_overtake_that_would_close_a_cycle_is_refused_and_leaves_the_order():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (2, 0))
    g.plan(1, [(0, 0), (1, 0), (1, 1)], [0.0, 1.0, 2.0])    # 1 stands in (0, 0), late
    g.plan(2, [(2, 0), (1, 0), (0, 0)], [0.0, 3.0, 4.0])    # head-on: 2 needs (0, 0)
    assert g.blocker(2, 1) == 1
    # 2 first at (1, 0) would wait there for 1 to leave (0, 0), which waits for (1, 0)
    assert g.overtake(2, 1) == 0
    assert g.pending((1, 0)) == [1, 2] and g.acyclic()
    assert g.blocker(2, 1) == 1


def test_a_visit_behind_an_agvs_goal_waits_for_good_and_overtaking_into_a_goal_is_refused():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (0, 1))
    g.plan(1, [(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0])
    g.plan(2, [(0, 1), (1, 1), (1, 0)], [0.0, 1.0, 5.0])    # 2 parks on (1, 0), after 1
    assert g.acyclic()
    # 2 going first would park on (1, 0) while 1 still has to pass it: refused
    assert g.overtake(2, 1) == 0 and g.pending((1, 0)) == [1, 2]
    g.plan(3, [(3, 0), (2, 0)], [0.0, 9.0])                 # 3 parks on 1's goal: never
    assert not g.acyclic()


def test_a_late_agvs_visits_are_retimed_and_the_agvs_due_before_its_new_times_go_first():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (0, 1))
    g.plan(1, [(0, 0), (1, 0), (2, 0), (3, 0)], [0.0, 1.0, 2.0, 3.0])   # 1 breaks down
    g.plan(2, [(0, 1), (1, 1), (2, 1), (2, 0), (2, 2)], [0.0, 1.0, 2.0, 6.0, 7.0])
    assert g.pending((2, 0)) == [1, 2]
    assert g.retime(1, {1: 11.0, 2: 12.0, 3: 13.0}) == 1     # only (2, 0) is shared
    assert g.pending((2, 0)) == [2, 1] and g.acyclic()
    assert g.may_enter(2, 3) and not g.may_enter(1, 2)
    # a plan made against the re-timed reservations slots in by those times
    g.place(3, (5, 0))
    g.plan(3, [(5, 0), (4, 0), (3, 0)], [0.0, 8.0, 9.0])
    assert g.pending((3, 0)) == [3, 1]
    assert g.retime(1, {1: 11.0}) == 0                         # not later: nothing moves


def test_a_retime_that_would_close_a_cycle_is_refused_and_a_trial_changes_nothing():
    g = Dependencies()
    g.place(1, (0, 0))
    g.place(2, (3, 0))
    g.plan(1, [(0, 0), (1, 0), (2, 0), (2, 1)], [0.0, 1.0, 2.0, 3.0])
    g.plan(2, [(3, 0), (2, 0), (1, 0)], [0.0, 4.0, 5.0])   # 2 parks on (1, 0), after 1
    assert g.acyclic()
    # 1 behind 2 in (1, 0) would wait for 2's goal visit to end: never
    assert g.retime(1, {1: 9.0, 2: 10.0, 3: 11.0}) == 0
    assert g.pending((1, 0)) == [1, 2] and g.acyclic()
    before = [(v.cell, v.t_in) for v in g._mine[1] if v is not None]
    assert not g.would_accept([], trust_order=False, retimes={1: {1: 9.0, 2: 10.0, 3: 11.0}})
    # with 2 re-planned away from 1's way first, the same re-timing can happen
    assert g.would_accept([(2, [(3, 0), (3, 1)], [4.0, 5.0])], trust_order=False,
                          retimes={1: {1: 9.0, 2: 10.0, 3: 11.0}})
    assert [(v.cell, v.t_in) for v in g._mine[1] if v is not None] == before
    assert g.pending((1, 0)) == [1, 2]


def test_late_agvs_retimed_together_leave_out_the_one_that_cannot_run():
    g = Dependencies()
    # AGV 1 behind 2's goal in (1, 0) would wait for good (as above): refused
    g.place(1, (0, 0))
    g.place(2, (3, 0))
    g.plan(1, [(0, 0), (1, 0), (2, 0), (2, 1)], [0.0, 1.0, 2.0, 3.0])
    g.plan(2, [(3, 0), (2, 0), (1, 0)], [0.0, 4.0, 5.0])
    # AGV 3 late in a cell that AGV 4 passes later: it lets 4 go first
    g.place(3, (0, 5))
    g.place(4, (1, 6))
    g.plan(3, [(0, 5), (1, 5), (2, 5)], [0.0, 1.0, 2.0])
    g.plan(4, [(1, 6), (1, 5), (1, 4)], [0.0, 6.0, 7.0])
    assert g.retime_many([(1, {1: 9.0, 2: 10.0, 3: 11.0}), (3, {1: 11.0, 2: 12.0})]) == 1
    assert g.pending((1, 0)) == [1, 2] and g.pending((1, 5)) == [4, 3] and g.acyclic()
    assert [v.t_in for v in g._mine[1][1:]] == [1.0, 2.0, 3.0]   # unchanged


# -- in SUMO ----------------------------------------------------------------------------------
def _scenario(tmp_path, **params):
    from agv_des.config import load_scenario

    return load_scenario(CORRIDOR).with_overrides(params=params)


def _drive(scenario, out, cells, times):
    """Drive one AGV along ``cells`` at ``times``; returns (SUMO arrival time, bridge)."""
    from agv_des.sumo.start import start_sumo

    bridge = start_sumo(scenario, str(out), seed=1)
    bridge.add_agv(1, cells[0])
    bridge.drive(1, cells, times)
    t = 0.0
    arrived = []
    while not arrived:
        t += 1.0
        assert t < 600, "the AGV never arrived"
        arrived = bridge.advance(t, until_arrival=True)
    at = bridge.time
    return at, bridge


def _plan(cells, step, turn_steps):
    """A plan along ``cells`` that waits ``turn_steps`` per quarter turn at each turn cell
    (as the planner plans them), one step per move."""
    out_c, out_t, k = [cells[0]], [0.0], 0
    for i in range(1, len(cells)):
        if 0 < i - 1 < len(cells) - 1:
            a, b, c = cells[i - 2], cells[i - 1], cells[i]
            if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
                for _ in range(turn_steps):
                    k += 1
                    out_c.append(cells[i - 1])
                    out_t.append(k * step)
        k += 1
        out_c.append(cells[i])
        out_t.append(k * step)
    return out_c, out_t


def test_a_route_with_k_turns_takes_k_turn_times_longer(tmp_path):
    """Corridor map: from the top-left corner down, along the middle row, up at the right:
    two quarter turns... and two more at the ends of the row: four turns."""
    cells = [(0, 0), (0, 1)] + [(x, 1) for x in range(1, 9)] + [(8, 0)]
    turns = 2
    s0 = _scenario(tmp_path, **{"fleet.turn_s": 0})
    step = s0.plan_step_s
    f = s0.fleet
    stop_s = f.speed_mps / (2 * f.decel_mps2) + f.speed_mps / (2 * f.accel_mps2)
    turn_s = 2 * step - stop_s          # a turn and its stop fill two plan steps exactly
    c0, t0 = _plan(cells, step, 0)
    base, b0 = _drive(s0, tmp_path / "a", c0, t0)
    b0.close()
    s1 = _scenario(tmp_path, **{"fleet.turn_s": turn_s})
    assert s1.turn_steps == 2
    c1, t1 = _plan(cells, step, s1.turn_steps)
    with_turns, b1 = _drive(s1, tmp_path / "b", c1, t1)
    times = b1.execution_times(1)
    b1.close()
    # each turn: its time, one SUMO step, braking to a halt and accelerating again
    extra = with_turns - base
    assert turns * turn_s <= extra <= turns * (turn_s + s1.sumo.step_s + stop_s) + 1e-9, \
        (extra, base, with_turns)
    assert times["turning_s"] == pytest.approx(turns * turn_s)
    # the plan's arrival matches SUMO's as well as without turns: late by the braking and
    # acceleration of one stop and a few SUMO steps (the README's measured lag bound)
    bound = stop_s + 3 * s0.sumo.step_s + 1e-9
    assert 0.0 <= base - t0[-1] <= bound
    assert 0.0 <= with_turns - t1[-1] <= bound


@pytest.mark.parametrize("robust", [True, False])
def test_a_turn_takes_its_time_not_its_rounding_to_plan_steps(tmp_path, robust):
    """``turn_s`` = 2 s: with its stop (v/2a + v/2b = 1.625 s) 3.625 s, three plan steps
    (4.8 s) in the plan. Executed through the dependency graph the AGV leaves as soon as it
    has turned and keeps that lead: the two turns cost their physical time over the same
    route without turns. By the plan's times only, it stands out the whole three steps. At
    1.575 s (two steps exactly, the shipped value) both agree; before the executor let the
    rounding go (2026-12-18), 1.6 s made every turn a step longer (a helper's audit)."""
    cells = [(0, 0), (0, 1)] + [(x, 1) for x in range(1, 9)] + [(8, 0)]
    turns = 2
    extra_params = {"execution.robust": str(robust).lower()}
    s0 = _scenario(tmp_path, **{"fleet.turn_s": 0}, **extra_params)
    step = s0.plan_step_s
    f = s0.fleet
    stop_s = f.speed_mps / (2 * f.decel_mps2) + f.speed_mps / (2 * f.accel_mps2)
    c0, t0 = _plan(cells, step, 0)
    base, b0 = _drive(s0, tmp_path / "a", c0, t0)
    b0.close()
    s1 = _scenario(tmp_path, **{"fleet.turn_s": 2.0}, **extra_params)
    assert s1.turn_steps == 3
    c1, t1 = _plan(cells, step, s1.turn_steps)
    with_turns, b1 = _drive(s1, tmp_path / "b", c1, t1)
    b1.close()
    extra = with_turns - base
    if robust:   # the turn, its stop, a SUMO step: not the 4.8 s of the plan
        assert turns * 2.0 <= extra <= turns * (2.0 + stop_s + s1.sumo.step_s) + 1e-9, extra
        # ahead of the plan's clock: by the turns' rounding (2 x 1.175 s) less the lag of a
        # route's start and end (v/2a + v/2b; measured 0.6 s ahead)
        assert with_turns < t1[-1], (with_turns, t1[-1])
    else:         # never before the plan's time: each turn stands out its three steps
        assert with_turns >= t1[-1] and extra > turns * s1.turn_steps * step - stop_s, extra


@pytest.mark.parametrize("robust", [True, False])
def test_a_turn_from_a_standstill_at_a_plans_start_takes_its_time(tmp_path, robust):
    """An AGV that stands (facing east after its first route) and starts its next route
    with a quarter turn north: it turns in ``turn_s`` and drives off. The planner counts the
    turn as on the way (the braking and start-up included, two plan steps at 1.575 s); by
    the graph the AGV does not stand out the difference (1.625 s), by time only it does."""
    from agv_des.sumo.start import start_sumo

    s = _scenario(tmp_path, **{"fleet.turn_s": 1.575,
                               "execution.robust": str(robust).lower()})
    step = s.plan_step_s
    assert s.turn_steps == 2
    bridge = start_sumo(s, str(tmp_path / "net"), seed=1)
    try:
        bridge.add_agv(1, (6, 1))
        bridge.drive(1, [(6, 1), (7, 1), (8, 1)], [0.0, step, 2 * step])
        t = 0.0
        while not bridge.advance(t := t + 1.0, until_arrival=True):
            assert t < 60
        k0 = math.ceil(bridge.time / step) + 1
        start = k0 * step
        cells = [(8, 1), (8, 1), (8, 1), (8, 0)]   # two steps of turning, one move
        times = [start, start + step, start + 2 * step, start + 3 * step]
        bridge.advance(start)
        bridge.drive(1, cells, times)
        while not bridge.advance(t := t + 1.0, until_arrival=True):
            assert t < 120
        took = bridge.time - start
        f = s.fleet
        accel_s, brake_s = f.speed_mps / (2 * f.accel_mps2), f.speed_mps / (2 * f.decel_mps2)
        if robust:
            assert took <= 1.575 + step + accel_s + brake_s + 3 * s.sumo.step_s + 1e-9, took
        else:
            assert took >= 3 * step - 1e-9, took
        assert bridge.collisions == 0
    finally:
        bridge.close()


@pytest.mark.slow
@pytest.mark.parametrize("turn_s, seed", [("2", 2), ("1.7", 1)])
def test_an_agv_ahead_of_its_plan_never_closes_a_cycle_in_the_graph(tmp_path, turn_s, seed):
    """factory_20, 2 h, turning slower than two plan steps (a lead of up to 1.5 s a turn),
    no overtaking and no re-planning to clear a jam: an AGV ahead of its plan can be let
    into a cell that a new plan passes before it (an inversion), and such a batch is
    checked in full. Taken on trust, the first inversion closed a cycle and the watchdog
    ended the runs: at 1.5 h with 161 delivered (2 s, seed 2) and at 1.73 h with 216 (1.7 s,
    seed 1), where they deliver 388 and 385 (found by a helper's review, 2026-12-18)."""
    from agv_des import load_scenario, run_shift

    s = load_scenario(ROOT / "scenarios" / "factory_20.toml").with_overrides(params={
        "fleet.turn_s": turn_s, "execution.overtake": "false", "execution.replan": "false"})
    log = run_shift(s, seed=seed, hours=2.0, out_dir=str(tmp_path))
    assert log.complete, log.reason
    assert sum(1 for t in log.tasks if t.delivered_s is not None) >= 380
    assert log.collisions == 0


def _summary(out):
    return next(csv.DictReader(open(out / "shift_summary.csv")))


@pytest.mark.slow
def test_delays_and_breakdowns_mid_route_stay_collision_free_with_the_graph(tmp_path):
    """factory_20 with delays (5 % of moves, 10 s mean), turning as shipped and breakdowns
    that strike while driving: robust execution keeps every AGV apart; the same run by
    times only is reported beside it, and the same run without overtaking."""
    from agv_des.cli import main   # not agv_des.__main__: its exit path ignores SIGINT

    common = ["--hours", "1", "--planner", "pp-sipp",
              "--param", "execution.delay_prob=0.05", "--param", "execution.delay_mean_s=10",
              "--param", "breakdowns.mtbf_h=1", "--param", "breakdowns.mttr_min=3"]
    assert main(["run", str(ROOT / "scenarios" / "factory_20.toml"), "--out",
                 str(tmp_path / "robust")] + common) == 0
    r = _summary(tmp_path / "robust")
    assert r["complete"] == "true"
    assert int(r["collisions"]) == 0 and int(r["teleports"]) == 0
    assert float(r["min_separation_m"]) >= 1.0   # fleet.length_m
    assert int(r["tasks_arrived"]) == int(r["tasks_completed"]) + int(r["tasks_open_at_end"])
    conflicts = list(csv.DictReader(open(tmp_path / "robust" / "conflicts.csv")))
    mid = [c for c in conflicts if c["kind"] == "breakdown" and "between" in c["detail"]]
    assert mid, "no breakdown struck between two nodes"
    assert any(c["kind"] == "execution_wait" for c in conflicts)
    vehicles = list(csv.DictReader(open(tmp_path / "robust" / "vehicles.csv")))
    assert sum(float(v["delayed_s"]) for v in vehicles) > 0
    assert sum(float(v["held_s"]) for v in vehicles) > 0
    assert main(["run", str(ROOT / "scenarios" / "factory_20.toml"), "--out",
                 str(tmp_path / "by_time"), "--param", "execution.robust=false"] + common) == 0
    n = _summary(tmp_path / "by_time")
    assert n["complete"] == "true"
    by_time = list(csv.DictReader(open(tmp_path / "by_time" / "conflicts.csv")))
    assert not any(c["kind"] == "execution_wait" for c in by_time)
    # by time, a late AGV is overtaken into a station's queue and the one it overtook waits
    # behind it in SUMO's lane for good (measured: one stall of 1063 s); the graph has none
    assert int(r["stalls"]) == 0
    stalls = [c for c in by_time if c["kind"] == "stalled"]
    assert int(n["stalls"]) == len(stalls) >= 1
    assert all("behind AGV" in c["detail"] and float(c["seconds"]) >= 600 for c in stalls)
    # without overtaking, every AGV due after a broken-down one in some cell waits for its
    # repair there: more of the fleet's time is held by the graph
    assert any(c["kind"] == "overtake" for c in conflicts) and int(r["overtakes"]) > 0
    assert main(["run", str(ROOT / "scenarios" / "factory_20.toml"), "--out",
                 str(tmp_path / "no_overtake"), "--param", "execution.overtake=false"]
                + common) == 0
    o = _summary(tmp_path / "no_overtake")
    assert o["complete"] == "true" and int(o["collisions"]) == 0 and int(o["overtakes"]) == 0
    held = sum(float(v["held_s"]) for v in csv.DictReader(open(tmp_path / "no_overtake"
                                                                / "vehicles.csv")))
    assert held > sum(float(v["held_s"]) for v in vehicles)


def _full_check(g: Dependencies, plans) -> bool:
    """The reference: apply the plans to a deep copy and run Kahn over every event."""
    import copy

    trial = copy.deepcopy(g)
    for agv, cells, t_in in plans:
        trial.plan(agv, cells, t_in)
    return trial.acyclic()


def _orders(g: Dependencies):
    """Every cell's pending visits (AGV, planned time), in order."""
    return {c: [(v.agv, round(v.t_in, 9)) for v in q] for c, q in g._queues.items() if q}


@pytest.mark.parametrize("seed", range(6))
def test_the_incremental_check_agrees_with_kahn_over_every_event(seed):
    """would_accept, retime(_many) and overtake look only at the events a change reaches; on
    random plans, progress, lateness and overtakes of a small floor they must decide as the
    full check does."""
    import copy
    import random

    rng = random.Random(seed)
    cells = [(x, y) for x in range(4) for y in range(2)]
    g = Dependencies()
    for agv in range(1, 5):
        g.place(agv, cells[agv * 2 - 1])
    t = 0.0
    decided = {True: 0, False: 0}
    decided_retime = {True: 0, False: 0}
    decided_many = {True: 0, False: 0}
    for _ in range(120):
        t += 1.0
        agv = rng.randint(1, 4)
        op = rng.random()
        visits = g._mine.get(agv, [])
        k = next((i for i, v in enumerate(visits) if v is not None), None)
        if op < 0.5:   # a new plan from where it stands, once its last one is done
            if k != len(visits) - 1:
                continue
            path = [visits[k].cell]
            for _ in range(rng.randint(1, 4)):
                x, y = path[-1]
                nxt = rng.choice([c for c in cells if abs(c[0] - x) + abs(c[1] - y) == 1])
                path.append(nxt)
            path = [c for i, c in enumerate(path) if i == 0 or c != path[i - 1]]
            times = [t + k + rng.random() * 3 for k in range(len(path))]
            plan = (agv, path, times)
            fast = g.would_accept([plan], trust_order=False)
            assert fast == _full_check(g, [plan])
            decided[fast] += 1
            if fast:
                g.plan(*plan)
        elif op < 0.75:  # progress: the AGV moves on when the graph lets it
            if k is not None and k + 1 < len(visits) and g.may_enter(agv, k + 1):
                g.grant(agv, k + 1)
                g.left(agv, k)
        elif op < 0.85:  # the AGV runs late: its pending visits re-timed, if that can run
            if k is None:
                continue
            late_by = rng.random() * 6
            t_in = {i: v.t_in + late_by for i, v in enumerate(visits)
                    if v is not None and not v.granted}
            trial = copy.deepcopy(g)
            would_pass = trial._retime(agv, t_in)[2]
            can = trial.acyclic()
            passed = g.retime(agv, t_in)
            assert g.acyclic()
            assert passed == (would_pass if can else 0)   # kept exactly when it can run
            decided_retime[can] += 1
        elif op < 0.92:  # several AGVs late at once: one check of them all
            items = []
            for a in rng.sample(range(1, 5), rng.randint(2, 4)):
                vs = g._mine.get(a, [])
                late_by = rng.random() * 6
                items.append((a, {i: v.t_in + late_by for i, v in enumerate(vs)
                                  if v is not None and not v.granted}))
            together = copy.deepcopy(g)
            for a, t_in in items:
                together._retime(a, t_in)
            g.retime_many(items)
            # all kept when they can run together; else those that cannot are left out
            if together.acyclic():
                assert _orders(g) == _orders(together)
            assert g.acyclic()
            decided_many[together.acyclic()] += 1
        else:            # an overtake, checked against the full check
            late = rng.randint(1, 4)
            before = _full_check(g, [])
            moved = g.overtake(agv, late)
            assert before and g.acyclic()
            if moved == 0:
                continue
            assert g.acyclic()
        assert g.acyclic()
    assert decided[True] and decided[False]   # both answers were exercised
    assert decided_retime[True] and decided_many[True]


@pytest.mark.parametrize("seed", range(4))
def test_the_depth_first_check_answers_as_kahn_does(seed):
    """_can_happen without a stuck set searches depth first and stops at the first event
    that cannot happen; with one it runs Kahn's algorithm. On random graphs (plans put in
    unchecked, so cycles and visits behind goals are common) both give the same answer for
    random starting events, and both answers occur."""
    import random

    rng = random.Random(seed)
    cells = [(x, y) for x in range(4) for y in range(3)]
    answers = {True: 0, False: 0}
    for _ in range(60):
        g = Dependencies()
        for agv in range(1, 7):
            g.place(agv, rng.choice(cells))
        for agv in rng.sample(range(1, 7), rng.randint(2, 6)):
            here = g._mine[agv][-1].cell
            path = [here]
            for _ in range(rng.randint(1, 5)):
                x, y = path[-1]
                path.append(rng.choice([c for c in cells if abs(c[0] - x) + abs(c[1] - y) == 1]))
            times = [rng.random() * 10 for _ in path]
            g.plan(agv, path, sorted(times))
            if rng.random() < 0.3:   # some progress: the first move granted
                g.grant(agv, 1)
        events = [(agv, i) for agv, vs in g._mine.items() for i in range(1, len(vs) + 1)]
        for _ in range(5):
            starts = rng.sample(events, rng.randint(1, min(4, len(events))))
            fast = g._can_happen(starts, g._indexer())
            assert fast == g._can_happen(starts, g._indexer(), stuck=set())
            answers[fast] += 1
    assert answers[True] and answers[False]


# -- re-planning late AGVs (ExecutionSpec.replan) ----------------------------------------------
DETOUR = ROOT / "tests" / "agv_des" / "fixtures" / "detour.toml"
REPAIR_S = 400.0


def _detour_run(tmp_path, **params):
    """The detour fixture with AGV 1 broken down for REPAIR_S between two nodes of row 1
    while AGV 2 follows it there; returns (log, time of the breakdown)."""
    from agv_des.config import load_scenario
    from agv_des.sim import World

    scenario = load_scenario(DETOUR).with_overrides(params=params)
    world = World(scenario, seed=0, hours=scenario.shift.hours, out_dir=str(tmp_path))
    world.repair_time_s = lambda agv: REPAIR_S
    struck = []

    def strike():   # the first moment AGV 1 drives between two nodes of row 1, AGV 2 behind
        while not (world.mover.where(1).startswith("between (") and
                   world.mover.where(1).endswith(", 1)") and world.agvs[1].arrival is not None):
            yield world.env.timeout(0.5)
        struck.append(world.env.now)
        world.agvs[0].fail()

    world.env.process(strike())
    try:
        log = world.run()
    finally:
        world.close()
    return scenario, log, struck[0]


@pytest.mark.parametrize("replan", [True, False])
def test_an_agv_held_behind_a_broken_one_is_replanned_round_it(tmp_path, replan):
    """AGV 1 breaks down in row 0 with AGV 2 right behind it. Re-planned after
    ``replan_after_s`` (60 s), AGV 2 turns back and drives round the ring, loading at P2 long
    before the repair ends; without re-planning it waits for the repair."""
    from .test_simulation import check_invariants

    scenario, log, t_fail = _detour_run(tmp_path, **{"execution.replan": replan})
    check_invariants(log, scenario)
    assert log.complete and log.collisions == 0 and log.min_separation_m >= 1.0
    assert all(t.delivered_s is not None for t in log.tasks)
    task2 = next(t for t in log.tasks if t.agv == 2)
    reroutes = [c for c in log.conflicts if c.kind == "reroute"]
    repaired = t_fail + REPAIR_S
    if replan:
        # AGV 2, once, replan_after_s (60 s) behind its plan and at most a few seconds more
        first = reroutes[0]
        assert first.agv == 2 and 60.0 < first.t_s - t_fail < 65.0, reroutes
        assert [c.agv for c in reroutes if c.t_s < repaired] == [2]
        # round the ring (20 moves and 4 turns, about 40 s) instead of 340 s of waiting
        assert task2.arrived_pickup_s < first.t_s + 60.0 < repaired
        assert task2.delivered_s < repaired
    else:
        assert not reroutes
        assert task2.arrived_pickup_s > repaired


# -- a plan continued while it is driven (station booking on arrival) --------------------------
def _until(bridge, t_end, agv=1):
    """Advance ``bridge`` in 0.1 s steps up to ``t_end``; returns the arrival time or None."""
    while bridge.time < t_end - 1e-9:
        if agv in bridge.advance(bridge.time + 0.1, until_arrival=True):
            return bridge.time
    return None


def _arrive(bridge, agv=1):
    at = _until(bridge, 600.0, agv)
    assert at is not None, "the AGV never arrived"
    return at


def _straight(x0, x1, step, k0=0):
    cells = [(x, 1) for x in range(x0, x1 + 1)]
    return cells, [(k0 + i) * step for i in range(len(cells))]


@pytest.mark.parametrize("turn_s", [0.0, 1.575])
def test_a_plan_extended_in_time_is_driven_through_its_old_goal(tmp_path, turn_s):
    """Along the corridor's row: a plan to (4, 1) extended to (8, 1) while the AGV is two cells
    away arrives when the plan made in one piece does (the AGV does not stop at (4, 1)); the
    graph and the separation see one plan."""
    from agv_des.sumo.start import start_sumo

    s = _scenario(tmp_path, **{"fleet.turn_s": turn_s})
    step = s.plan_step_s
    whole_c, whole_t = _straight(1, 8, step)
    whole, b0 = _drive(s, tmp_path / "a", whole_c, whole_t)
    b0.close()
    bridge = start_sumo(s, str(tmp_path / "b"), seed=1)
    try:
        bridge.add_agv(1, (1, 1))
        c1, t1 = _straight(1, 4, step)
        bridge.drive(1, c1, t1)
        assert _until(bridge, t1[-1] - 2 * step) is None
        c2, t2 = _straight(4, 8, step, k0=3)
        assert bridge.accepts([(1, c2, t2)], trust_order=False, cutting={1: 3})   # its end
        assert bridge.extend(1, c2, t2) is True
        at = _arrive(bridge)
        assert bridge.where(1) == "at (8, 1)"
        assert bridge.collisions == 0 and bridge.execution_times(1)["turning_s"] == 0.0
    finally:
        bridge.close()
    assert at == pytest.approx(whole, abs=2 * s.sumo.step_s)


def test_a_plan_extended_too_late_to_pass_stops_at_the_old_goal_and_goes_on(tmp_path):
    """The same extension given when the AGV is about to stop at (4, 1) (inside the
    distance it brakes in): it stops there, leaves at once and arrives a stop later; an
    extension that waits at the old goal, or turns there, stops there too."""
    from agv_des.sumo.start import start_sumo

    s = _scenario(tmp_path, **{"fleet.turn_s": 0})
    step = s.plan_step_s
    f = s.fleet
    stop_s = f.speed_mps / (2 * f.decel_mps2) + f.speed_mps / (2 * f.accel_mps2)
    whole_c, whole_t = _straight(1, 8, step)
    whole, b0 = _drive(s, tmp_path / "a", whole_c, whole_t)
    b0.close()
    c1, t1 = _straight(1, 4, step)
    for name, when, c2, t2 in [
            # braking for the stop at (4, 1), which it reaches 1.6 s after the plan's time
            ("late", t1[-1] + 0.8, *_straight(4, 8, step, k0=3)),
            ("wait", t1[-1] - 2 * step, [(4, 1)] + _straight(4, 8, step, k0=4)[0],
             [3 * step] + _straight(4, 8, step, k0=4)[1])]:
        bridge = start_sumo(s, str(tmp_path / name), seed=1)
        try:
            bridge.add_agv(1, (1, 1))
            bridge.drive(1, c1, t1)
            assert _until(bridge, when) is None
            assert bridge.extend(1, c2, t2) is False
            at = _arrive(bridge)
            assert bridge.where(1) == "at (8, 1)"
        finally:
            bridge.close()
        extra = step if name == "wait" else 0.0
        assert whole + extra < at <= whole + extra + stop_s + 3 * s.sumo.step_s, (name, at, whole)


def test_a_plan_redirected_at_a_node_ahead_is_driven_on_or_turns_there(tmp_path):
    """Along the corridor's row from (1, 1) to (8, 1): three steps ahead the AGV's plan is cut
    at the node :meth:`branch_point` names and continued to (6, 1), straight on: it arrives
    when a plan made to (6, 1) in one piece does. Continued back west instead, it stops at
    that node, turns round (two quarter turns) and arrives at (0, 1)."""
    from agv_des.sumo.start import start_sumo

    s = _scenario(tmp_path, **{"fleet.turn_s": 1.575})
    step = s.plan_step_s
    short_c, short_t = _straight(1, 6, step)
    short, b0 = _drive(s, tmp_path / "a", short_c, short_t)
    b0.close()
    for name in ("on", "back"):
        bridge = start_sumo(s, str(tmp_path / name), seed=1)
        try:
            bridge.add_agv(1, (1, 1))
            c1, t1 = _straight(1, 8, step)
            bridge.drive(1, c1, t1)
            assert _until(bridge, 2 * step) is None
            j, cell, t_in, h = bridge.branch_point(1, bridge.time + 3 * step)
            assert cell == (j + 1, 1) and t_in >= bridge.time + 3 * step - 1e-9 and h == 0
            k = round(t_in / step)
            if name == "on":
                c2, t2 = _straight(cell[0], 6, step, k0=k)
            else:   # the planner waits two steps a quarter turn
                c2 = [cell] * 5 + [(x, 1) for x in range(cell[0] - 1, -1, -1)]
                t2 = [(k + i) * step for i in range(len(c2))]
            assert bridge.accepts([(1, c2, t2)], trust_order=False, cutting={1: j})
            through = bridge.redirect(1, j, c2, t2)
            at = _arrive(bridge)
            here = bridge.where(1)
            turned = bridge.execution_times(1)["turning_s"]
            assert bridge.collisions == 0 and bridge.redirects == 1
        finally:
            bridge.close()
        if name == "on":
            assert through is True and here == "at (6, 1)"
            assert at == pytest.approx(short, abs=2 * s.sumo.step_s) and turned == 0.0
        else:
            assert through is False and here == "at (0, 1)"
            assert turned == pytest.approx(2 * 1.575)
            assert at >= t2[-1]
