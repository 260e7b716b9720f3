"""Anytime MAPF by large neighbourhood search (MAPF-LNS; Li, Chen, Harabor, Stuckey and
Koenig, "Anytime Multi-Agent Path Finding via Large Neighborhood Search", IJCAI 2021).

Starting from a complete collision-free solution P (prioritized planning,
:mod:`planner.prioritized`), the search repeatedly destroys the paths of a few agents and
re-plans them against everyone else, keeping the result when the sum of costs falls::

    P   <- initial solution;  w_h <- 1 for every heuristic h in H
    until the time limit (or max_iterations, or should_stop()):
        h    <- h in H with probability w_h / sum(w)                 (adaptive LNS)
        A_s  <- N agents chosen by h                                  (destroy)
        old  <- sum of the costs of A_s in P
        P-   <- P without the paths of A_s                            (kept as reservations)
        P+   <- prioritized planning (SIPP) of A_s in a random order against P-   (repair)
        if P+ is complete and soc(P+) < old:  P <- P- + P+           (accept)
        w_h  <- gamma * max(0, old - soc(P+)) / |A_s| + (1 - gamma) * w_h

Symbols: N = ``neighbourhood_size``, H = ``neighbourhoods``, gamma = ``reaction_factor``,
dt = ``dt_steps`` (the safety window of Eq. 2, :mod:`planner.reservations`), the delay of
an agent is its cost minus its lower bound (free-space step distance start -> goal), and
the lower bound of the instance (:attr:`LnsResult.lower_bound`) is their sum.

Neighbourhoods (H, the paper's Section 4):

* ``"agent"`` (agent-based): the agent with the largest delay that is not in the tabu list
  (the list is cleared once every delayed agent is in it) starts the set; random walks in
  space-time from a random step of its path move (or wait) only where its goal could still
  be reached before its current arrival (t + 1 + h(v) < arrival), and every agent whose
  reservation (window dt included) blocks a step of the walk joins the set: these agents are
  in the way of a shorter path. When a walk ends, the next one starts on the path of a
  random member, with that member's bound, until N agents are found or 4 N walks were made.
* ``"intersection"`` (map-based): a random cell of degree >= 3 (four-connected degree, also
  for 8-connected moves); a breadth-first search from it collects the agents whose paths
  (parking included) visit the intersection cells it reaches, nearest first, until N are
  found; from a larger set of the last cell's visitors N are drawn at random. Off when the
  map has no intersection.
* ``"random"``: N agents uniformly at random.

Choices where the paper is vague, or ours:

* acceptance is strict (the sum of costs must fall); a repair stops as soon as its partial
  cost plus the lower bounds of the agents still to re-plan reaches ``old``;
* while A_s is re-planned, each of its agents not re-planned yet holds its start cell at
  its start step (one reserved run), so that with dt >= 1 an earlier re-planned agent keeps
  the window around its departure; an arrived agent stays on its goal for good, and SIPP
  accepts a goal only in its last safe interval, as in prioritized planning;
* turning in place (``turn_steps > 0``): the repairs are SIPP with headings (each agent
  from its ``heading``, :mod:`planner.sipp`), so costs count the turn waits; the delays and
  the lower bound stay the free-space step distances, which ignore turns (still bounds);
* the weight update divides the gain by |A_s| (as the authors' code does) and keeps every
  weight above 1e-9 so that no heuristic is starved for good;
* the reservation table is never rebuilt: a destroy releases the neighbourhood's runs, a
  repair adds the new ones, a rejection restores the old ones;
* the clock (:func:`time.perf_counter`) is read before every single-agent search: a repair
  that meets the deadline is rolled back and the search ends, so one search (bounded by
  ``max_expansions``) is the most the limit can be overrun by.

When the initial prioritized planning fails, there is nothing to improve: :func:`lns_plan`
raises :class:`~planner.errors.PlanningFailed` (LNS2-style repair of a colliding solution is
not implemented). The first call in a process loads the compiled kernels inside its time
limit; :func:`warm_up` does that ahead.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
from numba import njit

from planner.errors import ParameterError, PlanningInterrupted
from planner.grid import Grid, moves
from planner.prioritized import Agent, _check_batch, prioritized_plan
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import _FOUND, _sipp_kernel, turn_args

__all__ = ["LnsResult", "NEIGHBOURHOODS", "improve", "lns_plan", "warm_up"]

#: The destroy heuristics H, by name (module docstring).
NEIGHBOURHOODS: tuple[str, ...] = ("agent", "intersection", "random")

_MIN_WEIGHT = 1e-9


@dataclass(frozen=True)
class LnsResult:
    """The outcome of :func:`improve` (or :func:`lns_plan`).

    ``plans`` holds one collision-free :class:`~planner.reservations.Plan` per agent;
    ``sum_of_costs`` is theirs, ``initial_sum_of_costs`` that of the plans the search started
    from and ``lower_bound`` the sum of the agents' free-space distances. ``iterations``
    counts destroy-and-repair rounds, ``improvements`` the accepted ones; ``uses`` and
    ``gains`` give, per neighbourhood, the rounds it was chosen and the cost it saved.
    ``history`` lists ``(seconds, sum_of_costs)`` at the start and after each improvement
    (the anytime curve); ``seconds`` is the wall time of the call.
    """

    plans: dict[int, Plan]
    sum_of_costs: int
    initial_sum_of_costs: int
    lower_bound: int
    iterations: int = 0
    improvements: int = 0
    seconds: float = 0.0
    uses: dict[str, int] = field(default_factory=dict)
    gains: dict[str, int] = field(default_factory=dict)
    history: tuple[tuple[float, int], ...] = ()
    pp_seconds: float = 0.0

    @property
    def makespan(self) -> int:
        if not self.plans:
            return 0
        return (max(p.end_time for p in self.plans.values())
                - min(p.start_time for p in self.plans.values()))


# -- compiled helpers ---------------------------------------------------------------------
@njit(cache=True)
def _walk(nbr, cnt, lo, hi, ag, dt, own, h, cell, t, arrival, rand, found, n_found):
    """One random walk from ``(cell, t)``: steps (or waits) only where the goal could still
    be reached before ``arrival``; agents whose runs block a step join ``found``. Returns
    the new size of ``found``."""
    k = nbr.shape[1]
    cand = np.empty(k + 1, dtype=np.int64)
    cap = found.shape[0]
    r = 0
    while t + 1 < arrival and n_found < cap and r < rand.shape[0]:
        m = 0
        if t + 1 + h[cell] < arrival:
            cand[m] = cell
            m += 1
        for j in range(k):
            v = nbr[cell, j]
            if v >= 0 and h[v] >= 0 and t + 1 + h[v] < arrival:
                cand[m] = v
                m += 1
        if m == 0:
            break
        pick = int(rand[r] * m)
        r += 1
        cell = cand[min(pick, m - 1)]
        t += 1
        for e in range(cnt[cell]):
            b = ag[cell, e]
            if b == own:
                continue
            w_hi = hi[cell, e]
            if w_hi < FOREVER:
                w_hi += dt
            if lo[cell, e] - dt <= t and t <= w_hi:
                new = True
                for q in range(n_found):
                    if found[q] == b:
                        new = False
                        break
                if new and n_found < cap:
                    found[n_found] = b
                    n_found += 1
    return n_found


def _runs_of(path: np.ndarray, t0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(cells, t_from, t_to)`` of a flat path, waits merged, the last run parked."""
    change = np.flatnonzero(path[1:] != path[:-1]) + 1
    first = np.concatenate(([0], change))
    last = np.concatenate((change - 1, [len(path) - 1]))
    his = (last + t0).astype(np.int64)
    his[-1] = FOREVER
    return path[first].astype(np.int64), (first + t0).astype(np.int64), his


