"""The dispatch rules and the energy reserve, through whole simulated shifts (real SUMO).

paper_map1's four AGVs stand at depots D1..D4 (x = 2..5 on the bottom row) at 41 / 45 / 25 /
30 % charge; a task from S6 (16, 21) is nearest to AGV 4, AGV 2 has the most charge and all
four have been idle since the start (the tie goes to AGV 1)."""

from __future__ import annotations

import csv
import pytest

from agv_des.cli import main
from agv_des.config import load_scenario
from agv_des.sim import run_shift

from .test_simulation import SCEN, _schedule_scenario, check_invariants


def _scenario(tmp_path, rows, **policy):
    path = _schedule_scenario(tmp_path, rows)
    text = path.read_text()
    for key, value in policy.items():
        old = next(l for l in text.splitlines() if l.startswith(f"{key} ="))
        text = text.replace(old, f"{key} = {value}", 1)
    path.write_text(text)
    return load_scenario(path)


def _state_at(log, agv: int, t: float) -> str:
    return next(s.state for s in log.spans if s.agv == agv and s.start_s <= t < s.end_s)


@pytest.mark.parametrize("rule, first", [("nearest", 4), ("fcfs", 1), ("battery", 2)])
def test_each_rule_picks_its_agv_for_the_first_task(tmp_path, rule, first):
    scenario = _scenario(tmp_path, ["10,S6,S1"], dispatch=f'"{rule}"')
    log = run_shift(scenario, hours=0.1, out_dir=str(tmp_path))
    (task,) = log.tasks
    assert task.agv == first and task.delivered_s is not None
    check_invariants(log, scenario)


def test_fcfs_gives_the_next_task_to_the_agv_idle_longest(tmp_path):
    scenario = _scenario(tmp_path, ["10,S6,S1", "900,S6,S1"], dispatch='"fcfs"')
    log = run_shift(scenario, hours=0.3, out_dir=str(tmp_path))
    first, second = log.tasks
    assert first.agv == 1
    assert _state_at(log, 1, 900.0) == "idle"  # AGV 1 is back and idle, but only since then
    assert second.agv == 2 and second.assigned_s == pytest.approx(900.0)
    check_invariants(log, scenario)


def test_battery_rule_prefers_the_fullest_agv_also_later(tmp_path):
    scenario = _scenario(tmp_path, ["10,S6,S1", "900,S6,S1"], dispatch='"battery"')
    log = run_shift(scenario, hours=0.3, out_dir=str(tmp_path))
    first, second = log.tasks
    soc = {v.agv: v for v in log.vehicles}
    assert first.agv == 2
    # the second goes to whoever has the most charge at 900 s (the SoC samples tell)
    at_900 = {a: max((s for s in log.soc_samples if s.agv == a and s.t_s <= 900.0),
                     key=lambda s: s.t_s).soc_pct for a in (1, 2, 3, 4)}
    best = max(at_900, key=lambda a: (at_900[a], -a))
    assert second.agv == best, (at_900, second.agv)
    assert soc[3].energy_consumed_wh < soc[2].energy_consumed_wh  # AGV 3 (25 %) was left idle


def test_reserve_pct_refuses_agvs_that_could_not_finish_with_the_reserve(tmp_path):
    # reserve 44 %: only AGV 2 (45 %) can afford the task, though AGV 4 is nearest
    scenario = _scenario(tmp_path, ["10,S6,S1"], reserve_pct=44)
    log = run_shift(scenario, hours=0.1, out_dir=str(tmp_path))
    (task,) = log.tasks
    assert task.agv == 2 and task.delivered_s is not None
    check_invariants(log, scenario)
    # reserve 46 %: nobody can afford it: it stays open, and the AGVs (below resume_above_pct)
    # go to charge rather than wait idle for a task they cannot take
    scenario = _scenario(tmp_path, ["10,S6,S1"], reserve_pct=46)
    log = run_shift(scenario, hours=0.1, out_dir=str(tmp_path))
    (task,) = log.tasks
    assert task.agv is None and task.assigned_s is None
    at_10 = {s.agv: s.state for s in log.spans if s.start_s == pytest.approx(10.0)}
    assert at_10 == {1: "to_charger", 2: "to_charger", 3: "to_charger", 4: "to_charger"}
    # three charging points: AGV 4 waits in the charger's line (at the free place nearest to
    # the charger) while the others charge
    states_4 = [s.state for s in log.spans if s.agv == 4]
    assert "waiting_charger" in states_4 and "charging" not in states_4[:states_4.index(
        "waiting_charger")]


