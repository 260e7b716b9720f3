"""Runs that stop early keep their results: signals, SUMO failures, the watchdog."""

from __future__ import annotations

import csv
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

import agv_des.sim.traffic as traffic_mod
from agv_des.cli import main
from agv_des.sim import WATCHDOG_S
from reports import PLOT_FILES
from tests.pictures import assert_drawn

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"


def _summary(out: pathlib.Path) -> dict:
    with open(out / "shift_summary.csv", newline="") as fh:
        return next(csv.DictReader(fh))


@pytest.mark.parametrize("sig, code, group", [(signal.SIGINT, 130, False),
                                              (signal.SIGTERM, 143, False),
                                              (signal.SIGINT, 130, True)],
                         ids=["SIGINT", "SIGTERM", "ctrl-c-to-the-process-group"])
def test_signal_mid_run_writes_the_partial_report(tmp_path, sig, code, group):
    """``group``: the signal reaches every process of the run, the plot workers too, as a
    Ctrl-C at a terminal does; the partial report still has its pictures."""
    out = tmp_path / "run"
    # stderr on a terminal: the run shows its progress bar over simulated minutes, the
    # condition waited for (simulated time has moved), whatever the machine's load
    proc, stderr_text = _start_on_a_terminal(
        [sys.executable, "-m", "agv_des", "run", str(SCEN / "paper_map1.toml"), "--out",
         str(out)], group=group)
    progress = re.compile(r"sim (0:0[1-9]|0:[1-5]\d|[1-7]:\d\d):\d\d / 8:00:00")  # >= 1 sim min
    deadline = time.monotonic() + 120
    while not progress.search(stderr_text()):
        assert proc.poll() is None, stderr_text()
        assert time.monotonic() < deadline, "the shift never started: " + stderr_text()
        time.sleep(0.02)
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    proc.wait(timeout=60)
    stderr = stderr_text(final=True)
    assert proc.returncode == code, stderr
    row = _summary(out)
    assert row["complete"] == "false"
    assert f"interrupted by {sig.name}" in row["reason"]
    assert 0 < float(row["shift_hours"]) < 8
    assert "Traceback" not in stderr and "run incomplete" in stderr
    assert (out / "tasks.csv").exists() and (out / "vehicles.csv").exists()
    for name in PLOT_FILES:
        assert_drawn(out / name)


def _start_on_a_terminal(argv, *, group: bool):
    """Start ``argv`` with stderr on a pseudo-terminal; returns the process and a function
    giving what it wrote to stderr so far (``final=True``: all of it, once it ended)."""
    import fcntl
    import pty
    import struct
    import termios
    import threading

    master, slave = pty.openpty()
    # a terminal 120 columns wide (a fresh pty is 0 x 0, on which tqdm draws nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=slave,
                            start_new_session=group)
    os.close(slave)
    chunks: list[bytes] = []

    def pump() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the other side closed
                break
            if not data:
                break
            chunks.append(data)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()

    def text(final: bool = False) -> str:
        if final:
            reader.join(timeout=30)
            os.close(master)
        return b"".join(chunks).decode("utf-8", "replace")

    return proc, text



