"""Prioritized planning of an AGV fleet: Algorithm 1 of the seed paper (revised PP, Cap et al.).

::

    Delta <- {}                                   (the ReservationTable)
    for i = 1..n in priority order:
        S  <- union of the start cells of agents j > i
        pi <- Best-traj(W \\ S, Delta)              (sipp | astar | iac)
        if pi is empty: report failure and stop   (PPResult.failed_agent, .reason)
        Delta <- Delta + R_i(pi)                  (Eq. 1, with the window dt of Eq. 2)

The priority order is :mod:`planner.priority` (battery, lowest first, by default; ``urgent``
agents first). Avoiding the start cells of lower-priority agents (``avoid_starts``, on by
default) is what makes the revised algorithm complete on well-formed infrastructures: an
agent that has not been planned yet still stands on its start. An arrived agent parks on its
goal until it is re-planned, so the single-agent planners accept a goal only where the agent
can stay for good.

A batch either succeeds for every agent or reports the agent that could not be planned and
why; it never returns a partial plan. With ``restarts > 0`` a failed batch is retried with
another priority order, at most ``restarts`` times, each retry counted in
:attr:`PPResult.restarts`. The next order is derived from the failure: when the start cells
of lower-priority agents cut the failed agent off from its goal (checked for the whole order
before any search), those agents move just ahead of it; when the traffic of higher-priority
agents stops it, it moves to the top; an order already tried is replaced by a random one
(the random restarts of the PP baselines of MAPF-LNS2). Urgent agents always keep the lead.
Restarts are off by default because they break the battery order the paper requires.
In classic PP (``avoid_starts=False``) the restarts stop when the agent that failed was the
first of its order: agents not yet planned are no obstacles there, so it saw the least
traffic any order can give it, and every other order only adds plans in its way. A complete
planner (SIPP, A*) then fails in every order, and the restarts stop at once; the colony is
not complete (its route may not fit between the traffic where another would), so it gets
:data:`HOPELESS_COLONY` such failures. Measured on a jammed 1000-AGV floor (10 simulated
minutes, pp-iac, deadlock resolutions with 20 restarts): the failed resolutions planned for
165 s; stopping at the first such failure, 53 s, but 84 deadlocks were resolved instead of
107 (the colony had found a route in later restarts); with three, 75 s and 119 resolved.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from numba import njit

from planner.errors import NoPathError, ParameterError, PlanningFailed, PlanningInterrupted
from planner.grid import Cell, Grid, _check_heading, _check_turn_steps, moves
from planner.priority import PRIORITIES, priority_order
from planner.reservations import Plan, ReservationTable
from planner.sipp import sipp
from planner.spacetime_astar import spacetime_astar

if TYPE_CHECKING:
    from planner.pp_iac import ColonyCache

__all__ = ["Agent", "HOPELESS_COLONY", "PLANNERS", "PPResult", "Plan", "prioritized_plan"]

log = logging.getLogger(__name__)

#: classic PP with the colony: how often the first-planned agent may fail before the
#: restarts stop (module docstring)
HOPELESS_COLONY = 3

#: Single-agent planners usable as Best-traj, by name.
PLANNERS: tuple[str, ...] = ("sipp", "astar", "iac")

_OPTIONS = {
    "sipp": frozenset({"max_expansions"}),
    "astar": frozenset({"max_expansions"}),
}


@dataclass(frozen=True)
class Agent:
    """One AGV to plan: ``start`` and ``goal`` are ``(x, y)`` cells, ``battery`` the remaining
    charge (any unit, lower plans first), ``start_time`` the absolute step it leaves its start,
    ``heading`` its heading there (:func:`planner.grid.heading`; None: unknown), which
    matters only when the planner turns in place (``turn_steps``)."""

    id: int
    start: Cell
    goal: Cell
    battery: float | None = None
    start_time: int = 0
    heading: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, (int, np.integer)):
            raise ParameterError(f"agent id: expected an integer, got {self.id!r}")
        for name in ("start", "goal"):
            cell = getattr(self, name)
            try:
                x, y = cell
                cell = (int(x), int(y))
            except (TypeError, ValueError):
                raise ParameterError(f"agent {self.id}: {name}: expected a cell (x, y), got {cell!r}") from None
            object.__setattr__(self, name, cell)
        if self.battery is not None and not (isinstance(self.battery, (int, float))
                                             and math.isfinite(self.battery)):
            raise ParameterError(f"agent {self.id}: battery: expected a finite number, got {self.battery!r}")
        if isinstance(self.start_time, bool) or not isinstance(self.start_time, (int, np.integer)):
            raise ParameterError(f"agent {self.id}: start_time: expected an integer step, got {self.start_time!r}")
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "start_time", int(self.start_time))
        object.__setattr__(self, "heading",
                           _check_heading(self.heading, f"agent {self.id}: heading"))


@dataclass(frozen=True)
class PPResult:
    """The outcome of :func:`prioritized_plan`.

    When ``solved``, ``plans`` holds one :class:`Plan` per agent; otherwise it is empty and
    ``failed_agent`` and ``reason`` say who could not be planned and why. ``order`` is the
    priority order of the last attempt (highest first), ``restarts`` the number of retries
    used. ``sum_of_costs`` adds the steps from start to arrival of each agent; ``makespan`` is
    the last arrival minus the earliest start. ``seconds`` is the wall time.
    """

    solved: bool
    order: tuple[int, ...]
    plans: dict[int, Plan] = field(default_factory=dict)
    failed_agent: int | None = None
    reason: str = ""
    restarts: int = 0
    seconds: float = 0.0

    @property
    def sum_of_costs(self) -> int:
        return sum(p.cost for p in self.plans.values())

    @property
    def makespan(self) -> int:
        if not self.plans:
            return 0
        return (max(p.end_time for p in self.plans.values())
                - min(p.start_time for p in self.plans.values()))

    def raise_for_failure(self) -> "PPResult":
        """Return self when solved, else raise :class:`~planner.errors.PlanningFailed`."""
        if not self.solved:
            raise PlanningFailed(self.failed_agent, self.reason)
        return self


def _best_traj(planner: str) -> Callable[..., Plan]:
    if planner == "sipp":
        return sipp
    if planner == "astar":
        return spacetime_astar
    from planner.pp_iac import pp_iac  # the ant colony is imported only when asked for

    return pp_iac


def _check_batch(grid: Grid, agents: Sequence[Agent], table: ReservationTable,
                 connectivity: int) -> dict[int, int]:
    """Validate the batch; return each agent's free-space step distance start -> goal."""
    if not agents:
        return {}
    seen: dict[int, Agent] = {}
    starts: dict[Cell, int] = {}
    goals: dict[Cell, int] = {}
    dist: dict[int, int] = {}
    for a in agents:
        if not isinstance(a, Agent):
            raise ParameterError(f"agents: expected planner.prioritized.Agent, got {type(a).__name__}")
        if a.id in seen:
            raise ParameterError(f"agent {a.id} is listed twice")
        seen[a.id] = a
        grid.require_free(a.start, f"agent {a.id}: start")
        grid.require_free(a.goal, f"agent {a.id}: goal")
        if a.start in starts:
            raise ParameterError(f"agents {starts[a.start]} and {a.id} share the start cell {a.start}")
        if a.goal in goals:
            raise ParameterError(f"agents {goals[a.goal]} and {a.id} share the goal cell {a.goal}")
        starts[a.start] = a.id
        goals[a.goal] = a.id
        table._check_not_pruned(a.start_time, f"agent {a.id}: start_time")
        d = int(table.step_distances(a.goal, connectivity)[grid.index(a.start)])
        if d < 0:
            raise NoPathError(a.start, a.goal, agent=a.id, reason="the goal is not connected to the start")
        dist[a.id] = d
    return dist


