"""``agv-des sweep`` and :mod:`agv_des.sweep`: the same rows on a process pool with 1 or 2
workers and on a Dask LocalCluster, resume after an interruption (also a real SIGTERM),
``--param``, failing runs, the statistics, the recommendation rule and the error messages.

The sweeps are real (SUMO, one process per run) but tiny: ``paper_avoidance.toml`` for
3 simulated minutes, fleet 1:2, 2 seeds.
"""

from __future__ import annotations

import csv
import math
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

from agv_des import cli, sweep as sweep_mod
from agv_des.sweep import runners
from agv_des.sweep import (SWEEP_WALL_COLUMNS, mean_ci, parse_fleet, parse_param_values,
                           recommend, summarize, t_quantile)

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
# paper_avoidance has two depots and a per-AGV initial SoC list: one value for every fleet size
TINY = [str(SCEN / "paper_avoidance.toml"), "--hours", "0.05", "--param", "fleet.initial_soc_pct=50"]
BASE = TINY + ["--fleet", "1:2", "--seeds", "2"]
RUN_IDS = ["1-fleet.initial_soc_pct=50-0", "1-fleet.initial_soc_pct=50-1",
           "2-fleet.initial_soc_pct=50-0", "2-fleet.initial_soc_pct=50-1"]
# the command is registered by the integrator; until then the tests add it
REGISTER = ("import sys\nfrom agv_des import cli\nif 'sweep' not in cli.COMMANDS:\n"
            "    cli.COMMANDS = cli.COMMANDS + ('sweep',)\nsys.exit(cli.main(sys.argv[1:]))\n")


@pytest.fixture(autouse=True)
def sweep_command(monkeypatch):
    if "sweep" not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + ("sweep",))


def _main(argv: list[str]) -> int:
    with pytest.MonkeyPatch.context() as mp:
        if "sweep" not in cli.COMMANDS:
            mp.setattr(cli, "COMMANDS", cli.COMMANDS + ("sweep",))
        return cli.main(argv)


