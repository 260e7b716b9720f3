"""Runs that stop early keep their results: signals, SUMO failures, the watchdog."""

from __future__ import annotations

import csv
import pathlib
import signal
import subprocess
import sys
import time

import pytest

import agv_des.traffic as traffic_mod
from agv_des.cli import main
from agv_des.simulation import WATCHDOG_S

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"


def _summary(out: pathlib.Path) -> dict:
    with open(out / "shift_summary.csv", newline="") as fh:
        return next(csv.DictReader(fh))


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_mid_run_writes_the_partial_report(tmp_path, sig, code):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "agv_des", "run",
                             str(SCEN / "paper_map1.toml"), "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until the simulation runs (its network is built), then interrupt it mid-shift
    deadline = time.monotonic() + 60
    while not (out / "net" / "factory1.net.xml").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    row = _summary(out)
    assert row["complete"] == "false"
    assert f"interrupted by {sig.name}" in row["reason"]
    assert 0 < float(row["shift_hours"]) < 8
    assert "Traceback" not in stderr and "run incomplete" in stderr
    assert (out / "tasks.csv").exists() and (out / "vehicles.csv").exists()


def test_sumo_failure_ends_the_run_with_a_partial_report(tmp_path, capsys, monkeypatch):
    import libsumo

    from agv_des.sumo_bridge import SumoBridge

    calls = {"n": 0}
    real = SumoBridge._apply

    def failing(self, v):
        calls["n"] += 1
        if calls["n"] == 3:
            raise libsumo.TraCIException("vehicle 'agv1' is not known")
        return real(self, v)

    monkeypatch.setattr(SumoBridge, "_apply", failing)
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
