"""Route every dispatch with prioritized planning against one shift-long reservation table.

Time: the planner counts integer steps of ``step_s = pitch / v`` seconds (one cell at speed
v); step ``k`` is simulated time ``k * step_s``. A request made at time ``t`` is planned to
start at step ``ceil(t / step_s)``, the first step boundary not in the past.

Batching: all AGVs whose requests share a start step are planned together, at that step's
boundary, in battery order (lowest SoC first; urgent AGVs before all others), against the
reservations of AGVs already under way (Algorithm 1 with the start cells of lower-priority
AGVs avoided). Waiting for the boundary makes the priority order mean what the paper says:
two AGVs that finish loading a few tenths of a second apart are still ranked by battery, not
by who asked first. It is not free: a route waits half a plan step on average before it
starts (measured by a helper's audit on 2026-12-18: 0.53 s a route on factory_20, 0.55 s on
warehouse_100, about 1 % of a task's lead time), where a fleet manager's control cycle is
0.1-0.5 s.
Idle AGVs are obstacles at their cells (``ReservationTable.park``); an AGV that arrives parks
at its goal until its next plan.

Failure: when the batch cannot be planned, the AGV the planner names is taken out, its
parking reservation restored, and the rest re-planned; the failed AGV gets ``None`` and asks
again after ``retry_s`` (the simulation counts it as a re-plan and records the wait).

Movable AGVs in the way: when a request fails and movable AGVs (standing waiting: idle,
parked, in a line; ``blockers``) stand on the requester's shortest path, they are planned
together with it at once, each towards the free parking place the world chose for it off that
path (:mod:`agv_des.sim.places`); their routes go to ``on_aside``, which makes their processes
drive them.

Deadlock: an AGV whose request failed :data:`DEADLOCK_AFTER` times in a row is deadlocked
(two AGVs facing each other in a one-cell corridor, each with its goal behind the other, is
the classic case: revised PP avoids the other's start cell, so neither can be planned). It
is detected at its second failed request, one retry interval after the first. Resolution:
the AGVs found stuck at one batch are split into groups that stand in each other's way (one
stands on another's shortest path to its goal, directly or through a third), and each group
is resolved on its own, one after the other: on a big jammed floor a batch finds a dozen
AGVs stuck in unrelated jams, and planned as one they fail whenever any of the jams does
(measured on 1000 AGVs: 4 of 289 resolved, 251 s of a 459 s run). A group's AGVs are
planned together with the movable AGVs on their shortest paths (sent to
free parking places, or stepping aside and back when none is free), by plain prioritized
planning (start cells not avoided: a lower AGV may move out of the way) with up to
:data:`RESOLVE_RESTARTS` random priority orders. When none works, each stuck AGV in turn is
planned first with a later start (:data:`RESOLVE_WAITS`), standing where it is while the
others move aside: the first-planned AGV would otherwise drive at once, and an AGV that has
to turn in place to get out of its way cannot escape in time (two AGVs facing each other in
a corridor with 2 s turns). Each attempt is reported through
``on_conflict`` as a ``deadlock`` record saying whether it was resolved; the simulation's
watchdog ends a run that stays stuck.

Back-off: an unresolved group is not tried again at every retry while nothing around it
changed. A group's surroundings are the AGVs standing or bound for a cell of its shortest
paths (each with that cell) and the movable ones among them; a stuck AGV whose surroundings
are the same as at its last unresolved try waits: after its ``n``-th unresolved resolution in
a row, ``min(2 ** (n - 1),`` :data:`RESOLVE_BACKOFF_MAX` ``)`` more failed requests (with a
5 s retry: the 2nd, 3rd, 5th, 9th, 17th, 25th, ... failed request, at most every 40 s). Its
plain requests go on at every retry and are planned as usual, and a group is tried when one
of its AGVs is due or its surroundings changed. Measured on the 1000-AGV benchmark floor (10
simulated minutes, jammed by a demand over its packing stations' capacity): 2908 of 3040
resolutions failed, 270 AGVs tried up to 65 times each, 292 s of a 725 s run; a third of the
132 that succeeded did so after ten or more failures, so a plain back-off (526 s) resolved
fewer (83) and delivered fewer tasks (125 against 140).

Late AGVs (``[execution] replan``): the executor knows which AGVs run more than
``replan_after_s`` behind their plans; their reservations are stale (in the past), and a
plan made against them would route AGVs into cells a late AGV still stands in. ``late``
gives their remaining routes re-timed to where they really are (from the next step on, at
the cell they stand at or are committed to, until they can move, then their planned route
shifted by their lateness; a body halted between two nodes covers both cells), and every
batch puts those into the table before it plans. Such plans are checked against the
dependency graph in full (``accept`` with ``trust_order=False``): they are not ordered by
the graph's planned times. :meth:`Traffic.replan` plans AGVs standing late at a node of
their plans anew, from there to the same goal (the world's re-planning of late AGVs and
their dependants).

Stop requests: ``should_stop`` is passed to the planner, which raises
:class:`planner.errors.PlanningInterrupted` within about 0.1 s of wall time; the world ends the
run with its partial report.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable

import simpy

from planner.astar import astar
from planner.errors import PlannerError
from planner.grid import Cell, Grid, end_heading, heading, turn_rows
from planner.pp_iac import ColonyCache
from planner.prioritized import Agent, prioritized_plan
from planner.reservations import Plan, ReservationTable

__all__ = ["DEADLOCK_AFTER", "RESOLVE_BACKOFF_MAX", "RESOLVE_RESTARTS", "Route", "Traffic",
           "planned_waits"]

log = logging.getLogger(__name__)

#: Consecutive failed requests after which an AGV counts as deadlocked.
DEADLOCK_AFTER = 2
#: Random priority orders tried when resolving a deadlock.
RESOLVE_RESTARTS = 20
#: Then, per stuck AGV, start delays tried for it (in quarter turns, or steps when AGVs turn
#: in no time) while the others get out of its way.
RESOLVE_WAITS = (2, 4, 8, 16)
#: The most failed requests an AGV waits between two unresolved resolutions (module docstring).
RESOLVE_BACKOFF_MAX = 8


@dataclass(frozen=True)
class Route:
    """A committed plan: ``cells[i]`` is reached at ``times[i]`` (s); waits repeat a cell."""

    agv: int
    cells: tuple[Cell, ...]
    times: tuple[float, ...]
    start_step: int
    wait_steps: int          # planned waits (steps the AGV stands still on its way)
    priority_rank: int       # 0 = planned first in its batch
    batch_size: int

    @property
    def arrival_s(self) -> float:
        return self.times[-1]


@dataclass
class _Request:
    agv: int
    goal: Cell
    battery: float
    urgent: int       # > 0: planned before the battery order, the most urgent first
    event: simpy.Event
    #: a branch off the AGV's plan under way: (cell, step, heading there, node index)
    branch: tuple[Cell, int, int | None, int] | None = None
    keep: tuple | None = None    # what the branch replaces, put back when it fails


def _urgency(r: _Request) -> tuple:
    """The order of urgent requests: the most urgent first; among AGVs carrying tasks of one
    priority the battery order (lowest SoC first), among those of ``policy.urgent_agvs``
    the AGV number."""
    return (-r.urgent, r.battery if r.urgent <= 100 else 0.0, r.agv)


class Traffic:
    """Plans routes for AGVs; one instance per simulation."""

    def __init__(self, env: simpy.Environment, grid: Grid, *, connectivity: int, dt_steps: int,
                 step_s: float, planner: str, planner_options: dict, seed: int,
                 on_plan: Callable[[float, int, float], None] | None = None,
                 on_conflict: Callable[[str, int, str], None] | None = None,
                 blockers: Callable[[list[int], set[Cell]], list[tuple[int, Cell]]] | None = None,
                 on_aside: Callable[[int, "Route"], None] | None = None,
                 should_stop: Callable[[], bool] | None = None, turn_steps: int = 0) -> None:
        self.env = env
        self.grid = grid
        self.connectivity = connectivity
        self.step_s = float(step_s)
        self.planner = planner
        self.options = dict(planner_options)
        self.seed = int(seed)
        self.table = ReservationTable(grid, dt_steps=dt_steps)
        self.cells: dict[int, Cell] = {}
        #: steps of a quarter turn in place (0: omnidirectional) and each AGV's heading
        #: after its last route (None before its first move: the first turn is free)
        self.turn_steps = int(turn_steps)
        self.headings: dict[int, int | None] = {}
        self._pending: list[_Request] = []
        self._batch_step: int | None = None   # start step of the batch being gathered
        #: (time, start step, priority order) of recent batches, for reports and tests
        self.batches: deque[tuple[float, int, tuple[int, ...]]] = deque(maxlen=10_000)
        self.shared_branch_starts = 0   # branches not planned: another left from their node
        self._on_plan = on_plan
        self._on_conflict = on_conflict
        self._blockers = blockers
        self._on_aside = on_aside
        self._should_stop = should_stop
        #: asked whether a solved batch's routes may be executed (the dependency graph stays
        #: free of cycles); None: always
        self.accept: Callable[..., bool] | None = None
        #: (first step, AGVs to leave out, graph=...) -> [(agv, cells from that step, extra
        #: cell or None)]: remaining routes of AGVs running late, re-timed (module docstring)
        self.late: Callable[..., list[tuple[int, list[Cell], Cell | None]]] | None = None
        #: AGVs whose reservations were re-timed by the last batch (plans made then are
        #: checked against the dependency graph in full)
        self.retimed: tuple[int, ...] = ()
        # pp-iac: move tables, heuristics, pheromone and routes kept across the shift's batches
        self.colony_cache = ColonyCache(grid) if planner == "iac" else None
        self.fail_streak: dict[int, int] = {}
        #: per AGV: unresolved resolutions in a row, and the failed-request count at which
        #: the next may be tried (back-off, module docstring)
        self._misses: dict[int, int] = {}
        self._due: dict[int, int] = {}
        self._seen: dict[int, tuple] = {}   # surroundings at the last unresolved try
        self.batteries: dict[int, float] = {}
        self.calls = 0
        self.seconds = 0.0
        self._batches = 0

    def place(self, agv: int, cell: Cell) -> None:
        """Put an AGV at ``cell`` (its depot) at time 0: an obstacle until its first plan."""
        self.cells[agv] = tuple(cell)
        self.table.park(agv, tuple(cell), from_time=0)

    def step_at(self, t: float) -> int:
        """The first planner step at or after simulated time ``t``."""
        return int(math.ceil(t / self.step_s - 1e-9))

    def request(self, agv: int, goal: Cell, *, battery: float, urgent: int = 0,
                branch: tuple[Cell, int, int | None, int] | None = None) -> simpy.Event:
        """Ask for a route from the AGV's cell to ``goal``; the event's value is a
        :class:`Route`, or ``None`` when no conflict-free route was found this time.

        ``branch = (cell, step, heading, node)``: the AGV is under way, and the route is to
        leave its plan at ``cell``, reached at ``step`` with ``heading`` (node ``node`` of the
        executor's plan, :meth:`agv_des.sumo.bridge.SumoBridge.branch_point`): planned from
        there against the others, its own reservations from that step on given up. When no
        route is found, or the step has passed by the batch's boundary, the event gets
        ``None``, the plan under way keeps its reservations, and no deadlock is counted."""
        ev = self.env.event()
        self.batteries[agv] = float(battery)
        self._pending.append(_Request(agv, tuple(goal), float(battery), int(urgent), ev,
                                      branch=None if branch is None else
                                      (tuple(branch[0]), int(branch[1]), branch[2],
                                       int(branch[3]))))
        if self._batch_step is None:
            self._batch_step = self.step_at(self.env.now)
            self.env.process(self._plan_batch(self._batch_step))
        return ev

    def _plan_batch(self, k0: int):
        # gather every request made before the start step's boundary (timeout(0) at least,
        # so that all requests of this instant join)
        yield self.env.timeout(max(k0 * self.step_s - self.env.now, 0.0))
        batch, self._pending = self._pending, []
        self._batch_step = None
        now = self.env.now
        self.table.prune(before=k0 - 2 * self.table.dt_steps - 2)
        results: dict[int, Route | None] = {}
        # a branch leaves its node at a later step; the planner takes one start cell an agent,
        # so of two branches off one node (two AGVs due through it at different times) the
        # one due first is planned and the other drives on as it was (it may ask again; they
        # had stopped factory_20 with an internal error, 12 AGVs, seed 0, at 2.3 h)
        taken = {self.cells[r.agv] for r in batch if r.branch is None}
        for r in sorted((r for r in batch if r.branch is not None),
                        key=lambda r: (r.branch[1], r.agv)):
            if r.branch[1] <= k0 or r.branch[0] in taken:   # too late (it is there), or shared
                self.shared_branch_starts += r.branch[1] > k0
                results[r.agv] = None
                batch.remove(r)
                r.event.succeed(None)
                continue
            taken.add(r.branch[0])
            r.keep = (self.table.snapshot([r.agv]), self.cells[r.agv],
                      self.headings.get(r.agv))
            self.cells[r.agv], self.headings[r.agv] = r.branch[0], r.branch[2]
        starts = {r.agv: k0 if r.branch is None else r.branch[1] for r in batch}
        cuts = {r.agv: r.branch[3] for r in batch if r.branch is not None}
        todo = sorted(batch, key=lambda r: r.agv)
        self._retime(k0, {r.agv for r in batch})
        while todo:
            agents = [Agent(id=r.agv, start=self.cells[r.agv], goal=r.goal, battery=r.battery,
                            start_time=starts[r.agv], heading=self.headings.get(r.agv))
                      for r in todo]
            urgent = tuple(r.agv for r in sorted(todo, key=_urgency) if r.urgent)
            self.table.release_many({r.agv: starts[r.agv] for r in todo})
            res = self._plan(agents, now, urgent=urgent)
            rejected = self._rejected(res, cutting=cuts) if res.solved and self.accept else None
            if rejected is not None:
                # executing this batch could deadlock the dependency graph: the AGV whose
                # route closes the cycle waits for its next try, the others are re-planned
                for r in todo:
                    self._back(r, k0)
                if self._on_conflict is not None:
                    self._on_conflict("plan_rejected", rejected,
                                      "its route would close a cycle in the dependency graph")
                results[rejected] = None
                todo = [r for r in todo if r.agv != rejected]
                continue
            if res.solved:
                order = list(res.order)
                self.batches.append((now, k0, tuple(order)))
                for r in todo:
                    route = self._route(res.plans[r.agv], rank=order.index(r.agv), size=len(todo))
                    results[r.agv] = route
                    self.cells[r.agv] = route.cells[-1]
                break
            failed = res.failed_agent
            log.debug("t=%.1f: planning failed for AGV %s: %s", now, failed, res.reason)
            for r in todo:  # nothing was committed: everyone is back where they stand
                self._back(r, k0)
            if failed is None or all(r.agv != failed for r in todo):
                for r in todo:
                    results[r.agv] = None
                break
            results[failed] = None
            todo = [r for r in todo if r.agv != failed]
        for r in batch:   # a branch not taken: the plan under way goes on as it was
            if r.branch is not None and results.get(r.agv) is None:
                _, self.cells[r.agv], self.headings[r.agv] = r.keep
        failed = [r for r in batch if results.get(r.agv) is None and r.branch is None]
        for r in batch:
            if r.branch is not None:
                continue
            if results.get(r.agv) is not None:
                self._unstuck(r.agv)
            else:
                self.fail_streak[r.agv] = self.fail_streak.get(r.agv, 0) + 1
        stuck = [r for r in failed if self.fail_streak[r.agv] >= DEADLOCK_AFTER]
        if stuck:
            results.update(self._resolve(stuck, k0, now, kind="deadlock"))
        for r in failed:  # first failures: movable AGVs in the way are sent aside at once
            if r.agv not in results or results[r.agv] is not None or r in stuck:
                continue
            results.update(self._resolve([r], k0, now, kind="move_aside"))
        for r in batch:
            r.event.succeed(results.get(r.agv))

    def _back(self, r: _Request, k0: int) -> None:
        """Nothing of ``r``'s batch was committed: its AGV holds again what it held."""
        if r.branch is None:
            self.table.park(r.agv, self.cells[r.agv], from_time=k0)
        else:
            self.table.restore(r.keep[0])

    def _plan(self, agents: list[Agent], now: float, *, urgent: tuple[int, ...] = ()):
        """One batch of prioritized planning against the table, committed when solved."""
        return self._batch(agents, now, priority="battery", urgent=urgent, **self.options)

    def _batch(self, agents: list[Agent], now: float, **kwargs):
        """Run one prioritized planning batch against the table (committed when solved),
        timed and counted: every batch, resolutions included, reaches ``on_plan`` (the run's
        planner_seconds and planner_calls)."""
        t0 = time.perf_counter()
        res = prioritized_plan(self.grid, agents, reservations=self.table,
                               planner=self.planner, connectivity=self.connectivity,
                               seed=self.seed + self._batches, commit=True,
                               should_stop=self._should_stop, colony_cache=self.colony_cache,
                               turn_steps=self.turn_steps, **kwargs)
        elapsed = time.perf_counter() - t0
        self.seconds += elapsed
        self.calls += 1
        self._batches += 1
        if self._on_plan is not None:
            self._on_plan(now, len(agents), elapsed)
        return res

    def _retime(self, k0: int, leave_out: set, *, replanning: bool = False) -> None:
        """Reservations of AGVs running late, re-timed from step ``k0`` (module docstring)."""
        self.retimed = ()
        if self.late is None:
            return
        done = []
        for agv, cells, extra in self.late(k0, leave_out, graph=not replanning):
            plan = Plan(agv, k0, tuple(cells))
            self.table.reserve(plan)
            if extra is not None:
                first = next((i for i, c in enumerate(cells) if c != cells[0]), len(cells))
                self.table.occupy(agv, extra, from_time=k0, to_time=k0 + first - 1)
            done.append(agv)
        self.retimed = tuple(done)

    def replan(self, starts: list[tuple[int, Cell, float, int | None]]) -> dict[int, Route]:
        """New routes for AGVs standing late at a node of their plans: ``(agv, cell, earliest
        start s, heading there)`` each, planned together (battery order) from there to the
        goal of their current route, against the rest, late AGVs re-timed. An AGV whose
        route cannot be found, or would close a cycle in the dependency graph, keeps its
        route (and its reservations); the others are planned without it. Returns the new
        routes by AGV."""
        now = self.env.now
        k0 = self.step_at(now)
        self.table.prune(before=k0 - 2 * self.table.dt_steps - 2)
        todo = sorted(starts)
        self._retime(k0, {a for a, _, _, _ in todo}, replanning=True)
        snap = self.table.snapshot([a for a, _, _, _ in todo])   # only theirs change
        res = None
        while todo:
            agents = [Agent(id=a, start=cell, goal=self.cells[a],
                            battery=self.batteries.get(a, 100.0),
                            start_time=max(k0, self.step_at(t)), heading=h)
                      for a, cell, t, h in todo]
            for a in agents:
                self.table.park(a.id, a.start, from_time=k0)
            res = self._plan(agents, now)
            drop = None
            if res.solved:
                drop = self._rejected(res, trust_order=False) if self.accept else None
                if drop is None:
                    break
            else:
                drop = res.failed_agent
            self.table.restore(snap)
            res = None
            todo = [s for s in todo if s[0] != drop] if drop is not None else []
        if res is None:
            return {}
        order = list(res.order)
        self.batches.append((now, k0, tuple(order)))
        out = {}
        for a, _, _, h in todo:
            self.headings[a] = h
            out[a] = self._route(res.plans[a], rank=order.index(a), size=len(todo))
        return out

    def _timed(self, plan) -> tuple[tuple[Cell, ...], tuple[float, ...]]:
        """A plan's cells and the simulated time (s) of each."""
        cells = plan.cells   # a Plan's cells are (int, int) tuples already
        return cells, tuple((plan.start_time + i) * self.step_s for i in range(len(cells)))

    def _rejected(self, res, *, trust_order: bool = True,
                  cutting: dict[int, int] | None = None) -> int | None:
        """The first AGV, in priority order, whose route added to those before it would close
        a cycle in the dependency graph (``accept``); None when the batch may run. Plans
        made against re-timed reservations are checked in full (``trust_order`` off)."""
        trust = trust_order and not self.retimed
        plans = [(agv, *self._timed(res.plans[agv])) for agv in res.order]
        # branches off plans under way (``request(branch=...)``)
        kw = {"cutting": cutting} if cutting else {}
        if self.accept(plans, trust_order=trust, **kw):   # the common case: one check
            return None
        # name one: the first whose route, with those before it, cannot run (a route may
        # also wait for a later one to move out of its way, so the whole batch comes last)
        for i in range(1, len(plans)):
            if not self.accept(plans[:i], trust_order=trust, **kw):
                return plans[i - 1][0]
        return plans[-1][0]

    def _route(self, plan, *, rank: int, size: int) -> Route:
        cells, times = self._timed(plan)
        start_heading = self.headings.get(plan.agent_id)
        self.headings[plan.agent_id] = end_heading(cells, start_heading)
        waits = planned_waits(cells, start_heading, self.turn_steps)
        return Route(agv=plan.agent_id, cells=cells, times=times, start_step=plan.start_time,
                     wait_steps=waits, priority_rank=rank, batch_size=size)

    def _resolve(self, stuck: list[_Request], k0: int, now: float, *,
                 kind: str) -> dict[int, Route]:
        """Plan stuck AGVs with the movable AGVs in their way (module docstring), each group
        of AGVs that stand in each other's way on its own."""
        path = self._shortest_paths(stuck)
        if kind != "deadlock":
            ids = [r.agv for r in stuck]
            moves = self._moves(ids, set().union(*(path[a] for a in ids)))
            return self._resolve_group(stuck, moves, k0, now, kind=kind)
        out: dict[int, Route] = {}
        bound: dict[Cell, list[int]] = {}
        for agv, cell in self.cells.items():
            bound.setdefault(cell, []).append(agv)
        for group in self._groups(stuck, path):
            ids = [r.agv for r in group]
            on_paths = set().union(*(path[a] for a in ids))
            moves = self._moves(ids, on_paths)
            seen = (frozenset(b for b, _ in moves),
                    frozenset((b, c) for c in on_paths for b in bound.get(c, ()) if b not in ids))
            if all(self.fail_streak[a] < self._due.get(a, 0) and self._seen.get(a) == seen
                   for a in ids):
                continue   # backing off (module docstring)
            routes = self._resolve_group(group, moves, k0, now, kind=kind)
            if not routes:
                for a in ids:
                    n = self._misses[a] = self._misses.get(a, 0) + 1
                    self._due[a] = self.fail_streak[a] + min(2 ** (n - 1), RESOLVE_BACKOFF_MAX)
                    self._seen[a] = seen
            out.update(routes)
        return out

    def _moves(self, ids: list[int], on_paths: set[Cell]) -> list[tuple[int, Cell]]:
        """The movable AGVs on ``on_paths`` (not in ``ids``), each with where it is sent."""
        return [(b, p) for b, p in (self._blockers(ids, on_paths) if self._blockers else [])
                if b not in ids]

    def _unstuck(self, agv: int) -> None:
        """An AGV got a route: its failure streak and back-off start again."""
        self.fail_streak[agv] = 0
        self._misses.pop(agv, None)
        self._due.pop(agv, None)
        self._seen.pop(agv, None)

    def _shortest_paths(self, stuck: list[_Request]) -> dict[int, set[Cell]]:
        """The cells of each stuck AGV's shortest path to its goal, ignoring traffic (empty
        when the goal cannot be reached)."""
        path: dict[int, set[Cell]] = {}
        for r in stuck:
            try:
                path[r.agv] = set(astar(self.grid, self.cells[r.agv], r.goal,
                                        connectivity=self.connectivity).cells)
            except PlannerError:
                path[r.agv] = set()
        return path

    def _groups(self, stuck: list[_Request],
                path: dict[int, set[Cell]]) -> list[list[_Request]]:
        """The stuck AGVs in groups: two are in one group when one stands on the other's
        shortest path to its goal, or through a third (module docstring); groups in the
        order of their first member."""
        root = {r.agv: r.agv for r in stuck}

        def find(a: int) -> int:
            while root[a] != a:
                root[a] = root[root[a]]
                a = root[a]
            return a

        for r in stuck:
            for s in stuck:
                if r.agv != s.agv and self.cells[s.agv] in path[r.agv]:
                    root[find(s.agv)] = find(r.agv)
        groups: dict[int, list[_Request]] = {}
        for r in stuck:
            groups.setdefault(find(r.agv), []).append(r)
        return list(groups.values())

    def _resolve_group(self, stuck: list[_Request], moves: list[tuple[int, Cell]], k0: int,
                       now: float, *, kind: str) -> dict[int, Route]:
        stuck = sorted(stuck, key=lambda r: (-self.fail_streak[r.agv], r.agv))
        ids = [r.agv for r in stuck]
        aside = [b for b, _ in moves]
        if kind == "move_aside" and not moves:
            return {}
        # the AGVs in the way go first: they clear the path, the stuck ones follow
        agents = [Agent(id=b, start=self.cells[b], goal=p, battery=self.batteries.get(b, 100.0),
                        start_time=k0, heading=self.headings.get(b)) for b, p in moves]
        agents += [Agent(id=r.agv, start=self.cells[r.agv], goal=r.goal, battery=r.battery,
                         start_time=k0, heading=self.headings.get(r.agv)) for r in stuck]
        self.table.release_many({a.id: k0 for a in agents})
        res = self._plan_plain(agents, RESOLVE_RESTARTS, now)
        waited = ""
        if not res.solved and kind == "deadlock" and len(stuck) > 1:
            # a higher-priority AGV plans its way at once and the others cannot get out of
            # it in time (turning in place makes the escape slower than the approach): one
            # stuck AGV, planned first, waits where it stands while the others move aside
            for waiter in ids:
                for delay in RESOLVE_WAITS:
                    d = delay * max(1, self.turn_steps)
                    first = next(a for a in agents if a.id == waiter)
                    order = [replace(first, start_time=k0 + d)] + \
                        [a for a in agents if a.id != waiter]
                    self.table.park(waiter, first.start, from_time=k0)
                    res = self._plan_plain(order, 0, now)
                    if res.solved:
                        waited = f", AGV {waiter} waiting {d} steps"
                        break
                    self.table.release(waiter, from_time=k0)
                if res.solved:
                    break
        who = ", ".join(map(str, ids)) + (f" (moving aside {', '.join(map(str, aside))})"
                                          if aside else "")
        rejected = self._rejected(res) if res.solved and self.accept else None
        if not res.solved or rejected is not None:
            for a in agents:
                self.table.park(a.id, self.cells[a.id], from_time=k0)
            if rejected is not None:
                reason = f"AGV {rejected}'s route would close a cycle in the dependency graph"
            else:
                reason = res.reason
            if self._on_conflict is not None and kind == "deadlock":
                self._on_conflict("deadlock", ids[0], f"unresolved: AGVs {who}: {reason}")
            return {}
        order = list(res.order)
        self.batches.append((now, k0, tuple(order)))
        out: dict[int, Route] = {}
        for a in agents:
            route = self._route(res.plans[a.id], rank=order.index(a.id), size=len(agents))
            self.cells[a.id] = route.cells[-1]
            if a.id in ids:
                out[a.id] = route
                self._unstuck(a.id)
            elif len(set(route.cells)) > 1 and self._on_aside is not None:
                self._on_aside(a.id, route)
        if self._on_conflict is not None and kind == "deadlock":
            self._on_conflict("deadlock", ids[0], f"resolved: AGVs {who}, "
                                                  f"{res.restarts} restarts{waited}")
        return out

    def _plan_plain(self, agents: list[Agent], restarts: int, now: float):
        """Classic prioritized planning of a resolution (start cells not avoided), in the
        order given, then ``restarts`` random orders."""
        return self._batch(agents, now, priority="given", restarts=restarts,
                           avoid_starts=False, **self._resolve_options())

    def _resolve_options(self) -> dict:
        opts = dict(self.options)
        opts.pop("restarts", None)
        return opts


def planned_waits(cells: tuple[Cell, ...], start_heading: int | None, turn_steps: int) -> int:
    """Steps a plan stands still on its way *waiting*: the stationary steps less the ones it
    spends turning in place (a turn is driving, not waiting for traffic).

    >>> planned_waits(((0, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 1)), 0, 2)  # 3 still, 2 turn
    1
    >>> planned_waits(((0, 0), (0, 0), (1, 0)), None, 2)                 # unknown heading
    1
    """
    rows = turn_rows(turn_steps)   # row 8: the unknown heading, no turn
    h = 8 if start_heading is None else start_heading
    waits = 0
    k0, n = 0, len(cells)
    for k in range(1, n + 1):
        if k < n and cells[k] == cells[k0]:
            continue
        still = k - k0 - 1   # the run cells[k0:k] stands still this many steps
        if k < n:
            out = heading(cells[k0], cells[k])
            if still:   # a run of one cell turns without waiting: no cost to look up
                still -= min(still, rows[h][out])
            h = out
        waits += still
        k0 = k
    return waits

