"""The shift simulation with the real SUMO (libsumo): invariants, the paper's cases, queues,
determinism. Every test here starts and closes one SUMO simulation."""

from __future__ import annotations

import csv
import pathlib
import subprocess
import sys

import pytest

from agv_des.cli import main
from agv_des.config import load_scenario
from agv_des.sim import World, run_shift, task_stream
from reports import PLOT_FILES, summary_row, write_report
from reports.shift import WALL_COLUMNS
from reports.states import CATEGORIES
from reports.workers import default_worker_count
from tests.pictures import assert_drawn

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
SHIPPED = ["paper_map1", "paper_map2", "paper_avoidance", "factory_20"]


def check_invariants(log, scenario) -> None:
    done = sum(1 for t in log.tasks if t.delivered_s is not None)
    failed = sum(1 for t in log.tasks if t.failed)
    open_ = sum(1 for t in log.tasks if t.delivered_s is None and not t.failed)
    assert len(log.tasks) == done + open_ + failed
    assert log.collisions == 0
    assert log.teleports == 0
    assert log.min_separation_m >= scenario.fleet.length_m
    cap = scenario.fleet.capacity_wh
    for v in log.vehicles:
        start = v.soc_start_pct / 100 * cap
        end = v.soc_end_pct / 100 * cap
        assert start + v.energy_charged_wh - v.energy_consumed_wh == pytest.approx(end, rel=1e-3, abs=0.1)
        assert 0.0 <= v.soc_end_pct <= 100.0
    assert all(0.0 <= s.soc_pct <= 100.0 for s in log.soc_samples)
    assert [v.depletions for v in log.vehicles] == [0] * len(log.vehicles)  # nobody ran flat
    # lateness against the plan at every node reached: never early; without the dependency
    # graph's waits (plans run by their times only) late by what starting from and stopping
    # at a standstill costs (v / 2a + v / 2b) plus SUMO's step granularity
    f = scenario.fleet
    assert len(log.arrival_lags) and min(log.arrival_lags) >= -1e-9
    if not scenario.execution.robust and scenario.execution.delay_prob == 0.0:
        bound = f.speed_mps / (2 * f.accel_mps2) + f.speed_mps / (2 * f.decel_mps2) \
            + 3 * scenario.sumo.step_s
        assert max(log.arrival_lags) <= bound + 1e-9, (max(log.arrival_lags), bound)
    for a in log.vehicles:  # the state spans of every AGV tile the shift
        spans = sorted((s for s in log.spans if s.agv == a.agv), key=lambda s: s.start_s)
        assert spans[0].start_s == 0.0 and spans[-1].end_s == pytest.approx(log.shift_hours * 3600)
        for s0, s1 in zip(spans, spans[1:]):
            assert s1.start_s == pytest.approx(s0.end_s)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_keep_the_invariants(name, tmp_path):
    scenario = load_scenario(SCEN / f"{name}.toml")
    hours = min(scenario.shift.hours, 0.5)
    log = run_shift(scenario, hours=hours, out_dir=str(tmp_path))
    check_invariants(log, scenario)
    assert sum(1 for t in log.tasks if t.delivered_s is not None) > 0


@pytest.mark.parametrize("name", SHIPPED + ["warehouse_100"])
def test_lag_against_the_plan_on_shipped_scenarios(name, tmp_path):
    """The timing of execution itself, without the graph's waits: plans run by their times
    only, no delays (the README's lag bound); turning as shipped."""
    scenario = load_scenario(SCEN / f"{name}.toml").with_overrides(
        params={"execution.robust": False})
    log = run_shift(scenario, hours=0.25, out_dir=str(tmp_path))
    check_invariants(log, scenario)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_sumo_step_does_not_change_the_answers(seed, tmp_path):
    """SUMO's step length is a numerical choice, not a model one: factory_20 for an hour at
    0.1 s (shipped) and at 0.2 s steps delivers the same tasks with the same lead times,
    distances and shares of AGV time (README, *SUMO's step*, measured over seeds from 0.05 to
    0.8 s). Releases that waited a step longer than they must (0.1 s a stop more at 0.2 s
    than at 0.1 s) fail it on both seeds: lead time mean -0.6 % and +1.4 %. (0.05 s is no fit
    here: a single seed's hour there drifts from 0.2 s's by up to 3 % in lead time, chance
    that the mean over seeds does not show.)"""
    base = load_scenario(SCEN / "factory_20.toml")
    rows = {}
    for step in (0.1, 0.2):
        scenario = base.with_overrides(params={"sumo.step_s": step})
        log = run_shift(scenario, seed=seed, hours=1.0, out_dir=str(tmp_path))
        check_invariants(log, scenario)
        rows[step] = summary_row(log)
    fine, coarse = rows[0.1], rows[0.2]
    assert abs(fine["tasks_completed"] - coarse["tasks_completed"]) <= 1
    assert coarse["lead_time_mean_s"] == pytest.approx(fine["lead_time_mean_s"], rel=0.005)
    assert coarse["lead_time_p95_s"] == pytest.approx(fine["lead_time_p95_s"], rel=0.01)
    assert coarse["distance_m"] == pytest.approx(fine["distance_m"], rel=0.005)
    for c in CATEGORIES:
        assert abs(coarse[f"{c}_pct"] - fine[f"{c}_pct"]) <= 0.2, c


