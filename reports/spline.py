"""Smoothing of grid routes for drawing: a clamped uniform cubic B-spline.

``planner.smoothing`` smooths routes for driving (refined until no sample enters a blocked
cell); the report may not import the planner, and a picture needs less: the control points
are the route's cells (waits removed), with the end cells tripled so that the curve starts
and ends on them along the first and last move (a clamped curve). Straight runs stay
straight; a right-angle corner is rounded by sqrt(2)/6 of a cell towards its inside, so the
curve stays within the cells the route uses, up to the cell corners it turns around.

Where a route comes back to a cell within :data:`LOOP_STEPS` moves (a reversal ``A B A``,
a turn around a 2 x 2 block), the spline would draw a small loop or a spike that stops short
of the cell turned in. There the route is drawn as straight segments between the cell
centres, and the spline resumes, clamped again, on each side of the stretch.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from itertools import chain

import numpy as np

from reports.spool import Spool

__all__ = ["smooth_route", "spline_pieces", "RoutePieces", "RouteBook", "dedupe_waits",
           "LOOP_STEPS", "BOOK_ROWS"]

#: a route back on a cell within this many moves is drawn straight over that stretch
LOOP_STEPS = 4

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


def _clamped(pts: np.ndarray, samples: int) -> np.ndarray:
    """The clamped spline through control points ``pts`` (no waits), ending on its cell."""
    ctrl = np.concatenate([pts[:1], pts[:1], pts, pts[-1:], pts[-1:]])
    idx = np.arange(len(ctrl) - 3)[:, None] + np.arange(4)[None, :]          # (segments, 4)
    out = np.einsum("sk,nkd->nsd", _basis(samples), ctrl[idx]).reshape(-1, 2)
    return np.concatenate([out, pts[-1:]])


def _straight_moves(pts: np.ndarray, rid: np.ndarray) -> np.ndarray:
    """Per move ``m`` (from point ``m`` to ``m + 1``): is it inside a stretch where the route
    comes back to a cell within :data:`LOOP_STEPS` moves (drawn straight)?"""
    straight = np.zeros(max(len(pts) - 1, 0), dtype=bool)
    for lag in range(2, LOOP_STEPS + 1):
        if len(pts) <= lag:
            break
        back = np.flatnonzero(np.all(pts[lag:] == pts[:-lag], axis=1) & (rid[lag:] == rid[:-lag]))
        for d in range(lag):
            straight[back + d] = True
    return straight


def smooth_route(cells: Sequence[Sequence[int]], *, samples: int = 4) -> np.ndarray:
    """Points ``(m, 2)`` (x, y in cells) of the smoothed route; ``samples`` per move (a
    stretch drawn straight, see the module docstring, has its cell centres only)."""
    pts = dedupe_waits(cells)
    if len(pts) < 2:
        return pts
    straight = _straight_moves(pts, np.zeros(len(pts), dtype=np.int64))
    if not straight.any():
        return _clamped(pts, samples)
    parts, start = [], 0
    for m in range(len(straight) + 1):
        if m == len(straight) or straight[m]:
            if m > start:                       # the spline run ends on point m
                parts.append(_clamped(pts[start:m + 1], samples))
            if m < len(straight):
                parts.append(pts[m:m + 2])      # one straight move
            start = m + 1
    out = [parts[0]] + [p[1:] for p in parts[1:]]  # each part starts where the last ended
    return np.concatenate(out)


def spline_pieces(routes: "Sequence[Sequence[Sequence[int]]] | RoutePieces", *,
                  samples: int = 3) -> np.ndarray:
    """The smoothed curves of many routes as their *distinct* pieces, for drawing.

    A cubic B-spline piece depends on four consecutive control points only, so the curves of
    all ``routes`` are the union of the pieces of their distinct 4-point windows (a window and
    its reverse give the same piece). The moves of a stretch drawn straight (see the module
    docstring) are pieces too: ``samples + 1`` points evenly along the move. Returns one
    ``(m, 2)`` array: each piece as ``samples + 1`` points followed by a NaN row (one
    polyline to draw). Deterministic: the pieces come sorted (the curved ones first).
    ``routes``: sequences of cells, ``(n, 2)`` integer arrays, or the :class:`RoutePieces`
    they were gathered into.
    """
    if not isinstance(routes, RoutePieces):
        routes = RoutePieces().add(routes)
    return routes.polyline(samples)


class RoutePieces:
    """The distinct 4-cell windows and straight moves of the routes added so far: all that
    :func:`spline_pieces` draws, and bounded by the map instead of the shift (the simulator
    folds each AGV's routes into one as it drives them; warehouse_100 drives some 3400
    distinct routes an hour, which as arrays had kept growing by 0.75 MB an hour).

    Adding routes in any grouping gives the same pieces as adding them all at once (a test).
    """

    def __init__(self) -> None:
        self._win = np.empty((0, 8), dtype=np.int32)     # canonical windows (x0 y0 .. x3 y3)
        self._moves = np.empty((0, 4), dtype=np.int32)   # canonical straight moves
        self._ends = np.empty((0, 2), dtype=np.int32)    # first and last cells

    def add(self, routes: Sequence[Sequence[Sequence[int]]]) -> "RoutePieces":
        ends = [(r[0], r[-1]) for r in routes if len(r)]
        if ends:
            self._ends = _distinct([self._ends, np.asarray(ends, dtype=np.int32).reshape(-1, 2)])
        win, moves = _windows(routes)
        if len(win):
            self._win = _distinct([self._win, win])
        if len(moves):
            self._moves = _distinct([self._moves, moves])
        return self

    def __len__(self) -> int:
        """Pieces to draw."""
        return len(self._win) + len(self._moves)

    @property
    def rows(self) -> int:
        """Rows held: pieces and end cells (what a :class:`RouteBook` bounds)."""
        return len(self._win) + len(self._moves) + len(self._ends)

    @classmethod
    def union(cls, parts: Sequence["RoutePieces"]) -> "RoutePieces":
        """The pieces of all ``parts`` (each distinct one once)."""
        out = cls()
        for name in ("_win", "_moves", "_ends"):
            arrays = [getattr(p, name) for p in parts]
            if any(len(a) for a in arrays):
                setattr(out, name, _distinct(arrays))
        return out

    def cells(self) -> set[tuple[int, int]]:
        """Every cell of the routes added."""
        pts = np.concatenate([self._win.reshape(-1, 2), self._moves.reshape(-1, 2)])
        return set(map(tuple, np.unique(pts, axis=0).tolist()))

    def ends(self) -> set[tuple[int, int]]:
        """The cells where routes started or ended."""
        return set(map(tuple, self._ends.tolist()))

    def polyline(self, samples: int = 3) -> np.ndarray:
        if not len(self):
            return np.empty((0, 2))
        win = self._win.reshape(-1, 4, 2).astype(float)
        pts = np.einsum("sk,nkd->nsd", _basis(samples, closed=True), win)  # (pieces, s+1, 2)
        moves = self._moves.reshape(-1, 2, 2).astype(float)
        u = (np.arange(samples + 1, dtype=float) / samples)[None, :, None]
        lines = moves[:, :1] + u * (moves[:, 1:] - moves[:, :1])
        return _as_polyline(np.concatenate([pts, lines]))


#: rows (pieces and end cells, 16-32 bytes each) a :class:`RouteBook` keeps in memory for
#: the whole fleet before it writes them to disk
BOOK_ROWS = 1 << 17


class RouteBook(Mapping[int, RoutePieces]):
    """Every AGV's :class:`RoutePieces`, in bounded memory over any shift length: a mapping
    AGV -> its pieces, each built when asked for.

    The distinct pieces are bounded by the map, but the bound is far: warehouse_100's fleet
    adds some 1.3 MB of them an hour in its first hours and 0.95 MB in its eighth, each AGV
    driving new combinations of aisles (9.2 MB after 8 h, more than half of what its peak
    memory grew by from 8 h to 24 h). When the fleet's pieces come to :data:`BOOK_ROWS`
    rows, every AGV's are written to an unnamed temporary file (a :class:`Spool`, one item
    per AGV) and the book starts empty. ``book[agv]`` reads that AGV's items back and unites
    them with what is in memory, so the simulation never holds more than the bound; the
    report asks for one AGV at a time (a plot worker gets them all, as a dict). A piece
    driven again after a write is written again (some 4 MB per write; warehouse_100 writes
    every 2-3 simulated hours).
    """

    def __init__(self, rows: int = BOOK_ROWS, agvs: Iterable[int] = ()) -> None:
        if rows < 1:
            raise ValueError(f"rows: expected a positive bound, got {rows!r}")
        self.limit = int(rows)
        self.rows = 0
        self.writes = 0
        self._mem: dict[int, RoutePieces] = {}
        # one item per AGV and write; chunk 1: nothing of it stays in memory
        self._disk: Spool[RoutePieces] = Spool(chunk=1)
        self._where: dict[int, list[int]] = {int(a): [] for a in agvs}   # items on disk

    def add(self, agv: int, routes: Sequence[Sequence[Sequence[int]]]) -> None:
        """Add ``routes`` (as :meth:`RoutePieces.add`) to AGV ``agv``'s pieces."""
        self._where.setdefault(agv, [])
        p = self._mem.get(agv)
        if p is None:
            p = self._mem[agv] = RoutePieces()
        before = p.rows
        p.add(routes)
        self.rows += p.rows - before
        if self.rows >= self.limit:
            self._write()

    def _write(self) -> None:
        for agv in sorted(self._mem):
            if self._mem[agv].rows:   # (a failed write leaves the book as it was)
                self._disk.append(self._mem[agv])
                self._where[agv].append(len(self._disk) - 1)
        self._mem = {}
        self.rows = 0
        self.writes += 1

    def __getitem__(self, agv: int) -> RoutePieces:
        parts = [self._disk[k] for k in self._where[agv]]   # KeyError: not an AGV of it
        if agv in self._mem:
            parts.append(self._mem[agv])
        return parts[0] if len(parts) == 1 else RoutePieces.union(parts)

    def __contains__(self, agv: object) -> bool:
        return agv in self._where   # without building the pieces

    def __iter__(self) -> Iterator[int]:
        return iter(sorted(self._where))

    def __len__(self) -> int:
        return len(self._where)

    def __reduce__(self) -> tuple:
        return (dict, (dict(self.items()),))   # to a plot worker: a plain dict


