"""Scenario files: the TOML format of ``scenarios/README.md``, validated and frozen.

Rooms: :mod:`~agv_des.config.checks` (value checks, the spec base), :mod:`~agv_des.config.specs`
(one frozen dataclass per TOML table), :mod:`~agv_des.config.scenario` (the :class:`Scenario`
and its hash), :mod:`~agv_des.config.loader` (scenario files), :mod:`~agv_des.config.sites`
(sites files, the one loader ``run`` and ``net`` share), :mod:`~agv_des.config.schedule`
(schedule CSV files), :mod:`~agv_des.config.overrides` (``KEY=VALUE``) and
:mod:`~agv_des.config.tomlpos` (line numbers of TOML keys). Nothing here imports SimPy or SUMO.
"""

from agv_des.config.checks import FrozenMap, InvalidField
from agv_des.config.loader import check_simulable, load_scenario, parse_scenario
from agv_des.config.overrides import parse_param
from agv_des.config.scenario import Scenario
from agv_des.config.sites import load_sites
from agv_des.config.specs import (DISPATCH_RULES, PARK_RULES, PLANNERS, BreakdownSpec,
                                  ChargerSpec, ExecutionSpec, FleetSpec, FlowSpec, LayoutSpec, PlannerSpec,
                                  PolicySpec, ScheduledTask, ShiftSpec, SumoSpec, TaskSpec,
                                  UniformSoc, schema_keys)

__all__ = [
    "BreakdownSpec", "ChargerSpec", "DISPATCH_RULES", "ExecutionSpec", "FleetSpec", "FlowSpec",
    "FrozenMap",
    "InvalidField", "LayoutSpec", "check_simulable", "PARK_RULES", "PLANNERS", "PlannerSpec", "PolicySpec",
    "Scenario", "ScheduledTask", "ShiftSpec", "SumoSpec", "TaskSpec", "UniformSoc",
    "load_scenario", "load_sites", "parse_param", "parse_scenario", "schema_keys",
]
