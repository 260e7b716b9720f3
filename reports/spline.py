"""Smoothing of grid routes for drawing: a clamped uniform cubic B-spline.

``planner.smoothing`` smooths routes for driving (refined until no sample enters a blocked
cell); the report may not import the planner, and a picture needs less: the control points
are the route's cells (waits removed), with the end cells tripled so that the curve starts
and ends on them along the first and last move (a clamped curve). Straight runs stay
straight; a right-angle corner is rounded by sqrt(2)/6 of a cell towards its inside, so the
curve stays within the cells the route uses, up to the cell corners it turns around.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["smooth_route", "smooth_routes", "dedupe_waits"]

# uniform cubic B-spline basis: point(u) = [u^3, u^2, u, 1] @ _M @ [P0, P1, P2, P3]
_M = np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 0, 3, 0], [1, 4, 1, 0]], dtype=float) / 6.0


def _basis(samples: int) -> np.ndarray:
    u = np.arange(samples, dtype=float) / samples
    return np.stack([u ** 3, u ** 2, u, np.ones_like(u)], axis=1) @ _M      # (samples, 4)


def dedupe_waits(cells: Sequence[Sequence[int]]) -> np.ndarray:
    """The cells of a route as an ``(n, 2)`` float array, repeated cells (waits) dropped."""
    pts = np.asarray(cells, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        return pts
    keep = np.empty(len(pts), dtype=bool)
    keep[0] = True
    np.any(pts[1:] != pts[:-1], axis=1, out=keep[1:])
    return pts[keep]


def smooth_route(cells: Sequence[Sequence[int]], *, samples: int = 4) -> np.ndarray:
    """Points ``(m, 2)`` (x, y in cells) of the smoothed route; ``samples`` per move."""
    pts = dedupe_waits(cells)
    if len(pts) < 2:
        return pts
    ctrl = np.concatenate([pts[:1], pts[:1], pts, pts[-1:], pts[-1:]])
    idx = np.arange(len(ctrl) - 3)[:, None] + np.arange(4)[None, :]          # (segments, 4)
    out = np.einsum("sk,nkd->nsd", _basis(samples), ctrl[idx]).reshape(-1, 2)
    return np.concatenate([out, pts[-1:]])


def smooth_routes(routes: Sequence[np.ndarray], *, samples: int = 4) -> np.ndarray:
    """All ``routes`` (arrays of cells without waits, at least 2 each) smoothed in one pass,
    as one ``(m, 2)`` array with a NaN row after each route (one polyline to draw)."""
    routes = [r for r in routes if len(r) >= 2]
    if not routes:
        return np.empty((0, 2))
    lens = np.array([len(r) for r in routes])
    # padded control polygons back to back: first and last cell three times each
    ctrl = np.concatenate([np.concatenate([r[:1], r[:1], r, r[-1:], r[-1:]]) for r in routes])
    starts = np.concatenate([[0], np.cumsum(lens + 4)[:-1]])
    nseg = lens + 1
    seg0 = np.repeat(starts, nseg) + (np.arange(nseg.sum()) - np.repeat(np.cumsum(nseg) - nseg, nseg))
    idx = seg0[:, None] + np.arange(4)[None, :]
    curve = np.einsum("sk,nkd->nsd", _basis(samples), ctrl[idx]).reshape(-1, 2)
    # per route: its samples, its last cell, a NaN break
    per = nseg * samples
    out = np.empty((per.sum() + 2 * len(routes), 2))
    pos = np.cumsum(per + 2) - (per + 2)                 # where each route's block starts
    row = np.arange(per.sum()) + np.repeat(pos - (np.cumsum(per) - per), per)
    out[row] = curve
    out[pos + per] = np.array([r[-1] for r in routes])
    out[pos + per + 1] = np.nan
    return out
