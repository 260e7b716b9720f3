"""Smoothing of grid routes for drawing: a clamped uniform cubic B-spline.

``planner.smoothing`` smooths routes for driving (refined until no sample enters a blocked
cell); the report may not import the planner, and a picture needs less: the control points
are the route's cells (waits removed), with the end cells tripled so that the curve starts
and ends on them along the first and last move (a clamped curve). Straight runs stay
straight; a right-angle corner is rounded by sqrt(2)/6 of a cell towards its inside, so the
curve stays within the cells the route uses, up to the cell corners it turns around.
"""

from __future__ import annotations

from itertools import chain
from typing import Sequence

import numpy as np

__all__ = ["smooth_route", "spline_pieces", "dedupe_waits"]

# uniform cubic B-spline basis: point(u) = [u^3, u^2, u, 1] @ _M @ [P0, P1, P2, P3]
_M = np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 0, 3, 0], [1, 4, 1, 0]], dtype=float) / 6.0


def _basis(samples: int, *, closed: bool = False) -> np.ndarray:
    u = np.arange(samples + closed, dtype=float) / samples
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


def spline_pieces(routes: Sequence[Sequence[Sequence[int]]], *, samples: int = 3) -> np.ndarray:
    """The smoothed curves of many routes as their *distinct* pieces, for drawing.

    A cubic B-spline piece depends on four consecutive control points only, so the curves of
    all ``routes`` are the union of the pieces of their distinct 4-point windows (a window and
    its reverse give the same piece). Returns one ``(m, 2)`` array: each piece as
    ``samples + 1`` points followed by a NaN row (one polyline to draw). Deterministic: the
    pieces come sorted.
    """
    routes = [r for r in routes if len(r) >= 2]
    if not routes:
        return np.empty((0, 2))
    lens = np.fromiter((len(r) for r in routes), dtype=np.int64, count=len(routes))
    flat = np.fromiter(chain.from_iterable(chain.from_iterable(routes)), dtype=float,
                       count=2 * int(lens.sum())).reshape(-1, 2)
    rid = np.repeat(np.arange(len(routes)), lens)
    keep = np.ones(len(flat), dtype=bool)          # drop waits (a cell repeated in a route)
    keep[1:] = np.any(flat[1:] != flat[:-1], axis=1) | (rid[1:] != rid[:-1])
    flat, rid = flat[keep], rid[keep]
    n = np.bincount(rid, minlength=len(routes))
    ok = (n >= 2)[rid]                             # routes that move at all
    flat, rid = flat[ok], rid[ok]
    n = n[n >= 2]
    if not len(n):
        return np.empty((0, 2))
    first = np.r_[True, rid[1:] != rid[:-1]]
    last = np.r_[rid[1:] != rid[:-1], True]
    ctrl = np.repeat(flat, 1 + 2 * first + 2 * last, axis=0)   # end cells tripled
    plen = n + 4
    pos = np.arange(int(plen.sum())) - np.repeat(np.cumsum(plen) - plen, plen)
    starts = np.flatnonzero(pos <= np.repeat(n, plen))         # n + 1 windows per route
    win = ctrl[starts[:, None] + np.arange(4)[None, :]]                 # (windows, 4, 2)
    rev = win[:, ::-1]
    key, key_rev = _window_key(win), _window_key(rev)
    if key is None or key_rev is None:  # cells too far apart to pack: sort the rows (slower)
        win = np.unique(win.reshape(-1, 8), axis=0).reshape(-1, 4, 2)
    else:  # a window and its reverse make the same piece: keep the smaller key's
        flip = key_rev < key
        _, idx = np.unique(np.where(flip, key_rev, key), return_index=True)
        win = np.where(flip[idx, None, None], rev[idx], win[idx])
    pts = np.einsum("sk,nkd->nsd", _basis(samples, closed=True), win)   # (pieces, samples+1, 2)
    out = np.concatenate([pts, np.full((len(pts), 1, 2), np.nan)], axis=1)
    return out.reshape(-1, 2)


def _window_key(win: np.ndarray) -> np.ndarray | None:
    """One int64 per 4-cell window: the first cell (16 bits per coordinate) and the three
    steps (4 bits per coordinate); ``None`` if a coordinate or step does not fit."""
    c0 = win[:, 0].astype(np.int64)
    steps = np.diff(win, axis=1).astype(np.int64).reshape(len(win), 6) + 8
    if len(win) and (c0.min() < 0 or c0.max() >= 1 << 16 or steps.min() < 0 or steps.max() > 15):
        return None
    key = (c0[:, 0] << 16) | c0[:, 1]
    for j in range(6):
        key = (key << 4) | steps[:, j]
    return key
