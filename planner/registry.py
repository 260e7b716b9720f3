"""The one registry of fleet planner names.

A fleet planner is prioritized planning (:func:`planner.prioritized.prioritized_plan`, the
paper's Algorithm 1) over a single-agent planner, its Best-traj. Every part of the product that
names a planner (the scenario's ``planner.name``, ``agv-des run --planner``, ``agv-des mapf
--planner``, the simulation) reads this table, so a name works everywhere or nowhere.

>>> single_agent("pp-iac")
'iac'
>>> sorted(FLEET_PLANNERS)
['pp-astar', 'pp-iac', 'pp-sipp']
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

from planner.errors import ParameterError

__all__ = ["FLEET_PLANNERS", "FleetPlanner", "single_agent", "uses_colony"]


@dataclass(frozen=True)
class FleetPlanner:
    """A fleet planner: its name, its Best-traj (``single``) and a one-line description."""

    name: str
    single: str
    description: str

    @property
    def colony(self) -> bool:
        """Whether the ant colony's options (ants, iterations, alpha, beta, rho) apply."""
        return self.single == "iac"


FLEET_PLANNERS = MappingProxyType({p.name: p for p in (
    FleetPlanner("pp-iac", "iac", "prioritized planning over the improved ant colony (the paper's)"),
    FleetPlanner("pp-sipp", "sipp", "prioritized planning over SIPP (optimal per agent, fast)"),
    FleetPlanner("pp-astar", "astar", "prioritized planning over space-time A* (slow reference)"),
)})


def _get(name: str) -> FleetPlanner:
    try:
        return FLEET_PLANNERS[name]
    except (KeyError, TypeError):
        raise ParameterError(f"planner: expected one of {', '.join(FLEET_PLANNERS)}, "
                             f"got {name!r}") from None


def single_agent(name: str) -> str:
    """The single-agent planner (``prioritized_plan(planner=...)``) of fleet planner ``name``.

    Raises
    ------
    ParameterError
        ``name`` is not a fleet planner.
    """
    return _get(name).single


def uses_colony(name: str) -> bool:
    """Whether fleet planner ``name`` runs the ant colony (and takes its options)."""
    return _get(name).colony
