"""Exact distance fields: Dijkstra from one cell to every cell (BFS when 4-connected).

Used for lower bounds (sum of 4-connected BFS distances in the MAPF benchmark), as the
admissible, exact heuristic of SIPP and space-time A*, and for dispatch by path length.
"""

from __future__ import annotations

import heapq
import math
from collections import deque

import numpy as np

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
    n = grid.width * grid.height
    dist = np.full(n, math.inf)
    s = grid.index(source)
    dist[s] = 0.0
    if connectivity == 4:
        queue = deque([s])
        while queue:
            u = queue.popleft()
            du = dist[u] + 1.0
            for v in nbr[u]:
                if v >= 0 and dist[v] == math.inf:
                    dist[v] = du
                    queue.append(int(v))
    else:
        heap = [(0.0, s)]
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist[u]:
                continue
            for v, c in zip(nbr[u], cost[u]):
                if v >= 0 and d + c < dist[v] - 1e-12:
                    dist[v] = d + c
                    heapq.heappush(heap, (d + c, int(v)))
    return dist.reshape(grid.height, grid.width)