def test_a_pp_astar_shift(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", str(SCEN / "paper_map1.toml"), "--planner", "pp-astar", "--hours",
                 "0.3", "--out", str(out)]) == 0, capsys.readouterr().err
    with open(out / "shift_summary.csv", newline="") as fh:
        row = next(csv.DictReader(fh))
    assert row["planner"] == "pp-astar" and row["complete"] == "true"
    assert int(row["tasks_completed"]) > 0 and row["collisions"] == "0"


def test_the_fleet_wide_check_agrees_with_each_agvs_own_to_the_bit(tmp_path):
    """:func:`agv_des.sim.dispatch.affordable` (one numpy pass over the idle AGVs) takes exactly
    the AGVs whose own :meth:`can_afford` says yes, with the path lengths the ``nearest``
    rule compares, on factory_20's stations and charges from empty to full, the ones at the
    reserve's edge included."""
    import random

    from agv_des.sim import World
    from agv_des.sim.dispatch import affordable
    from reports.log import TaskRecord

    scenario = load_scenario(SCEN / "factory_20.toml")
    world = World(scenario, seed=1, hours=0.02, out_dir=str(tmp_path))
    try:
        world.run()
    finally:
        world.close()
    rng = random.Random(3)
    cells = [c for c in world.stations.values()] + [a.cell for a in world.agvs]
    names = sorted(world.stations)
    checked = edge = 0
    for trial in range(60):
        for a in world.agvs:
            a.cell = rng.choice(cells)
            a.battery.energy_wh = rng.uniform(0.0, 1.0) * a.battery.capacity_wh
        origin, dest = rng.sample(names, 2)
        task = TaskRecord(id=trial, origin=origin, destination=dest, created_s=0.0)
        if trial % 3 == 0:   # put one AGV exactly at the reserve after the task
            a = world.agvs[trial % len(world.agvs)]
            need = a.energy_needed_pct(task) + world.policy.reserve_pct
            a.battery.energy_wh = need / 100.0 * a.battery.capacity_wh
        want = [(a, world.distance_m(a.cell, world.stations[origin])) for a in world.agvs
                if a.can_afford(task)]
        got = affordable(list(world.agvs), task)
        assert [(a.idx, d) for a, d in got] == [(a.idx, d) for a, d in want]
        checked += len(world.agvs)
        edge += len(want)
    assert checked == 60 * len(world.agvs) and 0 < edge < checked


# -- look-ahead: a task kept for the AGV that finishes where it starts (policy.look_ahead) ------
@pytest.mark.parametrize("look_ahead", [True, False])
def test_a_task_from_where_an_agv_unloads_is_kept_for_it_when_it_is_there_first(tmp_path,
                                                                                 look_ahead):
    """AGV 4 carries S6 -> S1; 5 s into its unload a task from S1 comes. The other three
    stand at their depots, farther from S1 than the 15 s its unload has left, so with
    ``look_ahead`` the task is kept for AGV 4, which loads on the slot it unloaded on
    without moving (the station's visit ends and the next starts); without, a parked AGV
    drives there and waits in S1's line until AGV 4 has left."""
    (tmp_path / "a").mkdir()
    first = run_shift(_scenario(tmp_path / "a", ["10,S6,S1"]), hours=0.1,
                      out_dir=str(tmp_path / "a"))
    unload_from = first.tasks[0].arrived_drop_s
    (tmp_path / "b").mkdir()
    scenario = _scenario(tmp_path / "b", ["10,S6,S1", f"{unload_from + 5:.3f},S1,S6"],
                         dispatch=f'"nearest"\nlook_ahead = {str(look_ahead).lower()}')
    assert scenario.policy.look_ahead is look_ahead
    log = run_shift(scenario, hours=0.15, out_dir=str(tmp_path / "b"))
    one, two = log.tasks
    assert one.agv == 4 and two.delivered_s is not None
    if look_ahead:
        assert two.agv == 4 and two.assigned_s == pytest.approx(two.created_s)
        assert two.arrived_pickup_s == pytest.approx(one.delivered_s)   # it never left S1
        visits = [v for v in log.station_visits if v.station == "S1"]
        assert [v.agv for v in visits] == [4, 4]
        assert visits[0].left_s == pytest.approx(visits[1].slot_s)
    else:
        assert two.agv != 4 and two.arrived_pickup_s > one.delivered_s + 5.0
    check_invariants(log, scenario)