def _schedule_scenario(tmp_path, rows, *, extra="", fleet=None) -> pathlib.Path:
    """paper_map1 with a fixed schedule instead of its Poisson flows."""
    text = (SCEN / "paper_map1.toml").read_text()
    head = text.split("[[tasks.flow]]")[0]
    tail = text[text.index("[policy]"):]
    head = head.replace('map = "maps/factory1.map"', f'map = "{SCEN / "maps" / "factory1.map"}"')
    if fleet:
        head = head.replace("initial_soc_pct = [41, 45, 25, 30]", fleet)
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n" + "".join(f"{r}\n" for r in rows))
    path = tmp_path / "s.toml"
    path.write_text(head + 'schedule = "tasks.csv"\n\n' + extra + tail)
    return path


def test_first_dispatch_follows_the_papers_battery_order(tmp_path):
    # Section 4.1: 41/45/25/30 % -> 3 > 4 > 1 > 2 when all four are dispatched together
    path = _schedule_scenario(tmp_path, ["0,S1,S4", "0,S2,S5", "0,S3,S6", "0,S6,S1"])
    scenario = load_scenario(path)
    world = World(scenario, seed=1, hours=0.05, out_dir=str(tmp_path))
    try:
        world.run()
        first = world.traffic.batches[0]
    finally:
        world.close()
    assert first[0] == 0.0 and first[2] == (3, 4, 1, 2)


def test_avoidance_scenario_agv2_yields_at_the_centre(tmp_path):
    scenario = load_scenario(SCEN / "paper_avoidance.toml")
    trace: list = []
    world = World(scenario, seed=1, hours=0.05, out_dir=str(tmp_path), trace=trace)
    try:
        log = world.run()
    finally:
        world.close()
    # the loaded legs were planned together, urgent AGV 1 first
    loaded = [b for b in world.traffic.batches if len(b[2]) == 2 and b[0] > 0]
    assert loaded and loaded[0][2] == (1, 2)
    legs = {agv: (cells, times) for t, agv, cells, times, *_ in trace if t == loaded[0][0]}
    centre = (7, 7)
    shortest = {a: world.distance_m(legs[a][0][0], legs[a][0][-1]) / scenario.pitch_m for a in (1, 2)}
    assert centre in legs[1][0] and len(legs[1][0]) - 1 == pytest.approx(shortest[1])  # AGV 1 straight
    assert len(legs[2][0]) - 1 > shortest[2] + 0.5     # AGV 2 yields: it waits or detours
    # Figure 4: AGV 2 crosses the centre too, once AGV 1 has passed it by more than dt
    assert centre in legs[2][0]
    t1 = min(t for c, t in zip(*legs[1]) if c == centre)
    t2 = min(t for c, t in zip(*legs[2]) if c == centre)
    assert t2 - t1 > scenario.dt_steps * scenario.plan_step_s
    check_invariants(log, scenario)


def test_one_charging_point_makes_a_queue(tmp_path):
    path = _schedule_scenario(tmp_path, ["3000,S1,S4"], fleet="initial_soc_pct = [15, 16, 17, 90]",
                              extra="")
    text = path.read_text().replace("[chargers.C1]", "[chargers.C1]\ncells = [[23, 1]]")
    path.write_text(text.replace("power_kw = 0.6", "power_kw = 3.0"))
    scenario = load_scenario(path)
    log = run_shift(scenario, hours=1.5, out_dir=str(tmp_path))
    charges = sorted(log.charges, key=lambda c: c.start_s)
    assert [c.agv for c in charges][:3] == [1, 2, 3]
    assert all(c.queued_s == 0.0 for c in charges[:3])
    # one point: each session starts after the previous one ended
    for a, b in zip(charges, charges[1:]):
        assert b.start_s >= a.end_s
    waited = {s.agv for s in log.spans if s.state == "waiting_charger" and s.end_s > s.start_s}
    assert {2, 3} <= waited
    assert all(c.soc_out_pct >= scenario.policy.resume_above_pct - 1e-6 for c in charges[:2])
    check_invariants(log, scenario)


def test_task_stream_depends_on_seed_only(tmp_path):
    sc = load_scenario(SCEN / "factory_20.toml")
    a = task_stream(sc, 3, 3600.0)
    assert a == task_stream(sc.with_overrides(fleet_count=8), 3, 3600.0)  # common random numbers
    assert a != task_stream(sc, 4, 3600.0)