def _distinct(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """The distinct rows of ``arrays`` together, sorted."""
    return np.unique(np.concatenate(arrays), axis=0)


def _canonical(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per row, the lexicographically smaller of ``a`` and ``b`` (a window or its reverse)."""
    diff = a != b
    j = np.argmax(diff, axis=1)
    rows = np.arange(len(a))
    take_b = diff[rows, j] & (b[rows, j] < a[rows, j])
    return np.where(take_b[:, None], b, a)


def _windows(routes: Sequence[Sequence[Sequence[int]]]) -> tuple[np.ndarray, np.ndarray]:
    """The distinct canonical 4-cell windows ``(w, 8)`` and straight moves ``(m, 4)`` of
    ``routes`` (int32 cells)."""
    none = np.empty((0, 8), dtype=np.int32), np.empty((0, 4), dtype=np.int32)
    routes = [r for r in routes if len(r) >= 2]
    if not routes:
        return none
    lens = np.fromiter((len(r) for r in routes), dtype=np.int64, count=len(routes))
    if all(isinstance(r, np.ndarray) for r in routes):   # as the simulator keeps them
        flat = np.concatenate(routes).astype(np.int64).reshape(-1, 2)
    else:
        flat = np.fromiter(chain.from_iterable(chain.from_iterable(routes)), dtype=np.int64,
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
        return none
    moves = none[1]
    straight = _straight_moves(flat, rid)
    if straight.any():
        flat, rid, n, moves = _split_straight(flat, rid, straight)
        if not len(n):
            return none[0], moves
    first = np.r_[True, rid[1:] != rid[:-1]]
    last = np.r_[rid[1:] != rid[:-1], True]
    ctrl = np.repeat(flat, 1 + 2 * first + 2 * last, axis=0)   # end cells tripled
    plen = n + 4
    pos = np.arange(int(plen.sum())) - np.repeat(np.cumsum(plen) - plen, plen)
    starts = np.flatnonzero(pos <= np.repeat(n, plen))         # n + 1 windows per route
    win = ctrl[starts[:, None] + np.arange(4)[None, :]]                 # (windows, 4, 2)
    # a window and its reverse make the same piece
    win = _canonical(win.reshape(-1, 8), win[:, ::-1].reshape(-1, 8))
    return np.unique(win, axis=0).astype(np.int32), moves


def _as_polyline(pieces: np.ndarray) -> np.ndarray:
    """``(pieces, k, 2)`` as one ``(pieces * (k + 1), 2)`` polyline, a NaN row after each."""
    out = np.concatenate([pieces, np.full((len(pieces), 1, 2), np.nan)], axis=1)
    return out.reshape(-1, 2)


def _split_straight(flat: np.ndarray, rid: np.ndarray, straight: np.ndarray):
    """Cut the routes (points ``flat`` of route ``rid``) at the moves drawn straight.

    Returns the runs left for the spline as ``(points, run id, points per run)`` and the
    straight moves as distinct canonical ``(moves, 4)`` rows (a move and its reverse once)."""
    inner = rid[1:] == rid[:-1]                 # moves within one route
    curved = inner & ~straight
    ends = flat[np.flatnonzero(inner & straight)[:, None] + np.arange(2)]    # (moves, 2, 2)
    moves = np.unique(_canonical(ends.reshape(-1, 4), ends[:, ::-1].reshape(-1, 4)),
                      axis=0).astype(np.int32)
    m = np.flatnonzero(curved)                  # each curved move: its first point ...
    if not len(m):
        return flat[:0], rid[:0], np.zeros(0, dtype=np.int64), moves
    start = np.r_[True, m[1:] != m[:-1] + 1]
    run = np.cumsum(start) - 1
    last = np.r_[start[1:], True]               # ... and the last point of each run
    idx = np.concatenate([m, m[last] + 1])
    run_of = np.concatenate([run, run[last]])
    order = np.argsort(idx, kind="stable")
    return flat[idx[order]], run_of[order], np.bincount(run_of), moves
