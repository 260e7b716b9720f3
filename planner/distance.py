"""Exact distance fields: Dijkstra from one cell to every cell (BFS when 4-connected).

Compiled with numba (a pure-Python BFS took 12 ms per field on the 161 x 63 warehouse map,
3 s of a 0.4 h warehouse_100 run). Used for lower bounds (sum of 4-connected BFS distances in the MAPF benchmark), as the
admissible, exact heuristic of SIPP and space-time A*, and for dispatch by path length.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit

from planner.grid import Cell, Grid

__all__ = ["distance_field"]


def distance_field(grid: Grid, source: Cell, *, connectivity: int = 8,
                   corner_cutting: bool = False) -> np.ndarray:
    """Distances in cells from ``source`` to every cell, shape ``(height, width)``.

    Unreachable and blocked cells hold ``inf``. Moves are symmetric under the move rule, so
    the field is also the distance *to* ``source``.
    """
    source = grid.require_free(source, "source")
    nbr, cost = grid.neighbor_table(connectivity, corner_cutting=corner_cutting)
    s = grid.index(source)
    if connectivity == 4:
        steps = bfs_steps(nbr, np.int64(s))
        dist = steps.astype(np.float64)
        dist[steps < 0] = np.inf
    else:
        dist = _dijkstra(nbr, cost, np.int64(s))
    return dist.reshape(grid.height, grid.width)


@njit(cache=True)
def bfs_steps(nbr: np.ndarray, source: np.int64) -> np.ndarray:  # pragma: no cover - compiled
    """Unit-cost BFS over a neighbour table (-1: no neighbour): steps from ``source`` to
    every cell index, -1 where unreachable (int32). The reservation table's heuristic
    fields and :func:`distance_field` (4-connected) share it."""
    n = nbr.shape[0]
    dist = np.full(n, -1, dtype=np.int32)
    queue = np.empty(n, dtype=np.int64)
    dist[source] = 0
    queue[0] = source
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        du = dist[u] + 1
        for m in range(nbr.shape[1]):
            v = nbr[u, m]
            if v >= 0 and dist[v] < 0:
                dist[v] = du
                queue[tail] = v
                tail += 1
    return dist


@njit(cache=True)
def _dijkstra(nbr: np.ndarray, cost: np.ndarray, s: np.int64) -> np.ndarray:  # pragma: no cover
    """Dijkstra over the neighbour table with its move costs."""
    n = nbr.shape[0]
    dist = np.full(n, np.inf)
    dist[s] = 0.0
    heap = [(0.0, s)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for k in range(nbr.shape[1]):
            v = nbr[u, k]
            if v >= 0:
                nd = d + cost[u, k]
                if nd < dist[v] - 1e-12:
                    dist[v] = nd
                    heapq.heappush(heap, (nd, np.int64(v)))
    return dist
