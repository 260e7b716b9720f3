import logging
import math
import pathlib
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner import Grid, GridError, NoPathError, ParameterError, read_map
from planner.aco import ALGORITHMS, Pheromone, acs, iac, iac_paper, mmas
from planner.aco import _engine
from planner.astar import astar, heuristic
from planner.path import check_path, path_length

MAPS = pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "maps"
VARIANTS = sorted(ALGORITHMS)
SMALL = dict(ants=8, iterations=12)

# Greedy ants walk east from (0, 2) into the one-cell-wide tunnel y = 2, a dead end.
POCKET = [
    "..........",
    ".@@@@@@...",
    "......@...",
    ".@@@@@@...",
    "..........",
]
S, T = (0, 2), (9, 2)


def _valid(grid, result, start, goal, *, connectivity=8, corner_cutting=False):
    check_path(grid, result.cells, start, goal, connectivity=connectivity,
               corner_cutting=corner_cutting)
    assert result.length == pytest.approx(path_length(result.cells))
    assert len(set(result.cells)) == len(result.cells)  # a simple route


# -- tiny maps, checked by eye -------------------------------------------------------------
@pytest.mark.parametrize("name", VARIANTS)
def test_open_floor_gives_the_diagonal(name):
    g = Grid.from_strings(["....."] * 5)
    r = ALGORITHMS[name](g, (0, 0), (4, 4), seed=1, **SMALL)
    _valid(g, r, (0, 0), (4, 4))
    if name != "iac-paper":  # the paper's rules need not find it in 12 iterations
        assert r.cells == tuple((i, i) for i in range(5))
        assert r.length == pytest.approx(4 * math.sqrt(2))
    assert r.algorithm == name and len(r.history_best) == SMALL["iterations"]


@pytest.mark.parametrize("name", VARIANTS)
def test_wall_with_one_gap(name):
    g = Grid.from_strings([
        "...@...",
        "...@...",
        ".......",
        "...@...",
        "...@...",
    ])
    r = ALGORITHMS[name](g, (0, 0), (6, 0), seed=3, **SMALL)
    _valid(g, r, (0, 0), (6, 0))
    assert (3, 2) in r.cells  # the only way through
    if name != "iac-paper":
        assert r.length == pytest.approx(astar(g, (0, 0), (6, 0)).length)


def test_no_corner_cutting_unless_asked():
    g = Grid.from_strings([".@", "@."])
    with pytest.raises(NoPathError):
        iac(g, (0, 0), (1, 1), **SMALL)
    r = iac(g, (0, 0), (1, 1), corner_cutting=True, **SMALL)
    assert r.cells == ((0, 0), (1, 1))


def test_four_connected_moves_only():
    g = Grid.from_strings(["...."] * 4)
    r = iac(g, (0, 0), (3, 3), connectivity=4, seed=0, **SMALL)
    _valid(g, r, (0, 0), (3, 3), connectivity=4)
    assert r.length == 6


def test_start_equals_goal():
    g = Grid.from_strings(["..."])
    r = mmas(g, (1, 0), (1, 0))
    assert r.cells == ((1, 0),) and r.length == 0 and r.history_best == ()


@pytest.mark.parametrize("name", VARIANTS)
def test_unreachable_goal_raises_no_path(name):
    g = Grid.from_strings(["..@..", "..@..", "..@.."])
    with pytest.raises(NoPathError, match=r"no path from \(0, 0\) to \(4, 2\)"):
        ALGORITHMS[name](g, (0, 0), (4, 2), **SMALL)


@pytest.mark.parametrize("name", VARIANTS)
def test_bad_endpoints(name):
    g = Grid.from_strings([".@.", "..."])
    with pytest.raises(GridError, match="start"):
        ALGORITHMS[name](g, (1, 0), (2, 1))
    with pytest.raises(GridError, match="goal"):
        ALGORITHMS[name](g, (0, 0), (5, 5))


# -- dead ends -----------------------------------------------------------------------------
def test_backtracking_ants_always_arrive():
    g = Grid.from_strings(POCKET)
    r = iac(g, S, T, ants=3, iterations=20, seed=5, beta=60.0, heuristic="octile",
            shorten=0)
    _valid(g, r, S, T)
    assert all(math.isfinite(x) for x in r.history_best + r.history_mean)


