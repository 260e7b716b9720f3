"""The benchmark scripts run end to end on a small case (their figures are measured by hand,
on a quiet machine: README, Benchmarks)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_execution_benchmark_writes_its_table_and_json(tmp_path):
    out = tmp_path / "execution.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "execution.py"), "--scenario",
         str(ROOT / "scenarios" / "paper_map1.toml"), "--hours", "0.2", "--seeds", "2",
         "--variants", "turning,turning_by_time", "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "wall turning / turning_by_time" in proc.stdout
    doc = json.loads(out.read_text())
    assert set(doc["variants"]) == {"turning", "turning_by_time"}
    robust = doc["variants"]["turning"]
    assert len(robust["per_seed"]) == 2 and robust["complete"] is True
    mean, half = robust["throughput_per_hour"]
    per_seed = [float(r["throughput_per_hour"]) for r in robust["per_seed"]]
    assert mean == pytest.approx(sum(per_seed) / 2) and half >= 0
    assert doc["wall_ratio_turning"] > 0


def test_the_execution_benchmark_names_an_unknown_variant():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "execution.py"),
                           "--variants", "ideal,fast"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--variants: unknown fast" in proc.stderr


@pytest.mark.slow
def test_the_shift_benchmark_runs_replay_and_memory_on_any_scenario(tmp_path):
    out = tmp_path / "shift.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "shift.py"), "--scenario",
         str(ROOT / "scenarios" / "paper_avoidance.toml"), "--hours", "0.05",
         "--cases", "replay", "memory", "--repeat", "3", "--json", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["replay"]["ratio"] > 0 and doc["replay"]["full"]["collisions"] == 0
    rounds = doc["replay"]["rounds"]
    assert len(rounds) == 3 and {r["full_s"] > 0 < r["bare_s"] for r in rounds} == {True}
    assert doc["replay"]["ratio"] == sorted(r["ratio"] for r in rounds)[1]   # the median
    assert "ratios of the 3 rounds" in proc.stdout
    assert doc["replay"]["ratio_of_fastest"] == (min(r["full_s"] for r in rounds)
                                                 / min(r["bare_s"] for r in rounds))
    mem = doc["memory"]
    assert 0 < mem["8h_rss_sim_mb"] <= mem["8h_rss_mb"]
    assert mem["24h"]["tasks_arrived"] == mem["8h"]["tasks_arrived"] == 6   # its schedule
    assert "peak RSS 8 h / 24 h" in proc.stdout
    # resident memory after every simulated hour of the 24 h run, and its slope from 8 h
    hourly = mem["24h"]["rss_hourly_mb"]
    assert len(hourly) == 24 and len(mem["8h"]["rss_hourly_mb"]) == 8
    assert 0 < min(hourly) and max(hourly) <= mem["24h"]["rss_mb"]
    assert mem["rss_slope_mb_per_h_after_8h"] == pytest.approx((hourly[-1] - hourly[7]) / 16)
    assert "RSS sampled hourly, 24 h run" in proc.stdout
