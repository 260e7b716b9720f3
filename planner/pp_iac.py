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
   the *conflicting point becomes an obstacle* for this AGV and the loop goes back to 1, at
   most ``attempts`` times, unless the obstacle would be its start or goal. The point is the
   paper's intersection point, found by a greedy follower of the route (turn, move when
   the next cell is free, wait while its own stays free): the first cell it cannot enter
   in time (it meets a higher-priority AGV head-on), else the cell it waited longest to
   enter, the goal excepted (only waits to enter the goal: the loop stops).

   Until 2026-12-18 the point was the first cell the timed plan reached later than the
   route's own schedule. A plan often waits a step at its start for a passing AGV and much
   longer further on; the start's exit then became the obstacle, which on warehouse_100
   cuts a pocket off, and the loop ended with its first timing. Traced on warehouse_100
   (1 h, seed 1), against SIPP on the whole map in the same state, pp-iac's plans were
   3494 steps longer in all (471 of 3765 plans, up to 46 steps each); with the follower's
   point, 1027 (277 plans), and 943 with the cold rerun of :class:`ColonyCache`. The lead
   time p95 over seeds 0-4 (1 h) was 258.4 s against pp-sipp's 238.5 s before; over 10
   seeds it is now 245.2 s against 242.3 s, paired +2.9 s (95 % interval -3.7 to +9.6;
   README, Benchmarks).

Turning in place (``turn_steps > 0``, the model of :mod:`planner.sipp`): the AGV starts
from its ``heading`` and waits on each turn cell for the turn's steps before the move that
needs them. The route's own schedule (the reference for ``max_wait``) is the route with
those turn waits in it, so turning is not counted as waiting for traffic; the timing SIPP
and the greedy follower place the turns as waits that must lie inside the turn cell's safe
interval, and the follower's turns do not count as its waits.