def test_discarded_ants_die_in_the_pocket():
    g = Grid.from_strings(POCKET)
    r = iac(g, S, T, ants=1, iterations=20, seed=5, heuristic="octile",
            dead_end="discard", shorten=0)
    _valid(g, r, S, T)
    assert any(math.isinf(x) for x in r.history_best)  # all ants of some iteration died
    assert any(math.isfinite(x) for x in r.history_best)


def test_rescue_iteration_when_no_ant_ever_arrives(caplog):
    # beta 60 makes the ants greedy: every one walks into the pocket and dies there
    g = Grid.from_strings(POCKET)
    with caplog.at_level(logging.WARNING, logger="planner.aco._engine"):
        r = iac(g, S, T, ants=2, iterations=3, seed=0, beta=60.0,
                heuristic="octile", dead_end="discard", shorten=0)
    _valid(g, r, S, T)
    assert len(r.history_best) == 4 and all(math.isinf(x) for x in r.history_best[:3])
    assert math.isfinite(r.history_best[3]) and "rescue iteration" in caplog.text


# -- route shortening, eta, pheromone placement --------------------------------------------
@pytest.mark.parametrize("name", ["acs", "mmas", "iac"])
def test_shortening_straightens_a_single_walk(name):
    g = Grid.from_strings(["." * 12] * 9)
    r = ALGORITHMS[name](g, (0, 8), (11, 1), ants=1, iterations=1, seed=7, shorten=1)
    assert r.length == pytest.approx(heuristic((0, 8), (11, 1), 8))
    raw = ALGORITHMS[name](g, (0, 8), (11, 1), ants=1, iterations=1, seed=7, shorten=0)
    assert raw.length >= r.length


def test_shortening_keeps_routes_legal_around_obstacles():
    g = Grid.from_strings([
        "..........",
        ".@@@@@@@@.",
        ".@......@.",
        ".@.@@@@.@.",
        "...@..@...",
        ".@.@..@.@.",
        ".@......@.",
        ".@@@@.@@@.",
        "..........",
    ])
    for seed in range(10):
        r = iac(g, (4, 4), (9, 0), seed=seed, ants=5, iterations=5, shorten=5)
        _valid(g, r, (4, 4), (9, 0))
        assert r.length >= astar(g, (4, 4), (9, 0)).length - 1e-9


def test_detour_eta_prefers_moves_straight_at_the_goal():
    g = Grid.from_strings(["....."] * 5)
    eta = _engine.eta_beta(g, (4, 4), 8, False, "detour", 1.0, 4.0).reshape(25, 8)
    centre = g.index((1, 1))
    # moves: E, S, W, N, SE, SW, NW, NE; SE points at the goal and lengthens nothing
    assert eta[centre, 4] == pytest.approx(1 / 4.0)
    assert eta[centre, 0] == pytest.approx(1 / (4.0 + 2 - math.sqrt(2)))
    assert eta[centre, 6] == pytest.approx(1 / (4.0 + 2 * math.sqrt(2)))
    assert eta[g.index((0, 0)), 2] == 0  # no move off the map
    classic = _engine.eta_beta(g, (4, 4), 8, False, "octile", 1.0, 4.0).reshape(25, 8)
    assert classic[centre, 4] == pytest.approx(1 / (2 * math.sqrt(2)))


def _eta_beta_per_move(grid, goal, connectivity, corner_cutting, heuristic, beta, scale):
    """The reference: the heuristic move by move in plain Python, one power per move."""
    nbr, cost = grid.neighbor_table(connectivity, corner_cutting=corner_cutting)
    eta = np.ones(nbr.shape)   # illegal moves: 1 before the power, 0 after

    def h(i):
        x, y = grid.cell(i)
        dx, dy = float(abs(x - goal[0])), float(abs(y - goal[1]))
        if heuristic == "euclidean":
            return math.hypot(dx, dy)
        if connectivity == 8:
            return dx + dy + (math.sqrt(2.0) - 2.0) * min(dx, dy)
        return dx + dy

    for i in range(nbr.shape[0]):
        for m in range(nbr.shape[1]):
            j = int(nbr[i, m])
            if j < 0:
                continue
            if heuristic == "detour":
                den = scale + float(cost[i, m]) + h(j) - h(i)
                eta[i, m] = 1.0 / den if den else math.inf
            else:
                eta[i, m] = 1.0 / max(h(j), 1e-300)
    with np.errstate(over="ignore"):
        return np.where(nbr >= 0, eta ** beta, 0.0).ravel()   # one power per move


