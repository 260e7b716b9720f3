"""The drawing spline of reports.spline: clamped, straight where the route is, close to the
cells, no loops where a route comes back to a cell, and the de-duplicated pieces draw
exactly the curves of the routes."""

import numpy as np
import pytest

from reports.spline import dedupe_waits, smooth_route, spline_pieces


def _walk(rng, n):
    steps = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)])
    cells = [(10, 10)]
    for _ in range(n):
        dx, dy = steps[rng.integers(4)] if rng.random() > 0.1 else (0, 0)  # some waits
        cells.append((cells[-1][0] + int(dx), cells[-1][1] + int(dy)))
    return cells


def test_clamped_and_straight():
    pts = smooth_route([(0, 0), (1, 0), (1, 0), (2, 0), (3, 0)], samples=4)
    assert tuple(pts[0]) == (0, 0) and tuple(pts[-1]) == (3, 0)
    assert np.all(pts[:, 1] == 0) and np.all(np.diff(pts[:, 0]) >= 0)


def test_corner_is_rounded_by_a_sixth_of_the_diagonal():
    pts = smooth_route([(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)], samples=8)
    nearest = np.min(np.hypot(pts[:, 0] - 2, pts[:, 1] - 0))
    assert nearest == pytest.approx(np.sqrt(2) / 6)


def test_curve_stays_in_the_cells_of_the_route():
    rng = np.random.default_rng(0)
    for _ in range(50):
        cells = _walk(rng, 30)
        pts = smooth_route(cells, samples=6)
        c = np.asarray(cells, dtype=float)
        inside = np.max(np.abs(pts[:, None, :] - c[None, :, :]), axis=2).min(axis=1)
        assert inside.max() <= 0.5 + 1e-9


def test_pieces_draw_the_same_curves_once():
    rng = np.random.default_rng(1)
    routes = [_walk(rng, 20) for _ in range(10)]
    routes += [list(reversed(routes[0])), routes[1]]  # a reversed and a repeated route
    pieces = spline_pieces(routes, samples=3)
    breaks = np.isnan(pieces[:, 0])
    assert breaks.sum() * 5 == len(pieces)  # 4 points and a NaN row per piece
    drawn = pieces[~breaks]
    for r in routes:
        pts = smooth_route(r, samples=3)
        if len(dedupe_waits(r)) < 2:
            continue
        d = np.abs(pts[:, None, :] - drawn[None, :, :]).sum(axis=2).min(axis=1)
        assert d.max() < 1e-9
    assert len(spline_pieces(routes[:10], samples=3)) == len(pieces)  # nothing new to draw


def test_routes_as_int16_arrays_draw_the_same_pieces():
    # the simulator keeps its routes as (n, 2) int16 arrays (agv_des.sim.agv.record_route)
    rng = np.random.default_rng(2)
    routes = [[(int(x), int(y)) for x, y in dedupe_waits(_walk(rng, 25))] for _ in range(12)]
    arrays = [np.asarray(r, dtype=np.int16).reshape(-1, 2) for r in routes]
    assert np.array_equal(spline_pieces(arrays), spline_pieces(routes), equal_nan=True)


def test_waits_only_and_empty():
    assert spline_pieces([[(3, 3), (3, 3)], [(1, 1)]]).shape == (0, 2)
    assert spline_pieces([]).shape == (0, 2)
    assert len(spline_pieces([[(0, 0), (50, 0)]])) == 3 * 5  # cells far apart: the slow path


def _crossings(pts):
    """Proper crossings between non-adjacent segments of one polyline."""
    a, b = pts[:-1, None, :], pts[1:, None, :]
    c, d = pts[None, :-1, :], pts[None, 1:, :]

    def side(o, p, q):
        return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0])

    hit = (side(a, b, c) * side(a, b, d) < -1e-12) & (side(c, d, a) * side(c, d, b) < -1e-12)
    i, j = np.nonzero(hit)
    return int(np.sum(j > i + 1))


@pytest.mark.parametrize("cells", [
    [(0, 0), (1, 0), (1, 1), (1, 0), (0, 0)],                  # out and back twice
    [(0, 0), (1, 0), (2, 0), (1, 0), (1, 1)],                  # reversal, then a turn
    [(0, 1), (0, 0), (1, 0), (1, 1), (0, 1), (0, 2)],          # round a 2 x 2 block
    [(3, 0), (2, 0), (1, 0), (0, 0), (1, 0), (2, 0), (2, 1)],  # reversal at a dead end
])
def test_a_route_back_on_a_cell_is_drawn_straight_without_loops(cells):
    pts = smooth_route(cells, samples=12)
    assert _crossings(pts) == 0
    # the cell turned in is reached (a spline would turn a third of a cell short of it)
    far = np.asarray(cells, dtype=float)
    d = np.abs(pts[:, None, :] - far[None, :, :]).sum(axis=2).min(axis=0)
    assert d.max() < 1e-9
    pieces = spline_pieces([cells], samples=12)
    drawn = pieces[~np.isnan(pieces[:, 0])]
    gap = np.abs(pts[:, None, :] - drawn[None, :, :]).sum(axis=2).min(axis=1)
    assert gap.max() < 1e-9


