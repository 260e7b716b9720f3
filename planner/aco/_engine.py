"""The colony engine shared by ACS, MMAS and IAC: one compiled (numba) kernel.

The whole colony runs inside :func:`_colony`: every iteration walks ``ants`` ants one after
another, shortens the best routes, then applies the variant's pheromone update. No Python
code runs per ant or per step; a variant module only resolves its constants into
:class:`Rules`. Choices common to every variant (tested in ``tests/planner/test_aco.py``):

* **Walk.** Every ant starts on ``start`` (Algorithm 2's "initial map" location) and keeps a
  tabu list: it never re-enters a cell it has visited. At cell i the admissible moves are the
  moves of the grid's move rule (:meth:`planner.grid.Grid.neighbor_table`) to unvisited cells;
  move i->j is chosen with probability ``p ~ tau**alpha * eta_ij**beta`` (ACS: its
  pseudo-random-proportional rule). When the goal is an admissible neighbour the ant steps
  onto it: no route through another cell can end shorter.
* **eta**, from the octile distance h to the goal (Manhattan when 4-connected; the metric of
  the move rule and of A*'s heuristic). ``heuristic="detour"`` (default):
  ``eta_ij = 1 / (eta_scale + c_ij + h_j - h_i)``, where ``c_ij + h_j - h_i >= 0`` is how
  much the move lengthens the shortest conceivable route (0 for a move straight at the goal,
  2 sqrt 2 for a step back); ``eta_scale`` (4 cells) sets how sharply it discriminates. The
  classic ``eta_j = 1 / h_j`` (``heuristic="octile"``, or ``"euclidean"`` as in the Matlab
  grid-ACO code) hardly tells moves apart far from the goal: (h/(h+1))**6 is about 0.85 at
  h = 40, so on open floors the ants zig-zag and the colonies end 1-3 % above the optimum.
  Neither is the exact distance field: detours around obstacles are the pheromone's job.
* **Pheromone placement.** On moves (array of ``cells * k``, move m out of cell i at
  ``i * k + m``: the classic tau_ij on edges; ACS, MMAS, ``iac``) or on cells (array of
  ``cells``, "each location of the map", read as the pheromone of the target cell;
  ``iac-paper``).
* **Dead ends.** ``dead_end="backtrack"`` (default): an ant with no admissible move steps back
  to the previous cell of its route; the dead-end cell stays tabu and the branch is no part of
  the route nor of its length. A backtracking ant is a randomised depth-first search: it
  always reaches a reachable goal, and one that backtracks past ``start`` proves the goal
  unreachable. ``dead_end="discard"`` (the classic Matlab code): the ant dies, has no length
  and deposits nothing.
* **Route shortening** (a daemon action in Dorigo & Stützle's terms; ``shorten``, default 4):
  after the walks, the ``shorten`` shortest distinct routes of the iteration are shortened by
  greedy string pulling (:func:`_shorten`): a sub-route (of at most ``_WINDOW`` = 24 moves)
  longer than the octile distance between its ends is replaced by at most two straight runs
  of legal moves, and loops are cut.
  The iteration-best route (history, best-so-far, deposits) is taken after shortening;
  ``history_mean`` is the mean of the raw walks. ``shorten=0`` turns it off.
* **Fallback.** With ``discard``, if no ant of the ``iterations`` reached the goal, the engine
  runs one more iteration with backtracking ants (logged as a warning, recorded as one extra
  entry of the histories). If a backtracking ant fails, the goal is unreachable and
  :class:`~planner.errors.NoPathError` is raised; no separate reachability search is needed.
  The colony never returns another planner's path, and never an invalid one: every route is
  a chain of moves from the move-rule table.
* **RNG.** The engine owns its generator: ``numpy.random.default_rng(seed)`` draws the four
  64-bit words that seed a xoshiro256** generator inside the kernel. Same seed, same result.
* **Early stop.** ``patience`` (0 = off) ends the colony after that many iterations without a
  shorter route; ``stop_length`` (of :func:`solve`) ends it as soon as the best route is that
  short, e.g. the A* optimum, which no route can beat, so stopping there loses nothing. The
  iteration in which it stops completes, pheromone update included.
* **Warm start.** Pass a :class:`Pheromone` as ``pheromone=``: an empty one is filled with the
  pheromone the colony ends with; a filled one replaces the variant's initial pheromone on
  the next call for the same goal, grid size, move rule and algorithm (start and blocked cells
  may differ: moves that became illegal are simply never taken).

Paper symbols: tau = pheromone, eta = heuristic, alpha / beta = their exponents, rho =
evaporation, Q = ``q``, m = ``m``, c = ``c``, tau_min / tau_max = the bounds.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
from numba import njit

from planner.errors import NoPathError, ParameterError, PlanningInterrupted
from planner.grid import Cell, Grid, moves
from planner.path import PathResult

__all__ = ["ColonyParams", "Pheromone", "Rules", "solve", "warm_up", "seed_state"]

log = logging.getLogger(__name__)

_OFFSETS = {c: np.array(moves(c), dtype=np.int64) for c in (4, 8)}

# update rules of the kernel
UPDATE_ACS = 0
UPDATE_MMAS = 1
UPDATE_IAC = 2

#: With a stop request, the colony runs in chunks of about this much wall time between checks.
_CHUNK_SECONDS = 0.1

_U64_MAX = np.iinfo(np.uint64).max
_HEURISTICS = ("detour", "octile", "euclidean")
_DEAD_ENDS = ("backtrack", "discard")


def _check(ok: bool, name: str, expected: str, value: object) -> None:
    if not ok:
        raise ParameterError(f"{name}: expected {expected}, got {value!r}")


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and math.isfinite(float(v))


@dataclass(frozen=True)
class ColonyParams:
    """Options every variant shares. Paper defaults: 40 ants, 200 iterations, alpha 1,
    beta 6, rho 0.1; ``heuristic``, ``eta_scale``, ``dead_end``, ``shorten`` and
    ``patience`` are the engine's (module docstring). Validated on construction (:class:`ParameterError`)."""

    ants: int = 40
    iterations: int = 200
    alpha: float = 1.0
    beta: float = 6.0
    rho: float = 0.1
    heuristic: Literal["detour", "octile", "euclidean"] = "detour"
    eta_scale: float = 4.0
    dead_end: Literal["backtrack", "discard"] = "backtrack"
    shorten: int = 4
    patience: int = 0

    def __post_init__(self) -> None:
        _check(_is_int(self.ants) and self.ants >= 1, "ants", "a positive integer", self.ants)
        _check(_is_int(self.iterations) and self.iterations >= 1, "iterations",
               "a positive integer", self.iterations)
        _check(_is_real(self.alpha) and self.alpha >= 0, "alpha", "a number >= 0", self.alpha)
        _check(_is_real(self.beta) and self.beta >= 0, "beta", "a number >= 0", self.beta)
        _check(_is_real(self.rho) and 0 < self.rho <= 1, "rho", "a number in (0, 1]", self.rho)
        _check(self.heuristic in _HEURISTICS, "heuristic", f"one of {_HEURISTICS}", self.heuristic)
        _check(_is_real(self.eta_scale) and self.eta_scale > 0, "eta_scale", "a positive number",
               self.eta_scale)
        _check(self.dead_end in _DEAD_ENDS, "dead_end", f"one of {_DEAD_ENDS}", self.dead_end)
        _check(_is_int(self.shorten) and self.shorten >= 0, "shorten", "an integer >= 0",
               self.shorten)
        _check(_is_int(self.patience) and self.patience >= 0, "patience",
               "an integer >= 0 (0 = never stop early)", self.patience)