def _read(path: pathlib.Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _without_wall(path: pathlib.Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = [{k: v for k, v in r.items() if k not in SWEEP_WALL_COLUMNS} for r in reader]
        return list(reader.fieldnames or []), rows


def _mtimes(out: pathlib.Path) -> dict[str, int]:
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/shift_summary.csv")}


@pytest.fixture(scope="module")
def pool2(tmp_path_factory) -> pathlib.Path:
    """The reference sweep: process pool, 2 workers."""
    out = tmp_path_factory.mktemp("pool2")
    assert _main(["sweep", *BASE, "--workers", "2", "--out", str(out)]) == 0
    return out


def test_pool_sweep_writes_rows_summary_plot_and_recommendation(pool2, capsys):
    rows = _read(pool2 / "sweep.csv")
    assert [r["run"] for r in rows] == RUN_IDS  # plan order, not completion order
    assert [(r["fleet_size"], r["seed"]) for r in rows] == [("1", "0"), ("1", "1"), ("2", "0"),
                                                           ("2", "1")]
    assert all(r["complete"] == "true" and r["fleet.initial_soc_pct"] == "50" for r in rows)
    assert all(float(r["throughput_per_hour"]) > 0 for r in rows)
    for name in ("throughput_per_hour", "lead_time_p95_s", "utilisation_pct",
                 "energy_per_task_wh", "scenario_hash", "version", "run_wall_seconds"):
        assert name in rows[0]
    # the hash covers the fleet size, not the seed
    assert rows[0]["scenario_hash"] == rows[1]["scenario_hash"] != rows[2]["scenario_hash"]
    for run in RUN_IDS:
        assert (pool2 / "runs" / run / "shift_summary.csv").is_file()
        assert (pool2 / "runs" / run / "tasks.csv").is_file()
        for picture in ("routes.png", "congestion.png", "soc.png", "states.png", "hourly.png"):
            assert (pool2 / "runs" / run / picture).stat().st_size > 0, picture
    summary = _read(pool2 / "sweep_summary.csv")
    assert [s["fleet_size"] for s in summary] == ["1", "2"]
    for s, n in zip(summary, (1, 2)):
        thr = [float(r["throughput_per_hour"]) for r in rows if r["fleet_size"] == str(n)]
        m, lo, hi = mean_ci(thr)
        assert float(s["throughput_per_hour_mean"]) == pytest.approx(m, abs=1e-4)
        if thr[0] != thr[1]:
            assert float(s["throughput_per_hour_ci95_low"]) == pytest.approx(lo, abs=1e-4)
        assert s["runs_complete"] == "2"
    assert summary[0]["marginal_throughput_per_agv_mean"] == ""
    assert summary[1]["marginal_throughput_per_agv_mean"] != ""
    assert sum(s["recommended"] == "true" for s in summary) == 1
    png = (pool2 / "sweep_plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    text = (pool2 / "sweep_recommendation.txt").read_text()
    assert text.startswith("rule: the smallest fleet size") and "recommended fleet size" in text


def test_one_worker_gives_the_same_sweep_csv(pool2, tmp_path, capsys):
    assert _main(["sweep", *BASE, "--workers", "1", "--out", str(tmp_path)]) == 0
    assert _without_wall(tmp_path / "sweep.csv") == _without_wall(pool2 / "sweep.csv")
    assert (tmp_path / "sweep_summary.csv").read_bytes() == (pool2 / "sweep_summary.csv").read_bytes()


def test_dask_local_cluster_gives_the_same_sweep_csv(pool2, tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    assert _main(["sweep", *BASE, "--scheduler", "local", "--workers", "2",
                  "--out", str(tmp_path)]) == 0
    assert "on Dask local" in capsys.readouterr().out
    assert _without_wall(tmp_path / "sweep.csv") == _without_wall(pool2 / "sweep.csv")


def test_resume_reruns_only_missing_and_stale_runs(pool2, tmp_path, capsys):
    out = tmp_path / "sweep"
    shutil.copytree(pool2, out)
    for run in RUN_IDS[2:]:  # as if the sweep had stopped after two runs
        shutil.rmtree(out / "runs" / run)
    (out / "sweep.csv").unlink()
    stale = out / "runs" / RUN_IDS[1] / "shift_summary.csv"  # an old run of another scenario
    stale.write_text(stale.read_text().replace(_read(stale)[0]["scenario_hash"], "0" * 64))
    before = _mtimes(out)
    assert _main(["sweep", *BASE, "--workers", "2", "--out", str(out)]) == 0
    assert "3 run now, 1 already done, 0 failed" in capsys.readouterr().out
    after = _mtimes(out)
    assert after[RUN_IDS[0]] == before[RUN_IDS[0]]  # kept, not rerun
    assert after[RUN_IDS[1]] != before[RUN_IDS[1]]  # hash mismatch: rerun
    assert set(after) == set(RUN_IDS)
    assert _without_wall(out / "sweep.csv") == _without_wall(pool2 / "sweep.csv")
    assert _main(["sweep", *BASE, "--out", str(out)]) == 0  # all done: nothing runs
    assert "0 run now, 4 already done" in capsys.readouterr().out
    assert _mtimes(out) == after


def test_sigterm_keeps_finished_runs_and_a_rerun_skips_them(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["sweep", *TINY, "--fleet", "1", "--seeds", "3", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", REGISTER, *argv], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "sweep.csv").exists() and len(_read(out / "sweep.csv")) >= 1:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr, stderr
    assert "sweep interrupted by SIGTERM" in stderr and "of 3 runs finished and kept" in stderr, stderr
    kept = _mtimes(out)
    assert 1 <= len(kept) < 3
    assert len(_read(out / "sweep.csv")) == len(kept)
    assert not list((out / "runs").glob(".tmp-*"))  # nothing half-written in place
    assert _main(argv) == 0
    assert f"{3 - len(kept)} run now, {len(kept)} already done" in capsys.readouterr().out
    after = _mtimes(out)
    assert all(after[k] == v for k, v in kept.items())
    assert [r["seed"] for r in _read(out / "sweep.csv")] == ["0", "1", "2"]


def test_param_values_and_a_failing_run(tmp_path, capsys):
    # connectivity 8 loads (plan/mapf use it) but the simulation refuses it in the worker
    argv = ["sweep", *TINY, "--fleet", "2", "--seeds", "1", "--param",
            "policy.charge_below_pct=20,30", "--param", "layout.connectivity=4,8",
            "--out", str(tmp_path)]
    assert _main(argv) == 1
    captured = capsys.readouterr()
    assert "2 of 4 runs failed or stopped early" in captured.err
    rows = _read(tmp_path / "sweep.csv")
    assert [r["run"] for r in rows] == [
        "2-fleet.initial_soc_pct=50+policy.charge_below_pct=20+layout.connectivity=4-0",
        "2-fleet.initial_soc_pct=50+policy.charge_below_pct=20+layout.connectivity=8-0",
        "2-fleet.initial_soc_pct=50+policy.charge_below_pct=30+layout.connectivity=4-0",
        "2-fleet.initial_soc_pct=50+policy.charge_below_pct=30+layout.connectivity=8-0"]
    assert [r["policy.charge_below_pct"] for r in rows] == ["20", "20", "30", "30"]
    ok, bad = [r for r in rows if r["layout.connectivity"] == "4"], \
        [r for r in rows if r["layout.connectivity"] == "8"]
    assert all(r["complete"] == "true" for r in ok)
    assert ok[0]["scenario_hash"] != ok[1]["scenario_hash"]
    for r in bad:
        assert r["complete"] == "false" and r["throughput_per_hour"] == ""
        assert "layout.connectivity: the simulation moves AGVs 4-connected" in r["reason"]
        assert (tmp_path / "runs" / r["run"] / "error.txt").is_file()
        assert not (tmp_path / "runs" / r["run"] / "shift_summary.csv").exists()  # retried later
    summary = _read(tmp_path / "sweep_summary.csv")
    assert [(s["layout.connectivity"], s["runs_complete"], s["runs_failed"]) for s in summary] == \
        [("4", "1", "0"), ("8", "0", "1"), ("4", "1", "0"), ("8", "0", "1")]
    assert "no recommendation: no fleet size has all its seeds completed" in captured.out


# ----------------------------------------------------------------------------------------
# no SUMO below
# ----------------------------------------------------------------------------------------
def test_parse_fleet_and_param_values():
    assert parse_fleet("4:20:4") == (4, 8, 12, 16, 20)
    assert parse_fleet("2:12") == tuple(range(2, 13))
    assert parse_fleet("4:10:4") == (4, 8)
    assert parse_fleet("7") == (7,)
    assert parse_param_values("policy.charge_below_pct=20,30") == \
        ("policy.charge_below_pct", ("20", "30"))
    assert parse_param_values("fleet.initial_soc_pct=[40, 50], {low = 20, high = 60},70") == \
        ("fleet.initial_soc_pct", ("[40, 50]", "{low = 20, high = 60}", "70"))
    assert parse_param_values('policy.dispatch="a,b",fcfs') == ("policy.dispatch", ('"a,b"', "fcfs"))


def test_t_quantiles_match_the_tables():
    for df, t in ((1, 12.7062), (2, 4.3027), (4, 2.7764), (9, 2.2622), (30, 2.0423),
                  (120, 1.9799), (5000, 1.9604)):
        assert t_quantile(0.975, df) == pytest.approx(t, abs=1e-4)
    assert t_quantile(0.95, 10) == pytest.approx(1.8125, abs=1e-4)


def test_mean_ci_on_known_numbers():
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])  # s = 1, t(0.975, 2) = 4.302653
    assert m == 2.0 and hi - m == pytest.approx(4.302653 / math.sqrt(3), abs=1e-6)
    assert lo == pytest.approx(2.0 - 2.484138, abs=1e-6)
    m, lo, hi = mean_ci([5.0, float("nan")])  # one value: no interval
    assert m == 5.0 and math.isnan(lo) and math.isnan(hi)
    assert all(math.isnan(v) for v in mean_ci([]))


def _plan(fleets, seeds, keys=(), combos=((),)):
    return sweep_mod.SweepPlan(name="toy", fleets=tuple(fleets), seeds=tuple(range(seeds)),
                               param_keys=tuple(keys), combos=tuple(combos), hours=1.0,
                               version="0", scenarios={})


def test_summary_means_intervals_and_paired_marginal_gain():
    thr = {(2, 0): 50.0, (2, 1): 52.0, (2, 2): 54.0, (4, 0): 80.0, (4, 1): 86.0, (4, 2): 86.0}
    rows = [{"fleet_size": n, "seed": s, "complete": True, "throughput_per_hour": v,
             "lead_time_p95_s": 100.0 * s, "utilisation_pct": 50.0, "energy_per_task_wh": None}
            for (n, s), v in thr.items()]
    rows.append({"fleet_size": 4, "seed": 3, "complete": False, "throughput_per_hour": 1.0})
    rows.append({"fleet_size": 4, "seed": 4, "complete": False, "reason": "raised"})
    out = summarize(_plan((2, 4), 5), rows)
    assert [r["fleet_size"] for r in out] == [2, 4]
    a, b = out
    assert (a["runs_complete"], b["runs_complete"], b["runs_incomplete"], b["runs_failed"]) == \
        (3, 3, 1, 1)
    assert a["throughput_per_hour_mean"] == 52.0
    assert a["throughput_per_hour_ci95_high"] == pytest.approx(52.0 + 4.302653 * 2 / math.sqrt(3))
    assert a["utilisation_pct_ci95_low"] == 50.0  # no spread
    assert math.isnan(a["energy_per_task_wh_mean"])
    assert math.isnan(a["marginal_throughput_per_agv_mean"])
    # per seed (80-50)/2, (86-52)/2, (86-54)/2 = 15, 17, 16
    assert b["marginal_throughput_per_agv_mean"] == pytest.approx(16.0)
    assert b["marginal_throughput_per_agv_ci95_low"] == pytest.approx(16.0 - 4.302653 / math.sqrt(3))


def _table(*rows):
    return [{"fleet_size": n, "throughput_per_hour_mean": t, "lead_time_p95_s_mean": lead,
             "runs_complete": done} for n, t, lead, done in rows]


def test_recommendation_rule_on_a_hand_made_table():
    table = _table((2, 50.0, 900.0, 3), (4, 90.0, 400.0, 3), (6, 98.0, 300.0, 3),
                   (8, 99.0, 280.0, 3), (10, 97.5, 270.0, 3))
    rec = recommend(table, seeds=3)
    assert (rec.fleet_size, rec.best_fleet_size, rec.best_throughput_per_hour) == (6, 8, 99.0)
    assert recommend(table, seeds=3, within_pct=0.5).fleet_size == 8
    assert recommend(table, seeds=3, within_pct=20).fleet_size == 4
    assert recommend(table, seeds=3, max_lead_p95_s=290).fleet_size == 8
    none = recommend(table, seeds=3, max_lead_p95_s=100)
    assert none.fleet_size is None and "lead time p95 <= 100 s" in none.reason
    # a fleet size with a missing seed is not eligible
    table[2]["runs_complete"] = 2
    assert recommend(table, seeds=3).fleet_size == 8
    assert recommend(_table((2, 1.0, 1.0, 0)), seeds=3).fleet_size is None
    assert "recommended fleet size 8 (99.0 tasks/h, lead time p95 280 s; best 99.0 tasks/h " \
           "at 8 AGVs)" in recommend(table, seeds=3).describe()


@pytest.mark.parametrize("extra, message", [
    (["--fleet", "3:1"], "--fleet: expected A:B or A:B:STEP with integers 1 <= A <= B"),
    (["--fleet", "two"], "--fleet: expected A:B or A:B:STEP"),
    (["--fleet", "1:2:0"], "--fleet: expected A:B or A:B:STEP"),
    (["--fleet", "1:3"], "fleet.depots: expected at least 3 depots (one per AGV, fleet.count = 3)"),
    (["--fleet", "1", "--seeds", "0"], "--seeds: expected a positive number of seeds, got 0"),
    (["--fleet", "1", "--param", "policy.charge_bellow_pct=20,30"],
     "policy.charge_bellow_pct: unknown key (did you mean charge_below_pct?) (from an override)"),
    (["--fleet", "1", "--param", "fleet.count=3"], "--param fleet.count: this is an axis of "
                                                   "the sweep; use --fleet"),
    (["--fleet", "1", "--param", "policy.charge_below_pct=20,,30"], "got an empty value"),
    (["--fleet", "1", "--param", "policy.charge_below_pct"], "--param: expected KEY=V1,V2"),
    (["--fleet", "1", "--param", "policy.charge_below_pct=abc"], "policy.charge_below_pct: "),
    (["--fleet", "1", "--within", "100"], "--within: expected a percentage"),
    (["--fleet", "1", "--scheduler", "tcp://127.0.0.1:9"],
     "--scheduler tcp://127.0.0.1:9: cannot reach the Dask scheduler"),
])
def test_bad_input_is_one_line_and_exit_2(extra, message, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runners, "CONNECT_TIMEOUT_S", 1.0)
    argv = ["sweep", *TINY[:3], "--param", "fleet.initial_soc_pct=50", *extra,
            "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not list((tmp_path / "o" / "runs").glob("*")) if (tmp_path / "o").exists() else True


def test_a_fleet_beyond_the_depots_of_factory_20(tmp_path, capsys):
    argv = ["sweep", str(SCEN / "factory_20.toml"), "--fleet", "20:28:4", "--out", str(tmp_path)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "fleet.count: expected at most 24 AGVs" in err and "got 28" in err


def _quick_or_die(task):
    """A stand-in run (in the worker process): seed 1's process dies without a result."""
    import os

    if task.spec.seed == 1:
        os._exit(3)
    return runners._failure(task, runners.AgvDesError(f"stand-in run {task.spec.run_id}"))


def test_a_worker_process_that_dies_is_a_failed_run_and_the_others_go_on():
    from agv_des.config import load_scenario

    plan = sweep_mod.plan_sweep(load_scenario(SCEN / "paper_avoidance.toml"), fleets=[1],
                                seeds=3, hours=0.05, params=[("fleet.initial_soc_pct", ["50"])])
    tasks = [sweep_mod.RunTask(s, plan.scenario(s)) for s in plan.runs]
    runner = runners._PoolRunner(2, fn=_quick_or_die)
    try:
        results = {r.spec.seed: r.error for r in runner.results(tasks)}
    finally:
        runner.close()
    assert results[0] == f"stand-in run {RUN_IDS[0]}"
    assert results[2] == f"stand-in run {RUN_IDS[0][:-1]}2"
    assert results[1] == "a worker process died (exit code 3); rerun the sweep to retry"
    assert not runner.running


def _modules_loaded(task):
    import sys as _sys

    loaded = [m for m in ("matplotlib.figure", "reports.plots", "libsumo") if m in _sys.modules]
    return runners._failure(task, runners.AgvDesError(",".join(loaded)))


def test_run_processes_start_with_matplotlib_but_not_libsumo_loaded():
    """The fork server preloads what a run's report draws with (its import is paid once per
    sweep, not per run) and nothing of the simulation."""
    from agv_des.config import load_scenario

    plan = sweep_mod.plan_sweep(load_scenario(SCEN / "paper_avoidance.toml"), fleets=[1],
                                seeds=1, hours=0.05, params=[("fleet.initial_soc_pct", ["50"])])
    runner = runners._PoolRunner(1, fn=_modules_loaded)
    try:
        (result,) = list(runner.results([sweep_mod.RunTask(s, plan.scenario(s))
                                         for s in plan.runs]))
    finally:
        runner.close()
    assert result.error == "matplotlib.figure,reports.plots"
