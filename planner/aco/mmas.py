"""MAX-MIN Ant System (Stützle & Hoos 2000; the paper's Section 3.2, Eq. 5-6).

* Constant initial pheromone ``C``: by default the first estimate of tau_max,
  ``Q / (rho * L_lb)`` with L_lb the octile (Manhattan when 4-connected) distance from start
  to goal, a lower bound of every route, as Stützle & Hoos initialise to tau_max.
* After each iteration all pheromone evaporates and only the iteration-best ant deposits
  ``Q / L`` on its moves (Eq. 5-6, L = the iteration's shortest route; paper's Q = 15).
* Bounds ``[tau_min, tau_max]``: ``tau_max = Q / (rho L_gb)`` from the best-so-far length and
  ``tau_min = tau_max (1 - p_dec) / ((avg - 1) p_dec)``, ``p_dec = p_best ** (1 / n)``, with n
  the number of moves of the best route and avg = k / 2 the mean number of choices
  (Stützle & Hoos' p_best rule, ``pbest = 0.05``).

Pheromone is on moves. The walk, eta, dead-end handling and route shortening are the
engine's, shared with IAC (:mod:`planner.aco._engine`), so the variants differ only in their
pheromone rules.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

from planner.aco._engine import (UPDATE_MMAS, ColonyParams, Pheromone, Rules, _check, _is_real,
                                 solve)
from planner.astar import heuristic as _lower_bound
from planner.grid import Cell, Grid
from planner.path import PathResult

__all__ = ["MMASParams", "mmas"]


@dataclass(frozen=True)
class MMASParams(ColonyParams):
    """MMAS options: ``q`` (Q), ``pbest``, ``c`` (initial pheromone; None = tau_max estimate)."""

    q: float = 15.0
    pbest: float = 0.05
    c: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(_is_real(self.q) and self.q > 0, "q", "a positive number", self.q)
        _check(_is_real(self.pbest) and 0 < self.pbest < 1, "pbest", "a number in (0, 1)",
               self.pbest)
        _check(self.c is None or (_is_real(self.c) and self.c > 0), "c",
               "a positive number or None", self.c)

    def rules(self, lower_bound: float) -> Rules:
        c = float(self.c) if self.c is not None else self.q / (self.rho * max(lower_bound, 1.0))
        return Rules(on_moves=True, init="constant", c=c, update=UPDATE_MMAS, q=float(self.q),
                     pbest=float(self.pbest))


def mmas(grid: Grid, start: Cell, goal: Cell, *, connectivity: int = 8,
         corner_cutting: bool = False, seed: object = None, ants: int = 40,
         iterations: int = 200, alpha: float = 1.0, beta: float = 6.0, rho: float = 0.1,
         q: float = 15.0, pbest: float = 0.05, c: float | None = None,
         dead_end: Literal["backtrack", "discard"] = "backtrack",
         heuristic: Literal["detour", "octile", "euclidean"] = "detour",
         eta_scale: float = 4.0, shorten: int = 4, patience: int = 0,
         stop_length: float | None = None, pheromone: Pheromone | None = None,
        should_stop: Callable[[], bool] | None = None) -> PathResult:
    """Best route from ``start`` to ``goal`` by MMAS (algorithm ``"mmas"``).

    Errors, ``seed``, ``pheromone``, ``should_stop``, ``patience`` and ``stop_length`` as
    in :func:`planner.aco.iac`.
    """
    params = MMASParams(ants=ants, iterations=iterations, alpha=alpha, beta=beta, rho=rho,
                        heuristic=heuristic, eta_scale=eta_scale, dead_end=dead_end,
                        shorten=shorten, patience=patience, q=q, pbest=pbest, c=c)
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    rules = params.rules(_lower_bound(start, goal, connectivity))
    return solve(grid, start, goal, connectivity=connectivity, corner_cutting=corner_cutting,
                 seed=seed, params=params, rules=rules, algorithm="mmas", pheromone=pheromone,
                 should_stop=should_stop, stop_length=stop_length)