def test_a_task_kept_for_an_agv_that_breaks_down_goes_to_another(tmp_path):
    """As above, but AGV 4 breaks down 1 s after the task from S1 was kept for it (in its
    unload, so the breakdown takes effect when the unload ends): the task is open again at
    once, in its place by age, and goes to a parked AGV, which loads once AGV 4 is repaired
    and has left."""
    from agv_des.sim import World

    (tmp_path / "a").mkdir()
    first = run_shift(_scenario(tmp_path / "a", ["10,S6,S1"]), hours=0.1,
                      out_dir=str(tmp_path / "a"))
    at = first.tasks[0].arrived_drop_s + 5
    (tmp_path / "b").mkdir()
    path = _schedule_scenario(tmp_path / "b", ["10,S6,S1", f"{at:.3f},S1,S6"],
                              extra="[breakdowns]\nmtbf_h = 100000\nmttr_min = 1\n")
    world = World(load_scenario(path), seed=1, hours=0.2, out_dir=str(tmp_path / "b"))
    seen = {}

    def probe():
        yield world.env.timeout(at + 1.0)
        agv = world.agvs[3]
        seen["kept"] = agv.promised
        agv.fail()
        seen["after"] = (agv.promised, [t.id for t in world.dispatcher.open], agv.idx in
                         [a.idx for a in world.dispatcher.finishing])

    world.env.process(probe())
    try:
        log = world.run()
    finally:
        world.close()
    one, two = log.tasks
    assert seen["kept"] is two
    promised, open_ids, finishing = seen["after"]
    # (no parked AGV reaches S1 sooner than AGV 4 in line behind it: it went to one at once)
    assert promised is None and not finishing and two.id not in open_ids
    assert two.agv not in (None, 4) and two.delivered_s is not None
    assert two.assigned_s == pytest.approx(at + 1.0)
    assert "breakdown" in [c.kind for c in log.conflicts if c.agv == 4]


@pytest.mark.slow
@pytest.mark.parametrize("seed, breakdowns", [(0, {}), (2, {"breakdowns.mtbf_h": 0.3,
                                                            "breakdowns.mttr_min": 3})])
def test_tasks_are_kept_only_for_loaded_agvs_on_their_last_leg(tmp_path, seed, breakdowns):
    """factory_20 with 14 AGVs, 2.5 h (seed 0: the first AGV goes to charge at 1.8 h; seed
    2 with frequent breakdowns): at every second, each AGV the dispatcher may keep a task
    for, and each it keeps one for, carries a load with its drop's slot granted and is not
    broken down; every kept task is loaded by its AGV within a few minutes. An AGV that
    finished its unload and went to charge had stayed among them: tasks were kept for it
    while it charged, and waited up to 3880 s (measured on the first build of the
    look-ahead, 2026-12-18); one granted its drop's slot with a breakdown pending had stayed
    among them through its repair (a helper's review)."""
    from agv_des.sim import World

    scenario = load_scenario(SCEN / "factory_20.toml",
                             overrides={"fleet.count": 14, **breakdowns})
    world = World(scenario, seed=seed, hours=2.5, out_dir=str(tmp_path))
    bad: list[tuple[float, int, str]] = []

    def probe():
        while True:
            yield world.env.timeout(1.0)
            for a in world.dispatcher.finishing:
                if not a.loaded or a.ticket is None and a.state != "unloading" or \
                        a.broken_pending or a.state == "broken":
                    bad.append((world.env.now, a.idx, a.state))
            for a in world.agvs:
                if a.promised is not None and not a.loaded:
                    bad.append((world.env.now, a.idx, a.state))

    world.env.process(probe())
    try:
        log = world.run()
    finally:
        world.close()
    assert log.complete and len(world.agvs) == 14
    assert not bad, bad[:5]
    if breakdowns:
        assert sum(c.kind == "breakdown" for c in log.conflicts) > 20
        return
    assert any(c.reason == "low" for c in log.charges)
    kept = [t for t in log.tasks if t.picked_s is not None and t.assigned_s is not None]
    assert max(t.arrived_pickup_s - t.assigned_s for t in kept) < 300.0