def prioritized_plan(grid: Grid, agents: Sequence[Agent], *,
                     reservations: ReservationTable | None = None, planner: str = "sipp",
                     connectivity: int = 4, priority: str = "battery", urgent: Sequence[int] = (),
                     restarts: int = 0, seed: int | None = None, time_limit: float | None = None,
                     commit: bool = True, avoid_starts: bool = True,
                     should_stop: Callable[[], bool] | None = None,
                     colony_cache: "ColonyCache | None" = None, turn_steps: int = 0,
                     **options: object) -> PPResult:
    """Plan ``agents`` one after another in priority order (Algorithm 1).

    ``reservations`` holds the higher-priority traffic already planned (parked AGVs
    included); a fresh table with ``dt_steps=0`` is used when it is ``None``. Each batch
    agent's own reservations from its ``start_time`` on are superseded by the new plan. With
    ``commit`` the plans of a solved batch are added to the table (arrived agents parked on
    their goals); a failed batch, or ``commit=False``, leaves the table as it was.

    ``priority`` is ``"battery"`` (lowest first, ties by id), ``"given"`` (input order) or
    ``"distance"`` (shortest free-space path first); ``urgent`` ids go first. ``restarts``
    bounds the retries with other orders after a failure (see the module docstring; random
    orders are drawn from ``seed``); ``time_limit`` (seconds) bounds the whole call.
    ``avoid_starts=False`` gives classic PP (HCA*): lower-priority start cells are not
    avoided. ``should_stop`` is called before each agent is planned (and passed on to the
    ant colonies of ``planner="iac"``); when it returns True the table is restored and
    :class:`~planner.errors.PlanningInterrupted` is raised. ``options`` go to the
    single-agent planner (``max_expansions`` for sipp and astar; the colony and repair
    options of :func:`planner.pp_iac.pp_iac` for iac). ``colony_cache`` (iac only): a
    :class:`planner.pp_iac.ColonyCache` of ``grid`` that the caller keeps for a whole
    simulation, so that the colony reuses its tables, pheromone and routes across batches
    (None: every batch starts from scratch, as before). ``turn_steps``: the steps of a 90
    degree turn in place (:func:`planner.grid.turn_cost`; 0, the default: omnidirectional);
    each agent starts from its ``heading`` and Best-traj places the turns as waits.

    Input errors raise (:class:`~planner.errors.ParameterError`,
    :class:`~planner.errors.GridError`, :class:`~planner.errors.NoPathError` for a goal not
    connected to its start); a planning failure is reported in the result; a stop request
    raises :class:`~planner.errors.PlanningInterrupted`.

    Returns
    -------
    PPResult
        ``solved``, ``plans`` (agent id -> Plan), ``order``, ``sum_of_costs``, ``makespan``,
        ``restarts``; on failure ``failed_agent`` and ``reason``.

    Raises
    ------
    ParameterError, GridError, NoPathError
        Bad input (see above).
    PlanningInterrupted
        ``should_stop()`` returned True.

    Examples
    --------
    Two AGVs cross in a corridor with a passing bay; the lower battery is planned first
    (Eq. 1) and the other waits in the bay:

    >>> from planner import Grid
    >>> grid = Grid.from_strings(["......", "..@@.."])
    >>> agents = [Agent(1, (0, 0), (5, 0), battery=30.0), Agent(2, (5, 1), (0, 1), battery=60.0)]
    >>> r = prioritized_plan(grid, agents, connectivity=4)
    >>> r.solved, r.order, r.sum_of_costs >= 5 + 7
    (True, (1, 2), True)

    Turning in place: agent 2 faces east (heading 0) and must turn round (2 x 2 steps) first:

    >>> agents = [Agent(1, (0, 0), (5, 0), heading=0), Agent(2, (5, 1), (4, 1), heading=0)]
    >>> r = prioritized_plan(grid, agents, priority="given", turn_steps=2)
    >>> r.plans[1].cost, r.plans[2].cost
    (5, 5)
    """
    t_begin = time.perf_counter()
    if planner not in PLANNERS:
        raise ParameterError(f"planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
    if priority not in PRIORITIES:
        raise ParameterError(f"priority: expected one of {', '.join(PRIORITIES)}, got {priority!r}")
    moves(connectivity)
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise ParameterError(f"restarts: expected a non-negative integer, got {restarts!r}")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise ParameterError(f"time_limit: expected a positive number of seconds, got {time_limit!r}")
    if should_stop is not None and not callable(should_stop):
        raise ParameterError(f"should_stop: expected a callable or None, got {should_stop!r}")
    allowed = _OPTIONS.get(planner)
    if allowed is not None:
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ParameterError(f"planner {planner!r}: unknown option(s) {', '.join(unknown)}")
    turn_steps = _check_turn_steps(turn_steps)
    if colony_cache is not None and planner != "iac":
        raise ParameterError(f"colony_cache: only planner 'iac' uses it, not {planner!r}")
    if colony_cache is not None and getattr(colony_cache, "grid", None) is not grid:
        raise ParameterError("colony_cache: the cache belongs to another grid")
    table = reservations if reservations is not None else ReservationTable(grid)
    if table.grid is not grid:
        raise ParameterError("reservations: the table belongs to another grid")
    agents = list(agents)
    urgent = tuple(urgent)
    dist = _check_batch(grid, agents, table, connectivity)
    by_id = {a.id: a for a in agents}
    ids = [a.id for a in agents]
    order = priority_order(ids, priority, battery=lambda i: by_id[i].battery,
                           distance=lambda i: dist[i], urgent=urgent)
    n_urgent = len(urgent)
    best_traj = _best_traj(planner)
    if planner == "iac":
        options = {**options, "seed": seed} if "seed" not in options else options
    deadline = None if time_limit is None else t_begin + float(time_limit)
    rng: np.random.Generator | None = None   # made on the first restart (most batches have none)
    snapshot = table.snapshot([a.id for a in agents])  # planning changes only theirs
    nbr, _ = grid.neighbor_table(connectivity)
    n_cells = grid.width * grid.height
    start_idx = {a.id: grid.index(a.start) for a in agents}
    goal_idx = {a.id: grid.index(a.goal) for a in agents}
    owner = {grid.index(a.start): a.id for a in agents}
    tried = {tuple(order)}
    used = 0
    first_failed = 0
    while True:
        failed: int | None = None
        reason = ""
        blockers: list[int] = []
        lower = np.zeros(n_cells, dtype=np.uint8)
        if avoid_starts:
            for a in agents:
                lower[start_idx[a.id]] = 1
            # revised PP: an agent cut off from its goal by the start cells of lower-priority
            # agents fails whatever the traffic; find it before planning anyone
            for i in order:
                lower[start_idx[i]] = 0
                cut = _cut_cells(nbr, lower, np.int64(start_idx[i]), np.int64(goal_idx[i]))
                if cut.size:
                    failed = i
                    blockers = [owner[int(c)] for c in cut]
                    reason = (f"the start cells of lower-priority agents "
                              f"{', '.join(map(str, blockers))} cut it off from its goal "
                              f"{by_id[i].goal} (revised PP avoids them)")
                    break
            for a in agents:
                lower[start_idx[a.id]] = 1
        plans: dict[int, Plan] = {}
        if failed is None:
            table.release_many({a.id: a.start_time for a in agents})
            for i in order:
                a = by_id[i]
                lower[start_idx[i]] = 0
                if deadline is not None and time.perf_counter() > deadline:
                    failed, reason = i, f"time limit of {time_limit:g} s reached"
                    break
                if should_stop is not None and should_stop():
                    table.restore(snapshot)
                    raise PlanningInterrupted(f"prioritized planning interrupted by a stop "
                                              f"request before agent {i} (attempt {used + 1})")
                kwargs = dict(options, turn_steps=turn_steps, heading=a.heading)
                if planner == "iac":
                    kwargs["deadline"] = deadline
                    kwargs["should_stop"] = should_stop
                    kwargs["colony_cache"] = colony_cache
                try:
                    plan = best_traj(grid, a.start, a.goal, reservations=table, agent=i,
                                     start_time=a.start_time, connectivity=connectivity,
                                     avoid=lower, **kwargs)
                except NoPathError as exc:
                    failed, reason = i, str(exc).removeprefix(f"agent {i}: ")
                    break
                except PlanningInterrupted:
                    table.restore(snapshot)
                    raise
                table.reserve(plan, park=True, supersede=False)   # released above
                plans[i] = plan
        if failed is None:
            if not commit:
                table.restore(snapshot)
            return PPResult(True, tuple(order), plans, restarts=used,
                            seconds=time.perf_counter() - t_begin)
        table.restore(snapshot)
        out_of_time = deadline is not None and time.perf_counter() > deadline
        if not avoid_starts and failed == order[0]:   # module docstring
            first_failed += 1
        hopeless = first_failed >= (HOPELESS_COLONY if planner == "iac" else 1)
        if used >= restarts or out_of_time or len(agents) < 2 or hopeless:
            if used:
                reason += f" (after {used} restart{'s' if used > 1 else ''})"
            return PPResult(False, tuple(order), {}, failed_agent=failed, reason=reason,
                            restarts=used, seconds=time.perf_counter() - t_begin)
        used += 1
        log.debug("restart %d: agent %s failed: %s", used, failed, reason)
        if rng is None:
            rng = np.random.default_rng(seed)
        order = _next_order(order, failed, blockers, n_urgent, rng, tried)


def _next_order(order: list[int], failed: int, blockers: list[int], n_urgent: int,
                rng: np.random.Generator, tried: set[tuple[int, ...]]) -> list[int]:
    """The priority order of the next attempt after ``failed`` could not be planned.

    Agents whose start cells cut ``failed`` off move just ahead of it; an agent stopped by
    the traffic of higher-priority agents moves to the top. Urgent agents keep the lead. An
    order tried before is replaced by a random one (a random restart).
    """
    head, rest = order[:n_urgent], order[n_urgent:]
    if failed in rest:
        if blockers:
            moved = [a for a in rest if a in set(blockers)]
            others = [a for a in rest if a not in set(blockers)]
            k = others.index(failed)
            rest = others[:k] + moved + others[k:]
        else:
            rest = [failed] + [a for a in rest if a != failed]
    new = head + rest
    if tuple(new) in tried:
        new = head + [rest[j] for j in rng.permutation(len(rest))]
    tried.add(tuple(new))
    return new


@njit(cache=True)
def _cut_cells(nbr, avoid, start, goal):
    """The avoided cells on a path from ``start`` to ``goal`` that crosses as few of them as
    possible (then as short as possible); empty when the avoided cells do not cut them apart."""
    n = nbr.shape[0]
    # the usual case first: a plain search around the avoided cells reaches the goal
    seen = np.zeros(n, dtype=np.uint8)
    queue = np.empty(n, dtype=np.int64)
    queue[0] = start
    seen[start] = 1
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        if u == goal:
            return np.empty(0, dtype=np.int64)
        for m in range(nbr.shape[1]):
            v = nbr[u, m]
            if v >= 0 and not seen[v] and not avoid[v]:
                seen[v] = 1
                queue[tail] = v
                tail += 1
    big = n + 1
    cost = np.full(n, np.int64(2) ** 62, dtype=np.int64)
    parent = np.full(n, -1, dtype=np.int64)
    cost[start] = 0
    heap = [(np.int64(0), start)]
    while len(heap) > 0:
        c, u = heapq.heappop(heap)
        if c > cost[u]:
            continue
        if u == goal:
            break
        for m in range(nbr.shape[1]):
            v = np.int64(nbr[u, m])
            if v < 0:
                continue
            cv = c + 1 + (big if avoid[v] else 0)
            if cv < cost[v]:
                cost[v] = cv
                parent[v] = u
                heapq.heappush(heap, (cv, v))
    if cost[goal] < big:
        return np.empty(0, dtype=np.int64)
    out = []
    v = goal
    while v >= 0:
        if avoid[v]:
            out.append(v)
        v = parent[v]
    res = np.empty(len(out), dtype=np.int64)
    for j in range(len(out)):
        res[j] = out[len(out) - 1 - j]
    return res
