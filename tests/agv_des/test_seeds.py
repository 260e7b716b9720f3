"""Run seeds are 0 to 2**63 - 1; SUMO takes 31 bits: its seed is derived, the run's kept."""

from __future__ import annotations

import csv
import pathlib

import pytest

from agv_des.cli import main
from agv_des.sumo.bridge import SUMO_MAX_SEED, sumo_seed

SCEN = pathlib.Path(__file__).resolve().parents[2] / "scenarios"


def test_seeds_sumo_takes_are_passed_unchanged():
    # the golden outputs were made with SUMO seed = run seed
    for seed in (0, 1, 42, 2**31 - 2, SUMO_MAX_SEED):
        assert sumo_seed(seed) == seed


def test_larger_seeds_map_into_sumos_range_deterministically():
    big = [2**31, 2**31 + 1, 2**32, 2**62, 2**63 - 1]
    derived = [sumo_seed(s) for s in big]
    assert all(0 <= d <= SUMO_MAX_SEED for d in derived)
    assert derived == [sumo_seed(s) for s in big]       # the same every time
    assert len(set(derived)) == len(derived)           # not simply modulo: 2**31 is not 0
    with pytest.raises(ValueError):
        sumo_seed(-1)


def test_a_run_with_seed_2_to_the_31_completes_and_keeps_its_seed(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", str(SCEN / "paper_avoidance.toml"), "--seed", str(2**31),
                 "--hours", "0.01", "--out", str(out)]) == 0, capsys.readouterr().err
    with open(out / "shift_summary.csv", newline="") as fh:
        row = next(csv.DictReader(fh))
    assert row["seed"] == str(2**31) and row["complete"] == "true"
