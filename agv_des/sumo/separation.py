"""The closest pair of AGV centres, in O(n): the per-step separation measurement of
:mod:`agv_des.sumo.bridge`.

Points are sorted into square buckets of side ``cell``; only points in the same or
neighbouring buckets are compared, so every pair closer than ``cell`` is found and nothing
farther than two bucket diagonals is ever looked at. With few points, comparing all pairs
is faster (numpy's per-call cost) and gives the same answer.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["closest_pair", "closest_involving", "within", "dist", "ALL_PAIRS_BELOW"]

_NEIGHBOURS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]


def _dist(dx, dy):
    """``sqrt(dx * dx + dy * dy)``: only correctly rounded IEEE operations, so numpy arrays
    and Python floats (:func:`dist`) give the same bits (``hypot`` does not: numpy's and
    Python's differ in the last bit)."""
    return np.sqrt(dx * dx + dy * dy)


def dist(dx: float, dy: float) -> float:
    """:func:`_dist` for two Python floats."""
    return math.sqrt(dx * dx + dy * dy)


def _candidates(a: np.ndarray, b: np.ndarray | None, cell: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair in the same or neighbouring buckets of side ``cell`` (``i < j`` within
    ``a`` when ``b`` is None): ``(i, j, distance)`` arrays, in no particular order. Every
    pair closer than ``cell`` is among them."""
    same = b is None
    if same:
        b = a
    n, k = len(a), len(b)
    empty = np.empty(0, dtype=np.int64)
    if n == 0 or k == 0 or (same and n < 2):
        return empty, empty, np.empty(0)
    ca = np.floor(a / cell).astype(np.int64)
    cb = ca if same else np.floor(b / cell).astype(np.int64)
    lo_xy = np.minimum(ca.min(axis=0), cb.min(axis=0)) - 1
    ca = ca - lo_xy
    cb = ca if same else cb - lo_xy
    stride = int(max(ca[:, 1].max(), cb[:, 1].max())) + 2
    kb = cb[:, 0] * stride + cb[:, 1]
    order = np.argsort(kb, kind="stable")
    ks = kb[order]
    ka = ca[:, 0] * stride + ca[:, 1]
    offs = np.array([dx * stride + dy for dx, dy in _NEIGHBOURS], dtype=np.int64)
    targets = (ka[:, None] + offs[None, :]).ravel()
    lo = np.searchsorted(ks, targets, "left")
    cnt = np.searchsorted(ks, targets, "right") - lo
    total = int(cnt.sum())
    if total == 0:
        return empty, empty, np.empty(0)
    ia = np.repeat(np.repeat(np.arange(n), len(offs)), cnt)
    first = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    jb = order[first + np.arange(total)]
    if same:
        keep = ia < jb
        ia, jb = ia[keep], jb[keep]
    d = _dist(a[ia, 0] - b[jb, 0], a[ia, 1] - b[jb, 1])
    return ia, jb, d


def _smallest(ia: np.ndarray, jb: np.ndarray, d: np.ndarray, k: int) -> tuple[float, int, int]:
    """The closest of the pairs ``(ia, jb, d)``, the smallest ``(i, j)`` on equal
    distances (``k``: the number of columns); ``(inf, -1, -1)`` for no pairs."""
    if len(d) == 0:
        return math.inf, -1, -1
    best = d.min()
    sel = np.flatnonzero(d == best)
    s = sel[int(np.argmin(ia[sel] * k + jb[sel]))] if len(sel) > 1 else sel[0]
    return float(best), int(ia[s]), int(jb[s])


def closest_pair(a: np.ndarray, b: np.ndarray | None = None, *,
                 cell: float) -> tuple[float, int, int]:
    """The closest pair of points between ``a`` (n x 2) and ``b`` (k x 2), or within ``a``
    (``i < j``) without ``b``, comparing only points in the same or neighbouring square
    buckets of side ``cell``: O(n + k + pairs compared) instead of O(n k).

    Every pair closer than ``cell`` lies in neighbouring buckets, so the answer is exact
    when it is at most ``cell``; a larger answer only says that no pair is closer than
    ``cell``. Returns ``(distance, i, j)`` with ``i`` indexing ``a`` and ``j`` indexing
    ``b`` (or ``a``); on equal distances the smallest ``(i, j)``, as a row-major
    ``argmin`` over all pairs picks it; ``(inf, -1, -1)`` when no pair is compared.
    Distances are :func:`_dist` of the coordinate differences, as :func:`_all_pairs`
    computes them, so both give the same bits.
    """
    ia, jb, d = _candidates(a, b, cell)
    return _smallest(ia, jb, d, len(a) if b is None else len(b))


def closest_involving(a: np.ndarray, rows: list[int]) -> tuple[float, int, int]:
    """The closest pair of ``a`` (n x 2) with at least one point among ``rows``: ``(distance,
    i, j)``, ``i < j``, the smallest ``(i, j)`` on equal distances, as :func:`_all_pairs`
    would pick it among those pairs (the same bits: a difference and its negation square
    alike); ``(inf, -1, -1)`` without such a pair. O(len(rows) n): for a few AGVs that have
    just stopped, against all standing ones."""
    n = len(a)
    if n < 2 or not rows:
        return math.inf, -1, -1
    r = np.asarray(rows, dtype=np.intp)[:, None]
    col = np.arange(n)[None, :]
    d = _dist(a[r, 0] - a[None, :, 0], a[r, 1] - a[None, :, 1])
    lo, hi = np.broadcast_arrays(np.minimum(r, col), np.maximum(r, col))
    pair = lo != hi   # not a point and itself
    return _smallest(lo[pair], hi[pair], d[pair], n)


def within(a: np.ndarray, b: np.ndarray | None = None, *,
           cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair closer than ``cell``, as :func:`closest_pair` pairs them: ``(i, j,
    distance)`` arrays (all pairs compared at once below :data:`ALL_PAIRS_BELOW` pairs, the
    buckets above); the same distances, to the bit, either way."""
    pairs = len(a) * (len(a) if b is None else len(b))
    if pairs > ALL_PAIRS_BELOW:
        ia, jb, d = _candidates(a, b, cell)
        keep = d < cell
        return ia[keep], jb[keep], d[keep]
    if b is None:
        if len(a) < 2:
            return _candidates(a, None, cell)   # empty
        d = _dist(a[:, None, 0] - a[None, :, 0], a[:, None, 1] - a[None, :, 1])
        d += _lower_inf(len(a))
    else:
        d = _dist(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    ia, jb = np.nonzero(d < cell)
    return ia, jb, d[ia, jb]


#: below this many pairs comparing all of them is faster than the buckets (numpy's call
#: overhead; measured crossover about 6000-8000 pairs on the 2-core machine)
ALL_PAIRS_BELOW = 4096


def _closest(a: np.ndarray, b: np.ndarray | None = None, *, cell: float) -> tuple[float, int, int]:
    """The exact closest pair (:func:`_all_pairs` for few pairs), or ``(inf, -1, -1)`` when
    the buckets find no pair closer than ``cell``: all pairs are then at least ``cell``
    apart."""
    pairs = len(a) * (len(a) if b is None else len(b))
    if pairs <= ALL_PAIRS_BELOW:
        return _all_pairs(a, b)
    d, i, j = closest_pair(a, b, cell=cell)
    if d > cell:
        return math.inf, -1, -1   # no pair closer than a bucket side: unknown beyond
    return d, i, j


def _all_pairs(a: np.ndarray, b: np.ndarray | None = None) -> tuple[float, int, int]:
    """:func:`closest_pair` by comparing every pair (the reference, and the fallback while
    no pair is closer than a bucket side)."""
    if b is None:
        if len(a) < 2:
            return math.inf, -1, -1
        d = _dist(a[:, None, 0] - a[None, :, 0], a[:, None, 1] - a[None, :, 1])
        d += _lower_inf(len(a))
    else:
        if len(a) == 0 or len(b) == 0:
            return math.inf, -1, -1
        d = _dist(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    k = int(d.argmin())
    i, j = divmod(k, d.shape[1])
    return float(d.flat[k]), i, j


@functools.lru_cache(maxsize=64)
def _lower_inf(n: int) -> np.ndarray:
    """n x n: inf on and below the diagonal, 0 above (each pair counted once)."""
    return np.where(np.triu(np.ones((n, n), dtype=bool), k=1), 0.0, np.inf)