@dataclass(frozen=True)
class Rules:
    """What the kernel runs for one call, resolved by a variant from its params.

    ``init``: ``"constant"`` (every entry ``c``) or ``"uniform"`` (``c * rand()``, Eq. 7).
    ``q0`` / ``xi`` / ``tau0``: ACS's exploitation probability and local update (0 = off).
    ``update``: ``UPDATE_ACS`` (Eq. 3-4 on the global-best route), ``UPDATE_MMAS`` (Eq. 5-6,
    iteration-best deposits Q / L, bounds from ``pbest``) or ``UPDATE_IAC`` (Eq. 8-9,
    ``m (L_max - l) / l``, fixed bounds, Eq. 10 mutation). ``deposit_all``: every arrived ant
    deposits (else the iteration-best only). ``lmax_floor``: L_max is raised to at least
    ``(1 + lmax_floor) * l_best``. ``mutation``: fraction of the entries mutated per
    iteration; ``reclamp``: clamp mutated entries into the bounds again. ``restart``: after
    that many iterations without a better route, draw the pheromone afresh (``init``).
    """

    on_moves: bool
    init: Literal["constant", "uniform"]
    c: float
    update: int
    q0: float = 0.0
    xi: float = 0.0
    tau0: float = 0.0
    q: float = 1.0
    m: float = 1.0
    deposit_all: bool = False
    lmax_floor: float = 0.0
    tau_min: float = 0.0
    tau_max: float = math.inf
    pbest: float = 0.05
    mutation: float = 0.0
    reclamp: bool = False
    restart: int = 0


