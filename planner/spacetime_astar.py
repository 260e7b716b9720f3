"""Space-time A* (Silver 2005, the low level of HCA*): the slow, plain optimal reference.

States are ``(cell, step)``; a successor is a move or a wait, one step later. A state is
allowed when no other agent's reservation blocks the cell at that step (window included),
the move neither swaps with nor crosses another agent's move, and the cell is not avoided.
The goal counts when the agent can stay on it for good (from
:meth:`~planner.reservations.ReservationTable.free_from` on). After the last finite
reservation (window included) the world no longer changes, so states later than that step
are merged with the state at that step: the search space is finite and "no path" is proven.

Turning in place (``turn_steps > 0``, the model of :mod:`planner.sipp`): the state is
``(cell, step, heading)``, the heading that of the last move (unknown at the start when
``heading`` is None). A move in direction ``d`` from heading ``h`` is one successor that
waits ``turn_cost(h, d)`` steps on the cell (each of them free) and then moves; plain waits
keep the heading. Any plan that waits ``w >= turn_cost`` steps before a move is a run of
``w - turn_cost`` plain waits followed by that successor, so the search is still exhaustive
and its first goal state the earliest arrival. With ``turn_steps = 0`` every heading is the
same state: the search of before.

It reads the table only through its public queries, independently of the compiled SIPP
kernel, which makes it the cross-check of :func:`planner.sipp.sipp` in the tests (equal
costs on every instance).
"""

from __future__ import annotations

import bisect
import heapq

from planner.errors import NoPathError
from planner.grid import Cell, Grid, _check_heading, _check_turn_steps, turn_table
from planner.reservations import FOREVER, Plan, ReservationTable
from planner.sipp import avoid_mask, check_request, explain_failure

__all__ = ["spacetime_astar"]


def spacetime_astar(grid: Grid, start: Cell, goal: Cell, *,
                    reservations: ReservationTable | None = None, agent: int | None = None,
                    start_time: int = 0, connectivity: int = 4, avoid: object = None,
                    max_expansions: int | None = None, heading: int | None = None,
                    turn_steps: int = 0) -> Plan:
    """The earliest-arrival plan by space-time A* (the slow reference of SIPP).

    Parameters
    ----------
    grid, start, goal, reservations, agent, start_time, connectivity, avoid, max_expansions
        As :func:`planner.sipp.sipp`.
    heading, turn_steps
        As :func:`planner.sipp.sipp`: the start heading, the steps of a 90 degree turn.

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
    >>> spacetime_astar(Grid.from_strings(["..."]), (1, 0), (2, 0), heading=2, turn_steps=1).cells
    ((1, 0), (1, 0), (1, 0), (2, 0))
    """
    table, start, goal, t0 = check_request(grid, start, goal, reservations, start_time,
                                           connectivity)
    turn_steps = _check_turn_steps(turn_steps)
    head0 = _check_heading(heading)
    # heading slot: 8 = unknown; without turning every state has slot 8
    turns = turn_table(turn_steps).tolist()
    slot0 = 8 if head0 is None or turn_steps == 0 else head0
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
    heap = [(t0 + int(h[s]), -t0, 0, s, t0, slot0)]
    key = (s, min(t0, still), slot0)
    best = {key: t0}
    # state -> (its parent state, the turn waits on the parent's cell before the move)
    parent: dict[tuple[int, int, int], tuple[tuple[int, int, int], int] | None] = {key: None}
    closed: set[tuple[int, int, int]] = set()
    counter = 0
    expansions = 0
    while heap:
        _, _, _, u, t, q = heapq.heappop(heap)
        key = (u, min(t, still), q)
        if key in closed or best[key] != t:
            continue
        closed.add(key)
        if u == g and t >= goal_from:
            break
        expansions += 1
        if expansions > limit:
            raise fail("limit")
        cu = (u % w, u // w)
        for m, v in enumerate((u, *nbr[u].tolist())):
            if v < 0:
                continue
            turn = 0 if m == 0 else turns[q][m - 1]
            qv = q if m == 0 or turn_steps == 0 else m - 1
            t1 = t + turn + 1
            nxt = (v, min(t1, still), qv)
            if mask[v] or h[v] < 0 or nxt in closed or best.get(nxt, FOREVER) <= t1:
                continue
            cv = (v % w, v // w)
            if not all(free(cu, t + i) for i in range(1, turn + 1)):
                continue
            if not free(cv, t1) or (v != u and table.move_blocked(cu, cv, t1 - 1, agent=agent)):
                continue
            best[nxt] = t1
            parent[nxt] = (key, turn)
            counter += 1
            heapq.heappush(heap, (t1 + int(h[v]), -t1, counter, v, t1, qv))
    else:
        raise fail("none")
    chain = []
    node: tuple[int, int, int] | None = key
    while node is not None:
        link = parent[node]
        chain.append(node[0])
        if link is not None:
            chain.extend([link[0][0]] * link[1])
        node = None if link is None else link[0]
    chain.reverse()
    cells = [(c % w, c // w) for c in chain]
    return Plan(agent_id=agent, start_time=t0, cells=tuple(cells))
