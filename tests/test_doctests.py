"""The examples in the public docstrings run (networkx style: one example per public name)."""

from __future__ import annotations

import doctest
import importlib
import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
MODULES = ["agv_des", "agv_des.config.loader", "agv_des.sim.shift", "agv_des.version",
           "planner", "planner.pp_iac", "planner.registry", "planner.astar", "planner.sipp",
           "planner.spacetime_astar", "planner.validate", "agv_des.sim.stop", "reports.shift",
           "reports.report", "planner.prioritized", "planner.aco.iac", "planner.lns",
           "planner.grid", "agv_des.sim.traffic"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples name scenarios/... relative to the repository
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             report=True)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
