"""The paper's Best-traj: an IAC route, then its conflicts resolved as in Section 2.2.

The improved ant colony (:func:`planner.aco.iac.iac`, Algorithm 2) plans a route in space
only. The route is then *timed* against the reservations of the higher-priority AGVs (window
dt of Eq. 2, no swap, no diagonal crossing). The loop, per agent:

1. plan the route with IAC on the map minus the start cells of lower-priority agents
   (Algorithm 1) minus the conflict points found so far;
2. time it: the AGV follows the route and *waits before* a conflicting point until the
   higher-priority AGV has passed, window included; it may also step aside into a cell next
   to the route to let it pass. The waits and side steps are placed optimally: SIPP
   restricted to the route and its neighbours (``corridor`` cells wide; 0 = the route's
   cells only). Entering the goal waits until the AGV can stay there for good;
3. if that costs more than ``max_wait`` steps over the route's length, or no timing exists,
   the *conflicting point becomes an obstacle* for this AGV (the cell it waited before
   first, or the first cell a greedy follower cannot enter in time) and the loop goes back
   to 1, at most ``attempts`` times, unless the obstacle would be its start or goal.

The cheapest timed plan found is returned; it is conflict-free by construction (SIPP checks
every step against the table; the validator confirms it in the tests) but not optimal: the
route ignores time and repairs are local. Failure raises
:class:`~planner.errors.NoPathError` with the reason.
"""

from __future__ import annotations

import bisect
import inspect
import time
from typing import Callable

import numpy as np

from planner.errors import NoPathError, ParameterError, PlanningInterrupted
from planner.grid import Cell, Grid
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import avoid_mask, check_request, explain_failure, sipp

__all__ = ["pp_iac"]

_FIXED = {"grid", "start", "goal", "connectivity", "seed", "corner_cutting", "pheromone",
          "should_stop"}


def _colony():
    from planner.aco.iac import iac

    return iac


def _seed_for(seed: object, agent: object, attempt: int) -> object:
    if seed is None or isinstance(seed, (int, np.integer)):
        key = (int(agent) % 2 ** 63 if isinstance(agent, (int, np.integer)) else 0, attempt)
        return np.random.SeedSequence(None if seed is None else int(seed), spawn_key=key)
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + (attempt,))
    return seed  # a Generator: it advances on its own


class _Timer:
    """Follows a route through the reservations, step by step."""

    def __init__(self, table: ReservationTable, agent: object, t0: int) -> None:
        self.table = table
        self.agent = agent
        self.t0 = t0
        self._iv: dict[Cell, tuple[list[int], list[int]]] = {}
        self.still = max(t0, table.horizon()) + 1

    def free(self, cell: Cell, t: int) -> bool:
        iv = self._iv.get(cell)
        if iv is None:
            got = self.table.safe_intervals(cell, agent=self.agent, after=self.t0)
            iv = self._iv[cell] = ([a for a, _ in got], [b for _, b in got])
        i = bisect.bisect_right(iv[0], t) - 1
        return i >= 0 and t <= iv[1][i]

    def conflict(self, route: tuple[Cell, ...], goal_from: int) -> Cell:
        """The conflicting point of ``route``: the first cell a greedy follower (move when
        possible, wait while its own cell stays free) cannot enter in time."""
        t = self.t0
        i = 0
        while i < len(route) - 1:
            u, v = route[i], route[i + 1]
            into_goal = i + 1 == len(route) - 1
            if (self.free(v, t + 1) and not self.table.move_blocked(u, v, t, agent=self.agent)
                    and (not into_goal or t + 1 >= goal_from)):
                t += 1
                i += 1
            elif self.free(u, t + 1) and t < self.still:
                t += 1
            else:
                return u if into_goal else v
        return route[-1]


