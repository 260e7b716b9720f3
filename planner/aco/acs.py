"""Ant Colony System (Dorigo & Gambardella 1997; the paper's Section 3.1, Eq. 3-4).

* Pseudo-random-proportional rule: with probability ``q0`` an ant takes the move that
  maximises ``tau**alpha * eta**beta``, otherwise it samples the usual proportional rule.
* Local update as each ant moves: ``tau = (1 - xi) tau + xi tau0``. The ants of an iteration
  walk one after another, so a later ant sees the local updates of the earlier ones.
* Global update after each iteration, on the moves of the global-best route only:
  ``tau = (1 - rho) tau + rho / L_gb`` (Eq. 3-4).
* ``tau0`` (initial and local-update pheromone) defaults to ``1 / (n_lb * L_lb)``, the
  analogue of ACS's ``1 / (n L_nn)``: L_lb is the octile (Manhattan when 4-connected) distance
  from start to goal and n_lb its number of moves.

Pheromone is on moves. The walk, eta, dead-end handling and route shortening are the
engine's, shared with IAC (:mod:`planner.aco._engine`), so the variants differ only in their
pheromone rules.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

from planner.aco._engine import (UPDATE_ACS, ColonyParams, Pheromone, Rules, _check, _is_real,
                                 solve)
from planner.astar import heuristic as _lower_bound
from planner.grid import Cell, Grid
from planner.path import PathResult

__all__ = ["ACSParams", "acs"]


@dataclass(frozen=True)
class ACSParams(ColonyParams):
    """ACS options: ``q0`` (exploitation probability), ``xi`` (local evaporation), ``tau0``."""

    q0: float = 0.9
    xi: float = 0.1
    tau0: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(_is_real(self.q0) and 0 <= self.q0 <= 1, "q0", "a number in [0, 1]", self.q0)
        _check(_is_real(self.xi) and 0 <= self.xi <= 1, "xi", "a number in [0, 1]", self.xi)
        _check(self.tau0 is None or (_is_real(self.tau0) and self.tau0 > 0), "tau0",
               "a positive number or None", self.tau0)

    def rules(self, lower_bound: float, steps: int) -> Rules:
        tau0 = float(self.tau0) if self.tau0 is not None else \
            1.0 / (max(steps, 1) * max(lower_bound, 1.0))
        return Rules(on_moves=True, init="constant", c=tau0, update=UPDATE_ACS,
                     q0=float(self.q0), xi=float(self.xi), tau0=tau0)


def acs(grid: Grid, start: Cell, goal: Cell, *, connectivity: int = 8,
        corner_cutting: bool = False, seed: object = None, ants: int = 40,
        iterations: int = 200, alpha: float = 1.0, beta: float = 6.0, rho: float = 0.1,
        q0: float = 0.9, xi: float = 0.1, tau0: float | None = None,
        dead_end: Literal["backtrack", "discard"] = "backtrack",
        heuristic: Literal["detour", "octile", "euclidean"] = "detour",
        eta_scale: float = 4.0, shorten: int = 4, patience: int = 0,
        stop_length: float | None = None, pheromone: Pheromone | None = None,
        should_stop: Callable[[], bool] | None = None) -> PathResult:
    """Best route from ``start`` to ``goal`` by ACS (algorithm ``"acs"``).

    Errors, ``seed``, ``pheromone``, ``should_stop``, ``patience`` and ``stop_length`` as
    in :func:`planner.aco.iac`.
    """
    params = ACSParams(ants=ants, iterations=iterations, alpha=alpha, beta=beta, rho=rho,
                       heuristic=heuristic, eta_scale=eta_scale, dead_end=dead_end,
                       shorten=shorten, patience=patience, q0=q0, xi=xi, tau0=tau0)
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    dx, dy = abs(start[0] - goal[0]), abs(start[1] - goal[1])
    steps = max(dx, dy) if connectivity == 8 else dx + dy
    rules = params.rules(_lower_bound(start, goal, connectivity), steps)
    return solve(grid, start, goal, connectivity=connectivity, corner_cutting=corner_cutting,
                 seed=seed, params=params, rules=rules, algorithm="acs", pheromone=pheromone,
                 should_stop=should_stop, stop_length=stop_length)
