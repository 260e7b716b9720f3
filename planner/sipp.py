"""Safe-interval path planning (SIPP; Phillips and Likhachev, ICRA 2011) on a grid.

A *safe interval* of a cell is a maximal run of steps in which no other agent's reservation
(window dt included, see :mod:`planner.reservations`) blocks it. SIPP searches states
``(cell, safe interval)`` instead of ``(cell, step)``: within one interval the earliest arrival
dominates every later one, because the agent can always wait there. A successor is reached
at the earliest step of its interval that (a) is at least one step after the arrival at the
current state, (b) leaves the current interval no later than its end, and (c) does not swap
with, or cross the diagonal of, another agent's move (the step is pushed later until it
does not). With unit-time moves and waits this is optimal for the given reservations, and
it terminates even when no path exists: a cell has finitely many intervals.

The goal counts only when reached in its *last* safe interval, the one that never ends: an
AGV that arrives stays on its goal, so an arrival before a later reservation of that cell
would be a collision in waiting. The heuristic is the exact step distance to the goal
ignoring other agents (unit-cost BFS over the move rule), so it is admissible and
consistent; ties on ``f`` go to the larger ``g``.

Turning in place (``turn_steps > 0``, a differential-drive AGV; :mod:`planner.grid` for the
headings and the cost). The heading is the direction of the last move; rotating from heading
``h`` to the direction ``d`` of the next move costs ``turn_cost(h, d)`` steps, and the agent
spends them *waiting on the turn cell*, before the move that needs them: the plan repeats
that cell at least that many times, so the turn is reserved like any wait and lies inside
the cell's safe interval. The goal has no final heading (the AGV stops there in whatever
heading it arrived; a later trip starts from it), so arriving never costs a turn. An
unknown start heading (``None``) makes the first move free.

The search state becomes ``(cell, safe interval, heading)``. From a state reached at step
``g`` with heading ``h``, the move ``u -> v`` in direction ``d`` departs at step
``g + turn_cost(h, d)`` at the earliest and no later than the end of ``u``'s interval (the
wait, turn included, must be safe), and reaches ``v`` with heading ``d``. The dominance
argument of SIPP holds per heading: at a fixed cell, interval and heading the earliest
arrival dominates every later one, since the agent can wait there without changing heading,
and the earliest departure in direction ``d`` depends only on the arrival and the heading.
A rotation straight from ``h`` to ``d`` is never slower than one through other headings
(``ceil`` is subadditive), so only the heading of the last move matters. The heuristic
(steps ignoring turns) stays admissible and consistent (a move costs at least one step), so
the first goal state popped is the earliest arrival. ``turn_steps = 0`` collapses the heading
away: one state per interval, the search of before, step for step. With turning there are
up to ``k + 1`` states per interval (the start heading and the ``k`` move directions), so
the kernel's per-state arrays grow by that factor (``benchmarks/turning.py`` measures the
time: about 2.5 times as long on the MovingAI warehouse with ``turn_steps=2``).

The search kernel is compiled with numba and reads the table's raw runs directly.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit

from planner.errors import NoPathError, ParameterError
from planner.grid import Cell, Grid, _check_heading, _check_turn_steps, moves, turn_table
from planner.reservations import FOREVER, NOBODY, Plan, ReservationTable, _made_plan

__all__ = ["sipp", "avoid_mask", "check_request", "turn_args"]

_FOUND, _START_BLOCKED, _LIMIT, _EXHAUSTED = 0, 1, 2, 3


@njit(cache=True)
def _fill_intervals(c, cnt, lo, hi, ag, dt, own, t0, p_lo, p_hi, used):
    """Write the safe intervals of cell ``c`` (from ``t0`` on) at ``used``; return the count."""
    cur = t0
    k = 0
    for e in range(cnt[c]):
        if ag[c, e] == own:
            continue
        b_lo = lo[c, e] - dt
        b_hi = hi[c, e]
        if b_hi < FOREVER:
            b_hi += dt
        if b_hi < cur:
            continue
        if b_lo > cur:
            p_lo[used + k] = cur
            p_hi[used + k] = b_lo - 1
            k += 1
        if b_hi >= FOREVER:
            return k
        cur = b_hi + 1
    p_lo[used + k] = cur
    p_hi[used + k] = FOREVER
    return k + 1


@njit(cache=True)
def _occupies(c, agent, t, cnt, lo, hi, ag):
    for e in range(cnt[c]):
        if ag[c, e] == agent and lo[c, e] <= t and t <= hi[c, e]:
            return True
    return False


@njit(cache=True)
def _move_blocked(u, v, s, diagonal, width, cnt, lo, hi, ag, dt, own):
    """True if another agent's move forbids ``u -> v`` departing at step ``s``."""
    if dt == 0:
        for e in range(cnt[v]):
            b = ag[v, e]
            if b != own and lo[v, e] <= s and s <= hi[v, e] and _occupies(u, b, s + 1, cnt, lo, hi, ag):
                return True
    if diagonal:
        ux = u % width
        uy = u // width
        vx = v % width
        vy = v // width
        p = uy * width + vx
        q = vy * width + ux
        for e in range(cnt[p]):
            b = ag[p, e]
            if b == own:
                continue
            for f in range(cnt[q]):
                if ag[q, f] != b:
                    continue
                if lo[q, f] == hi[p, e] + 1 and abs(hi[p, e] - s) <= dt:
                    return True
                if lo[p, e] == hi[q, f] + 1 and abs(hi[q, f] - s) <= dt:
                    return True
    return False