*Straightening* (``straighten=True``, the default; only with ``turn_steps > 0`` on a
4-connected grid). The colony chooses its route by length alone (the paper's Algorithm 2:
eta and the pheromone deposit are per cell and move, the tour length is the fitness), and
on open floor many routes share the shortest length: the colony's is often a staircase.
The paper says so and smooths its routes with a B-spline (Section 4.1: "the path ... is too
tortuous"). On this grid every corner is a quarter turn in place, so the staircase costs
time: on factory_20 (8 h, 5 seeds) the colony's routes turned 42 % longer than SIPP's
plans over the same distance (32 700 s against 23 000 s of turning), and the lead time p95
was 327 s against 280 s, outside both 95 % intervals. The timing alone could not mend it:
SIPP may straighten within the route's corridor (``corridor`` cells around it), and a
staircase's corridor holds no L.

So before it is timed, each colony route is *straightened*: it is cut into its maximal
stretches monotone in x and in y (a stretch ends where either direction reverses), and one
dynamic programme over the stretches' boxes picks, through free cells (the grid, the
avoided cells and the conflict points so far), the monotone path with the fewest turn steps
from the AGV's start heading, the turns where two stretches meet included. Each stretch's
box paths are all as long as the stretch, so the route keeps its length, its start, its goal
and the cells where its stretches meet: the colony still decides where the AGV goes (which
aisle, which side of an obstacle), and the grid's counterpart of the paper's smoothing
decides how many corners it takes there. Straightening changes no choice of the colony
(its pheromone, its cache and its stop at the optimum see the route it found), and
``straighten=False`` keeps the paper's loop to the letter. It is not done in the colony
itself, whose ants would then need (cell, heading, move) states: a different colony,
and no longer the paper's. With ``turn_steps == 0`` a corner costs nothing and the route is
left as it is. Measured with it (the same 5 seeds): 23 440 s of turning, lead time p95 288 s,
inside pp-sipp's interval (267-293 s); the kernel's own cost is not measurable. What turning
remains above pp-sipp's (11 % on warehouse_100) comes from step 3, not from the routes: a
plan that would wait is routed again around the conflict point, and those detours carry the
extra corners (README, *Straightening the colony's routes*). Step 3 is the paper's rule, so it
stays as it is.

The cheapest timed plan found is returned; it is conflict-free by construction (SIPP checks
every step against the table; the validator confirms it in the tests) but not optimal: the
route ignores time and repairs are local. Failure raises
:class:`~planner.errors.NoPathError` with the reason.

When the loop gives up (``attempts`` routes could not be timed, the conflict points cut the
map, or a conflict point is the start or goal) the paper says no more. ``fallback=True``
(the simulation's default, ``[planner] fallback`` of a scenario) then returns SIPP's plan on
the whole map, the AGV's avoided cells still avoided, and fails only when that finds none
either; each such plan is counted in the cache's ``stats["fallbacks"]``. Why: the colony's
route and a one-cell corridor around it are a small part of the floor, so on a crowded floor
the loop often fails where a conflict-free plan exists, and the AGV then stood still until
its next try. Measured on a jammed 1000-AGV floor (10 simulated minutes): 23 495 of 57 536
colony plans failed that way, and SIPP on the whole map found a plan for 22 931 of them; the
failed batches, their restarts and the deadlock resolutions they caused were half the run
(with the fallback 303.6 s -> 215.7 s, planning 160.6 s -> 24.6 s, 139 tasks delivered
instead of 133). On the shipped factory_20 (2 h) and warehouse_100 (1 h) floors the loop never
gave up, so nothing changes there; in warehouse_100's 8 h it gave up 15 times (6768 tasks
delivered against 6770 without the fallback, whose 14 failed plans waited for a retry). The
loop alone leaves the corridor fixture of the tests deadlocked for its whole shift (0 of 2
tasks; 2 with the fallback, as with pp-sipp). ``fallback=False`` keeps the paper's loop alone
(the planner benchmarks).

A simulation plans thousands of routes on one map, mostly between the same few sites. A
:class:`ColonyCache`, created once per simulation and passed as ``colony_cache=``, keeps
what one call can hand to the next (see its docstring): the move tables and eta per goal,
a pheromone memory per goal (the warm start of :class:`planner.aco.Pheromone`), and the
colony's routes per (start, goal). With it the colony stops as soon as its route is as
short as the shortest route on the AGV's own map (the start cells of lower-priority agents
and the conflict points removed), which no route can beat, and a route the colony found
before is used again while it is still legal and that short. Same seed, same sequence of
calls, same plans.
"""

from __future__ import annotations

import bisect
import heapq
import inspect
import math
import time
from collections import OrderedDict
from typing import Callable

import numpy as np
from numba import njit

from planner.errors import NoPathError, ParameterError, PlanningInterrupted
from planner.grid import (_HEADING, Cell, Grid, _check_heading, _check_turn_steps,
                          _move_heading, moves, turn_rows, turn_table)
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import (_fill_intervals, _move_blocked, _agent_key, avoid_mask,
                          check_request, explain_failure, sipp, turn_args)

__all__ = ["ColonyCache", "pp_iac"]

_FIXED = {"grid", "start", "goal", "connectivity", "seed", "corner_cutting", "pheromone",
          "should_stop", "stop_length"}
_ALLOWED: frozenset[str] | None = None


def _colony():
    from planner.aco.iac import iac

    return iac


def _colony_options() -> frozenset[str]:
    global _ALLOWED
    if _ALLOWED is None:
        _ALLOWED = frozenset(set(inspect.signature(_colony()).parameters) - _FIXED)
    return _ALLOWED


class ColonyCache:
    """What :func:`pp_iac` keeps between calls on one grid: create one per simulation.

    Pass it to every call (``pp_iac(..., colony_cache=cache)`` or
    ``prioritized_plan(..., planner="iac", colony_cache=cache)``). It holds:

    * the move table of the grid and eta**beta (Section 3, the colony's heuristic) per goal,
      computed once; the AGV's own map (lower-priority start cells and conflict points
      removed) is the grid's table with those cells patched out;
    * with ``warm_start``, one :class:`planner.aco.Pheromone` per goal: every route to a
      destination starts from the pheromone the previous one ended with. When the AGV's own
      map differs from the one that pheromone was laid on (a conflict point or a start cell
      now blocks the trail), the warm colony can end on a detour: its route is then longer
      than the shortest route on the AGV's map (the A* length computed for the stop below),
      and the colony is run once more from the paper's initial pheromone, the shorter route
      kept (the memory keeps what the warm run left; ``stats["cold"]`` counts these runs).
      A goal's first colony, whose memory is still empty, already starts cold: not rerun.
      Measured on warehouse_100 (1 h, seed 1): 82 of 1829 colonies on a map with blocked
      cells ended longer than the shortest route, 460 moves longer in all; run again cold,
      98 moves (25 still longer). None of the 1413 colonies on the plain map did;
    * with ``reuse``, the colony's last routes per (start, goal): a route that is still
      legal on the AGV's own map and as short as the shortest route there is taken again
      without running the colony;
    * with ``stop_at_optimum``, the colony stops once its route is as short as the shortest
      route on the AGV's own map (an A* length: the colony cannot beat it, so the route is
      never longer than without the stop).

    ``max_goals`` bounds the destinations remembered (least recently used forgotten first; each
    costs two arrays of cells x moves floats, 0.6 MB on a 161 x 63 warehouse 4-connected),
    four routes are kept per (start, goal). The state depends only on the sequence of calls, so
    the same seeds and calls give the same plans. ``stats`` counts colony runs, reused
    routes, colony iterations and the plans of the SIPP fallback (``pp_iac(fallback=True)``).

    >>> from planner import Agent, Grid, ReservationTable, prioritized_plan
    >>> from planner.pp_iac import ColonyCache
    >>> grid = Grid.from_strings(["......", ".@@@@.", "......"])
    >>> cache, table = ColonyCache(grid), ReservationTable(grid)
    >>> trips = [((0, 0), (5, 2), 0), ((5, 2), (0, 0), 20), ((0, 0), (5, 2), 40)]
    >>> for start, goal, k0 in trips:
    ...     res = prioritized_plan(grid, [Agent(1, start, goal, battery=50.0, start_time=k0)],
    ...                            reservations=table, planner="iac", connectivity=4, seed=1,
    ...                            colony_cache=cache)
    >>> cache.stats["colonies"], cache.stats["reused"]   # the third trip reuses the first route
    (2, 1)
    """

    def __init__(self, grid: Grid, *, warm_start: bool = True, reuse: bool = True,
                 stop_at_optimum: bool = True, max_goals: int = 256) -> None:
        if not isinstance(grid, Grid):
            raise ParameterError(f"grid: expected a planner.grid.Grid, got {type(grid).__name__}")
        for name, v in (("warm_start", warm_start), ("reuse", reuse),
                        ("stop_at_optimum", stop_at_optimum)):
            if not isinstance(v, bool):
                raise ParameterError(f"{name}: expected True or False, got {v!r}")
        if isinstance(max_goals, bool) or not isinstance(max_goals, int) or max_goals < 1:
            raise ParameterError(f"max_goals: expected a positive integer, got {max_goals!r}")
        self.grid = grid
        self.warm_start = warm_start
        self.reuse = reuse
        self.stop_at_optimum = stop_at_optimum
        self.max_goals = max_goals
        self._eta: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._pheromone: OrderedDict[tuple, object] = OrderedDict()
        self._routes: OrderedDict[tuple, list[np.ndarray]] = OrderedDict()
        self._params: dict[tuple, tuple] = {}
        self.stats = {"colonies": 0, "reused": 0, "iterations": 0, "fallbacks": 0, "cold": 0}
        self._cells: list[Cell] | None = None   # (x, y) by flat index, built on first use

    def __repr__(self) -> str:
        return (f"ColonyCache({self.grid.name}, goals={len(self._pheromone)}, "
                f"routes={sum(len(r) for r in self._routes.values())}, stats={self.stats})")

    def _lru(self, store: OrderedDict, key: tuple, make: Callable[[], object],
             limit: int) -> object:
        value = store.get(key)
        if value is None:
            value = store[key] = make()
            if len(store) > limit:
                store.popitem(last=False)
        else:
            store.move_to_end(key)
        return value

    def _colony_params(self, colony: dict) -> tuple:
        key = tuple(sorted(colony.items()))
        got = self._params.get(key)
        if got is None:
            from planner.aco.iac import IACParams

            params = IACParams(**colony)
            got = self._params[key] = (params, params.rules())
        return got

    def route(self, start: Cell, goal: Cell, blocked: np.ndarray, *, connectivity: int,
              seed: object, should_stop: Callable[[], bool] | None,
              colony: dict) -> tuple[Cell, ...]:
        """The colony route from ``start`` to ``goal`` avoiding the extra cells ``blocked``
        (flat bool, the AGV's own obstacles on top of the grid's); raises
        :class:`~planner.errors.NoPathError` when they cut the goal off."""
        from planner.aco._engine import eta_beta, solve

        grid = self.grid
        params, rules = self._colony_params(colony)
        nbr, cost = grid.neighbor_table(connectivity)
        extra = np.flatnonzero(blocked)
        if extra.size:
            nbr = _own_table(nbr, blocked, extra.astype(np.int64),
                             np.array(moves(connectivity), dtype=np.int64), grid.width)
        s, g = grid.index(start), grid.index(goal)
        best = _shortest(nbr, cost, np.int64(s), np.int64(g), np.int64(grid.width))
        if not math.isfinite(best):
            raise NoPathError(start, goal, reason="the avoided cells cut the goal off")
        pair = (s, g, connectivity)
        if self.reuse:
            for flat in self._routes.get(pair, ()):
                if _route_length(nbr, cost, flat) <= best + 1e-9:
                    self._routes.move_to_end(pair)
                    self.stats["reused"] += 1
                    return self._shared(flat)
        goal_key = (g, connectivity)
        eta_key = goal_key + (params.heuristic, float(params.beta), float(params.eta_scale))
        eta_b = self._lru(self._eta, eta_key, lambda: eta_beta(
            grid, goal, connectivity, False, params.heuristic, float(params.beta),
            float(params.eta_scale)), self.max_goals)
        memory = None
        if self.warm_start:
            from planner.aco import Pheromone

            memory = self._lru(self._pheromone, goal_key, Pheromone, self.max_goals)
        def colony(pheromone: object) -> object:
            got = solve(grid, start, goal, connectivity=connectivity, corner_cutting=False,
                        seed=seed, params=params, rules=rules, algorithm="iac",
                        pheromone=pheromone, should_stop=should_stop,
                        stop_length=best if self.stop_at_optimum else None,
                        tables=(nbr, cost, eta_b))
            self.stats["colonies"] += 1
            self.stats["iterations"] += len(got.history_best)
            return got

        warm = memory is not None and memory.tau is not None   # an empty memory starts cold
        result = colony(memory)
        if warm and result.length > best + 1e-9:
            # the warm start misled the colony (class docstring): run it cold once
            cold = colony(None)
            self.stats["cold"] += 1
            if cold.length < result.length - 1e-9:
                result = cold
        if self.reuse:
            flat = _flat(grid, result.cells).astype(self._index_type)
            kept = self._lru(self._routes, pair, list, 16 * self.max_goals)
            kept[:] = [flat] + [r for r in kept if not np.array_equal(r, flat)][:3]
        return result.cells

    @property
    def _index_type(self) -> type:
        """The smallest integer type that holds a flat cell index of this grid."""
        n = self.grid.width * self.grid.height
        return np.int16 if n <= 2 ** 15 else np.int32 if n <= 2 ** 31 else np.int64

    def _shared(self, flat: np.ndarray) -> tuple[Cell, ...]:
        """A kept route's cells, built again from its flat indices, as one shared ``(x, y)``
        object per grid cell.

        The kept routes (up to four for each of ``16 * max_goals`` (start, goal) pairs) are
        stored as flat indices only, in the smallest integer type the grid allows: 2 bytes a
        cell on warehouse_100 instead of 8 for an int64 index plus 8 for a tuple slot. There
        some 600 routes an hour are added until the bound; kept compact, the simulation's
        peak RSS at 8 h / 24 h is 636 / 656 MB instead of 639 / 665 MB. Building the tuple
        again when a route is reused costs a few microseconds."""
        if self._cells is None:
            g = self.grid
            self._cells = [(x, y) for y in range(g.height) for x in range(g.width)]
        cells = self._cells
        return tuple(cells[i] for i in flat.tolist())


def _flat(grid: Grid, cells: tuple[Cell, ...]) -> np.ndarray:
    xy = np.array(cells, dtype=np.int64).reshape(-1, 2)
    return xy[:, 1] * grid.width + xy[:, 0]


def _seed_for(seed: object, agent: object, attempt: int) -> object:
    if seed is None or isinstance(seed, (int, np.integer)):
        key = (int(agent) % 2 ** 63 if isinstance(agent, (int, np.integer)) else 0, attempt)
        return np.random.SeedSequence(None if seed is None else int(seed), spawn_key=key)
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + (attempt,))
    return seed  # a Generator: it advances on its own


class _Timer:
    """Follows a route through the reservations, step by step."""

    def __init__(self, table: ReservationTable, agent: object, t0: int, *,
                 heading: int | None = None, turn_steps: int = 0) -> None:
        self.table = table
        self.agent = agent
        self.t0 = t0
        self.heading = heading
        self.turn_steps = turn_steps
        self._iv: dict[Cell, tuple[list[int], list[int]]] = {}
        self._still: int | None = None

    @property
    def still(self) -> int:
        """After this step nothing moves any more: waiting longer cannot help."""
        if self._still is None:
            self._still = max(self.t0, self.table.horizon()) + 1
        return self._still

    def free(self, cell: Cell, t: int) -> bool:
        iv = self._iv.get(cell)
        if iv is None:
            got = self.table.safe_intervals(cell, agent=self.agent, after=self.t0)
            iv = self._iv[cell] = ([a for a, _ in got], [b for _, b in got])
        i = bisect.bisect_right(iv[0], t) - 1
        return i >= 0 and t <= iv[1][i]

    def conflict(self, route: tuple[Cell, ...], goal_from: int, *,
                 longest: bool = False) -> Cell | None:
        """The conflicting point of ``route``: the first cell a greedy follower (turn, then
        move when possible, wait while its own cell stays free) cannot enter in time.

        ``longest``: when the follower gets through, the cell it waited longest to enter
        (the goal excepted), None when it waited for none; without ``longest`` the goal is
        returned then."""
        table = self.table
        cnt, lo, hi, ag = table.arrays()
        scratch = np.empty(2 * (int(cnt.max()) + 2), dtype=np.int64)
        turns, _, head0 = turn_args(self.turn_steps, self.heading, 8)
        waited = np.zeros(len(route), dtype=np.int64)
        k = _follow(_flat(table.grid, route), np.int64(self.t0), np.int64(goal_from),
                    np.int64(self.still), cnt, lo, hi, ag, np.int64(table.dt_steps),
                    np.int64(_agent_key(self.agent)), np.int64(table.grid.width), scratch,
                    turns, head0, waited)
        if not longest or k < len(route) - 1:
            return route[k]
        if len(route) < 2:   # start and goal are one cell: nothing to enter
            return None
        j = int(np.argmax(waited[:-1]))
        return route[j] if waited[j] > 0 else None


def pp_iac(grid: Grid, start: Cell, goal: Cell, *, reservations: ReservationTable | None = None,
           agent: int | None = None, start_time: int = 0, connectivity: int = 4,
           avoid: object = None, seed: object = None, attempts: int = 10,
           max_wait: int | None = 0, corridor: int = 1, deadline: float | None = None,
           should_stop: Callable[[], bool] | None = None,
           colony_cache: ColonyCache | None = None, heading: int | None = None,
           turn_steps: int = 0, fallback: bool = False, straighten: bool = True,
           **colony: object) -> Plan:
    """A conflict-free plan from an IAC route repaired by waits and obstacles (module doc).

    ``attempts`` bounds the IAC routes tried, ``max_wait`` the steps of waiting and side
    stepping accepted without a re-route (None: any), ``corridor`` the cells around the
    route usable for side steps. ``colony`` options go to :func:`planner.aco.iac.iac`
    (``ants``, ``iterations``, ``alpha``, ``beta``, ``rho``, ...); ``seed`` seeds one child
    stream per agent and attempt. ``deadline`` is a :func:`time.perf_counter` value after
    which no new attempt starts. ``should_stop`` is asked before each attempt and by the
    colony between its chunks of iterations; True raises
    :class:`~planner.errors.PlanningInterrupted`. ``colony_cache``: a :class:`ColonyCache`
    of this grid, kept across calls (None: every call starts from scratch). ``heading`` and
    ``turn_steps``: the start heading and the steps of a 90 degree turn in place, as for
    :func:`planner.sipp.sipp` (0: omnidirectional). ``fallback``: SIPP on the whole map when
    the loop gives up (module docstring). ``straighten``: take the needless turns out of each
    colony route before it is timed (module docstring, *Straightening*; only with
    ``turn_steps > 0`` on a 4-connected grid).

    >>> from planner import Grid
    >>> from planner.validate import validate
    >>> grid = Grid.from_strings(["....", "....", "...."])
    >>> plan = pp_iac(grid, (0, 0), (3, 2), heading=0, turn_steps=2, seed=1)
    >>> plan.cost, validate(grid, [plan], turn_steps=2)   # 5 moves and one quarter turn
    (7, None)
    """
    iac = _colony()
    allowed = _colony_options()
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
    if colony_cache is not None and not isinstance(colony_cache, ColonyCache):
        raise ParameterError(f"colony_cache: expected a planner.pp_iac.ColonyCache or None, "
                             f"got {type(colony_cache).__name__}")
    if colony_cache is not None and colony_cache.grid is not grid:
        raise ParameterError("colony_cache: the cache belongs to another grid")
    if not isinstance(fallback, bool):
        raise ParameterError(f"fallback: expected True or False, got {fallback!r}")
    if not isinstance(straighten, bool):
        raise ParameterError(f"straighten: expected True or False, got {straighten!r}")
    table, start, goal, t0 = check_request(grid, start, goal, reservations, start_time,
                                           connectivity)
    turn_steps = _check_turn_steps(turn_steps)
    heading = _check_heading(heading)
    mask = avoid_mask(grid, avoid)

    def fail(kind: str, detail: str = "") -> NoPathError:
        reason = detail or explain_failure(table, start, goal, agent=agent, start_time=t0,
                                           avoid=mask, status=kind)
        return NoPathError(start, goal, agent=agent, reason=reason)

    timer = _Timer(table, agent, t0, heading=heading, turn_steps=turn_steps)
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
    out_of_time = False
    for attempt in range(attempts):
        if deadline is not None and time.perf_counter() > deadline:
            why = "time limit reached"
            out_of_time = True
            break
        if should_stop is not None and should_stop():
            raise PlanningInterrupted(f"agent {agent}: pp-iac interrupted by a stop request "
                                      f"before attempt {attempt + 1}")
        try:
            if colony_cache is None:
                own = Grid(blocked, pitch=grid.pitch, name=grid.name)
                route = iac(own, start, goal, connectivity=connectivity,
                            seed=_seed_for(seed, agent, attempt), should_stop=should_stop,
                            **colony).cells
            else:
                route = colony_cache.route(start, goal, (blocked & ~grid.blocked).ravel(),
                                           connectivity=connectivity,
                                           seed=_seed_for(seed, agent, attempt),
                                           should_stop=should_stop, colony=colony)
        except NoPathError:
            what = f"the conflict points {obstacles}" if obstacles else "the avoided start cells"
            why = f"{what} cut the route to the goal (pp-iac, attempt {attempt + 1})"
            break
        if straighten and turn_steps and connectivity == 4:
            route = _straightened(grid, tuple(route), blocked, heading, turn_steps)
        outside = np.ones(grid.width * grid.height, dtype=bool)
        inside = _flat(grid, route)
        outside[inside] = False
        for ring in range(corridor):   # each ring around what is inside so far
            near = nbr[inside if ring == 0 else np.flatnonzero(~outside)].ravel()
            outside[near[near >= 0]] = False
        try:
            plan = sipp(grid, start, goal, reservations=table, agent=agent, start_time=t0,
                        connectivity=connectivity, avoid=outside | mask.astype(bool),
                        heading=heading, turn_steps=turn_steps)
        except NoPathError:
            plan = None
            point = timer.conflict(tuple(route), goal_from)
        else:
            if best is None or plan.cost < best.cost:
                best = plan
            # the route's own schedule: its moves and its turns, no waiting for traffic
            own = _with_turns(tuple(route), heading, turn_steps)
            waits = plan.cost - (len(own) - 1)
            if max_wait is None or waits <= max_wait:
                # the cheapest timed plan so far: a detour without waits must not beat a
                # shorter route with a short wait found on an earlier attempt
                return best
            point = timer.conflict(tuple(route), goal_from, longest=True)
            if point is None:
                why = ("the IAC route waits for traffic only to enter its goal, which cannot "
                       "become an obstacle (pp-iac)")
                break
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
    if fallback and not out_of_time:
        try:
            plan = sipp(grid, start, goal, reservations=table, agent=agent, start_time=t0,
                        connectivity=connectivity, avoid=mask, heading=heading,
                        turn_steps=turn_steps)
        except NoPathError:
            why += "; SIPP on the whole map found none either"
        else:
            if colony_cache is not None:
                colony_cache.stats["fallbacks"] += 1
            return plan
    raise fail("none", why)


def _with_turns(route: tuple[Cell, ...], heading: int | None,
                turn_steps: int) -> tuple[Cell, ...]:
    """``route`` with each turn's waits on its turn cell: the schedule of an AGV that meets
    no traffic (``route`` itself when ``turn_steps`` is 0). One table lookup per move (row 8
    of :func:`planner.grid.turn_rows`: the unknown heading, no turn)."""
    if not turn_steps:
        return route
    rows = turn_rows(turn_steps)
    h = 8 if heading is None else heading
    u = route[0]
    out = [u]
    for v in route[1:]:
        d = _HEADING.get((v[0] - u[0], v[1] - u[1]))
        if d is None:
            d = _move_heading(u, v)   # raises: not one move
        n = rows[h][d]
        if n:
            out.extend([u] * n)
        out.append(v)
        h, u = d, v
    return tuple(out)


def _straightened(grid: Grid, route: tuple[Cell, ...], blocked: np.ndarray,
                  heading: int | None, turn_steps: int) -> tuple[Cell, ...]:
    """``route`` with its needless turns taken out (module docstring, *Straightening*):
    each stretch monotone in x and y replaced by the path of its box with the fewest quarter
    turns, the turns at the stretches' ends included. ``blocked`` (``(height, width)`` bool)
    holds every cell the route may not use. Same length, same start and goal, same
    stretch ends; ``route`` itself when nothing changes."""
    flat = _flat(grid, route)
    w = grid.width
    out = _straighten(flat, blocked.ravel(), np.int64(w),
                      np.int64(8 if heading is None else heading), turn_table(turn_steps))
    if np.array_equal(out, flat):
        return route
    return tuple((i % w, i // w) for i in out.tolist())


@njit(cache=True)
def _straighten(flat, blocked, width, head0, turns):
    """The kernel of :func:`_straightened`: ``flat`` cell indices of a 4-connected route
    (unit moves, no waits), ``blocked`` flat bool, ``head0`` the start heading (8: unknown),
    ``turns`` :func:`planner.grid.turn_table`. A route that is not a chain of unit moves is
    returned as it is."""
    n = flat.size
    out = flat.copy()
    if n < 3:
        return out
    xs = flat % width
    ys = flat // width
    # 1. maximal stretches monotone in x and in y (a stretch ends where either reverses)
    bounds = np.empty(n, dtype=np.int64)
    nb = 1
    bounds[0] = 0
    sx = 0
    sy = 0
    for k in range(1, n):
        dx = xs[k] - xs[k - 1]
        dy = ys[k] - ys[k - 1]
        if abs(dx) + abs(dy) != 1:
            return out
        if (dx != 0 and sx != 0 and dx != sx) or (dy != 0 and sy != 0 and dy != sy):
            bounds[nb] = k - 1   # a reversal: the new stretch starts with this move
            nb += 1
            sx = dx
            sy = dy
        else:
            sx = dx if dx != 0 else sx
            sy = dy if dy != 0 else sy
    bounds[nb] = n - 1
    nb += 1
    # 2. one dynamic programme over the stretches' boxes: state (cell, heading of the move
    # that entered it: 0 along x, 1 along y), cost the turn steps so far
    box = np.empty((nb - 1, 4), dtype=np.int64)   # per stretch: gx, gy and its box's sides
    offset = np.zeros(nb, dtype=np.int64)         # per stretch: its first state
    for s in range(nb - 1):
        p, q = bounds[s], bounds[s + 1]
        box[s, 0] = np.sign(xs[q] - xs[p])
        box[s, 1] = np.sign(ys[q] - ys[p])
        box[s, 2] = abs(xs[q] - xs[p])
        box[s, 3] = abs(ys[q] - ys[p])
        offset[s + 1] = offset[s] + 2 * (box[s, 2] + 1) * (box[s, 3] + 1)
    inf = np.int64(1) << 60
    cost = np.full(offset[nb - 1], inf, dtype=np.int64)
    pred = np.full(offset[nb - 1], -1, dtype=np.int8)
    entry = np.full(2 * (nb - 1), 8, dtype=np.int64)   # heading entering each stretch's moves
    cost_in = np.full(9, inf, dtype=np.int64)
    cost_in[head0] = 0
    for s in range(nb - 1):
        x0, y0 = xs[bounds[s]], ys[bounds[s]]
        gx, gy, a_n, b_n = box[s, 0], box[s, 1], box[s, 2], box[s, 3]
        # MOVES_4 order (1, 0), (0, 1), (-1, 0), (0, -1): x headings are even, y headings odd
        hx = 0 if gx > 0 else 2
        hy = 1 if gy > 0 else 3
        start = np.full(2, inf, dtype=np.int64)
        for d in range(2):
            if (d == 0 and a_n == 0) or (d == 1 and b_n == 0):
                continue
            hd = hx if d == 0 else hy
            for h in range(9):
                if cost_in[h] < inf and cost_in[h] + turns[h, hd] < start[d]:
                    start[d] = cost_in[h] + turns[h, hd]
                    entry[2 * s + d] = h
        base = offset[s]
        t_xy = turns[hx, hy]
        t_yx = turns[hy, hx]
        for a in range(a_n + 1):
            for b in range(b_n + 1):
                if a == 0 and b == 0:
                    continue
                cell = (x0 + a * gx) + (y0 + b * gy) * width
                if blocked[cell]:
                    continue
                i = base + 2 * (a * (b_n + 1) + b)
                if a > 0:   # entered by a move along x, from (a - 1, b)
                    if a == 1 and b == 0:
                        cost[i] = start[0]
                    else:
                        j = base + 2 * ((a - 1) * (b_n + 1) + b)
                        if cost[j] <= cost[j + 1] + t_yx:
                            cost[i], pred[i] = cost[j], 0
                        else:
                            cost[i], pred[i] = cost[j + 1] + t_yx, 1
                if b > 0:   # entered by a move along y, from (a, b - 1)
                    if a == 0 and b == 1:
                        cost[i + 1] = start[1]
                    else:
                        j = base + 2 * (a * (b_n + 1) + b - 1)
                        if cost[j + 1] <= cost[j] + t_xy:
                            cost[i + 1], pred[i + 1] = cost[j + 1], 1
                        else:
                            cost[i + 1], pred[i + 1] = cost[j] + t_xy, 0
        e = offset[s + 1] - 2   # the box's far corner
        if cost[e] >= inf and cost[e + 1] >= inf:
            return out   # cannot happen: the route itself runs through the box
        cost_in[:] = inf
        cost_in[hx] = cost[e]
        cost_in[hy] = cost[e + 1]
    # 3. back from the goal: each stretch's cells, then the heading it was entered with
    s = nb - 2
    e = offset[nb - 1] - 2
    d = 0 if cost[e] <= cost[e + 1] else 1
    while s >= 0:
        p = bounds[s]
        x0, y0 = xs[p], ys[p]
        gx, gy, a, b = box[s, 0], box[s, 1], box[s, 2], box[s, 3]
        b_n = b
        while True:
            out[p + a + b] = (x0 + a * gx) + (y0 + b * gy) * width
            if a + b == 1:   # the stretch's first move: d is its heading's axis
                break
            nd = pred[offset[s] + 2 * (a * (b_n + 1) + b) + d]
            if d == 0:
                a -= 1
            else:
                b -= 1
            d = nd
        d = entry[2 * s + d] % 2   # the axis of the previous stretch's last move
        s -= 1
    return out


@njit(cache=True)
def _own_table(nbr, extra, cells, offsets, width):
    """The move table ``nbr`` with the cells ``cells`` (flags ``extra``) blocked as well:
    what :meth:`Grid.neighbor_table` gives for the grid with them blocked (no corner
    cutting), patched around those cells only."""
    out = nbr.copy()
    n, k = nbr.shape
    height = n // width
    for b in cells:
        bx, by = b % width, b // width
        for y in range(max(by - 1, 0), min(by + 2, height)):
            for x in range(max(bx - 1, 0), min(bx + 2, width)):
                u = y * width + x
                for m in range(k):
                    v = out[u, m]
                    if v < 0:
                        continue
                    dx, dy = offsets[m, 0], offsets[m, 1]
                    if extra[u] or extra[v] or (dx != 0 and dy != 0 and (
                            extra[u + dx] or extra[u + dy * width])):
                        out[u, m] = -1
    return out


@njit(cache=True)
def _shortest(nbr, cost, start, goal, width):
    """The length of a shortest route: breadth-first when 4-connected (every move costs 1),
    else A* with the octile bound; inf if there is none."""
    n, k = nbr.shape
    if k == 4:
        dist = np.full(n, -1, dtype=np.int64)
        queue = np.empty(n, dtype=np.int64)
        dist[start] = 0
        queue[0] = start
        head, tail = 0, 1
        while head < tail:
            u = queue[head]
            head += 1
            if u == goal:
                return float(dist[u])
            for m in range(k):
                v = nbr[u, m]
                if v >= 0 and dist[v] < 0:
                    dist[v] = dist[u] + 1
                    queue[tail] = v
                    tail += 1
        return np.inf
    gx, gy = goal % width, goal // width
    best = np.full(n, np.inf)
    best[start] = 0.0
    heap = [(0.0, 0.0, start)]
    while len(heap) > 0:
        _, d, u = heapq.heappop(heap)
        if u == goal:
            return d
        if d > best[u]:
            continue
        for m in range(k):
            v = np.int64(nbr[u, m])
            if v < 0:
                continue
            nd = d + cost[u, m]
            if nd < best[v] - 1e-12:
                best[v] = nd
                dx = abs(v % width - gx)
                dy = abs(v // width - gy)
                h = dx + dy + (math.sqrt(2.0) - 2.0) * min(dx, dy)
                heapq.heappush(heap, (nd + h - 1e-9, nd, v))
    return np.inf


@njit(cache=True)
def _route_length(nbr, cost, cells):
    """The length of the route ``cells`` (flat indices) under ``nbr``; inf if a move of it
    is not legal there."""
    k = nbr.shape[1]
    total = 0.0
    for j in range(1, cells.shape[0]):
        u, v = cells[j - 1], cells[j]
        ok = False
        for m in range(k):
            if nbr[u, m] == v:
                total += cost[u, m]
                ok = True
                break
        if not ok:
            return np.inf
    return total


@njit(cache=True)
def _free_until(c, t, cnt, lo, hi, ag, dt, own, t0, scratch):
    """The last step of the safe interval of cell ``c`` holding step ``t``; -1 if none."""
    half = scratch.shape[0] // 2
    k = _fill_intervals(c, cnt, lo, hi, ag, dt, own, t0, scratch[:half], scratch[half:], 0)
    for j in range(k):
        if scratch[j] <= t and t <= scratch[half + j]:
            return scratch[half + j]
    return -1


@njit(cache=True)
def _next_free(c, t, cnt, lo, hi, ag, dt, own, t0, scratch):
    """The first step at or after ``t`` at which cell ``c`` is free; FOREVER if none."""
    half = scratch.shape[0] // 2
    k = _fill_intervals(c, cnt, lo, hi, ag, dt, own, t0, scratch[:half], scratch[half:], 0)
    for j in range(k):
        if scratch[half + j] >= t:
            return max(t, scratch[j])
    return FOREVER


@njit(cache=True)
def _direction(u, v, width):
    """The heading (:mod:`planner.grid`, the MOVES_8 order) of the move between flat cells."""
    dx = v % width - u % width
    dy = v // width - u // width
    if dy == 0:
        return 0 if dx > 0 else 2
    if dx == 0:
        return 1 if dy > 0 else 3
    if dy > 0:
        return 4 if dx > 0 else 5
    return 6 if dx < 0 else 7


@njit(cache=True)
def _follow(route, t0, goal_from, still, cnt, lo, hi, ag, dt, own, width, scratch, turns,
            head0, waited):
    """:meth:`_Timer.conflict` compiled: the index in ``route`` (flat cells) of the first
    cell the greedy follower cannot enter in time (the last index if it arrives).
    ``waited[i]`` (zeros on entry) gets the steps it waited for traffic before entering
    ``route[i]`` (its turns not counted).

    Before each move the follower turns: it stays on its cell until ``turns[heading, d]``
    steps after its arrival there (``heading`` 8: unknown, free), and fails on the next
    cell if its own does not stay free that long. Waits jump from one possible departure to
    the next (the next step the cell ahead is free; for the goal, the step from which it
    can be kept), so a long wait costs a few interval look-ups, not one check per step."""
    n = route.shape[0]
    t = t0
    i = 0
    arrived = t0
    head = head0
    while i < n - 1:
        u, v = route[i], route[i + 1]
        into_goal = i + 1 == n - 1
        d = _direction(u, v, width)
        ready = arrived + turns[head, d]
        if t < ready:
            if _free_until(u, t + 1, cnt, lo, hi, ag, dt, own, t0, scratch) < ready:
                return i if into_goal else i + 1
            t = ready
        diagonal = d >= 4
        if (_free_until(v, t + 1, cnt, lo, hi, ag, dt, own, t0, scratch) >= t + 1
                and not _move_blocked(u, v, t, diagonal, width, cnt, lo, hi, ag, dt, own)
                and (not into_goal or t + 1 >= goal_from)):
            t += 1
            i += 1
            arrived = t
            head = d
            continue
        # the follower may wait on u up to step `last`: while u stays free, not past `still`
        last = min(_free_until(u, t + 1, cnt, lo, hi, ag, dt, own, t0, scratch), still)
        nxt = max(t + 1, _next_free(v, t + 2, cnt, lo, hi, ag, dt, own, t0, scratch) - 1)
        if into_goal:
            nxt = max(nxt, goal_from - 1)
        if last <= t or nxt > last:
            return i if into_goal else i + 1
        waited[i + 1] += nxt - t
        t = nxt
    return n - 1