class Pheromone:
    """Pheromone a colony learned for one destination, kept between calls (warm start).

    Create an empty one, pass it as ``pheromone=`` on every call that plans to the same goal
    (the start may change; so may the blocked cells, e.g. other agents' reservations); each
    call starts from what the previous one ended with and stores its own final pheromone.
    A call for another goal, grid size, move rule or algorithm raises :class:`ParameterError`:
    keep one ``Pheromone`` per (destination, algorithm).
    """

    __slots__ = ("_tau", "_key", "calls")

    def __init__(self) -> None:
        self._tau: np.ndarray | None = None
        self._key: tuple | None = None
        self.calls = 0

    @property
    def tau(self) -> np.ndarray | None:
        """A read-only view of the stored pheromone (``None`` before the first call)."""
        if self._tau is None:
            return None
        view = self._tau.view()
        view.setflags(write=False)
        return view

    @property
    def key(self) -> tuple | None:
        """``(algorithm, placement, height, width, goal, connectivity, corner_cutting)``."""
        return self._key

    def clear(self) -> None:
        self._tau, self._key, self.calls = None, None, 0

    def copy(self) -> "Pheromone":
        """An independent copy (e.g. to try several plans from the same learned state)."""
        twin = Pheromone()
        twin._tau = None if self._tau is None else self._tau.copy()
        twin._key, twin.calls = self._key, self.calls
        return twin

    def _load(self, key: tuple) -> np.ndarray | None:
        if self._tau is None:
            return None
        if key != self._key:
            raise ParameterError(f"pheromone was learned for {self._describe(self._key)}, "
                                 f"not {self._describe(key)}; keep one Pheromone per goal")
        return self._tau.copy()

    def _store(self, key: tuple, tau: np.ndarray) -> None:
        self._tau, self._key = tau, key
        self.calls += 1

    @staticmethod
    def _describe(key: tuple) -> str:
        algo, placement, h, w, goal, conn, cut = key
        return (f"{algo} (pheromone on {placement}) to goal {goal} on a {w}x{h} grid, "
                f"{conn}-connected{', corner cutting' if cut else ''}")

    def __repr__(self) -> str:
        what = self._describe(self._key) if self._key else "empty"
        return f"Pheromone({what}, calls={self.calls})"


def seed_state(seed: object) -> np.ndarray:
    """Four nonzero 64-bit words for the kernel's xoshiro256** from ``default_rng(seed)``.

    ``seed`` is anything :func:`numpy.random.default_rng` takes (None, an int, a
    SeedSequence or a Generator, e.g. a child generator spawned by the caller).
    """
    if isinstance(seed, (np.random.Generator, np.random.BitGenerator)):
        rng = np.random.default_rng(seed)   # the caller's generator, advanced
        state = rng.integers(0, _U64_MAX, size=4, dtype=np.uint64, endpoint=True)
    else:
        # the first four raw words of default_rng(seed)'s PCG64: what its integers() over the
        # full 64-bit range returns, without building a Generator (34 us instead of 78 us)
        state = np.random.PCG64(seed).random_raw(4).astype(np.uint64)  # type: ignore[arg-type]
    if not state.any():
        state[0] = 1
    return state


def eta_beta(grid: Grid, goal: Cell, connectivity: int, corner_cutting: bool, heuristic: str,
             beta: float, scale: float) -> np.ndarray:
    """``eta**beta`` per move (flat ``cell * k + m``; 0 for illegal moves), see above.

    The power is the costly part (some 17 500 legal moves on a 161 x 63 warehouse), so it is
    taken once per distinct value and gathered, which gives the same floats as one power per
    move: ``octile`` and ``euclidean`` depend on the target cell alone (one power per cell);
    ``detour``'s denominators, when they are whole numbers in a small range (4-connected
    with a whole ``eta_scale``: ``scale + 1 +- 1``), take one power per number. Other
    denominators (8-connected) take one per move. 0.36 ms a goal instead of 1.6-2.2 ms
    (warehouse_100's map).
    """
    flat, src, dst, cost = grid.legal_moves(connectivity, corner_cutting=corner_cutting)
    h, w = grid.height, grid.width
    dx = np.broadcast_to(np.abs(np.arange(w, dtype=np.float64) - goal[0]), (h, w))
    dy = np.broadcast_to(np.abs(np.arange(h, dtype=np.float64) - goal[1])[:, None], (h, w))
    if heuristic == "euclidean":
        d = np.hypot(dx, dy)
    elif connectivity == 8:
        d = dx + dy + (math.sqrt(2.0) - 2.0) * np.minimum(dx, dy)
    else:
        d = dx + dy
    d = d.ravel()
    out = np.zeros(h * w * len(moves(connectivity)))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        if heuristic != "detour":
            out[flat] = ((1.0 / np.maximum(d, 1e-300)) ** beta)[dst]
            return out
        den = scale + cost + d[dst] - d[src]
        if len(den):
            lo, hi = float(den.min()), float(den.max())
            if hi - lo < 64.0 and lo == math.floor(lo):
                vals = lo + np.arange(int(hi - lo) + 1, dtype=np.float64)
                at = (den - lo).astype(np.intp)
                if np.array_equal(vals[at], den):   # every denominator is one of vals
                    out[flat] = ((1.0 / vals) ** beta)[at]
                    return out
        out[flat] = (1.0 / den) ** beta
        return out


