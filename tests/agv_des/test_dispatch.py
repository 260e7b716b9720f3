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
