"""Space-time A* (Silver 2005, the low level of HCA*): the slow, plain optimal reference.

States are ``(cell, step)``; a successor is a move or a wait, one step later. A state is
allowed when no other agent's reservation blocks the cell at that step (window included),
the move neither swaps with nor crosses another agent's move, and the cell is not avoided.
The goal counts when the agent can stay on it for good (from
:meth:`~planner.reservations.ReservationTable.free_from` on). After the last finite
reservation (window included) the world no longer changes, so states later than that step
are merged with the state at that step: the search space is finite and "no path" is proven.

It reads the table only through its public queries, independently of the compiled SIPP
kernel, which makes it the cross-check of :func:`planner.sipp.sipp` in the tests (equal
costs on every instance).
"""

from __future__ import annotations

import bisect
import heapq

from planner.errors import NoPathError
from planner.grid import Cell, Grid
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import avoid_mask, check_request, explain_failure

__all__ = ["spacetime_astar"]


def spacetime_astar(grid: Grid, start: Cell, goal: Cell, *,
                    reservations: ReservationTable | None = None, agent: int | None = None,
                    start_time: int = 0, connectivity: int = 4, avoid: object = None,
                    max_expansions: int | None = None) -> Plan:
    """The earliest-arrival plan by space-time A* (the slow reference of SIPP).

    Parameters
    ----------
    grid, start, goal, reservations, agent, start_time, connectivity, avoid, max_expansions
        As :func:`planner.sipp.sipp`.

    Returns
    -------
    Plan
        The same arrival step as SIPP's plan.

    Raises
    ------
    NoPathError
        No conflict-free plan exists.

    Examples
    --------
    >>> from planner import Grid
    >>> spacetime_astar(Grid.from_strings(["..."]), (0, 0), (2, 0)).cells
    ((0, 0), (1, 0), (2, 0))
    """
    table, start, goal, t0 = check_request(grid, start, goal, reservations, start_time,
                                           connectivity)
    mask = avoid_mask(grid, avoid)
    h = table.step_distances(goal, connectivity)
    w = grid.width
    g = grid.index(goal)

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
    # from step `still` on no reservation starts, ends or moves: the world is static, so
    # (cell, t) for t >= still is the same state as (cell, still), reached later
    still = max(t0, table.horizon()) + 1
    nbr, _ = grid.neighbor_table(connectivity)
    limit = max_expansions if max_expansions is not None else FOREVER
    s = grid.index(start)
    heap = [(t0 + int(h[s]), -t0, 0, s, t0)]
    key = (s, min(t0, still))
    best = {key: t0}
    parent: dict[tuple[int, int], tuple[int, int] | None] = {key: None}
    closed: set[tuple[int, int]] = set()
    counter = 0
    expansions = 0
    while heap:
        _, _, _, u, t = heapq.heappop(heap)
        key = (u, min(t, still))
        if key in closed or best[key] != t:
            continue
        closed.add(key)
        if u == g and t >= goal_from:
            break
        expansions += 1
        if expansions > limit:
            raise fail("limit")
        cu = (u % w, u // w)
        for v in (u, *nbr[u].tolist()):
            if v < 0:
                continue
            nxt = (v, min(t + 1, still))
            if mask[v] or h[v] < 0 or nxt in closed or best.get(nxt, FOREVER) <= t + 1:
                continue
            cv = (v % w, v // w)
            if not free(cv, t + 1) or (v != u and table.move_blocked(cu, cv, t, agent=agent)):
                continue
            best[nxt] = t + 1
            parent[nxt] = key
            counter += 1
            heapq.heappush(heap, (t + 1 + int(h[v]), -(t + 1), counter, v, t + 1))
    else:
        raise fail("none")
    chain = []
    node: tuple[int, int] | None = key
    while node is not None:
        chain.append(node[0])
        node = parent[node]
    chain.reverse()
    cells = [(c % w, c // w) for c in chain]
    return Plan(agent_id=agent, start_time=t0, cells=tuple(cells))
