"""The result type of single-agent planners and helpers on cell paths."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

from planner.grid import Cell, Grid

__all__ = ["PathResult", "path_length", "check_path"]


@dataclass(frozen=True)
class PathResult:
    """A planned path.

    ``cells`` runs from start to goal inclusive; ``length`` is in cells (diagonal = sqrt 2),
    metres are ``length * grid.pitch``. ``history_best`` / ``history_mean`` hold the
    iteration-best and iteration-mean ant lengths (empty for exact planners; ``inf`` in an
    iteration where no ant arrived). ``converged_at`` is the first iteration whose
    best-so-far equals the final best (0 for exact planners).
    """

    cells: tuple[Cell, ...]
    length: float
    history_best: tuple[float, ...] = field(default=(), repr=False)
    history_mean: tuple[float, ...] = field(default=(), repr=False)
    converged_at: int = 0
    algorithm: str = ""

    @property
    def start(self) -> Cell:
        return self.cells[0]

    @property
    def goal(self) -> Cell:
        return self.cells[-1]


def path_length(cells: Sequence[Cell]) -> float:
    """Length in cells of a path of unit and diagonal moves."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(cells, cells[1:]):
        total += math.sqrt(2.0) if (x0 != x1 and y0 != y1) else 1.0
    return total


def check_path(grid: Grid, cells: Sequence[Cell], start: Cell, goal: Cell, *,
               connectivity: int = 8, corner_cutting: bool = False) -> None:
    """Raise ``ValueError`` unless ``cells`` is a legal path from ``start`` to ``goal``."""
    if not cells:
        raise ValueError("empty path")
    if tuple(cells[0]) != tuple(start) or tuple(cells[-1]) != tuple(goal):
        raise ValueError(f"path runs {cells[0]} -> {cells[-1]}, expected {start} -> {goal}")
    for k, c in enumerate(cells):
        if not grid.is_free(c):
            raise ValueError(f"step {k}: cell {c} is blocked or outside the map")
    for k, (a, b) in enumerate(zip(cells, cells[1:])):
        if not grid.can_move(a, b, connectivity=connectivity, corner_cutting=corner_cutting):
            raise ValueError(f"step {k}: {a} -> {b} is not a legal move")