@pytest.mark.parametrize("connectivity,corner_cutting", [(4, False), (8, False), (8, True)])
@pytest.mark.parametrize("heuristic", ["detour", "octile", "euclidean"])
@pytest.mark.parametrize("beta,scale", [(6.0, 4.0), (2.5, 3.0), (6.0, 3.3), (1.0, 0.0)])
def test_eta_beta_gives_the_floats_of_one_power_per_move(connectivity, corner_cutting,
                                                         heuristic, beta, scale):
    # eta_beta takes the power once per distinct value and gathers it: the same floats to
    # the bit as one power per move (goals on the map, in a corner and on an edge)
    g = Grid.from_strings(["..........",
                           ".@@@..@@..",
                           "....@.....",
                           ".@.....@@.",
                           "..@@......",
                           "......@..."])
    for goal in [(4, 3), (0, 0), (9, 5), (5, 0)]:
        got = _engine.eta_beta(g, goal, connectivity, corner_cutting, heuristic, beta, scale)
        want = _eta_beta_per_move(g, goal, connectivity, corner_cutting, heuristic, beta, scale)
        assert got.dtype == np.float64 and got.shape == want.shape
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64)), goal


def test_pheromone_lives_on_moves_or_cells():
    g = Grid.from_strings(["....", "....", "...."])
    on_moves, on_cells, paper = Pheromone(), Pheromone(), Pheromone()
    iac(g, (0, 0), (3, 2), pheromone=on_moves, **SMALL)
    r = iac(g, (0, 0), (3, 2), placement="cells", pheromone=on_cells, **SMALL)
    _valid(g, r, (0, 0), (3, 2))
    iac_paper(g, (0, 0), (3, 2), pheromone=paper, **SMALL)
    assert on_moves.tau.shape == (12 * 8,)
    assert on_cells.tau.shape == paper.tau.shape == (12,)
    assert on_moves.key[1] == "moves" and paper.key[1] == "cells"


# -- determinism and the RNG ---------------------------------------------------------------
@pytest.mark.parametrize("name", VARIANTS)
def test_same_seed_same_result(name):
    g = Grid.from_strings(POCKET)
    a = ALGORITHMS[name](g, S, T, seed=42, **SMALL)
    b = ALGORITHMS[name](g, S, T, seed=42, **SMALL)
    assert a == b
    c = ALGORITHMS[name](g, S, T, seed=np.random.default_rng(42), **SMALL)
    assert c == a  # a Generator seeds the kernel the same way as its seed


def test_kernel_rng_is_xoshiro256starstar():
    def reference(s):
        mask = (1 << 64) - 1
        rotl = lambda x, k: ((x << k) | (x >> (64 - k))) & mask  # noqa: E731
        while True:
            result = (rotl((s[1] * 5) & mask, 7) * 9) & mask
            t = (s[1] << 17) & mask
            s[2] ^= s[0]
            s[3] ^= s[1]
            s[1] ^= s[2]
            s[0] ^= s[3]
            s[2] ^= t
            s[3] = rotl(s[3], 45)
            yield result

    state = np.array([1, 2, 3, 4], dtype=np.uint64)
    want = reference([1, 2, 3, 4])
    assert [int(_engine._next_u64(state)) for _ in range(20)] == [next(want) for _ in range(20)]
    u = np.array([_engine._uniform(state) for _ in range(2000)])
    assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.03


def test_seed_state_is_deterministic_and_nonzero():
    assert (_engine.seed_state(3) == _engine.seed_state(3)).all()
    assert _engine.seed_state(3).any() and _engine.seed_state(None).dtype == np.uint64


