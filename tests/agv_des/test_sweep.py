"""``agv-des sweep`` and :mod:`agv_des.sweep`: the same rows on a process pool with 1 or 2
workers and on a Dask LocalCluster, resume after an interruption (also a real SIGTERM),
``--param``, failing runs, the statistics, the recommendation rule and the error messages.

The sweeps are real (SUMO, one process per run) but tiny: ``paper_avoidance.toml`` for
3 simulated minutes, fleet 1:2, 2 seeds.
"""

from __future__ import annotations

import csv
import json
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
from tests.streams import FakeStream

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
                 "wh_per_task", "scenario_hash", "version", "run_wall_seconds",
                 "measured_hours", "delivered_share_pct", "open_trend_per_hour"):
        assert name in rows[0]
    assert "energy_per_task_wh" not in rows[0]  # one name per quantity: wh_per_task
    assert all(r["measured_hours"] == "0.0500" for r in rows)
    assert all(0 <= float(r["delivered_share_pct"]) <= 100 for r in rows)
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
        assert float(s["throughput_per_hour_mean"]) == pytest.approx(sum(thr) / 2, abs=1e-4)
        # 2 seeds: no interval, the seeds' range instead, and said so
        assert s["throughput_per_hour_ci95_low"] == s["throughput_per_hour_ci95_high"] == ""
        assert (float(s["throughput_per_hour_min"]), float(s["throughput_per_hour_max"])) == \
            pytest.approx((min(thr), max(thr)), abs=1e-4)
        assert s["throughput_per_hour_band"] == "min-max"
        assert s["runs_complete"] == "2" and s["measured_hours"] == "0.0500"
    assert summary[0]["marginal_throughput_per_agv_mean"] == ""
    assert summary[1]["marginal_throughput_per_agv_mean"] != ""
    # 3 simulated minutes cannot show a stable size: half the work is still in progress
    assert [s["stable"] for s in summary] == ["false", "false"]
    assert all(s["verdict"].startswith("overloaded (delivered below 95 % of the arrivals") for s in summary)
    assert sum(s["recommended"] == "true" for s in summary) == 0
    png = (pool2 / "sweep_plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    text = (pool2 / "sweep_recommendation.txt").read_text()
    lines = text.splitlines()
    assert lines[0] == "measured period: 0.05 h per run (0.05 h shift - 0 h warm-up)"
    assert lines[1].startswith("stability: stable when the tasks delivered in the measured period")
    assert lines[2].startswith("rule: the smallest stable fleet size")
    assert lines[3].startswith("spread: means over 2 seeds; no confidence interval below 3")
    assert lines[-1].startswith("fleet.initial_soc_pct=50: no recommendation: overloaded at "
                                "every size tried")
    page = (pool2 / "sweep_report.html").read_text()
    assert "data:image/png;base64," in page and "overloaded at every size tried" in page
    for run in RUN_IDS:
        assert f'href="runs/{run}/report.html"' in page
        assert (pool2 / "runs" / run / "report.html").is_file()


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
    for run in RUN_IDS[3:]:  # as if the sweep had stopped after three runs
        shutil.rmtree(out / "runs" / run)
    (out / "sweep.csv").unlink()
    stale = out / "runs" / RUN_IDS[1] / "shift_summary.csv"  # an old run of another scenario
    stale.write_text(stale.read_text().replace(_read(stale)[0]["scenario_hash"], "0" * 64))
    old = out / "runs" / RUN_IDS[2] / "shift_summary.csv"  # a run of other code
    version = _read(old)[0]["version"]
    assert "+src." in version
    old.write_text(old.read_text().replace(version, version.split("+")[0] + "+src.000000000000"))
    before = _mtimes(out)
    assert _main(["sweep", *BASE, "--workers", "2", "--out", str(out)]) == 0
    assert "3 run now, 1 already done, 0 failed" in capsys.readouterr().out
    after = _mtimes(out)
    assert after[RUN_IDS[0]] == before[RUN_IDS[0]]  # kept, not rerun
    assert after[RUN_IDS[1]] != before[RUN_IDS[1]]  # hash mismatch: rerun
    assert after[RUN_IDS[2]] != before[RUN_IDS[2]]  # other code: rerun
    assert set(after) == set(RUN_IDS)
    assert _without_wall(out / "sweep.csv") == _without_wall(pool2 / "sweep.csv")
    assert _main(["sweep", *BASE, "--out", str(out)]) == 0  # all done: nothing runs
    assert "0 run now, 4 already done" in capsys.readouterr().out
    assert _mtimes(out) == after


def test_rows_of_other_code_are_not_listed_before_they_are_run_again(pool2, tmp_path):
    """A resume after a code change, interrupted before it reruns a run: ``sweep.csv`` (written
    from the loaded rows) lists the current runs only, never an old result beside new ones."""
    from agv_des.config import load_scenario
    from agv_des.sweep import Sweep, plan_sweep

    out = tmp_path / "sweep"
    shutil.copytree(pool2, out)
    row_file = out / "runs" / RUN_IDS[2] / "sweep_row.json"
    row = json.loads(row_file.read_text())
    row["version"] = row["version"].split("+")[0] + "+src.000000000000"
    row_file.write_text(json.dumps(row))
    plan = plan_sweep(load_scenario(SCEN / "paper_avoidance.toml"), fleets=[1, 2], seeds=2,
                      params=[("fleet.initial_soc_pct", ["50"])], hours=0.05)
    assert len(_read(out / "sweep.csv")) == 4
    with Sweep(plan, out) as sweep:   # opened, then stopped before any run
        assert [r["run"] for r in sweep.sweep_rows()] == [RUN_IDS[0], RUN_IDS[1], RUN_IDS[3]]
        assert RUN_IDS[2] not in sweep.done
    assert [r["run"] for r in _read(out / "sweep.csv")] == [RUN_IDS[0], RUN_IDS[1], RUN_IDS[3]]


def blocking_after_seed_0(task):
    """A run stand-in (in the worker process): seed 0 runs for real, later seeds block until
    killed, so a sweep stopped after the first row has exactly one finished run."""
    if task.spec.seed == 0:
        return runners.execute_run(task)
    time.sleep(3600)
    raise AssertionError("not killed")


# seed 0 real, later seeds hang: no race with how fast short runs finish
BLOCKING = REGISTER.replace("sys.exit(", "from agv_des.sweep import runners\n"
                            "from tests.agv_des.test_sweep import blocking_after_seed_0\n"
                            "import agv_des.sweep.store as store\n"
                            "_Pool = store._PoolRunner\n"
                            "store._PoolRunner = lambda n, **kw: _Pool(n, fn=blocking_after_seed_0, **kw)\n"
                            "sys.exit(", 1)


def test_sigterm_keeps_finished_runs_and_a_rerun_skips_them(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["sweep", *TINY, "--fleet", "1", "--seeds", "3", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", BLOCKING, *argv], cwd=ROOT,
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
    assert list(kept) == [RUN_IDS[0]]  # seed 0 finished; seed 1 was running (blocked)
    assert "1 of 3 runs finished and kept" in stderr, stderr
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
             "lead_time_p95_s": 100.0 * s, "utilisation_pct": 50.0, "wh_per_task": None,
             "delivered_share_pct": 99.0, "delivered_per_arrival_pct": 99.5,
             "open_trend_per_hour": 0.0,
             "open_trend_pct_of_arrivals": 0.0, "measured_hours": 1.0}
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
    assert math.isnan(a["wh_per_task_mean"]) and a["wh_per_task_band"] == ""
    # 5 seeds planned, 3 complete: neither size is judged
    assert a["stable"] is None and b["stable"] is None
    assert a["verdict"] == b["verdict"] == "not judged: 2 of 5 seeds did not complete"
    full = summarize(_plan((2,), 3), [r for r in rows if r["fleet_size"] == 2])
    assert full[0]["stable"] is True and full[0]["verdict"].startswith("stable: delivered 99.5 % of the arrivals")
    assert math.isnan(a["marginal_throughput_per_agv_mean"])
    # per seed (80-50)/2, (86-52)/2, (86-54)/2 = 15, 17, 16
    assert b["marginal_throughput_per_agv_mean"] == pytest.approx(16.0)
    assert b["marginal_throughput_per_agv_ci95_low"] == pytest.approx(16.0 - 4.302653 / math.sqrt(3))


def _table(*rows):
    """Summary rows: (fleet, throughput, lead p95, runs complete[, stable])."""
    out = []
    for row in rows:
        n, t, lead, done, stable = (*row, True) if len(row) == 4 else row
        out.append({"fleet_size": n, "throughput_per_hour_mean": t, "lead_time_p95_s_mean": lead,
                    "runs_complete": done, "stable": stable,
                    "verdict": "stable" if stable else "overloaded (delivered share below 95 %)"})
    return out


def test_recommendation_rule_on_a_hand_made_table():
    table = _table((2, 50.0, 900.0, 3), (4, 90.0, 400.0, 3), (6, 98.0, 300.0, 3),
                   (8, 99.0, 280.0, 3), (10, 97.5, 270.0, 3))
    rec = recommend(table, seeds=3)
    assert (rec.fleet_size, rec.best_fleet_size, rec.best_throughput_per_hour) == (6, 8, 99.0)
    assert rec.warning == ""
    assert recommend(table, seeds=3, within_pct=0.5).fleet_size == 8
    assert recommend(table, seeds=3, within_pct=20).fleet_size == 4
    assert recommend(table, seeds=3, max_lead_p95_s=290).fleet_size == 8
    none = recommend(table, seeds=3, max_lead_p95_s=100)
    assert none.fleet_size is None and "lead time p95 <= 100 s" in none.reason
    # a fleet size with a missing seed is not eligible
    table[2]["runs_complete"] = 2
    assert recommend(table, seeds=3).fleet_size == 8
    assert recommend(_table((2, 1.0, 1.0, 0)), seeds=3).fleet_size is None
    assert "recommended fleet size 8 (99.0 tasks/h, lead time p95 280 s; best stable 99.0 " \
           "tasks/h at 8 AGVs)" in recommend(table, seeds=3).describe()


def test_recommendation_only_among_stable_sizes_smallest_within():
    # throughput still rises at 8 and 10, but those sizes are the only stable ones: the
    # smallest stable size within 2 % of the best stable throughput is 8
    table = _table((4, 60.0, 900.0, 3, False), (6, 80.0, 600.0, 3, False),
                   (8, 99.0, 300.0, 3, True), (10, 100.0, 280.0, 3, True),
                   (12, 100.5, 270.0, 3, True))
    rec = recommend(table, seeds=3)
    assert (rec.fleet_size, rec.best_fleet_size, rec.warning) == (8, 12, "")
    assert recommend(table, seeds=3, within_pct=0.1).fleet_size == 12


def test_overloaded_at_every_size_gives_no_recommendation():
    table = _table((8, 115.0, 1573.0, 2, False), (12, 147.0, 1253.0, 2, False),
                   (16, 160.0, 1085.0, 2, False))
    rec = recommend(table, seeds=2)
    assert rec.fleet_size is None
    assert rec.reason.startswith("overloaded at every size tried (at 16 AGVs: overloaded")
    assert rec.reason.endswith("try larger fleets")
    assert "no recommendation: overloaded at every size tried" in rec.describe()
    # some stable sizes not judged (a seed missing) is not "every size overloaded"
    table[0]["runs_complete"] = 1
    assert "overloaded at every size" not in recommend(table, seeds=2).reason


def test_the_largest_size_tried_as_the_pick_warns():
    table = _table((8, 115.0, 1573.0, 3, False), (12, 147.0, 1253.0, 3, False),
                   (16, 160.0, 1085.0, 3, True))
    rec = recommend(table, seeds=3)
    assert rec.fleet_size == 16 and rec.warning == "the best is the largest tried: try larger fleets"
    assert rec.describe().endswith("; warning: the best is the largest tried: try larger fleets")


def test_spread_gives_intervals_only_from_3_seeds_and_inside_the_bounds():
    two = sweep_mod.spread([0.6, 229.0], bounds=(0.0, math.inf))
    assert two["band"] == "min-max" and math.isnan(two["ci95_low"]) and math.isnan(two["ci95_high"])
    assert (two["min"], two["max"], two["n"]) == (0.6, 229.0, 2)
    three = sweep_mod.spread([10.0, 11.0, 12.0], bounds=(0.0, math.inf))
    assert three["band"] == "ci95" and three["ci95_low"] == pytest.approx(11 - 2.484138, abs=1e-6)
    # the t interval of a positive quantity with a far outlier would go below 0: not shown
    skew = sweep_mod.spread([100.0, 110.0, 900.0], bounds=(0.0, math.inf))
    assert mean_ci([100.0, 110.0, 900.0])[1] < 0
    assert skew["band"] == "min-max" and math.isnan(skew["ci95_low"]) and skew["min"] == 100.0
    share = sweep_mod.spread([99.0, 100.0, 100.0], bounds=(0.0, 100.0))  # hi above 100 %
    assert share["band"] == "min-max" and share["max"] == 100.0
    assert sweep_mod.spread([])["band"] == ""


def _task(created, delivered=None, failed=""):
    from types import SimpleNamespace

    return SimpleNamespace(created_s=created, delivered_s=delivered, failed=failed)


def test_backlog_counts_the_measured_period_only():
    # warm-up to 600 s: two tasks open at its start (one delivered inside), 4 arrive inside
    tasks = [_task(0, 300), _task(100, 700), _task(200), _task(650, 900), _task(700, 1000),
             _task(800), _task(900, failed="broken")]
    b = sweep_mod.backlog(tasks, start_s=600.0, end_s=1200.0)
    assert b["measured_hours"] == pytest.approx(600 / 3600)
    assert (b["tasks_open_at_measure_start"], b["tasks_arrived_measured"],
            b["tasks_delivered_measured"]) == (2, 4, 3)
    assert b["delivered_share_pct"] == pytest.approx(100 * 3 / 6)
    assert b["delivered_per_arrival_pct"] == pytest.approx(100 * 3 / 4)
    assert b["open_tasks_at_measure_end"] == 2  # task 2 and task 5 (the failed one left)
    # a queue that never grows has no trend; one that grows 60 per hour has 60 / h
    flat = [_task(60.0 * i, 60.0 * i + 30) for i in range(60)]
    assert sweep_mod.backlog(flat, start_s=0.0, end_s=3600.0)["open_trend_per_hour"] == \
        pytest.approx(0.0, abs=1.0)
    growing = sweep_mod.backlog([_task(60.0 * i) for i in range(60)], start_s=0.0, end_s=3600.0)
    assert growing["open_trend_per_hour"] == pytest.approx(60.0, rel=0.05)
    assert growing["open_trend_pct_of_arrivals"] == pytest.approx(100.0, rel=0.05)
    assert growing["delivered_share_pct"] == 0.0


def test_stability_rule():
    def run(share, trend):
        return {"delivered_per_arrival_pct": share, "open_trend_pct_of_arrivals": trend,
                "open_trend_per_hour": trend}
    assert sweep_mod.stability([run(99, 0.0), run(98, 1.0)])[0] is True
    assert sweep_mod.stability([run(90, 0.0)])[1].startswith("overloaded (delivered below 95 % of the arrivals")
    # 2 seeds: growing only when every seed grows beyond 5 %
    assert sweep_mod.stability([run(99, 30.0), run(99, 2.0)])[0] is True
    assert sweep_mod.stability([run(99, 30.0), run(99, 20.0)])[0] is False
    # 3 seeds: the interval's lower end decides
    assert sweep_mod.stability([run(99, 20.0), run(99, 21.0), run(99, 22.0)])[0] is False
    assert sweep_mod.stability([run(99, -20.0), run(99, 1.0), run(99, 40.0)])[0] is True
    assert sweep_mod.stability([])[0] is None
    assert sweep_mod.stability([run(math.nan, math.nan)])[0] is None


def test_parse_fleet_lists_ranges_and_limits():
    assert parse_fleet("12,16,20") == (12, 16, 20)
    assert parse_fleet("20,4:12:4, 2") == (2, 4, 8, 12, 20)
    assert parse_fleet("1:200") == tuple(range(1, 201))
    for bad in ("4,4:8", "1:1000000000000", "1:201", "", "4,,8", "3:1", "1:2:0", "x"):
        with pytest.raises(sweep_mod.plan.UsageError):
            parse_fleet(bad)


def test_a_per_agv_soc_list_meets_other_fleet_sizes_in_turn():
    from agv_des.config import load_scenario

    base = load_scenario(SCEN / "paper_map1.toml")
    plan = sweep_mod.plan_sweep(base, fleets=parse_fleet("2:4"), seeds=1)
    assert [plan.scenarios[(n, ())].fleet.initial_soc_pct for n in (2, 3, 4)] == \
        [(41, 45), (41, 45, 25), (41, 45, 25, 30)]
    assert plan.scenarios[(4, ())].hash == base.hash  # its own size: the scenario unchanged
    assert plan.soc_rule.startswith("the scenario's 4 initial SoC values in turn")
    assert sweep_mod.cycled_soc((41, 45, 25, 30), 6) == (41, 45, 25, 30, 41, 45)
    # an explicit --param value is the user's: no rule
    own = sweep_mod.plan_sweep(load_scenario(SCEN / "paper_avoidance.toml"), fleets=[1, 2],
                               seeds=1, params=[("fleet.initial_soc_pct", ["50"])])
    assert own.soc_rule == "" and own.socs == {}


def test_sweep_limits_are_checked_before_work():
    from agv_des.config import load_scenario

    sc = load_scenario(SCEN / "paper_avoidance.toml")
    with pytest.raises(sweep_mod.plan.UsageError, match="at most 10000 seeds"):
        sweep_mod.plan_sweep(sc, fleets=[1], seeds=100_000_000_000)
    with pytest.raises(sweep_mod.plan.UsageError, match="expected at most 100000"):
        sweep_mod.plan_sweep(sc, fleets=[1, 2], seeds=10_000,
                             params=[("policy.charge_below_pct", [str(v) for v in range(10)])])


@pytest.mark.parametrize("extra, message", [
    (["--fleet", "3:1"], "--fleet: '3:1' needs 1 <= A <= B and STEP >= 1"),
    (["--fleet", "two"], "--fleet: cannot read 'two'"),
    (["--fleet", "1:2:0"], "--fleet: '1:2:0' needs 1 <= A <= B and STEP >= 1"),
    (["--fleet", "1,1"], "--fleet: fleet size 1 given twice"),
    (["--fleet", "1:1000000000000"], "--fleet: '1:1000000000000' goes beyond the limit of "
                                     "10000 AGVs"),
    (["--fleet", "1:201"], "--fleet: more than 200 fleet sizes"),
    (["--fleet", "1", "--seeds", "100000000000"], "--seeds: expected at most 10000 seeds, "
                                                  "got 100000000000"),
    (["--fleet", "1", "--run-timeout", "0"], "--run-timeout: expected a positive number"),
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
    assert list((tmp_path / "o" / "runs").glob("*")) == []  # nothing ran (none if no folder)


def test_a_fleet_beyond_the_depots_of_factory_20(tmp_path, capsys):
    argv = ["sweep", str(SCEN / "factory_20.toml"), "--fleet", "20:28:4", "--out", str(tmp_path)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "fleet.count: expected at most 24 AGVs" in err and "got 28" in err


@pytest.mark.slow
def test_the_shipped_warehouse_sweeps_60_to_140_agvs(tmp_path, capsys):
    """Issue 14's sweep over the big floor: its generator gives depots for 1.5 times the fleet
    (150), so every size runs to the end; one beyond them is refused by name."""
    argv = ["sweep", str(SCEN / "warehouse_100.toml"), "--fleet", "60:140:20", "--seeds", "1",
            "--hours", "0.06", "--param", "shift.warmup_h=0", "--out", str(tmp_path / "s")]
    assert cli.main(argv) == 0, capsys.readouterr().err
    rows = _read(tmp_path / "s" / "sweep.csv")
    assert sorted(int(r["fleet_size"]) for r in rows) == [60, 80, 100, 120, 140]
    assert all(r["complete"] == "true" and int(r["collisions"]) == 0 for r in rows)
    assert all(int(r["tasks_completed"]) > 0 for r in rows)
    argv[3] = "151"
    argv[-1] = str(tmp_path / "t")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "fleet.count: expected at most 150 AGVs" in err and "got 151" in err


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


def _hangs(task):
    """A stand-in run that hangs (seed 1) or fails at once."""
    if task.spec.seed == 1:
        time.sleep(3600)
    return runners._failure(task, runners.AgvDesError(f"stand-in run {task.spec.run_id}"))


def test_a_run_over_its_time_limit_is_killed_and_recorded_as_failed():
    from agv_des.config import load_scenario

    plan = sweep_mod.plan_sweep(load_scenario(SCEN / "paper_avoidance.toml"), fleets=[1],
                                seeds=3, hours=0.05, params=[("fleet.initial_soc_pct", ["50"])])
    tasks = [sweep_mod.RunTask(s, plan.scenario(s)) for s in plan.runs]
    runner = runners._PoolRunner(2, fn=_hangs, timeout_s=3.0)
    t0 = time.monotonic()
    try:
        results = {r.spec.seed: r for r in runner.results(tasks)}
    finally:
        runner.close()
    assert time.monotonic() - t0 < 60
    assert results[1].error == "the run took longer than --run-timeout 3 s and was stopped"
    assert results[1].row["complete"] is False and results[1].row["run_wall_seconds"] >= 3.0
    assert results[0].error.startswith("stand-in run") and results[2].error.startswith("stand-in")
    assert not runner.running


def test_the_default_run_timeout_grows_with_the_shift():
    assert runners.default_run_timeout_s(8.0) == 300.0 + 2880.0
    assert runners.default_run_timeout_s(0.05) == pytest.approx(318.0)


@pytest.mark.parametrize("make, message", [
    (lambda d: (d / "afile").write_text("x") and "afile",
     "argument --out: cannot use 'afile' as a folder: it exists and is not a folder"),
    (lambda d: (d / "afile").write_text("x") and "afile/sub",
     "argument --out: cannot write into folder 'afile/sub': "),
    (lambda d: "/dev/null",
     "argument --out: cannot use '/dev/null' as a folder: it exists and is not a folder"),
    (lambda d: "/proc/agv-des-out", "argument --out: cannot write into folder '/proc/agv-des-out'"),
    (lambda d: "", "argument --out: expected a folder path, got ''"),
])
def test_an_out_folder_that_cannot_be_made_is_one_line_before_any_work(make, message, tmp_path,
                                                                     capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = make(tmp_path)
    argv = ["sweep", *TINY[:3], "--param", "fleet.initial_soc_pct=50", "--fleet", "1",
            "--seeds", "1", "--out", out]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err, err



def test_progress_is_one_line_per_run_when_not_on_a_terminal():
    from agv_des.commands.sweep import _Progress

    stream = FakeStream(False)
    spec = sweep_mod.RunSpec(8, (), 0)
    with _Progress(4, 1, "toy", stream=stream) as bar:
        bar.update(sweep_mod.RunResult(spec, {"complete": True}))
        bar.update(sweep_mod.RunResult(sweep_mod.RunSpec(8, (), 1), {"complete": False},
                                       error="boom"))
    lines = stream.text.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("toy: run 8-base-0 complete (2/4 runs, 0:00:00 elapsed, about ")
    assert lines[1].startswith("toy: run 8-base-1 FAILED: boom (3/4 runs")


def test_progress_is_a_bar_with_time_left_on_a_terminal():
    from agv_des.commands.sweep import _Progress

    stream = FakeStream(True)
    with _Progress(4, 1, "toy", stream=stream) as bar:
        bar.update(sweep_mod.RunResult(sweep_mod.RunSpec(8, (), 0), {"complete": True}))
        bar.bar.refresh()
        text = stream.text
    assert "2/4" in text and "<" in text  # tqdm: done/total [elapsed<remaining]


@pytest.mark.slow
def test_factory_20_sweep_of_2_seeds_states_its_conditions_and_has_no_interval(tmp_path, capsys):
    """The sweep of issue 15: every size judged with the facts behind it (the old model left
    every size overloaded; with station queues the floor keeps up), the recommendation only
    among stable sizes, and 2 seeds give min-max, no interval."""
    argv = ["sweep", str(SCEN / "factory_20.toml"), "--fleet", "8:16:4", "--seeds", "2",
            "--hours", "1", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "measured period: 0.5 h per run (1 h shift - 0.5 h warm-up)" in out
    assert "95 % CI" not in out and "min-max" in out
    summary = _read(tmp_path / "sweep_summary.csv")
    for s in summary:
        stable = float(s["delivered_per_arrival_pct_mean"]) >= 95.0
        assert s["stable"] == ("true" if stable else "false")
        assert s["verdict"].startswith("stable: delivered" if stable else "overloaded")
        assert f"factory_20, {s['fleet_size']} AGVs: {s['verdict']}" in out
        for m in ("throughput_per_hour", "lead_time_p95_s", "utilisation_pct"):
            assert s[f"{m}_ci95_low"] == s[f"{m}_ci95_high"] == "" and s[f"{m}_band"] == "min-max"
            assert float(s[f"{m}_min"]) >= 0
        assert float(s["utilisation_pct_max"]) <= 100
        assert 0 <= float(s["delivered_share_pct_max"]) <= 100
    chosen = [s for s in summary if s["recommended"] == "true"]
    assert all(s["stable"] == "true" for s in chosen)
    if chosen:
        assert f"factory_20: recommended fleet size {chosen[0]['fleet_size']} " in out
    else:
        assert "factory_20: no recommendation: overloaded at every size tried" in out


@pytest.mark.slow
def test_paper_map1_fleet_2_to_4_runs_and_recommends_a_stable_size(tmp_path, capsys):
    argv = ["sweep", str(SCEN / "paper_map1.toml"), "--fleet", "2:4", "--seeds", "1",
            "--hours", "2", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "initial SoC: the scenario's 4 initial SoC values in turn" in out
    assert "paper_map1: recommended fleet size 2 " in out
    rows = _read(tmp_path / "sweep.csv")
    assert [r["initial_soc_pct"] for r in rows] == ["41;45", "41;45;25", "41;45;25;30"]
    assert all(r["initial_soc_rule"].startswith("the scenario's 4 initial SoC") for r in rows)
    assert [s["stable"] for s in _read(tmp_path / "sweep_summary.csv")] == ["true"] * 3