def _line_world():
    """A dispatcher's world on a line: metres are |x1 - x2|, top speed 1 m/s, no energy."""
    import simpy
    from types import SimpleNamespace as NS

    def distance_m(a, b):
        return float(abs(a[0] - b[0]) + abs(a[1] - b[1]))

    w = NS(env=simpy.Environment(), stations={"P": (50, 0), "D": (0, 0)},
           policy=NS(look_ahead=True, charge_below_pct=20.0, reserve_pct=10.0,
                     resume_above_pct=80.0),
           fleet=NS(speed_mps=1.0, wh_per_m_empty=0.0, wh_per_m_loaded=0.0, idle_w=0.0),
           handling=NS(mean=lambda station, kind: 10.0), distance_m=distance_m,
           pickup_options=lambda task: (task.origin,),
           drop_options=lambda task, pickup=None: (task.destination,),
           nearest_charger_m=lambda cell: 0.0)
    w.affordable = lambda task, agvs: [(a, distance_m(a.dispatch_cell()[0], w.stations["P"]))
                                       for a in agvs]
    return w


def _line_agv(w, idx, x, free_at=None):
    from types import SimpleNamespace as NS

    return NS(idx=idx, world=w, cell=(x, 0), free_at=free_at, promised=None, soc=90.0,
              battery=NS(capacity_wh=1000.0), state="idle", idle_since=0.0,
              wake=w.env.event(), offer=None, charging=None, book_now=lambda: None,
              dispatch_cell=lambda: ((x, 0), 0.0), can_afford=lambda task: True)


def test_a_kept_task_goes_to_an_agv_free_later_that_gets_there_sooner():
    """On a line: AGV 1 finishes at D (x = 0) in 30 s, 50 m from the pickup P (at P in 80 s);
    AGV 2 is idle 150 m from P. The task is kept for AGV 1. Then AGV 3 becomes idle 10 m from
    P, with no task open: it takes the kept task, and AGV 1 may be kept another."""
    from agv_des.sim.dispatch import Dispatcher
    from reports.log import TaskRecord

    w = _line_world()
    d = Dispatcher(w, "nearest")
    one, two, three = (_line_agv(w, 1, 0, free_at=((0, 0), 30.0)), _line_agv(w, 2, 200),
                       _line_agv(w, 3, 60))
    d.finishing_from(one)
    d.agv_idle(two)
    task = TaskRecord(1, "P", "D", created_s=0.0)
    d.add_task(task)
    assert one.promised is task and task.agv == 1 and d.kept == [one]
    assert not two.wake.triggered and not d.open
    d.agv_idle(three)
    assert three.wake.triggered and three.wake.value is task and task.agv is None
    assert one.promised is None and d.kept == [] and d.finishing == [one]
    assert two.wake.triggered is False and d.idle == [two]


def test_a_task_is_kept_only_when_a_free_agv_could_take_it():
    """The same finishing AGV 1, nobody free: the task waits open for the first AGV to be
    free (on a saturated floor keeping tasks left AGVs idle while others held the backlog)."""
    from agv_des.sim.dispatch import Dispatcher
    from reports.log import TaskRecord

    w = _line_world()
    d = Dispatcher(w, "nearest")
    one = _line_agv(w, 1, 0, free_at=((0, 0), 30.0))
    d.finishing_from(one)
    task = TaskRecord(1, "P", "D", created_s=0.0)
    d.add_task(task)
    assert one.promised is None and list(d.open) == [task]
    assert d.task_for(one) is task   # it takes it when it is free


def test_a_task_kept_for_an_agv_held_up_past_its_estimate_is_open_again():
    """As above, the task kept for AGV 1 (free at 30 s by its estimate). At 95 s it is still
    not free (held up behind a breakdown, say), more than LATE_S late: at the next dispatch
    moment the task is open again and goes to the free AGV 2; AGV 1, late, is no candidate."""
    from agv_des.sim.dispatch import LATE_S, Dispatcher
    from reports.log import TaskRecord

    w = _line_world()
    d = Dispatcher(w, "nearest")
    one, two = _line_agv(w, 1, 0, free_at=((0, 0), 30.0)), _line_agv(w, 2, 200)
    d.finishing_from(one)
    d.agv_idle(two)
    task = TaskRecord(1, "P", "D", created_s=0.0)
    d.add_task(task)
    assert one.promised is task
    w.env.run(until=30.0 + LATE_S + 5.0)
    d.add_task(TaskRecord(2, "D", "P", created_s=w.env.now))   # a dispatch moment
    assert one.promised is None and d.kept == []
    assert two.wake.triggered and two.wake.value is task and task.assigned_s == w.env.now
    assert [t.id for t in d.open] == [2]