def test_the_spline_resumes_clamped_after_a_straight_stretch():
    cells = [(0, 5), (0, 4), (0, 3), (1, 3), (0, 3), (0, 2), (0, 1), (1, 1), (2, 1)]
    pts = smooth_route(cells, samples=6)
    # the stretch (0,3) -> (1,3) -> (0,3) is straight; elsewhere the usual rounded corner
    assert any(np.allclose(p, (1, 3)) for p in pts)
    nearest = np.min(np.hypot(pts[:, 0] - 0, pts[:, 1] - 1))
    assert nearest == pytest.approx(np.sqrt(2) / 6, abs=1e-9)
    assert np.allclose(pts[0], (0, 5)) and np.allclose(pts[-1], (2, 1))


def test_route_pieces_gathered_in_any_grouping_draw_the_same():
    # the simulator folds each AGV's routes into RoutePieces a few at a time
    from reports.spline import RoutePieces

    rng = np.random.default_rng(3)
    routes = [_walk(rng, 15) for _ in range(30)] + [[(0, 0), (1, 0), (0, 0), (0, 1)]]
    once = spline_pieces(routes)
    gathered = RoutePieces()
    for k in range(0, len(routes), 7):
        gathered.add([np.asarray(r, dtype=np.int16) for r in routes[k:k + 7]])
    gathered.add(routes[:5])                       # routes seen again add nothing
    assert np.array_equal(spline_pieces(gathered), once, equal_nan=True)
    assert len(gathered) * 4 == (~np.isnan(once[:, 0])).sum()
    assert gathered.cells() == {c for r in routes for c in r}
    ends = {tuple(r[0]) for r in routes} | {tuple(r[-1]) for r in routes}
    assert gathered.ends() == ends


def test_a_route_book_bounds_memory_and_gives_back_every_agvs_pieces(monkeypatch):
    """Written to disk at its bound, read back whole: the same pieces as one RoutePieces
    per AGV holding everything."""
    import os
    import pickle
    import tempfile

    from reports.spline import RouteBook, RoutePieces

    rng = np.random.default_rng(5)
    routes = {agv: [_walk(rng, 12) for _ in range(40)] for agv in (1, 2, 3)}
    with tempfile.TemporaryDirectory() as tmp:
        monkeypatch.setattr(tempfile, "tempdir", tmp)
        book = RouteBook(rows=200, agvs=[4])
        most = 0
        for k in range(0, 40, 4):
            for agv in (3, 1, 2):
                book.add(agv, routes[agv][k:k + 4])
                most = max(most, book.rows)
                assert book.rows < 200
            book.add(1, routes[1][:3])                # driven again, maybe after a write
        assert book.writes >= 3 and most > 100
        assert os.listdir(tmp) == []                  # unnamed: a killed run leaves nothing
        got = dict(book)                              # each AGV's read back from disk
        assert pickle.loads(pickle.dumps(book)).keys() == got.keys()
    assert sorted(got) == [1, 2, 3, 4] and len(got[4]) == 0 and len(book) == 4
    for agv, rs in routes.items():
        whole = RoutePieces().add(rs)
        assert np.array_equal(spline_pieces(got[agv]), spline_pieces(whole), equal_nan=True)
        assert got[agv].ends() == whole.ends() and len(got[agv]) == len(whole)
    assert dict(RouteBook()) == {}
    with pytest.raises(KeyError):
        book[5]
    with pytest.raises(ValueError, match="positive bound"):
        RouteBook(rows=0)


def test_a_route_book_that_cannot_write_keeps_its_pieces(monkeypatch):
    """A full disk is the spool's one clear error, and nothing of the book is lost."""
    import errno
    import types

    import reports.spool as spool
    from reports.spline import RouteBook, RoutePieces

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    rng = np.random.default_rng(8)
    routes = [_walk(rng, 12) for _ in range(20)]
    monkeypatch.setattr(spool, "tempfile", types.SimpleNamespace(
        TemporaryFile=full, gettempdir=lambda: "/some/tmp"))
    book = RouteBook(rows=50)
    with pytest.raises(OSError, match="cannot keep the run log in a temporary file"):
        book.add(1, routes)
    assert np.array_equal(spline_pieces(book[1]), spline_pieces(RoutePieces().add(routes)),
                          equal_nan=True)