def test_seed_state_is_a_fresh_generators_first_words():
    """The kernel's xoshiro words are the first four 64-bit draws of ``default_rng(seed)``,
    for int and sequence entropy and spawned children alike: the streams the simulation's
    (batch seed, agent, attempt) keys name."""
    def fresh(ss):
        rng = np.random.default_rng(ss)
        return rng.integers(0, np.iinfo(np.uint64).max, size=4, dtype=np.uint64, endpoint=True)

    for entropy, key in [(11, (1, 0)), (11, (7, 3)), (11, (2**40, 9)), ([1, 2, 3], (4,)),
                         (np.array([5, 6], dtype=np.uint32), ())]:
        got = _engine.seed_state(np.random.SeedSequence(entropy, spawn_key=key))
        assert (got == fresh(np.random.SeedSequence(entropy, spawn_key=key))).all()
    assert not (_engine.seed_state(np.random.SeedSequence(11, spawn_key=(1, 0)))
                == _engine.seed_state(np.random.SeedSequence(12, spawn_key=(1, 0)))).all()
    for seed in (0, 3, 2**63 + 5, [7, 8]):   # ints and sequences, read from the bit generator
        assert (_engine.seed_state(seed) == fresh(seed)).all()
    # a caller's generator is drawn from (and advanced), as default_rng(generator) would be
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(2):
        assert (_engine.seed_state(a) == fresh(b)).all()
    assert (_engine.seed_state(np.random.PCG64(9)) == fresh(np.random.PCG64(9))).all()


# -- parameters ----------------------------------------------------------------------------
@pytest.mark.parametrize("fn, kwargs, match", [
    (iac, dict(rho=-0.1), "rho: expected a number in \\(0, 1\\], got -0.1"),
    (iac, dict(rho=1.5), "rho"),
    (mmas, dict(ants=0), "ants: expected a positive integer, got 0"),
    (acs, dict(ants=2.5), "ants"),
    (iac, dict(iterations=0), "iterations"),
    (iac, dict(alpha=-1), "alpha"),
    (iac_paper, dict(beta=float("nan")), "beta"),
    (iac, dict(m=0), "m: expected a positive number"),
    (iac, dict(tau_min=5.0, tau_max=1.0), "tau_min"),
    (iac, dict(mutation=1.5), "mutation"),
    (iac, dict(placement="edges"), "placement"),
    (iac, dict(deposit="some"), "deposit"),
    (iac, dict(lmax_floor=-1), "lmax_floor"),
    (iac, dict(restart=-1), "restart"),
    (iac, dict(patience=-1), "patience: expected an integer >= 0"),
    (mmas, dict(patience=1.5), "patience"),
    (acs, dict(stop_length="short"), "stop_length: expected a number or None"),
    (iac, dict(heuristic="manhattan"), "heuristic"),
    (iac, dict(eta_scale=0), "eta_scale"),
    (mmas, dict(dead_end="die"), "dead_end"),
    (mmas, dict(shorten=-1), "shorten"),
    (mmas, dict(q=0), "q: expected a positive number"),
    (mmas, dict(pbest=1.0), "pbest"),
    (acs, dict(q0=2), "q0"),
    (acs, dict(xi=-0.5), "xi"),
    (acs, dict(tau0=0), "tau0"),
    (iac, dict(connectivity=6), "connectivity: expected 4 or 8"),
    (iac, dict(corner_cutting="yes"), "corner_cutting"),
])
def test_parameters_are_validated(fn, kwargs, match):
    g = Grid.from_strings(["...", "..."])
    with pytest.raises(ParameterError, match=match):
        fn(g, (0, 0), (2, 1), **kwargs)


def test_options_are_keyword_only():
    g = Grid.from_strings(["..."])
    with pytest.raises(TypeError):
        iac(g, (0, 0), (2, 0), 8)  # type: ignore[misc]


# -- warm start ----------------------------------------------------------------------------
def test_warm_start_reuses_what_the_colony_learned():
    g = read_map(MAPS / "factory2.map")
    start, goal = (4, 28), (19, 5)  # D3 -> S2, inside a U-shaped cell
    few = dict(ants=4, iterations=2, heuristic="octile", shorten=0)
    cold = [iac(g, start, goal, seed=s, **few).length for s in range(8)]
    memory = Pheromone()
    iac(g, start, goal, seed=100, pheromone=memory)
    assert memory.calls == 1 and memory.key[4] == goal
    warm = [iac(g, start, goal, seed=s, pheromone=memory.copy(), **few).length
            for s in range(8)]
    optimum = astar(g, start, goal).length
    assert np.mean(warm) < np.mean(cold)
    assert np.mean(warm) < 1.05 * optimum < np.mean(cold)
    with pytest.raises(ValueError):
        memory.tau[0] = 1.0  # read-only view


