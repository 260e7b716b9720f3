"""B-spline smoothing of a grid route for figures (Section 4.1), pure numpy.

The paper smooths the tortuous grid routes with a B-spline curve before drawing them. Here:

* Control points are the route's cell centres (cell ``(x, y)`` is the unit square centred on
  ``(x, y)``); with ``simplify=True`` only the start, the goal and the cells where the route
  turns are kept, which gives a smoother curve and changes nothing for straight runs.
* The curve is a clamped uniform B-spline of ``degree`` (3: cubic), so it starts on the start
  cell's centre and ends on the goal's.
* It is checked by dense sampling (consecutive samples at most ``step`` cells apart): a sample
  strictly inside a blocked cell, or outside the map, is a violation. For each violation the
  control point nearest to it, among those the violating curve piece depends on, is repeated
  once more (up to ``degree`` times), which pulls the curve onto it. A control point repeated
  ``degree`` times is interpolated; when every one is, the curve is the route's polyline
  through cell centres, which never enters a blocked cell (a diagonal move only touches the
  corner of a cut cell). So refinement always ends with a clear curve.

Coordinates are cells; multiply by ``grid.pitch`` for metres.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from planner.errors import ParameterError
from planner.grid import Cell, Grid

__all__ = ["bspline", "blocked_samples", "smooth_path"]

_EPS = 1e-9


def bspline(control: np.ndarray, degree: int, u: np.ndarray) -> np.ndarray:
    """Points of the clamped uniform B-spline of ``control`` ``(n, 2)`` at ``u`` in [0, 1]."""
    basis = _basis(len(control), degree, np.asarray(u, dtype=float))
    return basis @ np.asarray(control, dtype=float)


def _knots(n: int, p: int) -> np.ndarray:
    inner = np.linspace(0.0, 1.0, n - p + 1)
    return np.concatenate([np.zeros(p), inner, np.ones(p)])


def _basis(n: int, p: int, u: np.ndarray) -> np.ndarray:
    """Cox-de Boor basis functions, shape ``(len(u), n)``."""
    t = _knots(n, p)
    # degree 0: the span containing u (u = 1 belongs to the last non-empty span)
    spans = np.clip(np.searchsorted(t, u, side="right") - 1, p, n - 1)
    b = np.zeros((len(u), len(t) - 1))
    b[np.arange(len(u)), spans] = 1.0
    for d in range(1, p + 1):
        nxt = np.zeros((len(u), len(t) - 1 - d))
        for i in range(len(t) - 1 - d):
            left = t[i + d] - t[i]
            right = t[i + d + 1] - t[i + 1]
            if left > 0:
                nxt[:, i] += (u - t[i]) / left * b[:, i]
            if right > 0:
                nxt[:, i] += (t[i + d + 1] - u) / right * b[:, i + 1]
        b = nxt
    return b


def blocked_samples(grid: Grid, points: np.ndarray) -> np.ndarray:
    """Indices of the ``points`` strictly inside a blocked cell or outside the map.

    A point on the border between cells is inside neither, so a curve touching the corner of
    a blocked cell (as a diagonal move does) is clear.
    """
    pts = np.asarray(points, dtype=float)
    fx, fy = pts[:, 0] + 0.5, pts[:, 1] + 0.5
    cx, cy = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    on_border = (fx - cx < _EPS) | (fy - cy < _EPS)
    outside = (fx < _EPS) | (fy < _EPS) | (fx > grid.width - _EPS) | (fy > grid.height - _EPS)
    inside = ~on_border & ~outside
    hit = outside.copy()
    xs, ys = np.clip(cx, 0, grid.width - 1), np.clip(cy, 0, grid.height - 1)
    hit[inside] = grid.blocked[ys[inside], xs[inside]]
    return np.nonzero(hit)[0]


def _turning_points(cells: np.ndarray) -> np.ndarray:
    if len(cells) <= 2:
        return cells
    d = np.diff(cells, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    keep = np.concatenate([[True], turn, [True]])
    return cells[keep]


def _dense(control: np.ndarray, p: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    polygon = float(np.sum(np.hypot(*np.diff(control, axis=0).T)))
    m = max(16, int(math.ceil(2.0 * polygon / step)) + 1)
    while True:
        u = np.linspace(0.0, 1.0, m)
        pts = bspline(control, p, u)
        if float(np.max(np.hypot(*np.diff(pts, axis=0).T), initial=0.0)) <= step:
            return u, pts
        m *= 2


def smooth_path(grid: Grid, cells: Sequence[Cell], *, degree: int = 3, step: float = 0.05,
                simplify: bool = True) -> np.ndarray:
    """A smooth curve along the route ``cells`` that enters no blocked cell.

    Returns an array ``(M, 2)`` of ``(x, y)`` points in cells, from the start cell's centre to
    the goal's, consecutive points at most ``step`` apart. ``cells`` must be a legal route
    (see :func:`planner.path.check_path`); ``degree`` >= 1.
    """
    if not (isinstance(degree, int) and degree >= 1):
        raise ParameterError(f"degree: expected a positive integer, got {degree!r}")
    if not (isinstance(step, (int, float)) and 0 < step <= 0.5):
        raise ParameterError(f"step: expected a number in (0, 0.5] cells, got {step!r}")
    route = np.asarray(cells, dtype=float).reshape(-1, 2)
    if len(route) == 0:
        raise ParameterError("cells: expected a route of at least one cell")
    if len(blocked_samples(grid, route)):
        raise ParameterError("cells: the route itself passes a blocked or outside cell")
    if len(route) == 1:
        return route.copy()
    points = _turning_points(route) if simplify else route
    mult = np.ones(len(points), dtype=np.int64)
    for _ in range(degree * len(points) + 1):  # each round repeats one more control point
        control = np.repeat(points, mult, axis=0)
        p = min(degree, len(control) - 1)
        u, curve = _dense(control, p, step)
        bad = blocked_samples(grid, curve)
        if len(bad) == 0:
            return curve
        if not _refine(points, mult, control, p, degree, u[bad], curve[bad]):
            break
    # every control point the violations depend on is interpolated already: the polyline
    return _dense(route, 1, step)[1]


def _refine(points: np.ndarray, mult: np.ndarray, control: np.ndarray, p: int, degree: int,
            u_bad: np.ndarray, bad: np.ndarray) -> bool:
    """Repeat once more the control point nearest to the first violation among those its
    curve piece depends on; False if all of them are repeated ``degree`` times already."""
    owner = np.repeat(np.arange(len(points)), mult)  # control row -> route point
    n = len(control)
    spans = np.clip(np.searchsorted(_knots(n, p), u_bad, side="right") - 1, p, n - 1)
    for span, point in zip(spans, bad):
        cand = np.unique(owner[span - p:span + 1])
        cand = cand[mult[cand] < degree]
        if len(cand):
            mult[cand[np.argmin(np.hypot(*(points[cand] - point).T))]] += 1
            return True
    return False