# -- the search ---------------------------------------------------------------------------
class _Search:
    """State of one call of :func:`improve`: paths as flat cell arrays, costs, the table."""

    def __init__(self, grid: Grid, agents: list[Agent], plans: dict[int, Plan], dt_steps: int,
                 connectivity: int, rng: np.random.Generator, max_expansions: int | None,
                 turn_steps: int = 0) -> None:
        self.grid = grid
        self.rng = rng
        self.table = ReservationTable(grid, dt_steps=dt_steps)
        self.nbr, _ = grid.neighbor_table(connectivity)
        self.width = np.int64(grid.width)
        self.dt = np.int64(self.table.dt_steps)
        self.no_avoid = np.zeros(grid.width * grid.height, dtype=np.uint8)
        self.max_expansions = np.int64(FOREVER if max_expansions is None else max_expansions)
        self.ids = np.array([a.id for a in agents], dtype=np.int64)
        self.index = {a.id: i for i, a in enumerate(agents)}
        self.t0 = np.array([a.start_time for a in agents], dtype=np.int64)
        self.turns = [turn_args(turn_steps, a.heading, connectivity) for a in agents]
        self.start = np.array([grid.index(a.start) for a in agents], dtype=np.int64)
        self.goal = np.array([grid.index(a.goal) for a in agents], dtype=np.int64)
        dist = _check_batch(grid, agents, self.table, connectivity)
        self.lb = np.array([dist[a.id] for a in agents], dtype=np.int64)
        # own copies: the table's cache of distance fields holds only 256 goals
        self.h = [self.table.step_distances(a.goal, connectivity) for a in agents]
        for a in agents:
            self.table.reserve(plans[a.id], park=True)   # checks cells and moves
        w = grid.width
        self.paths = [np.array([y * w + x for x, y in plans[a.id].cells], dtype=np.int64)
                      for a in agents]
        self.runs = [_runs_of(p, int(t)) for p, t in zip(self.paths, self.t0)]
        self.cost = np.array([len(p) - 1 for p in self.paths], dtype=np.int64)
        self.out = {a.id: plans[a.id] for a in agents}   # Plan objects, updated on acceptance
        self.tabu: set[int] = set()
        deg = (grid.neighbor_table(4)[0] >= 0).sum(axis=1)   # the paper's 4-connected degree
        free = ~grid.blocked.ravel()
        self.intersections = np.flatnonzero(free & (deg >= 3))
        self.is_intersection = np.zeros(grid.width * grid.height, dtype=bool)
        self.is_intersection[self.intersections] = True

    # table edits: runs are added unchecked (they come from checked plans or from SIPP)
    def _release(self, i: int) -> None:
        self.table.release(int(self.ids[i]), from_time=int(self.t0[i]))

    def _add(self, i: int, runs: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.table._add_runs(int(self.ids[i]), *runs)

    def _hold_start(self, i: int) -> None:
        t = self.t0[i:i + 1]
        self._add(i, (self.start[i:i + 1], t, t))

    # destroy heuristics
    def agent_based(self, size: int) -> list[int]:
        delay = self.cost - self.lb
        open_ = np.flatnonzero(delay > 0)
        if open_.size == 0:
            return []
        free = [i for i in open_.tolist() if i not in self.tabu]
        if not free:
            self.tabu.clear()
            free = open_.tolist()
        seed = max(free, key=lambda i: (delay[i], -i))
        self.tabu.add(seed)
        found = np.empty(size, dtype=np.int64)
        found[0] = self.ids[seed]
        n = 1
        cnt, lo, hi, ag = self.table.arrays()
        a = seed
        for _ in range(4 * size):
            if n >= size:
                break
            path = self.paths[a]
            k = int(self.rng.integers(len(path)))
            arrival = int(self.t0[a]) + int(self.cost[a])
            rand = self.rng.random(len(path))
            n = _walk(self.nbr, cnt, lo, hi, ag, self.dt, self.ids[a], self.h[a],
                      np.int64(path[k]), np.int64(self.t0[a] + k), np.int64(arrival), rand,
                      found, np.int64(n))
            a = self.index[int(found[int(self.rng.integers(n))])]
        return [self.index[int(x)] for x in found[:n]]

    def intersection(self, size: int) -> list[int]:
        if self.intersections.size == 0:
            return []
        v = int(self.intersections[int(self.rng.integers(self.intersections.size))])
        cnt, _, _, ag = self.table.arrays()
        chosen: dict[int, None] = {}
        seen = {v}
        queue = deque([v])
        while queue and len(chosen) < size:
            u = queue.popleft()
            if self.is_intersection[u]:
                visitors = [self.index[int(x)] for x in dict.fromkeys(ag[u, :cnt[u]].tolist())]
                visitors = [i for i in visitors if i not in chosen]
                room = size - len(chosen)
                if len(visitors) > room:
                    pick = self.rng.choice(len(visitors), size=room, replace=False)
                    visitors = [visitors[j] for j in sorted(pick.tolist())]
                chosen.update(dict.fromkeys(visitors))
            for w in self.nbr[u].tolist():
                if w >= 0 and w not in seen:
                    seen.add(w)
                    queue.append(w)
        return list(chosen)

    def random(self, size: int) -> list[int]:
        return self.rng.choice(len(self.ids), size=size, replace=False).tolist()

    # repair
    def repair(self, group: list[int], deadline: float) -> int | None:
        """Re-plan ``group`` by PP in a random order; keep it and return the gain when the
        sum of costs falls, else restore the old paths and return ``None``.
        Raises ``TimeoutError`` (after restoring) when the deadline passes."""
        old = int(self.cost[group].sum())
        rest = int(self.lb[group].sum())
        if rest >= old:
            return None          # everyone already on a shortest path
        for i in group:
            self._release(i)
            self._hold_start(i)
        new: dict[int, np.ndarray] = {}
        partial = 0
        ok = True
        timeout = False
        for i in self.rng.permutation(group).tolist():
            if time.perf_counter() > deadline:
                ok, timeout = False, True
                break
            self._release(i)      # its start-cell hold
            cnt, lo, hi, ag = self.table.arrays()
            status, path, _ = _sipp_kernel(
                self.nbr, self.width, cnt, lo, hi, ag, self.dt, self.ids[i], self.no_avoid,
                self.h[i], self.start[i], self.goal[i], self.t0[i], self.max_expansions,
                *self.turns[i])
            if status != _FOUND:
                ok = False
                break
            partial += len(path) - 1
            rest -= int(self.lb[i])
            new[i] = path
            self._add(i, _runs_of(path, int(self.t0[i])))
            if partial + rest >= old:
                ok = False
                break
        if ok:
            for i, path in new.items():
                self.paths[i] = path
                self.runs[i] = _runs_of(path, int(self.t0[i]))
                self.cost[i] = len(path) - 1
                self.out[int(self.ids[i])] = self._plan(i)
            return old - partial
        for i in group:
            self._release(i)
            self._add(i, self.runs[i])
        if timeout:
            raise TimeoutError
        return None

    def _plan(self, i: int) -> Plan:
        p, w = self.paths[i], self.grid.width
        cells = tuple(zip((p % w).tolist(), (p // w).tolist()))
        return Plan(int(self.ids[i]), int(self.t0[i]), cells)


def _as_plan_map(plans: Mapping[int, Plan] | Iterable[Plan],
                 agents: list[Agent]) -> dict[int, Plan]:
    items = list(plans.values()) if isinstance(plans, Mapping) else list(plans)
    by_id: dict[int, Plan] = {}
    for p in items:
        if not isinstance(p, Plan):
            raise ParameterError(f"plans: expected planner.reservations.Plan objects, got "
                                 f"{type(p).__name__}")
        if p.agent_id in by_id:
            raise ParameterError(f"plans: two plans for agent {p.agent_id}")
        by_id[p.agent_id] = p
    ids = {a.id for a in agents}
    extra = sorted(set(by_id) - ids)
    if extra:
        raise ParameterError(f"plans: agent {extra[0]} has a plan but is not in agents")
    for a in agents:
        p = by_id.get(a.id)
        if p is None:
            raise ParameterError(f"plans: agent {a.id} has no plan")
        if p.start_time != a.start_time or p.start != a.start:
            raise ParameterError(f"plans: agent {a.id}: the plan starts at {p.start} at "
                                 f"t={p.start_time}, expected {a.start} at t={a.start_time}")
        if p.goal != a.goal:
            raise ParameterError(f"plans: agent {a.id}: the plan ends at {p.goal}, expected "
                                 f"the goal {a.goal}")
    return by_id


def _check_options(time_limit: object, neighbourhood_size: object, neighbourhoods: object,
                   max_iterations: object, reaction_factor: object, should_stop: object,
                   max_expansions: object) -> tuple[str, ...]:
    if (isinstance(time_limit, bool) or not isinstance(time_limit, (int, float))
            or not math.isfinite(time_limit) or time_limit <= 0):
        raise ParameterError(f"time_limit: expected a positive number of seconds, got "
                             f"{time_limit!r}")
    if (isinstance(neighbourhood_size, bool)
            or not isinstance(neighbourhood_size, (int, np.integer)) or neighbourhood_size < 1):
        raise ParameterError(f"neighbourhood_size: expected a positive integer, got "
                             f"{neighbourhood_size!r}")
    if isinstance(neighbourhoods, str):
        neighbourhoods = (neighbourhoods,)
    try:
        hs = tuple(neighbourhoods)  # type: ignore[arg-type]
    except TypeError:
        raise ParameterError(f"neighbourhoods: expected names from {', '.join(NEIGHBOURHOODS)}, "
                             f"got {neighbourhoods!r}") from None
    bad = [h for h in hs if h not in NEIGHBOURHOODS]
    if not hs or bad or len(set(hs)) != len(hs):
        raise ParameterError(f"neighbourhoods: expected distinct names from "
                             f"{', '.join(NEIGHBOURHOODS)}, got {neighbourhoods!r}")
    if max_iterations is not None and (isinstance(max_iterations, bool) or not isinstance(
            max_iterations, (int, np.integer)) or max_iterations < 0):
        raise ParameterError(f"max_iterations: expected a non-negative integer or None, got "
                             f"{max_iterations!r}")
    if (isinstance(reaction_factor, bool) or not isinstance(reaction_factor, (int, float))
            or not 0 <= reaction_factor <= 1):
        raise ParameterError(f"reaction_factor: expected a number in [0, 1], got "
                             f"{reaction_factor!r}")
    if should_stop is not None and not callable(should_stop):
        raise ParameterError(f"should_stop: expected a callable or None, got {should_stop!r}")
    if max_expansions is not None and (isinstance(max_expansions, bool) or not isinstance(
            max_expansions, (int, np.integer)) or max_expansions < 1):
        raise ParameterError(f"max_expansions: expected a positive integer or None, got "
                             f"{max_expansions!r}")
    return hs


def improve(grid: Grid, agents: Sequence[Agent], plans: Mapping[int, Plan] | Iterable[Plan], *,
            time_limit: float, neighbourhood_size: int = 8,
            neighbourhoods: Sequence[str] = NEIGHBOURHOODS, seed: object = None,
            dt_steps: int = 0, connectivity: int = 4, max_iterations: int | None = None,
            reaction_factor: float = 0.01, max_expansions: int | None = None,
            should_stop: Callable[[], bool] | None = None, turn_steps: int = 0) -> LnsResult:
    """Lower the sum of costs of collision-free ``plans`` by MAPF-LNS (module docstring).

    Parameters
    ----------
    grid, agents : the instance (:class:`planner.prioritized.Agent`; ``battery`` is unused).
    plans : one :class:`~planner.reservations.Plan` per agent, collision-free under
        ``dt_steps`` and ``connectivity`` (as :func:`planner.prioritized.prioritized_plan`
        returns them); they are trusted, only their ends, cells and moves are checked.
    time_limit : seconds of wall time for the whole call, honoured to within one
        single-agent search.
    neighbourhood_size : N, the agents destroyed per round (fewer when there are fewer).
    neighbourhoods : the heuristics H to choose from adaptively (:data:`NEIGHBOURHOODS`).
    seed : anything :func:`numpy.random.default_rng` takes. With ``max_iterations`` reached
        before the time limit, the same seed gives the same result.
    dt_steps, connectivity : the conflict model, as for prioritized planning.
    max_iterations : stop after that many rounds (None: only the clock stops the search).
    reaction_factor : gamma of the weight update, in [0, 1] (0 keeps the choice uniform).
    max_expansions : bound on one single-agent SIPP search (None: none).
    should_stop : called before every round; when it returns True the search stops with
        :class:`~planner.errors.PlanningInterrupted`, whose ``result`` is the current
        :class:`LnsResult`.
    turn_steps : the steps of a 90 degree turn in place (:func:`planner.grid.turn_cost`);
        the repairs plan each agent from its ``heading`` with the turns as waits (SIPP with
        headings). 0, the default: omnidirectional. The lower bound ignores turns.

    Returns
    -------
    LnsResult : never worse than ``plans``; each of its plans is the given one or a
        re-planned one.

    Raises
    ------
    ParameterError : an option out of range, a missing or mismatched plan.
    GridError, NoPathError : an agent's start or goal is blocked, or not connected.
    PlanningInterrupted : ``should_stop()`` returned True.

    Examples
    --------
    >>> from planner.grid import Grid
    >>> from planner.prioritized import prioritized_plan
    >>> g = Grid.from_strings([".......", "...@.@.", ".@.@..@"])
    >>> agents = [Agent(1, (2, 2), (6, 0)), Agent(2, (4, 0), (1, 0))]
    >>> pp = prioritized_plan(g, agents, priority="distance", restarts=10, seed=0)
    >>> r = improve(g, agents, pp.plans, time_limit=0.5, seed=0)
    >>> r.sum_of_costs <= r.initial_sum_of_costs
    True
    """
    t_begin = time.perf_counter()
    hs = _check_options(time_limit, neighbourhood_size, neighbourhoods, max_iterations,
                        reaction_factor, should_stop, max_expansions)
    if not isinstance(grid, Grid):
        raise ParameterError(f"grid: expected a planner.grid.Grid, got {type(grid).__name__}")
    moves(connectivity)
    agents = list(agents)
    for a in agents:
        if not isinstance(a, Agent):
            raise ParameterError(f"agents: expected planner.prioritized.Agent, got "
                                 f"{type(a).__name__}")
    given = _as_plan_map(plans, agents)
    deadline = t_begin + float(time_limit)
    search = _Search(grid, agents, given, dt_steps, connectivity,
                     np.random.default_rng(seed), max_expansions,  # type: ignore[arg-type]
                     turn_steps)
    initial = int(search.cost.sum())
    lower = int(search.lb.sum())
    size = min(int(neighbourhood_size), len(agents))
    if "intersection" in hs and search.intersections.size == 0:
        hs = tuple(h for h in hs if h != "intersection") or ("random",)
    weights = np.ones(len(hs))
    uses = {h: 0 for h in hs}
    gains = {h: 0 for h in hs}
    history = [(time.perf_counter() - t_begin, initial)]
    iterations = improvements = 0
    soc = initial

    def result() -> LnsResult:
        return LnsResult(dict(search.out), soc, initial, lower, iterations, improvements,
                         time.perf_counter() - t_begin, dict(uses), dict(gains), tuple(history))

    while size > 0 and soc > lower:
        if max_iterations is not None and iterations >= max_iterations:
            break
        if time.perf_counter() > deadline:
            break
        if should_stop is not None and should_stop():
            raise PlanningInterrupted(f"LNS interrupted by a stop request after {iterations} "
                                      f"iterations", result=result())
        j = int(search.rng.choice(len(hs), p=weights / weights.sum())) if len(hs) > 1 else 0
        h = hs[j]
        group = getattr(search, {"agent": "agent_based"}.get(h, h))(size)
        try:
            gain = search.repair(group, deadline) if group else None
        except TimeoutError:
            break
        iterations += 1
        uses[h] += 1
        if gain:
            soc -= gain
            gains[h] += gain
            improvements += 1
            history.append((time.perf_counter() - t_begin, soc))
        weights[j] = max(_MIN_WEIGHT, reaction_factor * (gain or 0) / max(len(group), 1)
                         + (1 - reaction_factor) * weights[j])
    return result()


def lns_plan(grid: Grid, agents: Sequence[Agent], *, time_limit: float, dt_steps: int = 0,
             connectivity: int = 4, priority: str = "distance", restarts: int = 100,
             seed: int | None = None, neighbourhood_size: int = 8,
             neighbourhoods: Sequence[str] = NEIGHBOURHOODS, max_iterations: int | None = None,
             reaction_factor: float = 0.01,
             should_stop: Callable[[], bool] | None = None, turn_steps: int = 0) -> LnsResult:
    """Prioritized planning (SIPP) followed by :func:`improve` within one ``time_limit``.

    PP gets the whole limit (``priority`` and ``restarts`` as in
    :func:`planner.prioritized.prioritized_plan`, on a fresh table with ``dt_steps``); LNS
    gets what remains. ``seed`` seeds both through child streams; ``turn_steps`` goes to
    both. The result's ``initial_sum_of_costs`` is PP's and ``pp_seconds`` its time;
    ``seconds`` covers both.

    Raises :class:`~planner.errors.PlanningFailed` when PP finds no solution (LNS needs one to
    start from), :class:`~planner.errors.PlanningInterrupted` on a stop request, and the
    input errors of both functions.

    >>> from planner.grid import Grid
    >>> g = Grid.from_strings([".......", "...@.@.", ".@.@..@"])
    >>> r = lns_plan(g, [Agent(1, (2, 2), (6, 0)), Agent(2, (4, 0), (1, 0))], time_limit=0.5)
    >>> r.sum_of_costs, r.lower_bound
    (10, 9)
    """
    t_begin = time.perf_counter()
    _check_options(time_limit, neighbourhood_size, neighbourhoods, max_iterations,
                   reaction_factor, should_stop, None)
    pp_seed, lns_seed = np.random.SeedSequence(seed).spawn(2)
    table = ReservationTable(grid, dt_steps=dt_steps)
    pp = prioritized_plan(grid, agents, reservations=table, connectivity=connectivity,
                          priority=priority, restarts=restarts,
                          seed=pp_seed,  # type: ignore[arg-type]
                          time_limit=time_limit, commit=False, should_stop=should_stop,
                          turn_steps=turn_steps)
    pp.raise_for_failure()
    left = time_limit - (time.perf_counter() - t_begin)
    if left <= 0:
        soc = pp.sum_of_costs
        lb = int(sum(int(table.step_distances(a.goal, connectivity)[grid.index(a.start)])
                     for a in agents))
        seconds = time.perf_counter() - t_begin
        return LnsResult(dict(pp.plans), soc, soc, lb, history=((seconds, soc),),
                         seconds=seconds, pp_seconds=pp.seconds)
    res = improve(grid, agents, pp.plans, time_limit=left, neighbourhood_size=neighbourhood_size,
                  neighbourhoods=neighbourhoods, seed=lns_seed, dt_steps=dt_steps,
                  connectivity=connectivity, max_iterations=max_iterations,
                  reaction_factor=reaction_factor, should_stop=should_stop,
                  turn_steps=turn_steps)
    shift = pp.seconds
    return LnsResult(res.plans, res.sum_of_costs, res.initial_sum_of_costs, res.lower_bound,
                     res.iterations, res.improvements, time.perf_counter() - t_begin, res.uses,
                     res.gains, tuple((s + shift, c) for s, c in res.history), pp.seconds)


def warm_up() -> None:
    """Load the compiled kernels (numba's on-disk cache; compiled on a cold cache) now.

    The first call in a process otherwise pays this inside its time limit (about 0.1-0.5 s
    from the cache). Benchmarks and tests call it before timing.
    """
    grid = Grid.from_strings(["...", "...", "..."])
    agents = [Agent(1, (0, 1), (2, 1)), Agent(2, (1, 1), (1, 0))]
    pp = prioritized_plan(grid, agents, priority="given", commit=False)
    improve(grid, agents, pp.plans, time_limit=60, max_iterations=2, seed=0,
            neighbourhoods=("agent",))