def test_warm_start_keys():
    g = Grid.from_strings(["......"] * 4)
    memory = Pheromone()
    iac(g, (0, 0), (5, 3), pheromone=memory, **SMALL)
    # same goal from another start, and with other cells blocked: allowed
    iac(g, (0, 3), (5, 3), pheromone=memory, **SMALL)
    extra = np.zeros_like(g.blocked)
    extra[1:3, 2] = True
    g2 = Grid.from_array(g.blocked | extra)
    r = iac(g2, (0, 0), (5, 3), pheromone=memory, **SMALL)
    _valid(g2, r, (0, 0), (5, 3))
    assert memory.calls == 3
    with pytest.raises(ParameterError, match="keep one Pheromone per goal"):
        iac(g, (0, 0), (4, 3), pheromone=memory, **SMALL)
    with pytest.raises(ParameterError, match="iac"):
        mmas(g, (0, 0), (5, 3), pheromone=memory, **SMALL)
    with pytest.raises(ParameterError):
        iac(g, (0, 0), (5, 3), connectivity=4, pheromone=memory, **SMALL)
    memory.clear()
    assert memory.tau is None and "empty" in repr(memory)


def test_warm_start_is_deterministic():
    g = Grid.from_strings(POCKET)
    results = []
    for _ in range(2):
        memory = Pheromone()
        iac(g, S, T, seed=1, pheromone=memory, **SMALL)
        results.append(iac(g, S, T, seed=2, pheromone=memory, **SMALL))
    assert results[0] == results[1]


# -- properties on random grids ------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10**6), name=st.sampled_from(VARIANTS), conn=st.sampled_from([4, 8]),
       cut=st.booleans(), h=st.integers(2, 8), w=st.integers(2, 8),
       density=st.floats(0.0, 0.45), ants=st.integers(1, 6), iterations=st.integers(1, 6))
def test_every_route_is_valid_and_never_beats_astar(seed, name, conn, cut, h, w, density, ants,
                                                    iterations):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((h, w)) < density)
    free = g.free_cells()
    if len(free) < 2:
        return
    i, j = rng.choice(len(free), size=2, replace=False)
    s, t = free[i], free[j]
    opts = dict(connectivity=conn, corner_cutting=cut, seed=seed, ants=ants,
                iterations=iterations)
    try:
        best = astar(g, s, t, connectivity=conn, corner_cutting=cut).length
    except NoPathError:
        with pytest.raises(NoPathError):
            ALGORITHMS[name](g, s, t, **opts)
        return
    r = ALGORITHMS[name](g, s, t, **opts)
    _valid(g, r, s, t, connectivity=conn, corner_cutting=cut)
    assert r.length >= best - 1e-9
    assert len(r.history_best) in (iterations, iterations + 1)  # + the rescue iteration
    assert min(r.history_best) == pytest.approx(r.length)
    assert 1 <= r.converged_at <= len(r.history_best)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), name=st.sampled_from(VARIANTS), density=st.floats(0.1, 0.35))
def test_valid_routes_on_larger_random_grids(seed, name, density):
    rng = np.random.default_rng(seed)
    g = Grid.from_array(rng.random((16, 20)) < density)
    free = g.free_cells()
    s, t = free[0], free[-1]
    try:
        best = astar(g, s, t).length
    except NoPathError:
        return
    r = ALGORITHMS[name](g, s, t, seed=seed, ants=10, iterations=20)
    _valid(g, r, s, t)
    assert r.length >= best - 1e-9


# -- stop requests -------------------------------------------------------------------------
def _stop_after(n):
    calls = []

    def should_stop():
        calls.append(time.perf_counter())
        return len(calls) > n

    return should_stop, calls


@pytest.mark.parametrize("name", VARIANTS)
def test_chunked_runs_give_the_same_result(name):
    g = Grid.from_strings(POCKET)
    plain = ALGORITHMS[name](g, S, T, seed=3, ants=8, iterations=60)
    never, calls = _stop_after(10 ** 9)
    _engine_chunk = _engine._CHUNK_SECONDS
    try:
        _engine._CHUNK_SECONDS = 0.0      # one iteration per chunk: the most chunks
        chunked = ALGORITHMS[name](g, S, T, seed=3, ants=8, iterations=60, should_stop=never)
    finally:
        _engine._CHUNK_SECONDS = _engine_chunk
    assert chunked == plain and len(calls) == 59


