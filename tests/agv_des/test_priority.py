"""Task priorities (flows' and schedule rows' ``priority``), run with the real SUMO: the
dispatcher serves the highest priority first (first come first served within one), tasks of
one instant are queued together before any is assigned, and the AGV carrying a priority task
is planned ahead of the battery order (Section 4.2)."""

from __future__ import annotations

import pathlib
from types import SimpleNamespace

from agv_des.sim.traffic import _urgency
from tests.agv_des.test_places import LINE, PARK_LINE_SITES, delivered, run, write_case


def _case(tmp: pathlib.Path, schedule: str, count: int = 1):
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tasks.csv").write_text("time_s,from,to,priority\n" + schedule)
    path = write_case(tmp, map_rows=LINE, sites=PARK_LINE_SITES + "    D2 = [29, 1]\n",
                      count=count, hours=0.2, tasks="[tasks]\nschedule = \"tasks.csv\"\n")
    return run(path, tmp)


def test_a_free_agv_takes_the_most_urgent_open_task_first(tmp_path):
    """Task 1 keeps the one AGV busy; task 2 (priority 0) comes at 5 s, task 3 (priority 5)
    at 10 s: the AGV takes task 3 next, then task 2."""
    _, log = _case(tmp_path, "0,S1,S2,0\n5,S2,S1,0\n10,S1,S2,5\n")
    assert log.complete and delivered(log) == 3
    t1, t2, t3 = sorted(log.tasks, key=lambda t: t.id)
    assert t3.priority == 5 and t2.priority == 0
    assert t3.assigned_s < t2.assigned_s   # (kept for the AGV on its way to the drop)
    assert t1.delivered_s <= t3.arrived_pickup_s < t2.arrived_pickup_s
    from reports.shift import TASK_COLUMNS, task_rows
    assert TASK_COLUMNS[-3:] == ("priority", "from_group", "to_group")
    assert [r["priority"] for r in task_rows(log)] == [0, 0, 5]


def test_tasks_of_one_instant_are_queued_together_before_one_is_assigned(tmp_path):
    """Two tasks at 10 s, the urgent one second in the file: the idle AGV takes it."""
    _, log = _case(tmp_path, "10,S2,S1,0\n10,S1,S2,5\n")
    assert log.complete and delivered(log) == 2
    plain, urgent = sorted(log.tasks, key=lambda t: t.id)
    assert urgent.assigned_s == 10.0 and plain.assigned_s > urgent.assigned_s
    assert plain.arrived_pickup_s > urgent.delivered_s - 1e-9


def test_the_agv_carrying_the_most_urgent_task_is_planned_first():
    """The planning order of one batch: AGVs of policy.urgent_agvs (urgency 101) by number,
    then those carrying priority tasks (the most urgent first, then the lowest SoC), then the
    battery order of the rest (urgency 0, left to the planner)."""
    reqs = [SimpleNamespace(agv=a, urgent=u, battery=b) for a, u, b in
            [(1, 0, 10.0), (2, 5, 90.0), (3, 5, 40.0), (4, 101, 80.0), (5, 101, 20.0),
             (6, 50, 99.0)]]
    order = [r.agv for r in sorted(reqs, key=_urgency) if r.urgent]
    assert order == [4, 5, 6, 3, 2]


def test_an_agv_is_as_urgent_as_the_task_it_carries():
    from agv_des.sim.world import URGENT_AGV, World

    world = SimpleNamespace(urgent={2})
    carrying = SimpleNamespace(idx=1, task=SimpleNamespace(priority=7))
    assert World.is_urgent(world, carrying) == 7
    assert World.is_urgent(world, SimpleNamespace(idx=1, task=None)) == 0
    assert World.is_urgent(world, SimpleNamespace(idx=2, task=None)) == URGENT_AGV > 100