def solve(grid: Grid, start: Cell, goal: Cell, *, connectivity: int, corner_cutting: bool,
          seed: object, params: ColonyParams, rules: Rules, algorithm: str,
          pheromone: Pheromone | None = None,
          should_stop: Callable[[], bool] | None = None, stop_length: float | None = None,
          tables: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> PathResult:
    """Run one colony; the variants' public functions end here.

    ``should_stop`` is called between chunks of iterations (about ``_CHUNK_SECONDS`` of
    work each); when it returns True, :class:`~planner.errors.PlanningInterrupted` is raised
    and ``pheromone`` is left as it was. Chunking does not change the result.
    ``stop_length``: end the colony once its best route is at most this long (a lower bound
    such as the A* length; None = run every iteration). ``tables``: ``(nbr, cost, eta_b)``
    precomputed by the caller for this grid's move rule and goal (:func:`eta_beta`), so
    that a caller planning often on one map pays for them once; ``grid`` then only gives
    the shape and checks the endpoints.
    """
    if should_stop is not None and not callable(should_stop):
        raise ParameterError(f"should_stop: expected a callable or None, got {should_stop!r}")
    start = grid.require_free(start, "start")
    goal = grid.require_free(goal, "goal")
    if not isinstance(corner_cutting, (bool, np.bool_)):
        raise ParameterError(f"corner_cutting: expected True or False, got {corner_cutting!r}")
    if start == goal:  # nothing to learn: the one-cell route, no iterations
        return PathResult(cells=(start,), length=0.0, algorithm=algorithm)
    if stop_length is not None and not _is_real(stop_length):
        raise ParameterError(f"stop_length: expected a number or None, got {stop_length!r}")
    if tables is None:
        nbr, cost = grid.neighbor_table(connectivity, corner_cutting=corner_cutting)
        eta_b = None
    else:
        nbr, cost, eta_b = tables
    n, k = nbr.shape
    size = n * k if rules.on_moves else n
    state = seed_state(seed)
    key = (algorithm, "moves" if rules.on_moves else "cells", grid.height, grid.width, goal,
           connectivity, bool(corner_cutting))
    tau = pheromone._load(key) if pheromone is not None else None
    if tau is None:
        tau = _initial_tau(size, rules, state)
    if eta_b is None:
        eta_b = eta_beta(grid, goal, connectivity, corner_cutting, params.heuristic,
                         float(params.beta), float(params.eta_scale))
    iters = int(params.iterations)
    backtrack = params.dead_end == "backtrack"
    best_path = np.zeros(n, dtype=np.int32)
    best_mv = np.empty(n, dtype=np.int8)
    hist_best = np.full(iters + 1, np.inf)
    hist_mean = np.full(iters + 1, np.inf)
    fixed = (nbr, cost, eta_b, tau, grid.index(start), grid.index(goal), int(params.ants), iters,
             float(params.alpha), bool(rules.on_moves), backtrack,
             float(rules.q0), float(rules.xi), float(rules.tau0), int(rules.update),
             float(params.rho), float(rules.q), float(rules.m), bool(rules.deposit_all),
             float(rules.lmax_floor), float(rules.tau_min), float(rules.tau_max),
             float(rules.pbest), float(rules.mutation), bool(rules.reclamp), int(rules.restart),
             float(rules.c), int(params.shorten), _OFFSETS[connectivity], grid.width, state,
             best_path, best_mv, hist_best, hist_mean,
             -np.inf if stop_length is None else float(stop_length), int(params.patience))
    best_n, length, last_gain, last_better = 0, np.inf, 0, 0
    n_iter = 0
    # without a stop request one call runs every iteration; with one, chunks of about
    # _CHUNK_SECONDS (the first chunk is one iteration, to time it)
    chunk = iters if should_stop is None else 1
    while n_iter < iters and best_n >= 0:
        began = time.perf_counter()
        done = n_iter
        until = min(iters, n_iter + chunk)
        best_n, n_iter, length, last_gain, last_better = _colony(
            *fixed, n_iter, until, best_n, length, last_gain, last_better)
        if best_n > 0 and n_iter < until:
            break  # stopped early: the route reached stop_length, or patience ran out
        if should_stop is not None and best_n >= 0:
            per = (time.perf_counter() - began) / max(n_iter - done, 1)
            chunk = max(1, int(_CHUNK_SECONDS / max(per, 1e-9)))
            if n_iter < iters and should_stop():
                raise PlanningInterrupted(f"{algorithm}: colony interrupted by a stop request "
                                          f"after {n_iter} of {iters} iterations")
    if best_n == 0 and not backtrack:
        # no ant arrived at all: one rescue iteration with backtracking ants
        best_n, n_iter, length, last_gain, last_better = _colony(
            *fixed, iters, iters + 1, best_n, length, last_gain, last_better)
    if best_n <= 0:
        raise NoPathError(start, goal, reason="the goal is unreachable under the move rule")
    if n_iter > iters:
        log.warning("%s: no ant reached %s from %s in %d iterations; a rescue iteration with "
                    "backtracking ants found the route", algorithm, goal, start, iters)
    if pheromone is not None:
        pheromone._store(key, tau)
    w = grid.width
    cells = tuple((i % w, i // w) for i in best_path[:best_n].tolist())
    hb = hist_best[:n_iter]
    so_far = np.minimum.accumulate(hb)
    converged = int(np.argmax(so_far <= length + 1e-9)) + 1
    return PathResult(cells=cells, length=length, history_best=tuple(hb.tolist()),
                      history_mean=tuple(hist_mean[:n_iter].tolist()), converged_at=converged,
                      algorithm=algorithm)


def _initial_tau(size: int, rules: Rules, state: np.ndarray) -> np.ndarray:
    if rules.init == "constant":
        return np.full(size, float(rules.c))
    tau = np.empty(size)
    _fill_uniform(tau, float(rules.c), state)  # Eq. 7 draws from the colony's own generator
    return tau


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the kernel now, on a 2x2 grid.

    The first colony call otherwise pays this: about 0.2 s from the cache, several seconds
    when the cache is cold. Benchmarks and the CLI call it before timing.
    """
    grid = Grid.from_array(np.zeros((2, 2), dtype=bool))
    rules = Rules(on_moves=True, init="uniform", c=1.0, update=UPDATE_IAC)
    solve(grid, (0, 0), (1, 1), connectivity=8, corner_cutting=False, seed=0,
          params=ColonyParams(ants=1, iterations=1), rules=rules, algorithm="warm-up")


# ------------------------------------------------------------------------------------------
# compiled kernel
# ------------------------------------------------------------------------------------------
_U5 = np.uint64(5)
_U9 = np.uint64(9)
_U17 = np.uint64(17)
_U45 = np.uint64(45)
_U7 = np.uint64(7)
_U11 = np.uint64(11)
_U64 = np.uint64(64)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53
#: Route shortening looks at most this many moves ahead. Shortcuts in mazes are local and
#: routes across open floors are short, so the bound costs no quality on the benchmark maps
#: and cuts the cost per route from O(n**2) to O(n * _WINDOW) for long maze routes.
_WINDOW = 24


@njit(cache=True, inline="always")
def _rotl(x, r):
    return (x << r) | (x >> (_U64 - r))


@njit(cache=True)
def _next_u64(s):
    """xoshiro256** (Blackman & Vigna), state ``s`` uint64[4] updated in place."""
    result = _rotl(s[1] * _U5, _U7) * _U9
    t = s[1] << _U17
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], _U45)
    return result


@njit(cache=True)
def _uniform(s):
    """A double in [0, 1)."""
    return float(_next_u64(s) >> _U11) * _INV53


@njit(cache=True)
def _gauss(s):
    """A standard normal deviate (Box-Muller; one of the pair is dropped for simplicity)."""
    u1 = 1.0 - _uniform(s)  # (0, 1]
    u2 = _uniform(s)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def _below(s, n):
    """An integer in [0, n)."""
    return min(int(_uniform(s) * n), n - 1)


@njit(cache=True)
def _fill_uniform(tau, c, s):
    for i in range(tau.shape[0]):
        tau[i] = c * _uniform(s)


@njit(cache=True)
def _walk(nbr, cost, eta_b, tau, on_moves, start, goal, alpha, backtrack, q0, xi, tau0,
          visited, stamp, path, mv, plen, w, s):
    """One ant from ``start``. Writes its route into ``path`` (cells) and ``mv`` (move index
    into each cell from the previous one) and returns the number of cells, or 0 if it died
    (discard) or backtracked past the start (goal unreachable)."""
    k = nbr.shape[1]
    path[0] = start
    plen[0] = 0.0
    top = 1
    visited[start] = stamp
    u = start
    while u != goal:
        total = 0.0
        count = 0
        choice = -1
        for m in range(k):
            v = nbr[u, m]
            if v < 0 or visited[v] == stamp:
                w[m] = 0.0
                continue
            if v == goal:
                choice = m
                break
            t = tau[u * k + m] if on_moves else tau[v]
            if alpha != 1.0:
                t = t ** alpha
            x = t * eta_b[u * k + m]
            w[m] = x
            total += x
            count += 1
        if choice < 0:
            if count == 0:  # dead end
                if not backtrack:
                    return 0
                top -= 1
                if top == 0:
                    return 0
                u = path[top - 1]
                continue
            if total <= 0.0 or not math.isfinite(total):
                # all weights underflowed: choose uniformly among the admissible moves
                for m in range(k):
                    v = nbr[u, m]
                    w[m] = 1.0 if (v >= 0 and visited[v] != stamp) else 0.0
                total = float(count)
            if q0 > 0.0 and _uniform(s) < q0:  # ACS: exploit the best move
                best = -1.0
                for m in range(k):
                    if w[m] > best:
                        best = w[m]
                        choice = m
            else:
                r = _uniform(s) * total
                acc = 0.0
                for m in range(k):
                    if w[m] > 0.0:
                        choice = m
                        acc += w[m]
                        if acc > r:
                            break
        v = nbr[u, choice]
        if xi > 0.0:  # ACS local update, applied as the ant moves
            e = u * k + choice if on_moves else v
            tau[e] = (1.0 - xi) * tau[e] + xi * tau0
        mv[top] = choice
        path[top] = v
        plen[top] = plen[top - 1] + cost[u, choice]
        top += 1
        visited[v] = stamp
        u = v
    return top


@njit(cache=True)
def _deposit(tau, on_moves, k, path, mv, n, amount):
    for j in range(1, n):
        e = path[j - 1] * k + mv[j] if on_moves else path[j]
        tau[e] += amount
    if not on_moves:
        tau[path[0]] += amount


@njit(cache=True)
def _clamp(tau, lo, hi):
    for i in range(tau.shape[0]):
        if tau[i] < lo:
            tau[i] = lo
        elif tau[i] > hi:
            tau[i] = hi


@njit(cache=True)
def _same(a, na, b, nb):
    if na != nb:
        return False
    for q in range(na):
        if a[q] != b[q]:
            return False
    return True


@njit(cache=True)
def _octile(a, b, width, conn8):
    dx = abs(a % width - b % width)
    dy = abs(a // width - b // width)
    if conn8:
        return dx + dy + (math.sqrt(2.0) - 2.0) * min(dx, dy)
    return float(dx + dy)


@njit(cache=True)
def _runs(nbr, offsets, width):
    """``run[m, c]``: how many legal moves in a row of direction m start at cell c."""
    n, k = nbr.shape
    height = n // width
    run = np.zeros((k, n), dtype=np.int32)
    for m in range(k):
        dx, dy = offsets[m, 0], offsets[m, 1]
        for yy in range(height):
            y = height - 1 - yy if dy > 0 else yy
            for xx in range(width):
                x = width - 1 - xx if dx > 0 else xx
                c = y * width + x
                v = nbr[c, m]
                if v >= 0:
                    run[m, c] = 1 + run[m, v]
    return run


@njit(cache=True, inline="always")
def _straight(a, dx, dy, width, conn8, move_of, offsets, run, order):
    """A shortest route from cell a by (dx, dy) made of at most two straight runs (the
    diagonal run, then the straight one, or the reverse by ``order``; x then y, or y then
    x, when 4-connected) if every move of it is legal. Returns ``(m1, n1, m2, n2)``, with
    n1 = -1 when a move is illegal."""
    sx = (dx > 0) - (dx < 0)
    sy = (dy > 0) - (dy < 0)
    adx, ady = abs(dx), abs(dy)
    if conn8:
        n1 = min(adx, ady)
        m1 = move_of[(sy + 1) * 3 + sx + 1]
        if adx > ady:
            m2 = move_of[3 + sx + 1]
        else:
            m2 = move_of[(sy + 1) * 3 + 1]
        n2 = max(adx, ady) - n1
    else:
        n1, m1 = adx, move_of[3 + sx + 1]
        n2, m2 = ady, move_of[(sy + 1) * 3 + 1]
    if order == 1:
        n1, n2 = n2, n1
        m1, m2 = m2, m1
    if n1 > 0 and run[m1, a] < n1:
        return m1, -1, m2, n2
    mid = a + n1 * (offsets[m1, 0] + offsets[m1, 1] * width) if n1 > 0 else a
    if n2 > 0 and run[m2, mid] < n2:
        return m1, -1, m2, n2
    return m1, n1, m2, n2


@njit(cache=True)
def _shorten(route, mv, n, nbr, cost, width, conn8, move_of, offsets, run, pos, out, omv, plen,
             xs, ys):
    """Route shortening of one route in place (the daemon action, see ``shorten``).

    Greedy string pulling: from each kept cell i, jump to the farthest later cell j whose
    sub-route is longer than the octile distance and can be replaced by at most two
    straight runs of legal moves. A replacement may cross the route elsewhere; the loops
    this makes are cut afterwards, so the result is a simple route again, never longer.
    Returns the new number of cells; ``plen`` ends as the route's prefix lengths."""
    plen[0] = 0.0
    for j in range(n):
        xs[j] = route[j] % width
        ys[j] = route[j] // width
        if j > 0:
            plen[j] = plen[j - 1] + cost[route[j - 1], mv[j]]
    diag = (math.sqrt(2.0) - 2.0) if conn8 else 0.0
    out[0] = route[0]
    top = 1
    i = 0
    while i < n - 1:
        moved = False
        xi, yi, li = xs[i], ys[i], plen[i] + 1e-9
        for j in range(min(n - 1, i + _WINDOW), i + 1, -1):
            dx = abs(xs[j] - xi)
            dy = abs(ys[j] - yi)
            if plen[j] - li <= dx + dy + diag * min(dx, dy):
                continue
            for order in range(2):
                m1, n1, m2, n2 = _straight(route[i], xs[j] - xi, ys[j] - yi, width, conn8,
                                           move_of, offsets, run, order)
                if n1 < 0:
                    continue
                u = route[i]
                for step in range(n1 + n2):
                    mm = m1 if step < n1 else m2
                    u = nbr[u, mm]
                    out[top] = u
                    omv[top] = mm
                    top += 1
                i = j
                moved = True
                break
            if moved:
                break
        if not moved:
            out[top] = route[i + 1]
            omv[top] = mv[i + 1]
            top += 1
            i += 1
    # cut loops: keep a cell's first visit and go on after its last visit; the move into
    # the cell after the last visit starts from that same cell, so omv stays right
    for q in range(top):
        pos[out[q]] = q
    c = 0
    q = 0
    plen[0] = 0.0
    while q < top:
        route[c] = out[q]
        if c > 0:
            mv[c] = omv[q]
            plen[c] = plen[c - 1] + cost[route[c - 1], mv[c]]
        c += 1
        q = pos[out[q]] + 1
    return c


@njit(cache=True)
def _colony(nbr, cost, eta_b, tau, start, goal, ants, iterations, alpha, on_moves, backtrack,
            q0, xi, tau0, update, rho, q, m, deposit_all, lmax_floor, tau_min, tau_max, pbest,
            mutation, reclamp, restart, c_init, shorten, offsets, width, s, best_path, best_mv,
            hist_best, hist_mean, stop_len, patience, it_first, it_stop, best_n, best_len,
            last_gain, last_better):
    """Run iterations ``it_first .. it_stop - 1`` of the colony (``iterations`` is the total;
    an iteration at or past it is the rescue iteration). The colony's state lives in
    ``tau``, ``s``, ``best_path`` / ``best_mv`` and the carried ``best_n``, ``best_len`` and
    ``last_gain`` / ``last_better``, so consecutive chunks run exactly as one call would.
    The run ends before ``it_stop`` once the best route is at most ``stop_len`` long or
    ``patience`` (> 0) iterations passed without a shorter one (``last_better``).

    Returns ``(cells in the best route, next iteration, its length, last_gain,
    last_better)``, with
    ``-1`` cells when a backtracking ant proved the goal unreachable; the best route goes to
    ``best_path``, per-iteration best and mean lengths to the histories (``inf`` where no ant
    arrived)."""
    n, k = nbr.shape
    size = tau.shape[0]
    visited = np.zeros(n, dtype=np.int64)
    paths = np.empty((ants, n), dtype=np.int32)
    mvs = np.empty((ants, n), dtype=np.int8)
    plens = np.empty(n, dtype=np.float64)
    lens = np.empty(ants, dtype=np.float64)
    counts = np.zeros(ants, dtype=np.int64)
    w = np.empty(k, dtype=np.float64)
    rank = np.empty(ants, dtype=np.float64)
    raw = np.empty(max(shorten, 1), dtype=np.float64)
    raw_counts = np.empty(max(shorten, 1), dtype=np.int64)
    raw_paths = np.empty((max(shorten, 1), n), dtype=np.int32)
    pos = np.zeros(n, dtype=np.int64)
    out = np.empty(2 * n, dtype=np.int32)  # a shortened route may cross itself before cutting
    omv = np.empty(2 * n, dtype=np.int8)
    xs = np.empty(n, dtype=np.int64)
    ys = np.empty(n, dtype=np.int64)
    conn8 = k == 8
    move_of = np.full(9, -1, dtype=np.int64)
    for mm in range(k):
        move_of[(offsets[mm, 1] + 1) * 3 + offsets[mm, 0] + 1] = mm
    run = _runs(nbr, offsets, width) if shorten else np.zeros((k, 1), dtype=np.int32)
    stamp = 0
    it = it_first
    while it < it_stop:
        # checked before each iteration, so that a chunk that follows a stop returns at once
        if best_n > 0 and (best_len <= stop_len + 1e-9
                           or (patience > 0 and it - 1 - last_better >= patience)):
            break
        walk_back = backtrack or it >= iterations  # the rescue iteration backtracks
        ib = -1
        ib_len = np.inf
        lmax = 0.0
        total = 0.0
        arrived = 0
        for a in range(ants):
            stamp += 1
            c = _walk(nbr, cost, eta_b, tau, on_moves, start, goal, alpha, walk_back, q0, xi,
                      tau0, visited, stamp, paths[a], mvs[a], plens, w, s)
            counts[a] = c
            if c == 0:
                if walk_back:  # a depth-first ant found no way: the goal is unreachable
                    return -1, it + 1, np.inf, last_gain, last_better
                continue
            length = plens[c - 1]
            lens[a] = length
            arrived += 1
            total += length
            if length > lmax:
                lmax = length
            if length < ib_len:
                ib_len = length
                ib = a
        if shorten > 0 and arrived > 0:
            # the daemon action: shorten the `shorten` shortest routes of the iteration
            for a in range(ants):
                rank[a] = lens[a] if counts[a] > 0 else np.inf
            ib_len = np.inf
            done = 0
            for r in range(arrived):
                if done == shorten:
                    break
                a = np.argmin(rank)
                rank[a] = np.inf
                twin = False  # an ant on the route of an ant shortened already is skipped
                for q in range(done):
                    if raw[q] == lens[a] and _same(raw_paths[q], raw_counts[q], paths[a],
                                                   counts[a]):
                        twin = True
                        break
                if twin:
                    continue
                raw[done] = lens[a]
                raw_counts[done] = counts[a]
                raw_paths[done, :counts[a]] = paths[a, :counts[a]]
                done += 1
                if not _same(paths[a], counts[a], best_path, best_n):
                    c = _shorten(paths[a], mvs[a], counts[a], nbr, cost, width, conn8, move_of,
                                 offsets, run, pos, out, omv, plens, xs, ys)
                    counts[a] = c
                    lens[a] = plens[c - 1]
                if lens[a] < ib_len:
                    ib_len = lens[a]
                    ib = a
        hist_best[it] = ib_len
        hist_mean[it] = total / arrived if arrived > 0 else np.inf
        if ib >= 0 and ib_len < best_len - 1e-9:
            last_gain = it
            last_better = it
        if ib >= 0 and ib_len < best_len:
            best_len = ib_len
            best_n = counts[ib]
            best_path[:best_n] = paths[ib, :best_n]
            best_mv[:best_n] = mvs[ib, :best_n]
        # -- pheromone update --------------------------------------------------------------
        if update == 0:
            # ACS global update (Eq. 3-4), on the global-best route only
            if best_n > 0:
                amount = rho / best_len
                for j in range(1, best_n):
                    e = best_path[j - 1] * k + best_mv[j] if on_moves else best_path[j]
                    tau[e] = (1.0 - rho) * tau[e] + amount
        elif update == 1:
            # MMAS (Eq. 5-6): evaporate, iteration-best deposits Q / L, bounds from p_best
            for i in range(size):
                tau[i] *= 1.0 - rho
            if ib >= 0:
                _deposit(tau, on_moves, k, paths[ib], mvs[ib], counts[ib], q / ib_len)
            if best_n > 0:
                hi = q / (rho * best_len)
                steps = max(best_n - 1, 1)
                pdec = pbest ** (1.0 / steps)
                avg = k / 2.0
                lo = hi * (1.0 - pdec) / ((avg - 1.0) * pdec)
                if lo > hi:
                    lo = hi
                _clamp(tau, lo, hi)
        else:
            # IAC (Eq. 8-9): evaporate, deposit m (L_max - l) / l, clamp, mutate (Eq. 10)
            for i in range(size):
                tau[i] *= 1.0 - rho
            if arrived > 0:
                lcap = max(lmax, (1.0 + lmax_floor) * ib_len)
                if deposit_all:
                    for a in range(ants):
                        if counts[a] > 0:
                            _deposit(tau, on_moves, k, paths[a], mvs[a], counts[a],
                                     m * (lcap - lens[a]) / lens[a])
                else:
                    _deposit(tau, on_moves, k, paths[ib], mvs[ib], counts[ib],
                             m * (lcap - ib_len) / ib_len)
            _clamp(tau, tau_min, tau_max)
            if mutation > 0.0:
                for _ in range(int(mutation * size + 0.5)):
                    i = _below(s, size)
                    t = abs(tau[i] + (tau[i] - tau_min) * _gauss(s))
                    if reclamp:
                        t = min(max(t, tau_min), tau_max)
                    tau[i] = t
        if restart > 0 and it - last_gain >= restart:
            # stagnation: draw the pheromone afresh by Eq. 7, keep the best-so-far route
            _fill_uniform(tau, c_init, s)
            last_gain = it
        it += 1
    return best_n, it, best_len, last_gain, last_better
