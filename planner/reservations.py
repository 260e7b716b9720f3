"""The space-time reservation table Delta of Algorithm 1, with the safety window dt of Eq. 2.

Time is an integer step: one step is the time to cross one cell at the normal speed v, and a
move of either connectivity (orthogonal or diagonal) takes one step.

A planned AGV occupies cell ``c`` during a *run* of steps ``[t_from, t_to]`` (a wait is a run
longer than one step). Runs are stored unexpanded; the window is applied on every query: a
run blocks ``c`` for every other agent during ``[t_from - dt, t_to + dt]``, where

    dt = ceil((l + r) / v / step_seconds)    (Eq. 2; l body length, r buffer distance)

is converted to steps and rounded up by the caller and passed as ``dt_steps``. ``dt_steps=0``
is the plain MAPF model (vertex and swap conflicts). Beyond vertices, two moves are
forbidden to other agents:

* a *swap*: moving ``v -> u`` while the reserving agent moves ``u -> v`` in the same step
  (with ``dt_steps >= 1`` the window already excludes it);
* a *diagonal crossing* (8-connected): traversing the other diagonal of the same 2x2 block
  with departures less than or equal to dt steps apart.

An agent's reservations never block the agent itself. A run may last forever
(``t_to == FOREVER``): an AGV that has arrived is parked on its goal, an idle AGV on its
cell, until it is released or re-planned.

Storage: for each cell a short array of runs sorted by ``t_from``, in preallocated numpy
arrays ``(cells, capacity)`` that double when a cell overflows. :meth:`prune` forgets what
lies wholly in the past, so memory stays flat over a long shift.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
from numba import njit

from planner.distance import bfs_steps
from planner.errors import ParameterError
from planner.grid import Cell, Grid, moves

__all__ = ["FOREVER", "Plan", "ReservationTable"]

#: A time later than any plan: the end of a run that lasts until it is released.
FOREVER: int = 2 ** 62
#: The agent id that owns no reservation (queries made on behalf of nobody).
NOBODY: int = -(2 ** 63)

_HEURISTIC_CACHE = 256


@dataclass(frozen=True)
class Plan:
    """One agent's space-time path.

    ``cells[k]`` is the cell occupied at step ``start_time + k``; a wait is a repeated cell.
    The plan ends on arrival at the goal (``end_time``); the agent stays there afterwards.
    """

    agent_id: int
    start_time: int
    cells: tuple[Cell, ...]

    def __post_init__(self) -> None:
        if not self.cells:
            raise ParameterError(f"agent {self.agent_id}: a plan needs at least one cell")
        object.__setattr__(self, "cells", tuple((int(x), int(y)) for x, y in self.cells))
        object.__setattr__(self, "start_time", int(self.start_time))

    @property
    def end_time(self) -> int:
        """The step at which the agent reaches its goal (and stays)."""
        return self.start_time + len(self.cells) - 1

    @property
    def cost(self) -> int:
        """Steps from start to arrival, waits included (the MAPF sum-of-costs term)."""
        return len(self.cells) - 1

    @property
    def start(self) -> Cell:
        return self.cells[0]

    @property
    def goal(self) -> Cell:
        return self.cells[-1]

    def at(self, t: int) -> Cell | None:
        """The cell at step ``t``: the goal after ``end_time``, ``None`` before ``start_time``."""
        k = int(t) - self.start_time
        if k < 0:
            return None
        return self.cells[min(k, len(self.cells) - 1)]

    def runs(self) -> Iterator[tuple[Cell, int, int]]:
        """``(cell, t_from, t_to)`` for each stay, in time order (waits merged)."""
        t0 = self.start_time
        k0 = 0
        cells = self.cells
        for k in range(1, len(cells) + 1):
            if k == len(cells) or cells[k] != cells[k0]:
                yield cells[k0], t0 + k0, t0 + k - 1
                k0 = k


def _made_plan(agent_id: int, start_time: int, cells: tuple[Cell, ...]) -> Plan:
    """A :class:`Plan` of a planner's own making: ``cells`` a non-empty tuple of ``(int,
    int)`` tuples and ``start_time`` an ``int`` already, so the conversions of
    ``Plan.__post_init__`` (a second pass over every cell) are skipped."""
    plan = object.__new__(Plan)
    object.__setattr__(plan, "agent_id", agent_id)
    object.__setattr__(plan, "start_time", start_time)
    object.__setattr__(plan, "cells", cells)
    return plan


# -- compiled kernels on the (cells, capacity) arrays --------------------------------------
@njit(cache=True)
def _insert_runs(cnt, lo, hi, ag, cells, los, his, agent, first):
    """Insert runs ``first..`` keeping each cell sorted by ``lo``; return the index of the
    first run that did not fit (capacity), or -1 when all were inserted."""
    cap = lo.shape[1]
    for i in range(first, cells.shape[0]):
        c = cells[i]
        n = cnt[c]
        if n >= cap:
            return i
        j = n
        while j > 0 and lo[c, j - 1] > los[i]:
            lo[c, j] = lo[c, j - 1]
            hi[c, j] = hi[c, j - 1]
            ag[c, j] = ag[c, j - 1]
            j -= 1
        lo[c, j] = los[i]
        hi[c, j] = his[i]
        ag[c, j] = agent
        cnt[c] = n + 1
    return -1


@njit(cache=True)
def _release_many(cnt, lo, hi, ag, agents, times):
    """Cut the runs of every ``agents[i]`` (sorted ids) at ``times[i]``, in one pass: runs
    starting at or after it go, runs across it end just before. Returns the number of runs
    removed or shortened."""
    changed = 0
    for c in range(cnt.shape[0]):
        n = cnt[c]
        k = 0
        for j in range(n):
            keep = True
            i = np.searchsorted(agents, ag[c, j])
            if i < agents.shape[0] and agents[i] == ag[c, j] and hi[c, j] >= times[i]:
                changed += 1
                if lo[c, j] >= times[i]:
                    keep = False
                else:
                    hi[c, j] = times[i] - 1
            if keep:
                lo[c, k] = lo[c, j]
                hi[c, k] = hi[c, j]
                ag[c, k] = ag[c, j]
                k += 1
        cnt[c] = k
    return changed


@njit(cache=True)
def _runs_of(cnt, lo, hi, ag, agents):
    """``(cells, t_from, t_to, agent)`` of every run of ``agents`` (sorted ids)."""
    n = 0
    for c in range(cnt.shape[0]):
        for j in range(cnt[c]):
            k = np.searchsorted(agents, ag[c, j])
            if k < agents.shape[0] and agents[k] == ag[c, j]:
                n += 1
    cells = np.empty(n, np.int64)
    los = np.empty(n, np.int64)
    his = np.empty(n, np.int64)
    ags = np.empty(n, np.int64)
    i = 0
    for c in range(cnt.shape[0]):
        for j in range(cnt[c]):
            k = np.searchsorted(agents, ag[c, j])
            if k < agents.shape[0] and agents[k] == ag[c, j]:
                cells[i] = c
                los[i] = lo[c, j]
                his[i] = hi[c, j]
                ags[i] = ag[c, j]
                i += 1
    return cells, los, his, ags


@njit(cache=True)
def _prune(cnt, lo, hi, ag, before):
    """Drop runs whose blocking window ends before ``before`` (``hi + dt < before``)."""
    dropped = 0
    for c in range(cnt.shape[0]):
        n = cnt[c]
        k = 0
        for j in range(n):
            if hi[c, j] < before:
                dropped += 1
                continue
            lo[c, k] = lo[c, j]
            hi[c, k] = hi[c, j]
            ag[c, k] = ag[c, j]
            k += 1
        cnt[c] = k
    return dropped


class ReservationTable:
    """Space-time reservations of planned AGVs on ``grid`` (Delta of Algorithm 1).

    ``dt_steps`` is the safety window dt of Eq. 2 in steps (see the module docstring). A
    table is meant to live for a whole simulated shift: :meth:`reserve` adds a plan,
    :meth:`park` an idle AGV, :meth:`release` drops an AGV's future, :meth:`prune` the past.
    """

    def __init__(self, grid: Grid, dt_steps: int = 0, *, capacity: int = 8) -> None:
        if not isinstance(grid, Grid):
            raise ParameterError(f"grid: expected a planner.grid.Grid, got {type(grid).__name__}")
        if isinstance(dt_steps, bool) or not isinstance(dt_steps, (int, np.integer)) or dt_steps < 0:
            raise ParameterError(f"dt_steps: expected a non-negative integer, got {dt_steps!r}")
        if not isinstance(capacity, int) or capacity < 1:
            raise ParameterError(f"capacity: expected a positive integer, got {capacity!r}")
        self.grid = grid
        self.dt_steps = int(dt_steps)
        n = grid.width * grid.height
        self._cnt = np.zeros(n, dtype=np.int32)
        self._lo = np.zeros((n, capacity), dtype=np.int64)
        self._hi = np.zeros((n, capacity), dtype=np.int64)
        self._ag = np.zeros((n, capacity), dtype=np.int64)
        self._pruned_before = -FOREVER
        self._fields: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()

    # -- bookkeeping -----------------------------------------------------------------------
    def __len__(self) -> int:
        """The number of stored runs."""
        return int(self._cnt.sum())

    def __repr__(self) -> str:
        return (f"ReservationTable({self.grid.name}, dt_steps={self.dt_steps}, runs={len(self)}, "
                f"agents={len(self.agents())})")

    @property
    def pruned_before(self) -> int:
        """Queries before this step are meaningless: :meth:`prune` forgot them."""
        return self._pruned_before

    def agents(self) -> frozenset[int]:
        """The ids that hold at least one run."""
        mask = np.arange(self._lo.shape[1])[None, :] < self._cnt[:, None]
        return frozenset(int(a) for a in np.unique(self._ag[mask]))

    def copy(self) -> "ReservationTable":
        """An independent copy (the heuristic cache is shared, it depends on the grid only)."""
        other = object.__new__(ReservationTable)
        other.grid = self.grid
        other.dt_steps = self.dt_steps
        other._cnt = self._cnt.copy()
        other._lo = self._lo.copy()
        other._hi = self._hi.copy()
        other._ag = self._ag.copy()
        other._pruned_before = self._pruned_before
        other._fields = self._fields
        return other

    def snapshot(self, agents: "Sequence[int] | None" = None) -> tuple:
        """What the table holds, to be put back with :meth:`restore` (a caller that tries
        changes and may take them back; the snapshot can be restored more than once).

        With ``agents``, only their runs are kept: a restore then undoes changes to those
        agents' reservations only, which is all that planning them changes, at the cost of
        their runs instead of a copy of the whole table."""
        if agents is None:
            return self._snapshot()
        ids = np.unique(np.array([self._agent(a) for a in agents], dtype=np.int64))
        return ("agents", ids, *_runs_of(self._cnt, self._lo, self._hi, self._ag, ids),
                self._pruned_before)

    def restore(self, snap: tuple) -> None:
        """Put back what :meth:`snapshot` returned."""
        if not isinstance(snap[0], str):
            self._restore(snap)
            return
        _, ids, cells, los, his, ags, pruned = snap
        _release_many(self._cnt, self._lo, self._hi, self._ag, ids,   # every run of theirs
                      np.full(ids.shape[0], -FOREVER, dtype=np.int64))
        for a in ids:
            mine = ags == a
            if mine.any():
                self._add_runs(int(a), cells[mine], los[mine], his[mine])
        self._pruned_before = pruned

    def _snapshot(self) -> tuple:
        return (self._cnt.copy(), self._lo.copy(), self._hi.copy(), self._ag.copy(),
                self._pruned_before)

    def _restore(self, snap: tuple) -> None:
        cnt, lo, hi, ag, pruned = snap
        self._cnt, self._lo, self._hi, self._ag = cnt.copy(), lo.copy(), hi.copy(), ag.copy()
        self._pruned_before = pruned

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(count, t_from, t_to, agent)``: the raw runs per flat cell index, read by the
        compiled planners. Row ``c`` holds ``count[c]`` runs sorted by ``t_from``."""
        return self._cnt, self._lo, self._hi, self._ag

    def _grow(self) -> None:
        n, cap = self._lo.shape
        for name in ("_lo", "_hi", "_ag"):
            old = getattr(self, name)
            new = np.zeros((n, cap * 2), dtype=np.int64)
            new[:, :cap] = old
            setattr(self, name, new)

    def _cell_index(self, cell: Cell, what: str = "cell") -> int:
        return self.grid.index(self.grid.require_free(cell, what))

    @staticmethod
    def _agent(agent: object) -> int:
        if isinstance(agent, bool) or not isinstance(agent, (int, np.integer)):
            raise ParameterError(f"agent id: expected an integer, got {agent!r}")
        if int(agent) == NOBODY:
            raise ParameterError(f"agent id {agent} is reserved")
        return int(agent)

    @staticmethod
    def _time(t: object, what: str) -> int:
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise ParameterError(f"{what}: expected an integer step, got {t!r}")
        return int(t)

    def _check_not_pruned(self, t: int, what: str) -> None:
        if t < self._pruned_before:
            raise ParameterError(f"{what} {t} lies before the pruned horizon {self._pruned_before}")

    # -- writing ---------------------------------------------------------------------------
    def _add_runs(self, agent: int, cells: np.ndarray, los: np.ndarray, his: np.ndarray) -> None:
        first = 0
        while True:
            first = _insert_runs(self._cnt, self._lo, self._hi, self._ag, cells, los, his,
                                 np.int64(agent), first)
            if first < 0:
                return
            self._grow()

    def reserve(self, plan: Plan, *, park: bool = True, supersede: bool = True) -> None:
        """Add ``plan``; it supersedes the agent's reservations from ``plan.start_time`` on.

        With ``park`` (the default) the agent stays on its goal after ``end_time`` until it
        is released or re-planned; without it the reservation ends at ``end_time``.
        ``supersede=False`` is for a caller that has released the agent from
        ``plan.start_time`` on itself (:func:`planner.prioritized.prioritized_plan` releases
        a whole batch at once): the pass over the table that would find nothing is skipped.
        """
        agent = self._agent(plan.agent_id)
        self._check_not_pruned(plan.start_time, "plan start_time")
        runs = list(plan.runs())
        xy = np.array([c for c, _, _ in runs], dtype=np.int64)
        grid = self.grid
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < grid.width) & (xy[:, 1] >= 0) & (xy[:, 1] < grid.height)
        cells = xy[:, 1] * grid.width + xy[:, 0]
        bad = ~inside
        bad[inside] = grid.blocked.ravel()[cells[inside]]
        if bad.any():
            c = tuple(int(v) for v in xy[int(np.argmax(bad))])
            grid.require_free(c, f"agent {agent}: plan cell")
        if len(runs) > 1:
            nbr8, _ = grid.neighbor_table(8)
            step = (nbr8[cells[:-1]] == cells[1:, None]).any(axis=1)
            if not step.all():
                k = int(np.argmin(step))
                raise ParameterError(f"agent {agent}: plan jumps from {runs[k][0]} to {runs[k + 1][0]}")
        if supersede:
            self.release(agent, from_time=plan.start_time)
        los = np.array([lo for _, lo, _ in runs], dtype=np.int64)
        his = np.array([hi for _, _, hi in runs], dtype=np.int64)
        if park:
            his[-1] = FOREVER
        self._add_runs(agent, cells, los, his)

    def park(self, agent_id: int, cell: Cell, *, from_time: int) -> None:
        """``agent_id`` occupies ``cell`` from ``from_time`` until released (an idle AGV).

        Supersedes the agent's reservations from ``from_time`` on.
        """
        agent = self._agent(agent_id)
        t = self._time(from_time, "from_time")
        self._check_not_pruned(t, "from_time")
        c = self._cell_index(cell)
        self.release(agent, from_time=t)
        self._add_runs(agent, np.array([c], dtype=np.int64), np.array([t], dtype=np.int64),
                       np.array([FOREVER], dtype=np.int64))

    def occupy(self, agent_id: int, cell: Cell, *, from_time: int, to_time: int) -> None:
        """``agent_id`` also covers ``cell`` during ``[from_time, to_time]``, beside its plan
        (a body standing between two cells covers both). Kept until released."""
        agent = self._agent(agent_id)
        t0, t1 = self._time(from_time, "from_time"), self._time(to_time, "to_time")
        if t1 < t0:
            raise ParameterError(f"to_time {t1} before from_time {t0}")
        self._check_not_pruned(t0, "from_time")
        c = self._cell_index(cell)
        self._add_runs(agent, np.array([c], dtype=np.int64), np.array([t0], dtype=np.int64),
                       np.array([t1], dtype=np.int64))

    def release(self, agent_id: int, *, from_time: int) -> int:
        """Drop ``agent_id``'s reservations from ``from_time`` on (the agent gets a new plan,
        or leaves). Returns how many runs were removed or shortened."""
        return self.release_many({agent_id: from_time})

    def release_many(self, from_times: "dict[int, int]") -> int:
        """:meth:`release` of several agents at once (agent id -> its ``from_time``), in one
        pass over the table instead of one per agent. Returns how many runs changed."""
        if not from_times:
            return 0
        items = sorted((self._agent(a), self._time(t, "from_time")) for a, t in from_times.items())
        ids = np.array([a for a, _ in items], dtype=np.int64)
        if len(set(ids.tolist())) != len(ids):
            raise ParameterError("release_many: an agent id appears twice")
        ts = np.array([t for _, t in items], dtype=np.int64)
        return int(_release_many(self._cnt, self._lo, self._hi, self._ag, ids, ts))

    def prune(self, *, before: int) -> int:
        """Forget runs that can no longer block anything at or after ``before``.

        Afterwards plans and queries must not start before ``before``. Returns the number of
        runs dropped.
        """
        t = self._time(before, "before")
        if t <= self._pruned_before:
            return 0
        self._pruned_before = t
        return int(_prune(self._cnt, self._lo, self._hi, self._ag, np.int64(t - self.dt_steps)))

    # -- reading (plain Python; the compiled planners read :meth:`arrays`) ----------------
    def runs(self, cell: Cell) -> list[tuple[int, int, int]]:
        """``(agent, t_from, t_to)`` of every run on ``cell``, sorted by ``t_from``."""
        c = self._cell_index(cell)
        n = int(self._cnt[c])
        return list(zip(self._ag[c, :n].tolist(), self._lo[c, :n].tolist(), self._hi[c, :n].tolist()))

    def _others(self, c: int, agent: int) -> list[tuple[int, int, int]]:
        n = int(self._cnt[c])
        return [(a, lo, hi) for a, lo, hi in zip(self._ag[c, :n].tolist(), self._lo[c, :n].tolist(),
                                                  self._hi[c, :n].tolist()) if a != agent]

    def _window(self, lo: int, hi: int) -> tuple[int, int]:
        dt = self.dt_steps
        return lo - dt, (FOREVER if hi >= FOREVER else hi + dt)

    def blockers(self, cell: Cell, t: int, *, agent: int | None = None) -> tuple[int, ...]:
        """The agents whose runs block ``cell`` at step ``t`` for ``agent`` (window applied)."""
        c = self._cell_index(cell)
        me = NOBODY if agent is None else self._agent(agent)
        found = []
        for a, lo, hi in self._others(c, me):
            w_lo, w_hi = self._window(lo, hi)
            if w_lo <= t <= w_hi and a not in found:
                found.append(a)
        return tuple(found)

    def is_blocked(self, cell: Cell, t: int, *, agent: int | None = None) -> bool:
        """True if another agent's run blocks ``cell`` at step ``t`` for ``agent``."""
        return bool(self.blockers(cell, t, agent=agent))

    def _occupies(self, c: int, agent: int, t: int) -> bool:
        n = int(self._cnt[c])
        for j in range(n):
            if self._ag[c, j] == agent and self._lo[c, j] <= t <= self._hi[c, j]:
                return True
        return False

    def move_blocker(self, a: Cell, b: Cell, t: int, *, agent: int | None = None) -> int | None:
        """The agent whose move forbids ``agent`` to move ``a -> b`` departing at step ``t``
        (a swap, or a diagonal crossing within the window), or ``None``. Vertex occupancy of
        ``a`` and ``b`` is not checked here (see :meth:`is_blocked`)."""
        ia, ib = self._cell_index(a), self._cell_index(b)
        me = NOBODY if agent is None else self._agent(agent)
        if self.dt_steps == 0:
            for other, lo, hi in self._others(ib, me):
                if lo <= t <= hi and self._occupies(ia, other, t + 1):
                    return other
        dx, dy = b[0] - a[0], b[1] - a[1]
        if dx and dy:
            p = self.grid.index((a[0] + dx, a[1]))
            q = self.grid.index((a[0], a[1] + dy))
            for other, lo_p, hi_p in self._others(p, me):
                for other_q, lo_q, hi_q in self._others(q, me):
                    if other_q != other:
                        continue
                    # a run ending at s on one cell and the same agent's next run starting at
                    # s + 1 on the other is a move between them departing at s
                    if lo_q == hi_p + 1 and abs(hi_p - t) <= self.dt_steps:
                        return other
                    if lo_p == hi_q + 1 and abs(hi_q - t) <= self.dt_steps:
                        return other
        return None

    def move_blocked(self, a: Cell, b: Cell, t: int, *, agent: int | None = None) -> bool:
        """True if :meth:`move_blocker` names an agent."""
        return self.move_blocker(a, b, t, agent=agent) is not None

    def safe_intervals(self, cell: Cell, *, agent: int | None = None,
                       after: int | None = None) -> list[tuple[int, int]]:
        """Maximal ``(t_from, t_to)`` step intervals in which ``cell`` is free for ``agent``,
        from ``after`` (default: the pruned horizon) on; ``t_to == FOREVER`` is unbounded."""
        c = self._cell_index(cell)
        me = NOBODY if agent is None else self._agent(agent)
        cur = self._pruned_before if after is None else int(after)
        out = []
        for _, lo, hi in self._others(c, me):  # sorted by lo, so the windows are too
            w_lo, w_hi = self._window(lo, hi)
            if w_hi < cur:
                continue
            if w_lo > cur:
                out.append((cur, w_lo - 1))
            if w_hi >= FOREVER:
                return out
            cur = w_hi + 1
        out.append((cur, FOREVER))
        return out

    def free_from(self, cell: Cell, *, agent: int | None = None) -> int:
        """The first step from which ``cell`` stays free for ``agent`` forever: the start of
        its last safe interval, ``FOREVER`` if another agent is parked there for good."""
        c = self._cell_index(cell)
        me = NOBODY if agent is None else self._agent(agent)
        last = self._pruned_before
        for _, lo, hi in self._others(c, me):
            if hi >= FOREVER:
                return FOREVER
            last = max(last, hi + self.dt_steps + 1)
        return last

    def horizon(self) -> int:
        """The last finite step of any run, plus the window (``pruned_before`` if none)."""
        return int(_horizon(self._cnt, self._lo, self._hi, np.int64(self._pruned_before))) \
            + self.dt_steps

    # -- distance fields shared by the planners --------------------------------------------
    def step_distances(self, goal: Cell, connectivity: int) -> np.ndarray:
        """Steps from every cell to ``goal`` (flat int32, -1 unreachable), cached per goal.

        One move of either kind is one step, so for 8-connected moves this is the unit-cost
        BFS over the move rule (not the octile metric); for 4-connected moves it equals
        :func:`planner.distance.distance_field`.
        """
        moves(connectivity)
        g = self._cell_index(goal, "goal")
        key = (connectivity, g)
        field = self._fields.get(key)
        if field is None:
            nbr, _ = self.grid.neighbor_table(connectivity)
            field = bfs_steps(nbr, np.int64(g))
            field.setflags(write=False)
            self._fields[key] = field
            if len(self._fields) > _HEURISTIC_CACHE:
                self._fields.popitem(last=False)
        else:
            self._fields.move_to_end(key)
        return field


@njit(cache=True)
def _horizon(cnt, lo, hi, none):
    """The largest finite run end or run start (``none`` if there is no run)."""
    top = none
    seen_end = False
    first = True
    start_top = none
    for c in range(cnt.shape[0]):
        for e in range(cnt[c]):
            if hi[c, e] < FOREVER and (not seen_end or hi[c, e] > top):
                top = hi[c, e]
                seen_end = True
            if first or lo[c, e] > start_top:
                start_top = lo[c, e]
                first = False
    if not first and start_top > top:
        top = start_top
    return top
