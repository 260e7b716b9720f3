"""pp-iac's SIPP fallback (``[planner] fallback``, :mod:`planner.pp_iac`), from the CLI.

The corridor fixture forces a deadlock that resolution must undo by sending one AGV into
the pocket. The paper's conflict loop alone cannot plan that escape (its route and the cells
next to it hold no timing), so the AGVs stand for the whole shift; with the fallback pp-iac
delivers what pp-sipp delivers, and the summary counts the plans SIPP made."""

from __future__ import annotations

import csv
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CORRIDOR = ROOT / "tests" / "agv_des" / "fixtures" / "corridor.toml"


def _summary(tmp_path, name: str, *params: str) -> dict:
    out = tmp_path / name
    argv = [sys.executable, "-m", "agv_des", "run", str(CORRIDOR), "--seed", "1",
            "--out", str(out)]
    for p in params:
        argv += ["--param", p]
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with open(out / "shift_summary.csv", newline="") as fh:
        return next(csv.DictReader(fh))


@pytest.mark.slow
def test_the_fallback_gets_pp_iac_out_of_the_corridor_deadlock(tmp_path):
    sipp = _summary(tmp_path, "sipp")
    with_fb = _summary(tmp_path, "iac", "planner.name=pp-iac")
    alone = _summary(tmp_path, "alone", "planner.name=pp-iac", "planner.fallback=false")
    assert sipp["tasks_arrived"] == with_fb["tasks_arrived"] == alone["tasks_arrived"] == "2"
    assert with_fb["tasks_completed"] == sipp["tasks_completed"] == "2"
    assert int(with_fb["planner_fallbacks"]) >= 1
    assert (sipp["planner_fallbacks"], alone["planner_fallbacks"]) == ("0", "0")
    assert alone["tasks_completed"] == "0" and int(alone["deadlocks"]) > 1
    assert with_fb["collisions"] == "0"
