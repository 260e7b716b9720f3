"""Optimal single-agent A* on a grid, the reference the ant colonies are measured against.

The heuristic is the octile distance for 8-connected moves and the Manhattan distance for
4-connected moves; both are admissible and consistent under the move rule of
:mod:`planner.grid` (with or without corner cutting). Ties on f are broken towards larger g,
then by insertion order, so the result is deterministic.
"""

from __future__ import annotations

import heapq
import math

from planner.errors import NoPathError
from planner.grid import Cell, Grid
from planner.path import PathResult

__all__ = ["astar", "heuristic"]

_SQRT2_M2 = math.sqrt(2.0) - 2.0


def heuristic(a: Cell, b: Cell, connectivity: int) -> float:
    """Octile (8-connected) or Manhattan (4-connected) distance in cells."""
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    if connectivity == 8:
        return dx + dy + _SQRT2_M2 * min(dx, dy)
    return float(dx + dy)


def astar(grid: Grid, start: Cell, goal: Cell, *, connectivity: int = 8,
          corner_cutting: bool = False, agent: object = None) -> PathResult:
    """Shortest path from ``start`` to ``goal`` (A*, the optimal reference).

    Parameters
    ----------
    grid : Grid
        The occupancy grid.
    start, goal : (x, y)
        Free cells; x = column, y = row from the top.
    connectivity : 4 or 8
        Orthogonal moves of cost 1, or also diagonals of cost sqrt(2).
    corner_cutting : bool
        Whether a diagonal may pass a blocked corner (never by default).
    agent : object, optional
        Named in the error message.

    Returns
    -------
    PathResult
        ``cells`` (start to goal) and ``length`` in cells.

    Raises
    ------
    GridError
        ``start`` or ``goal`` is blocked or outside the map.
    NoPathError
        The goal cannot be reached.

    Examples
    --------
    >>> from planner import Grid
    >>> grid = Grid.from_strings(["...", ".@.", "..."])
    >>> r = astar(grid, (0, 0), (2, 2), connectivity=4)
    >>> r.length, r.cells[0], r.cells[-1]
    (4.0, (0, 0), (2, 2))
    """
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    nbr, cost = grid.neighbor_table(connectivity, corner_cutting=corner_cutting)
    w = grid.width
    s, g = grid.index(start), grid.index(goal)
    gx, gy = goal
    best = {s: 0.0}
    parent = {s: -1}
    closed: set[int] = set()
    heap = [(heuristic(start, goal, connectivity), 0.0, 0, s)]
    counter = 1
    while heap:
        _, neg_g, _, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == g:
            break
        closed.add(u)
        gu = -neg_g
        for v, c in zip(nbr[u], cost[u]):
            if v < 0 or v in closed:
                continue
            gv = gu + float(c)
            if gv < best.get(v, math.inf) - 1e-12:
                best[v] = gv
                parent[v] = u
                vy, vx = divmod(int(v), w)
                dx, dy = abs(vx - gx), abs(vy - gy)
                h = dx + dy + (_SQRT2_M2 * min(dx, dy) if connectivity == 8 else 0.0)
                heapq.heappush(heap, (gv + h, -gv, counter, int(v)))
                counter += 1
    else:
        raise NoPathError(start, goal, agent=agent)
    cells = []
    u = g
    while u >= 0:
        cells.append(grid.cell(u))
        u = parent[u]
    cells.reverse()
    return PathResult(cells=tuple(cells), length=float(best[g]), algorithm="astar")