def pp_iac(grid: Grid, start: Cell, goal: Cell, *, reservations: ReservationTable | None = None,
           agent: int | None = None, start_time: int = 0, connectivity: int = 4,
           avoid: object = None, seed: object = None, attempts: int = 10,
           max_wait: int | None = 0, corridor: int = 1, deadline: float | None = None,
           should_stop: Callable[[], bool] | None = None, **colony: object) -> Plan:
    """A conflict-free plan from an IAC route repaired by waits and obstacles (module doc).

    ``attempts`` bounds the IAC routes tried, ``max_wait`` the steps of waiting and side
    stepping accepted without a re-route (None: any), ``corridor`` the cells around the
    route usable for side steps. ``colony`` options go to :func:`planner.aco.iac.iac`
    (``ants``, ``iterations``, ``alpha``, ``beta``, ``rho``, ...); ``seed`` seeds one child
    stream per agent and attempt. ``deadline`` is a :func:`time.perf_counter` value after
    which no new attempt starts. ``should_stop`` is asked before each attempt and by the
    colony between its chunks of iterations; True raises
    :class:`~planner.errors.PlanningInterrupted`.
    """
    iac = _colony()
    allowed = set(inspect.signature(iac).parameters) - _FIXED
    unknown = sorted(set(colony) - allowed)
    if unknown:
        raise ParameterError(f"pp-iac: unknown option(s) {', '.join(unknown)} "
                             f"(colony options: {', '.join(sorted(allowed))})")
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ParameterError(f"attempts: expected a positive integer, got {attempts!r}")
    if isinstance(corridor, bool) or not isinstance(corridor, int) or corridor < 0:
        raise ParameterError(f"corridor: expected a non-negative integer, got {corridor!r}")
    if max_wait is not None and (isinstance(max_wait, bool) or not isinstance(max_wait, int)
                                 or max_wait < 0):
        raise ParameterError(f"max_wait: expected a non-negative integer or None, got {max_wait!r}")
    table, start, goal, t0 = check_request(grid, start, goal, reservations, start_time,
                                           connectivity)
    mask = avoid_mask(grid, avoid)

    def fail(kind: str, detail: str = "") -> NoPathError:
        reason = detail or explain_failure(table, start, goal, agent=agent, start_time=t0,
                                           avoid=mask, status=kind)
        return NoPathError(start, goal, agent=agent, reason=reason)

    timer = _Timer(table, agent, t0)
    if not timer.free(start, t0):
        raise fail("start")
    if mask[grid.index(goal)]:
        raise fail("none")
    goal_from = table.free_from(goal, agent=agent)
    if goal_from >= FOREVER:
        raise fail("none")
    nbr, _ = grid.neighbor_table(connectivity)
    blocked = grid.blocked | mask.reshape(grid.height, grid.width).astype(bool)
    blocked[start[1], start[0]] = False
    obstacles: list[Cell] = []
    best: Plan | None = None
    why = ""
    for attempt in range(attempts):
        if deadline is not None and time.perf_counter() > deadline:
            why = "time limit reached"
            break
        if should_stop is not None and should_stop():
            raise PlanningInterrupted(f"agent {agent}: pp-iac interrupted by a stop request "
                                      f"before attempt {attempt + 1}")
        own = Grid(blocked, pitch=grid.pitch, name=grid.name)
        try:
            route = iac(own, start, goal, connectivity=connectivity,
                        seed=_seed_for(seed, agent, attempt), should_stop=should_stop,
                        **colony).cells
        except NoPathError:
            what = f"the conflict points {obstacles}" if obstacles else "the avoided start cells"
            why = f"{what} cut the route to the goal (pp-iac, attempt {attempt + 1})"
            break
        outside = np.ones(grid.width * grid.height, dtype=bool)
        outside[[grid.index(c) for c in route]] = False
        for _ in range(corridor):
            outside[nbr[~outside][nbr[~outside] >= 0]] = False
        try:
            plan = sipp(grid, start, goal, reservations=table, agent=agent, start_time=t0,
                        connectivity=connectivity, avoid=outside | mask.astype(bool))
        except NoPathError:
            plan = None
            point = timer.conflict(tuple(route), goal_from)
        else:
            if best is None or plan.cost < best.cost:
                best = plan
            waits = plan.cost - (len(route) - 1)
            if max_wait is None or waits <= max_wait:
                # the cheapest timed plan so far: a detour without waits must not beat a
                # shorter route with a short wait found on an earlier attempt
                return best
            point = _deviation(plan, tuple(route))
        if point in (start, goal) or point in obstacles:
            why = (f"the IAC route conflicts with higher-priority traffic at {point}, which "
                   f"cannot become an obstacle (pp-iac)")
            break
        obstacles.append(point)
        blocked[point[1], point[0]] = True
    else:
        why = f"no conflict-free timing of the IAC route after {attempts} attempts (obstacles {obstacles})"
    if best is not None:
        return best
    raise fail("none", why)


def _deviation(plan: Plan, route: tuple[Cell, ...]) -> Cell:
    """The conflicting point of a timed route: the first route cell the plan does not reach
    on the route's own schedule (it waited before it or stepped aside)."""
    for k, cell in enumerate(route):
        if plan.at(plan.start_time + k) != cell:
            return cell
    return route[-1]
