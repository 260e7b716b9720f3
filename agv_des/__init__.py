"""agv-des: shift-long discrete-event simulation of AGV fleets (SimPy + Eclipse SUMO).

What a notebook needs: load a scenario, run a shift, read the result.

>>> import tempfile
>>> import agv_des
>>> scenario = agv_des.load_scenario("scenarios/paper_avoidance.toml")
>>> with tempfile.TemporaryDirectory() as tmp:
...     log = agv_des.run_shift(scenario, hours=0.05, out_dir=tmp)
>>> row = agv_des.summary_row(log)
>>> row["collisions"], row["complete"]
(0, True)

Rooms: :mod:`agv_des.config` (scenario, sites and schedule files), :mod:`agv_des.sim` (the
SimPy world, AGVs, dispatch, traffic, battery), :mod:`agv_des.sumo` (starting SUMO, the
bridge), :mod:`agv_des.sweep` (fleet-size what-ifs), :mod:`agv_des.commands` (the CLI).
"""

from __future__ import annotations

import importlib

from agv_des.errors import AgvDesError, ScenarioError, SimulationError, UsageError

# Loaded on first use: ``import agv_des.config`` (which runs this file first) must not pull
# in SimPy, SUMO or the report writers.
_LAZY = {"Scenario": "agv_des.config", "load_scenario": "agv_des.config",
         "StopRequest": "agv_des.sim", "run_shift": "agv_des.sim", "RunLog": "reports",
         "summary_row": "reports", "write_report": "reports"}


__all__ = [
    "AgvDesError", "RunLog", "Scenario", "ScenarioError", "SimulationError", "StopRequest",
    "UsageError", "load_scenario", "run_shift", "summary_row", "write_report",
]


def __getattr__(name: str) -> object:
    if name == "__version__":  # importlib.metadata costs 60 ms: not on the CLI's start path
        from agv_des.version import package_version

        globals()[name] = value = package_version()
        return value
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'agv_des' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | {"__version__"})