def test_rescue_iteration_also_when_chunked():
    g = Grid.from_strings(POCKET)
    never, _ = _stop_after(10 ** 9)
    options = dict(ants=2, iterations=3, seed=0, beta=60.0, heuristic="octile",
                   dead_end="discard", shorten=0)
    chunked = iac(g, S, T, should_stop=never, **options)
    assert chunked == iac(g, S, T, **options) and len(chunked.history_best) == 4


def test_a_stop_request_ends_a_long_colony_within_a_second():
    from planner.errors import PlanningInterrupted

    g = read_map(MAPS / "factory_large.map")
    free = g.free_cells()
    start, goal = free[0], free[-1]
    stop, calls = _stop_after(3)
    t = time.perf_counter()
    with pytest.raises(PlanningInterrupted, match="after .* of 100000 iterations"):
        iac(g, start, goal, seed=0, ants=20, iterations=100_000, should_stop=stop)
    assert len(calls) == 4 and time.perf_counter() - calls[-1] < 1.0
    assert time.perf_counter() - t < 5.0
    with pytest.raises(ParameterError, match="should_stop"):
        acs(g, start, goal, should_stop="soon")


# -- early stop ------------------------------------------------------------------------------
def _table1_legs():
    """The legs of the paper's Table 1 route (benchmarks/table1.py), per factory map."""
    import tomllib

    legs = []
    for name, (depot, station, charger) in {"factory1": ("D3", "S5", "C1"),
                                            "factory2": ("D3", "S2", "C1")}.items():
        with open(MAPS / f"{name}.sites.toml", "rb") as fh:
            sites = tomllib.load(fh)
        at = sites["stations"][station]       # [x, y] or { cell = [x, y], queue = ... }
        cells = [tuple(sites["depots"][depot]), tuple(at["cell"] if isinstance(at, dict) else at),
                 tuple(sites["chargers"][charger]["cells"][0])]
        grid = read_map(MAPS / f"{name}.map")
        legs += [pytest.param(grid, a, b, id=f"{name}-{a}-{b}") for a, b in zip(cells, cells[1:])]
    return legs


@pytest.mark.parametrize("grid, a, b", _table1_legs())
@pytest.mark.parametrize("name", ["iac", "acs", "mmas"])
def test_stopping_at_the_astar_length_never_gives_a_longer_route(grid, a, b, name):
    best = astar(grid, a, b).length
    for seed in range(3):
        full = ALGORITHMS[name](grid, a, b, seed=seed)          # the paper's 40 ants x 200
        early = ALGORITHMS[name](grid, a, b, seed=seed, stop_length=best)
        _valid(grid, early, a, b)
        assert early.length <= full.length + 1e-9
        assert len(early.history_best) <= len(full.history_best)
        if full.length <= best + 1e-9:
            # the best route only changes when a shorter one turns up: stopping at the first
            # optimal route returns exactly the route the full run ends with
            assert early.cells == full.cells and early.converged_at == full.converged_at
            assert len(early.history_best) == full.converged_at


def test_patience_stops_after_iterations_without_a_shorter_route():
    g = read_map(MAPS / "factory1.map")
    r = iac(g, (4, 28), (19, 14), seed=1, iterations=200, patience=10)
    hb = np.minimum.accumulate(np.array(r.history_best))
    assert len(hb) < 200 and len(hb) - r.converged_at == 10
    assert hb[-1] == hb[-11] and r.length == hb[-1]


def test_early_stops_are_the_same_when_chunked():
    g = read_map(MAPS / "factory1.map")
    best = astar(g, (4, 28), (19, 14)).length
    never, _ = _stop_after(10 ** 9)
    chunk = _engine._CHUNK_SECONDS
    for options in (dict(stop_length=best), dict(patience=7)):
        plain = iac(g, (4, 28), (19, 14), seed=2, **options)
        try:
            _engine._CHUNK_SECONDS = 0.0
            chunked = iac(g, (4, 28), (19, 14), seed=2, should_stop=never, **options)
        finally:
            _engine._CHUNK_SECONDS = chunk
        assert chunked == plain