@njit(cache=True)
def _sipp_kernel(nbr, width, cnt, lo, hi, ag, dt, own, avoid, h, start, goal, t0, max_exp,
                 turns, slots, head0):
    """The search. ``turns[r, m]``: the turn cost before move ``m`` from heading row ``r``
    (row 8: unknown heading). State ``j * slots + q`` is safe interval ``j`` with heading
    slot ``q``: 0 the start heading ``head0`` (its row), ``1 + m`` the heading of move ``m``;
    ``slots == 1`` (no turning) collapses the heading away."""
    n = nbr.shape[0]
    k = nbr.shape[1]
    size = n + 1
    for c in range(n):
        size += cnt[c]
    first = np.full(n, -1, dtype=np.int64)
    nint = np.zeros(n, dtype=np.int64)
    p_lo = np.empty(size, dtype=np.int64)
    p_hi = np.empty(size, dtype=np.int64)
    p_cell = np.empty(size, dtype=np.int64)
    p_g = np.empty(size * slots, dtype=np.int64)
    p_par = np.empty(size * slots, dtype=np.int64)
    p_closed = np.zeros(size * slots, dtype=np.uint8)
    used = 0
    empty = np.empty(0, dtype=np.int64)

    first[start] = used
    m0 = _fill_intervals(start, cnt, lo, hi, ag, dt, own, t0, p_lo, p_hi, used)
    nint[start] = m0
    for j in range(used, used + m0):
        p_cell[j] = start
        for q in range(slots):
            p_g[j * slots + q] = FOREVER
    used += m0
    s0 = -1
    for j in range(first[start], first[start] + m0):
        if p_lo[j] <= t0 and t0 <= p_hi[j]:
            s0 = j * slots
    if s0 < 0:
        return _START_BLOCKED, empty, 0
    p_g[s0] = t0
    p_par[s0] = -1
    counter = 0
    heap = [(t0 + h[start], -t0, counter, s0)]
    expansions = 0
    found = -1
    while len(heap) > 0:
        item = heapq.heappop(heap)
        s = item[3]
        if p_closed[s]:
            continue
        p_closed[s] = 1
        i = s // slots
        q = s - i * slots
        row = head0 if q == 0 else q - 1
        u = p_cell[i]
        gu = p_g[s]
        hi_u = p_hi[i]
        if u == goal and hi_u == FOREVER:
            found = s
            break
        expansions += 1
        if expansions > max_exp:
            return _LIMIT, empty, expansions
        t_max = hi_u + 1 if hi_u < FOREVER else FOREVER
        for m in range(k):
            v = nbr[u, m]
            if v < 0 or avoid[v] or h[v] < 0:
                continue
            if first[v] < 0:
                first[v] = used
                mv = _fill_intervals(v, cnt, lo, hi, ag, dt, own, t0, p_lo, p_hi, used)
                nint[v] = mv
                for j in range(used, used + mv):
                    p_cell[j] = v
                    for r in range(slots):
                        p_g[j * slots + r] = FOREVER
                used += mv
            # the turn is a wait on u before the move: departure >= arrival + turn
            t_min = gu + 1 + turns[row, m]
            qv = 0 if slots == 1 else 1 + m
            for j in range(first[v], first[v] + nint[v]):
                if p_lo[j] > t_max:
                    break
                sj = j * slots + qv
                if p_hi[j] < t_min or p_closed[sj]:
                    continue
                a = t_min if t_min > p_lo[j] else p_lo[j]
                b = t_max if t_max < p_hi[j] else p_hi[j]
                t = a
                while t <= b and _move_blocked(u, v, t - 1, m >= 4, width, cnt, lo, hi, ag, dt, own):
                    t += 1
                if t > b or t >= p_g[sj]:
                    continue
                p_g[sj] = t
                p_par[sj] = s
                counter += 1
                heapq.heappush(heap, (t + h[v], -t, counter, sj))
    if found < 0:
        return _EXHAUSTED, empty, expansions
    chain = []
    s = found
    while s >= 0:
        chain.append(s)
        s = p_par[s]
    path = np.empty(p_g[found] - t0 + 1, dtype=np.int64)
    for i in range(len(chain) - 1, -1, -1):
        s = chain[i]
        until = p_g[chain[i - 1]] if i > 0 else p_g[s] + 1
        for t in range(p_g[s], until):
            path[t - t0] = p_cell[s // slots]
    return _FOUND, path, expansions


def turn_args(turn_steps: int, heading: int | None,
              connectivity: int) -> tuple[np.ndarray, np.int64, np.int64]:
    """``(turns, slots, head0)`` for :func:`_sipp_kernel` (shared with LNS)."""
    turn_steps = _check_turn_steps(turn_steps)
    head0 = _check_heading(heading)
    slots = 1 if turn_steps == 0 else len(moves(connectivity)) + 1
    return turn_table(turn_steps), np.int64(slots), np.int64(8 if head0 is None else head0)


def avoid_mask(grid: Grid, avoid: object) -> np.ndarray:
    """A flat uint8 mask of the cells a planner must not enter.

    ``avoid`` is ``None``, a bool array of shape ``(height, width)`` or ``(height*width,)``,
    or an iterable of ``(x, y)`` cells.
    """
    n = grid.width * grid.height
    if avoid is None:
        return np.zeros(n, dtype=np.uint8)
    if isinstance(avoid, np.ndarray):
        if avoid.shape == (grid.height, grid.width):
            return avoid.astype(np.uint8).ravel()
        if avoid.shape == (n,):
            return avoid.astype(np.uint8, copy=False)
        raise ParameterError(f"avoid: expected shape {(grid.height, grid.width)}, got {avoid.shape}")
    mask = np.zeros(n, dtype=np.uint8)
    for cell in avoid:
        if not grid.in_bounds(tuple(cell)):
            raise ParameterError(f"avoid: cell {tuple(cell)} is outside the map")
        mask[grid.index(tuple(cell))] = 1
    return mask


def _agent_key(agent: object) -> int:
    if agent is None:
        return NOBODY
    return ReservationTable._agent(agent)


def explain_failure(table: ReservationTable, start: Cell, goal: Cell, *, agent: object,
                    start_time: int, avoid: np.ndarray, status: str) -> str:
    """A one-line reason why no conflict-free path exists (shared by the planners)."""
    grid = table.grid
    me = None if agent is None else agent
    if status == "start":
        who = table.blockers(start, start_time, agent=me)
        return (f"start {start} is reserved at t={start_time} by agent "
                f"{', '.join(map(str, who))}")
    if status == "limit":
        return "search limit reached"
    if avoid[grid.index(goal)]:
        return f"goal {goal} is the start cell of a lower-priority agent (revised PP avoids it)"
    if table.free_from(goal, agent=me) >= FOREVER:
        holders = [a for a, _, hi in table.runs(goal) if hi >= FOREVER and a != me]
        return f"goal {goal} is occupied for good by parked agent {holders[0]}"
    return (f"no conflict-free path from {start} at t={start_time} to {goal} under the "
            f"reservations ({len(table)} runs) and {int(avoid.sum())} avoided start cells")


def check_request(grid: Grid, start: Cell, goal: Cell, reservations: ReservationTable | None,
                  start_time: int, connectivity: int) -> tuple[ReservationTable, Cell, Cell, int]:
    """The checks every single-agent planner makes: returns ``(table, start, goal, t0)``.

    The table (a fresh one when ``None``) must belong to ``grid``; start and goal must be free
    cells; ``start_time`` an integer step not before the table's pruned past.
    """
    table = reservations if reservations is not None else ReservationTable(grid)
    if table.grid is not grid:
        raise ParameterError("reservations: the table belongs to another grid")
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    t0 = ReservationTable._time(start_time, "start_time")
    table._check_not_pruned(t0, "start_time")
    moves(connectivity)
    return table, start, goal, t0


def sipp(grid: Grid, start: Cell, goal: Cell, *, reservations: ReservationTable | None = None,
         agent: int | None = None, start_time: int = 0, connectivity: int = 4,
         avoid: object = None, max_expansions: int | None = None, heading: int | None = None,
         turn_steps: int = 0) -> Plan:
    """The earliest-arrival plan of ``agent`` from ``start`` (at ``start_time``) to ``goal``.

    Safe-interval path planning: optimal under the reservations, with waits where waiting
    pays; the plan ends in the goal's last safe interval (the agent may stay there). With
    ``turn_steps`` the agent turns in place, waiting on the turn cell (module docstring).

    Parameters
    ----------
    grid : Grid
        The occupancy grid.
    start, goal : (x, y)
        Free cells.
    reservations : ReservationTable, optional
        Other agents' reservations, safety window dt included; ``None``: an empty table.
    agent : int, optional
        Whose plan this is (its own reservations are ignored).
    start_time : int
        The step at which the agent leaves ``start``.
    connectivity : 4 or 8
        The move rule.
    avoid : cells, optional
        Cells the plan must not enter (the start cells of lower-priority agents, Algorithm 1).
    max_expansions : int, optional
        A bound on the search (``NoPathError`` beyond it).
    heading : int, optional
        The agent's heading at ``start`` (:func:`planner.grid.heading`); ``None``: unknown,
        the first move costs no turn.
    turn_steps : int
        Steps to rotate by 90 degrees (:func:`planner.grid.turn_cost`); 0: omnidirectional.

    Returns
    -------
    Plan
        ``cells[i]`` is occupied at step ``start_time + i``.

    Raises
    ------
    NoPathError
        No conflict-free plan exists (``reason`` says why).

    Examples
    --------
    >>> from planner import Grid, ReservationTable, Plan
    >>> grid = Grid.from_strings(["....."])
    >>> table = ReservationTable(grid, dt_steps=1)   # agent 1 waits one step, then leaves east
    >>> table.reserve(Plan(1, 0, [(2, 0), (2, 0), (3, 0), (4, 0)]))
    >>> sipp(grid, (0, 0), (3, 0), reservations=table, agent=2).cells  # waits one step at (1, 0)
    ((0, 0), (1, 0), (1, 0), (2, 0), (3, 0))

    Turning: a quarter turn costs ``turn_steps`` steps of waiting at the corner:

    >>> sipp(Grid.from_strings(["..", ".."]), (0, 0), (1, 1), turn_steps=2).cells
    ((0, 0), (1, 0), (1, 0), (1, 0), (1, 1))
    """
    table, start, goal, t0 = check_request(grid, start, goal, reservations, start_time,
                                           connectivity)
    turns, slots, head0 = turn_args(turn_steps, heading, connectivity)
    nbr, _ = grid.neighbor_table(connectivity)
    mask = avoid_mask(grid, avoid)
    h = table.step_distances(goal, connectivity)
    s, g = grid.index(start), grid.index(goal)
    if h[s] < 0:
        raise NoPathError(start, goal, agent=agent, reason="the goal is not connected to the start")
    limit = np.int64(max_expansions if max_expansions is not None else FOREVER)
    cnt, lo, hi, ag = table.arrays()
    status, path, _ = _sipp_kernel(nbr, np.int64(grid.width), cnt, lo, hi, ag,
                                   np.int64(table.dt_steps), np.int64(_agent_key(agent)), mask, h,
                                   np.int64(s), np.int64(g), np.int64(t0), limit, turns,
                                   slots, head0)
    if status != _FOUND:
        kind = {_START_BLOCKED: "start", _LIMIT: "limit"}.get(status, "none")
        raise NoPathError(start, goal, agent=agent,
                          reason=explain_failure(table, start, goal, agent=agent, start_time=t0,
                                                 avoid=mask, status=kind))
    w = grid.width
    cells = tuple((i % w, i // w) for i in path.tolist())
    return _made_plan(agent, t0, cells)

