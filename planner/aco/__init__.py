"""The ant-colony family: ACS, MMAS and the paper's IAC over one compiled engine.

Every variant has the same signature shape::

    r = iac(grid, start, goal, *, connectivity=8, corner_cutting=False, seed=None, ants=40,
            iterations=200, alpha=1.0, beta=6.0, rho=0.1, <variant options>, pheromone=None)

and returns a :class:`planner.path.PathResult`. Shared choices (walk, eta, pheromone
placement, dead ends, fallback, RNG, warm start) are documented in :mod:`planner.aco._engine`,
each variant's rules in its module.
"""

from planner.aco._engine import ColonyParams, Pheromone, warm_up
from planner.aco.acs import ACSParams, acs
from planner.aco.iac import IACParams, iac, iac_paper
from planner.aco.mmas import MMASParams, mmas

__all__ = ["ALGORITHMS", "ACSParams", "ColonyParams", "IACParams", "MMASParams", "Pheromone",
           "acs", "iac", "iac_paper", "mmas", "warm_up"]

#: The variants by their command-line names.
ALGORITHMS = {"acs": acs, "mmas": mmas, "iac": iac, "iac-paper": iac_paper}