def test_breaks_stop_the_flows_and_move_their_arrivals_on():
    """``shift.breaks_h``: no task arrives during a break; the flows run on a production
    clock, so the stream is the one without breaks, each arrival moved on by the breaks
    before it (the same tasks per working hour)."""
    sc = load_scenario(SCEN / "factory_20.toml")
    br = sc.with_overrides(params={"shift.breaks_h": "[[2.0, 2.25], [4.0, 4.5]]"})
    plain, paused = task_stream(sc, 1, 8 * 3600.0), task_stream(br, 1, 8 * 3600.0)
    assert not [e[0] for e in paused if 7200 <= e[0] < 8100 or 14400 <= e[0] < 16200]

    def moved(t):
        return t + (900 if t >= 7200 else 0) + (1800 if t + 900 >= 14400 else 0)

    expect = sorted((moved(t), *rest) for t, *rest in plain if moved(t) < 8 * 3600.0)
    paused_sorted = sorted(paused)
    assert [e[1:] for e in paused_sorted] == [e[1:] for e in expect] and len(paused) < len(plain)
    assert [e[0] for e in paused_sorted] == pytest.approx([e[0] for e in expect])
    assert paused[:10] == plain[:10]
    # a break beyond a shortened shift does not happen; none changes no hash
    assert task_stream(br, 1, 3600.0) == task_stream(sc, 1, 3600.0)
    assert sc.with_overrides(params={"shift.breaks_h": "[]"}).content_hash == sc.content_hash


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_same_seed_same_report_in_separate_processes(tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        subprocess.run([sys.executable, "-m", "agv_des", "run", str(SCEN / "paper_map1.toml"),
                        "--hours", "0.3", "--out", str(out)], check=True, cwd=ROOT,
                       capture_output=True, text=True)
        outs.append(out)
    a, b = (_rows(o / "shift_summary.csv")[0] for o in outs)
    for col in WALL_COLUMNS:
        a.pop(col), b.pop(col)
    assert a == b
    for name in ("tasks.csv", "vehicles.csv", *PLOT_FILES):  # pictures drawn by the workers
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_cli_run_draws_the_pictures_in_the_plot_workers(tmp_path):
    """The simulating process never imports matplotlib: the warm workers draw."""
    code = ("import sys; from agv_des.cli import main; "
            f"rc = main(['run', {str(SCEN / 'paper_avoidance.toml')!r}, '--hours', '0.05', "
            f"'--out', {str(tmp_path / 'r')!r}]); "
            "print('matplotlib loaded:', 'matplotlib' in sys.modules); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    loaded = default_worker_count() == 0  # one core: drawn in-process
    assert f"matplotlib loaded: {loaded}" in proc.stdout
    for name in PLOT_FILES:
        assert_drawn(tmp_path / "r" / name)


def test_cli_run_writes_the_report(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", str(SCEN / "paper_avoidance.toml"), "--hours", "0.05", "--seed", "4",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reports:" in text and str(out) in text
    row = _rows(out / "shift_summary.csv")[0]
    assert row["seed"] == "4" and row["complete"] == "true" and row["collisions"] == "0"
    assert float(row["shift_hours"]) == 0.05


def test_cli_run_errors(tmp_path, capsys, monkeypatch):
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "none.toml" in capsys.readouterr().err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["run", str(SCEN / "paper_avoidance.toml"), "--gui"]) == 2
    assert "no display" in capsys.readouterr().err
    assert main(["run", str(SCEN / "paper_avoidance.toml"), "--hours", "-1"]) == 2


def test_reinserted_vehicles_keep_the_invariants_and_their_odometer(tmp_path, monkeypatch):
    """SUMO's per-vehicle history is dropped by re-inserting standing vehicles (flat memory);
    with a tiny limit it happens on almost every leg, and nothing else may change."""
    import agv_des.sumo.executor as executor

    scenario = load_scenario(SCEN / "paper_map1.toml")

    def run(history_edges):
        monkeypatch.setattr(executor, "HISTORY_EDGES", history_edges)
        trace: list = []
        world = World(scenario, seed=1, hours=0.5, out_dir=str(tmp_path), trace=trace)
        try:
            return world.run(), world.mover.reinsertions, trace
        finally:
            world.close()

    reference, none, _ = run(10**9)
    log, reinsertions, trace = run(20)
    assert none == 0 and reinsertions > 10
    check_invariants(log, scenario)
    # every move of every leg planned (log.routes holds distinct routes only: a route driven
    # twice counts once there, so it is no measure of the distance)
    planned: dict[int, int] = {}
    for _, agv, cells, *_ in trace:   # drives, and branches off them (redirects)
        planned[agv] = planned.get(agv, 0) + sum(1 for a, b in zip(cells, cells[1:]) if a != b)
    ref = {v.agv: v.distance_m for v in reference.vehicles}
    # the odometer runs on across re-insertions: the fleet as far as without them (the runs
    # drift apart by a few legs: a re-inserted vehicle is a fraction of a second late, and
    # where the dispatcher compares two close arrival times a task goes to another AGV, so
    # one AGV's metres move to another's), each AGV a good part of that way (an odometer
    # reset at each re-insertion would leave it a few metres), and never beyond the moves
    # planned
    assert sum(v.distance_m for v in log.vehicles) == pytest.approx(sum(ref.values()), rel=0.02)
    for v in log.vehicles:
        assert v.distance_m > 0.5 * ref[v.agv] and ref[v.agv] > 100
        assert v.distance_m <= planned[v.agv] * scenario.pitch_m + 1e-6
