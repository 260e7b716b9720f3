"""IAC, the paper's improved ant colony (Section 3.3, Algorithm 2, Eq. 7-10), in two readings.

The paper's rules (symbols as in the paper):

* Eq. 7, random initial pheromone ``tau(0) = c * rand()``.
* Eq. 8-9, fitness-based update without Q: ``tau = (1 - rho) tau + m (L_max - l) / l``, with
  L_max the longest route of the iteration and l the route of the depositing ant.
* Bounds: after the update, tau is clamped into ``[tau_min, tau_max]``.
* Eq. 10, mutation of randomly chosen positions: ``tau' = |tau + (tau - tau_min) g|``,
  ``g ~ N(0, 1)``; ``mutation`` is the fraction of all positions drawn (with replacement)
  each iteration.

:func:`iac_paper` is Eq. 7-10 exactly as written: pheromone on map locations (cells); every
ant that reached the goal deposits ``m (L_max - l) / l`` on the cells of its route; the
mutated values are not clamped again (Algorithm 2 clamps, then mutates). Where the paper is
silent it takes the classic reading: eta = 1 / (octile distance to the goal), ants in a dead
end die, no route shortening. As written it stalls: when the arrived ants have similar
lengths, or only one arrives, ``L_max - l`` is about zero, the deposit vanishes and the
random initial pheromone, not the routes found, steers the ants.

:func:`iac` (the product default) keeps every idea of the paper (random initial pheromone,
bounds, the fitness-relative deposit without Q, Gaussian mutation) and fixes what breaks it.
Each deviation is an option; ``benchmarks/table1.py`` measures each by turning it off:

1. ``placement="moves"``: pheromone on moves (tau_ij on the edge i->j, as ACS and MMAS have
   it), not on cells: a cell's pheromone cannot say which way to leave the cell, so a cell
   shared by a good and a bad route misleads.
2. ``deposit="best"``: only the iteration-best ant deposits ``m (L_max - l) / l`` (as MMAS
   deposits Q / L), not every arrived ant, which reinforces mediocre routes too.
3. ``lmax_floor=0.5``: L_max is raised to at least ``(1 + lmax_floor) l``, so the best
   route's deposit never falls below ``m * lmax_floor`` when the colony agrees or a single
   ant arrives (with ``dead_end="discard"``). With backtracking ants the iteration's worst
   route is long enough that the floor rarely binds: no measurable effect on the benchmark
   maps, kept as insurance.
4. ``reclamp=True``: a mutated value is clamped into the bounds again, so Eq. 10 cannot lift
   an entry far above tau_max and freeze a route (a small effect, within the noise).
5. ``restart=50``: after 50 iterations without a shorter route the pheromone is drawn afresh
   by Eq. 7 (the best-so-far route is kept). A random initial pheromone commits the colony
   early to whatever region it favours; a redraw gives it another independent start, as
   MMAS's trail re-initialisation does (Stützle & Hoos 2000).
6. The engine's choices shared with ACS and MMAS (:mod:`planner.aco._engine`): backtracking
   ants, the detour heuristic and route shortening of the 4 best routes per iteration.

Constants the paper does not give (shared by both readings, so that only the rules differ):
``m = 1``, ``tau_max = m / rho`` (the level a deposit of m per iteration sustains),
``tau_min = tau_max / 500``, ``c = tau_max`` and ``mutation = 0.01``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

from planner.aco._engine import (UPDATE_IAC, ColonyParams, Pheromone, Rules, _check, _is_int,
                                 _is_real, solve)
from planner.grid import Cell, Grid
from planner.path import PathResult

__all__ = ["IACParams", "PAPER", "iac", "iac_paper"]

#: tau_max / tau_min when tau_min is not given.
TAU_RATIO = 500.0


@dataclass(frozen=True)
class IACParams(ColonyParams):
    """IAC options; ``None`` for ``c``, ``tau_min``, ``tau_max`` means the default above."""

    m: float = 1.0
    c: float | None = None
    tau_min: float | None = None
    tau_max: float | None = None
    mutation: float = 0.01
    placement: Literal["moves", "cells"] = "moves"
    deposit: Literal["best", "all"] = "best"
    lmax_floor: float = 0.5
    reclamp: bool = True
    restart: int = 50

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(_is_real(self.m) and self.m > 0, "m", "a positive number", self.m)
        for name in ("c", "tau_min", "tau_max"):
            v = getattr(self, name)
            _check(v is None or (_is_real(v) and v > 0), name, "a positive number or None", v)
        lo, hi = self.bounds
        _check(lo <= hi, "tau_min", f"a number <= tau_max ({hi:g})", lo)
        _check(_is_real(self.mutation) and 0 <= self.mutation <= 1, "mutation",
               "a fraction in [0, 1]", self.mutation)
        _check(self.placement in ("moves", "cells"), "placement", "'moves' or 'cells'",
               self.placement)
        _check(self.deposit in ("best", "all"), "deposit", "'best' or 'all'", self.deposit)
        _check(_is_real(self.lmax_floor) and self.lmax_floor >= 0, "lmax_floor",
               "a number >= 0", self.lmax_floor)
        _check(isinstance(self.reclamp, bool), "reclamp", "True or False", self.reclamp)
        _check(_is_int(self.restart) and self.restart >= 0, "restart",
               "an integer >= 0 (0 = never)", self.restart)

    @property
    def bounds(self) -> tuple[float, float]:
        """``(tau_min, tau_max)`` with the defaults resolved."""
        hi = float(self.tau_max) if self.tau_max is not None else float(self.m) / float(self.rho)
        lo = float(self.tau_min) if self.tau_min is not None else hi / TAU_RATIO
        return lo, hi

    def rules(self) -> Rules:
        lo, hi = self.bounds
        return Rules(on_moves=self.placement == "moves", init="uniform",
                     c=float(self.c) if self.c is not None else hi, update=UPDATE_IAC,
                     m=float(self.m), deposit_all=self.deposit == "all",
                     lmax_floor=float(self.lmax_floor), tau_min=lo, tau_max=hi,
                     mutation=float(self.mutation), reclamp=self.reclamp,
                     restart=int(self.restart))


#: The options that turn :func:`iac` into the paper's rules as written (:func:`iac_paper`).
PAPER = dict(placement="cells", deposit="all", lmax_floor=0.0, reclamp=False, restart=0,
             dead_end="discard", heuristic="octile", shorten=0)


def iac(grid: Grid, start: Cell, goal: Cell, *, connectivity: int = 8,
        corner_cutting: bool = False, seed: object = None, ants: int = 40,
        iterations: int = 200, alpha: float = 1.0, beta: float = 6.0, rho: float = 0.1,
        m: float = 1.0, c: float | None = None, tau_min: float | None = None,
        tau_max: float | None = None, mutation: float = 0.01,
        placement: Literal["moves", "cells"] = "moves", deposit: Literal["best", "all"] = "best",
        lmax_floor: float = 0.5, reclamp: bool = True, restart: int = 50,
        dead_end: Literal["backtrack", "discard"] = "backtrack",
        heuristic: Literal["detour", "octile", "euclidean"] = "detour", eta_scale: float = 4.0,
        shorten: int = 4, patience: int = 0, stop_length: float | None = None,
        pheromone: Pheromone | None = None,
        should_stop: Callable[[], bool] | None = None) -> PathResult:
    """Shortest route the IAC colony finds from ``start`` to ``goal`` (algorithm ``"iac"``).

    ``seed``: anything :func:`numpy.random.default_rng` takes. ``pheromone``: a
    :class:`~planner.aco.Pheromone` to warm-start from and store into. ``should_stop``: a
    callable asked between chunks of iterations (at least every 0.1 s or so of colony
    work); when it returns True the call raises :class:`~planner.errors.PlanningInterrupted`
    (the result is the same as without it otherwise). ``patience`` (> 0) stops the colony
    after that many iterations without a shorter route; ``stop_length`` stops it once the
    best route is at most that long (e.g. the A* length, which no route beats). Raises
    :class:`~planner.errors.GridError` for a blocked or outside endpoint,
    :class:`~planner.errors.ParameterError` for an option out of range and
    :class:`~planner.errors.NoPathError` when the goal is unreachable.

    Returns
    -------
    PathResult
        ``cells``, ``length`` (cells; diagonal sqrt 2), ``history_best``, ``converged_at``.

    Raises
    ------
    GridError, ParameterError, NoPathError, PlanningInterrupted
        As above.

    Examples
    --------
    >>> from planner import Grid
    >>> grid = Grid.from_strings([".....", ".@@@.", "....."])
    >>> r = iac(grid, (0, 0), (4, 2), connectivity=4, seed=1, ants=10, iterations=20)
    >>> r.length, r.cells[0], r.cells[-1]
    (6.0, (0, 0), (4, 2))
    """
    params = IACParams(ants=ants, iterations=iterations, alpha=alpha, beta=beta, rho=rho,
                       heuristic=heuristic, eta_scale=eta_scale, dead_end=dead_end,
                       shorten=shorten, patience=patience, m=m, c=c, tau_min=tau_min,
                       tau_max=tau_max, mutation=mutation, placement=placement, deposit=deposit,
                       lmax_floor=lmax_floor, reclamp=reclamp, restart=restart)
    return solve(grid, start, goal, connectivity=connectivity, corner_cutting=corner_cutting,
                 seed=seed, params=params, rules=params.rules(), algorithm="iac",
                 pheromone=pheromone, should_stop=should_stop, stop_length=stop_length)


def iac_paper(grid: Grid, start: Cell, goal: Cell, *, connectivity: int = 8,
              corner_cutting: bool = False, seed: object = None, ants: int = 40,
              iterations: int = 200, alpha: float = 1.0, beta: float = 6.0, rho: float = 0.1,
              m: float = 1.0, c: float | None = None, tau_min: float | None = None,
              tau_max: float | None = None, mutation: float = 0.01,
              pheromone: Pheromone | None = None,
        should_stop: Callable[[], bool] | None = None) -> PathResult:
    """IAC with Eq. 7-10 exactly as written (algorithm ``"iac-paper"``); see :func:`iac`."""
    params = IACParams(ants=ants, iterations=iterations, alpha=alpha, beta=beta, rho=rho,
                       m=m, c=c, tau_min=tau_min, tau_max=tau_max, mutation=mutation, **PAPER)
    return solve(grid, start, goal, connectivity=connectivity, corner_cutting=corner_cutting,
                 seed=seed, params=params, rules=params.rules(), algorithm="iac-paper",
                 pheromone=pheromone, should_stop=should_stop)