def test_sumo_failure_ends_the_run_with_a_partial_report(tmp_path, capsys, monkeypatch):
    import libsumo

    from agv_des.sumo.bridge import SumoBridge

    calls = {"n": 0}
    real = SumoBridge._release

    def failing(self, v, now):
        calls["n"] += 1
        if calls["n"] == 3:
            raise libsumo.TraCIException("vehicle 'agv1' is not known")
        return real(self, v, now)

    monkeypatch.setattr(SumoBridge, "_release", failing)
    out = tmp_path / "run"
    assert main(["run", str(SCEN / "paper_map1.toml"), "--hours", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "SUMO: vehicle 'agv1' is not known" in err and "Traceback" not in err
    row = _summary(out)
    assert row["complete"] == "false" and "SUMO: vehicle 'agv1' is not known" in row["reason"]


def test_watchdog_ends_a_run_that_cannot_plan(tmp_path, capsys, monkeypatch):
    real = traffic_mod.prioritized_plan

    def never(grid, agents, **kw):  # every route request fails: AGVs wait forever
        res = real(grid, agents, **{**kw, "commit": False})
        return type(res)(**{**res.__dict__, "solved": False, "failed_agent": agents[0].id,
                            "reason": "forced failure"}) if hasattr(res, "__dict__") else res

    monkeypatch.setattr(traffic_mod, "prioritized_plan", never)
    out = tmp_path / "run"
    assert main(["run", str(SCEN / "paper_avoidance.toml"), "--hours", "1", "--out", str(out)]) == 2
    row = _summary(out)
    assert row["complete"] == "false" and row["reason"].startswith("watchdog: no progress for 30 min")
    assert float(row["shift_hours"]) == pytest.approx((WATCHDOG_S + 60) / 3600, abs=2 / 60)
    with open(out / "tasks.csv", newline="") as fh:
        assert all(r["delivered_s"] == "" for r in csv.DictReader(fh))


FIXTURES = pathlib.Path(__file__).resolve().parent / "fixtures"


def test_corridor_deadlock_in_a_simulated_shift_is_detected_and_resolved(tmp_path):
    from agv_des.config import load_scenario
    from agv_des.sim import World

    from .test_simulation import check_invariants

    scenario = load_scenario(FIXTURES / "corridor.toml")
    world = World(scenario, seed=0, hours=0.1, out_dir=str(tmp_path))
    try:
        log = world.run()
    finally:
        world.close()
    deadlocks = [c for c in log.conflicts if c.kind == "deadlock"]
    assert deadlocks and deadlocks[0].detail.startswith("resolved")
    assert deadlocks[0].t_s <= 10.0               # within one retry of the first failure
    assert all(t.delivered_s is not None for t in log.tasks)
    assert log.complete
    check_invariants(log, scenario)
    # the resolution's planning counts in the run's planning time and calls
    assert log.planner_calls == world.traffic.calls
    assert log.planner_seconds == pytest.approx(world.traffic.seconds, rel=1e-9, abs=1e-12)


def test_breakdowns_stop_agvs_requeue_tasks_and_keep_the_invariants(tmp_path):
    from agv_des.config import load_scenario
    from agv_des.sim import run_shift

    from .test_simulation import check_invariants

    text = (SCEN / "paper_map1.toml").read_text().replace(
        'map = "maps/factory1.map"', f'map = "{SCEN / "maps" / "factory1.map"}"')
    path = tmp_path / "bd.toml"
    path.write_text(text + "\n[breakdowns]\nmtbf_h = 0.5\nmttr_min = 5\n")
    scenario = load_scenario(path)
    log = run_shift(scenario, hours=2.0, out_dir=str(tmp_path))
    breakdowns = [c for c in log.conflicts if c.kind == "breakdown"]
    assert len(breakdowns) >= 4
    broken = {}
    for s in log.spans:
        if s.state == "broken":
            broken[s.agv] = broken.get(s.agv, 0.0) + s.end_s - s.start_s
    # downtime as recorded equals the repairs drawn (the last one may run past the end)
    assert sum(broken.values()) == pytest.approx(
        sum(min(c.seconds, 2 * 3600 - c.t_s) for c in breakdowns), rel=1e-6)
    assert sum(1 for t in log.tasks if t.delivered_s is not None) > 50
    check_invariants(log, scenario)
    # without the table, the same seed gives no breakdown at all
    log0 = run_shift(load_scenario(SCEN / "paper_map1.toml"), hours=0.5, out_dir=str(tmp_path))
    assert not [c for c in log0.conflicts if c.kind == "breakdown"]


def _mutations():
    from hypothesis import strategies as st

    lines = (SCEN / "paper_avoidance.toml").read_text().splitlines()
    keyed = [i for i, l in enumerate(lines) if "=" in l and not l.lstrip().startswith("#")]
    values = st.sampled_from(["-1", "0", "1e9", '"x"', "true", "[]", "[1, 2, 3]", "{}", "nan",
                              '"maps/none.map"', "0.001", "[[1, 1]]", '"S1"', "1.5"])
    return st.lists(st.tuples(st.sampled_from(keyed), values), min_size=1, max_size=3)


def test_fuzzed_scenarios_never_give_a_traceback(tmp_path_factory):
    from hypothesis import HealthCheck, given, settings

    lines = (SCEN / "paper_avoidance.toml").read_text().splitlines()
    out = tmp_path_factory.mktemp("fuzz-out")

    @settings(max_examples=40, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(_mutations())
    def check(edits):
        text = list(lines)
        for i, value in edits:
            key = text[i].split("=")[0]
            text[i] = f"{key}= {value}"
        d = tmp_path_factory.mktemp("fuzz")
        for name in ("maps", ):
            (d / name).symlink_to(SCEN / name)
        (d / "paper_avoidance.tasks.csv").symlink_to(SCEN / "paper_avoidance.tasks.csv")
        path = d / "s.toml"
        path.write_text("\n".join(text) + "\n")
        proc = subprocess.run([sys.executable, "-m", "agv_des", "run", str(path), "--hours",
                               "0.002", "--out", str(out)], cwd=ROOT, capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode in (0, 2), proc.stderr
        assert "Traceback" not in proc.stderr
        if proc.returncode == 2:
            errors = [l for l in proc.stderr.splitlines() if l.startswith("agv-des")]
            assert len(errors) == 1, proc.stderr
            assert str(path) in errors[0] or "SUMO" in errors[0], proc.stderr

    check()


@pytest.mark.slow
def test_soak_24h_factory_20(tmp_path):
    """A full day of the what-if workhorse: no collision, no teleport, tasks conserved, SoC
    within [0, 100] at every sample (memory is measured by benchmarks/shift.py)."""
    from agv_des.config import load_scenario
    from agv_des.sim import run_shift

    from .test_simulation import check_invariants

    scenario = load_scenario(SCEN / "factory_20.toml")
    log = run_shift(scenario, hours=24.0, out_dir=str(tmp_path))
    assert log.complete, log.reason
    check_invariants(log, scenario)
    assert sum(1 for t in log.tasks if t.delivered_s is not None) > 1000
