"""Space-time A* (Silver 2005, the low level of HCA*): the slow, plain optimal reference.

States are ``(cell, step)``; a successor is a move or a wait, one step later. A state is
allowed when no other agent's reservation blocks the cell at that step (window included),
the move neither swaps with nor crosses another agent's move, and the cell is not avoided.
The goal counts when the agent can stay on it for good (from
:meth:`~planner.reservations.ReservationTable.free_from` on). The search is bounded by the
last finite reservation plus the number of free cells: after that the world no longer
changes, so a later arrival can never be optimal and "no path" is proven.

It reads the table only through its public queries, independently of the compiled SIPP
kernel, which makes it the cross-check of :func:`planner.sipp.sipp` in the tests (equal
costs on every instance).
"""

from __future__ import annotations

import bisect
import heapq

from planner.errors import NoPathError, ParameterError
from planner.grid import Cell, Grid, moves
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import avoid_mask, explain_failure

__all__ = ["spacetime_astar"]


def spacetime_astar(grid: Grid, start: Cell, goal: Cell, *,
                    reservations: ReservationTable | None = None, agent: int | None = None,
                    start_time: int = 0, connectivity: int = 4, avoid: object = None,
                    max_expansions: int | None = None) -> Plan:
    """The earliest-arrival plan, like :func:`planner.sipp.sipp` (same arguments and errors)."""
    table = reservations if reservations is not None else ReservationTable(grid)
    if table.grid is not grid:
        raise ParameterError("reservations: the table belongs to another grid")
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    t0 = ReservationTable._time(start_time, "start_time")
    table._check_not_pruned(t0, "start_time")
    offsets = moves(connectivity)
    mask = avoid_mask(grid, avoid)
    h = table.step_distances(goal, connectivity)
    w = grid.width

    if h[grid.index(start)] < 0:
        raise NoPathError(start, goal, agent=agent, reason="the goal is not connected to the start")

    def fail(kind: str) -> NoPathError:
        return NoPathError(start, goal, agent=agent,
                           reason=explain_failure(table, start, goal, agent=agent, start_time=t0,
                                                  avoid=mask, status=kind))

    intervals: dict[Cell, tuple[list[int], list[int]]] = {}

    def free(cell: Cell, t: int) -> bool:
        if cell not in intervals:
            iv = table.safe_intervals(cell, agent=agent, after=t0)
            intervals[cell] = ([a for a, _ in iv], [b for _, b in iv])
        los, his = intervals[cell]
        i = bisect.bisect_right(los, t) - 1
        return i >= 0 and t <= his[i]

    if not free(start, t0):
        raise fail("start")
    goal_from = table.free_from(goal, agent=agent)
    if goal_from >= FOREVER:
        raise fail("none")
    t_max = max(t0, table.horizon(), goal_from) + grid.free_count + 2
    limit = max_expansions if max_expansions is not None else FOREVER
    heap = [(t0 + int(h[grid.index(start)]), -t0, 0, start, t0)]
    parent: dict[tuple[Cell, int], tuple[Cell, int] | None] = {(start, t0): None}
    closed: set[tuple[Cell, int]] = set()
    counter = 0
    expansions = 0
    while heap:
        _, _, _, cell, t = heapq.heappop(heap)
        if (cell, t) in closed:
            continue
        closed.add((cell, t))
        if cell == goal and t >= goal_from:
            break
        expansions += 1
        if expansions > limit:
            raise fail("limit")
        if t >= t_max:
            continue
        for dx, dy in ((0, 0),) + offsets:
            nxt = (cell[0] + dx, cell[1] + dy)
            if (dx or dy) and not grid.can_move(cell, nxt, connectivity=connectivity):
                continue
            i = nxt[1] * w + nxt[0]
            if mask[i] or h[i] < 0 or (nxt, t + 1) in closed or not free(nxt, t + 1):
                continue
            if (dx or dy) and table.move_blocked(cell, nxt, t, agent=agent):
                continue
            if (nxt, t + 1) not in parent:
                parent[(nxt, t + 1)] = (cell, t)
                counter += 1
                heapq.heappush(heap, (t + 1 + int(h[i]), -(t + 1), counter, nxt, t + 1))
    else:
        raise fail("none")
    cells = []
    node: tuple[Cell, int] | None = (cell, t)
    while node is not None:
        cells.append(node[0])
        node = parent[node]
    cells.reverse()
    return Plan(agent_id=agent, start_time=t0, cells=tuple(cells))
