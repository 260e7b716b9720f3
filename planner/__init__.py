"""Pure path planning for AGV fleets: grids, A*, SIPP, ant colonies, prioritized planning.

This package imports only the standard library, numpy, networkx and numba. It knows
nothing of SimPy, SUMO, files other than map text, or plots.

The public names (the colonies load on first use; they compile with numba):

- grids: :class:`Grid`, :func:`read_map`, :func:`parse_map`; turning in place:
  :func:`heading`, :func:`turn_cost`, :func:`end_heading` (the planners take
  ``turn_steps``, the steps of a 90 degree turn, and the agent's start ``heading``);
- one agent: :func:`astar`, :func:`sipp`, :func:`spacetime_astar`, the colonies :func:`iac`
  (the paper's improved ant colony), :func:`acs`, :func:`mmas` with :class:`Pheromone`;
- the fleet: :func:`prioritized_plan` (the paper's Algorithm 1) with :class:`Agent`,
  :class:`ReservationTable` and :class:`Plan` (:class:`ColonyCache` keeps the colony's
  state across the calls of a simulation); :func:`improve` and :func:`lns_plan` (anytime
  large neighbourhood search, MAPF-LNS); :func:`validate` (the oracle);
  :data:`FLEET_PLANNERS` (the registry of fleet planner names);
- errors: :class:`PlannerError` and its subclasses.

>>> import planner
>>> grid = planner.Grid.from_strings(["....", ".@@.", "...."])
>>> planner.astar(grid, (0, 0), (3, 2), connectivity=4).length
5.0
>>> agents = [planner.Agent(1, (0, 0), (3, 2), battery=30.0),
...           planner.Agent(2, (3, 0), (0, 2), battery=60.0)]
>>> result = planner.prioritized_plan(grid, agents, connectivity=4)
>>> result.solved, [a for a in result.order]
(True, [1, 2])
>>> planner.validate(grid, result.plans, agents=agents, connectivity=4)

Turning in place: with ``turn_steps=2`` a quarter turn waits two steps at the corner.

>>> plan = planner.sipp(grid, (0, 0), (3, 2), connectivity=4, heading=0, turn_steps=2)
>>> plan.cost, planner.end_heading(plan.cells, 0), planner.turn_cost(0, 1, 2)
(7, 1, 2)
"""

from __future__ import annotations

import importlib

from planner.astar import astar
from planner.errors import (GridError, MapFormatError, NoPathError, ParameterError, PlannerError,
                            PlanningInterrupted)
from planner.grid import Grid, end_heading, heading, parse_map, read_map, turn_cost
from planner.lns import LnsResult, improve, lns_plan
from planner.prioritized import Agent, PPResult, prioritized_plan
from planner.registry import FLEET_PLANNERS
from planner.reservations import Plan, ReservationTable
from planner.sipp import sipp
from planner.spacetime_astar import spacetime_astar
from planner.validate import validate

# Imported here, not lazily: a function named like its module (astar, sipp, validate) must be
# bound before anything imports the submodule, or the module would shadow it. The colonies
# load on first use (their numba engine is the heavy part).
#: public name -> the module that defines it (imported on first use)
_LAZY = {"iac": "planner.aco", "acs": "planner.aco", "mmas": "planner.aco",
         "Pheromone": "planner.aco", "ColonyCache": "planner.pp_iac"}

__all__ = ["Agent", "FLEET_PLANNERS", "Grid", "GridError", "LnsResult", "MapFormatError",
           "NoPathError", "PPResult", "ParameterError", "Plan", "PlannerError",
           "PlanningInterrupted", "ReservationTable", "astar", "end_heading", "heading",
           "improve", "lns_plan", "parse_map", "prioritized_plan", "read_map", "sipp",
           "spacetime_astar", "turn_cost", "validate", *sorted(_LAZY)]


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
