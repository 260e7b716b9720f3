"""The build cache: unchanged inputs skip netconvert, any changed input rebuilds."""

import numpy as np
import pytest

from networks import AgvType, Sites, build, build_network
from planner import Grid

ROWS = ["....", ".@..", "...."]


@pytest.fixture
def count_netconvert(monkeypatch):
    calls = []
    real = build.run_netconvert

    def counting(args, **kw):
        calls.append(args)
        return real(args, **kw)

    monkeypatch.setattr(build, "run_netconvert", counting)
    return calls


def test_unchanged_inputs_do_not_rebuild(tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    first = build_network(grid, out_dir=tmp_path)
    stamp = first.net_file.stat().st_mtime_ns
    again = build_network(Grid.from_strings(ROWS, name="shop"), out_dir=tmp_path)
    assert len(count_netconvert) == 1
    assert (first.from_cache, again.from_cache) == (False, True)
    assert again.net_file.stat().st_mtime_ns == stamp
    assert (again.nodes, again.edges, again.lane_length_m, again.key) == (
        first.nodes, first.edges, first.lane_length_m, first.key)


def test_a_changed_map_rebuilds(tmp_path, count_netconvert):
    build_network(Grid.from_strings(ROWS, name="shop"), out_dir=tmp_path)
    blocked = Grid.from_strings(["....", ".@@.", "...."], name="shop")
    changed = build_network(blocked, out_dir=tmp_path)
    assert len(count_netconvert) == 2 and not changed.from_cache
    assert changed.nodes == 10
    for other in (Grid.from_strings(ROWS, name="shop", pitch=2.0),):
        assert not build_network(other, out_dir=tmp_path).from_cache
    assert not build_network(blocked, out_dir=tmp_path, connectivity=8).from_cache
    assert len(count_netconvert) == 4


def test_changed_vtype_or_sites_rewrite_only_the_additional_file(tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    first = build_network(grid, out_dir=tmp_path)
    longer = build_network(grid, out_dir=tmp_path, vtype=AgvType(length_m=0.8))
    assert len(count_netconvert) == 1 and longer.from_cache and longer.key != first.key
    assert 'length="0.8"' in longer.add_file.read_text()
    with_site = build_network(grid, out_dir=tmp_path, sites=Sites(stations={"S1": (0, 0)}))
    assert len(count_netconvert) == 1 and 'id="S1@' in with_site.add_file.read_text()


def test_damaged_outputs_or_cache_false_rebuild(tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    net = build_network(grid, out_dir=tmp_path)
    net.net_file.write_text(net.net_file.read_text().replace('length="1.000000"', 'length="9"', 1))
    assert not build_network(grid, out_dir=tmp_path).from_cache
    net.add_file.unlink()
    again = build_network(grid, out_dir=tmp_path)
    assert again.from_cache and again.add_file.exists()
    assert not build_network(grid, out_dir=tmp_path, cache=False).from_cache
    assert len(count_netconvert) == 3


def test_the_key_is_a_function_of_the_cells_not_the_object(tmp_path):
    a = Grid(np.array([[0, 0], [0, 1]], dtype=bool), name="k")
    b = Grid.from_strings(["..", ".@"], name="k")
    assert build_network(a, out_dir=tmp_path).key == build_network(b, out_dir=tmp_path).key


def test_a_garbled_manifest_rebuilds(tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    build_network(grid, out_dir=tmp_path)
    (tmp_path / "shop.build.json").write_text("{not json")
    assert not build_network(grid, out_dir=tmp_path).from_cache
    (tmp_path / "shop.build.json").write_text(
        (tmp_path / "shop.build.json").read_text().replace('"nodes"', '"knots"'))
    assert not build_network(grid, out_dir=tmp_path).from_cache
    assert len(count_netconvert) == 3


def test_leftovers_of_a_killed_build_are_removed_by_the_next(tmp_path):
    import os

    dead = 2**22 + 12345  # above Linux's largest pid: no such process
    half = tmp_path / f".shop-build-{dead}-x1y2"
    half.mkdir()
    (half / "shop.net.xml").write_text("<half")
    stale = [tmp_path / f".shop.add.xml.{dead}.tmp", tmp_path / f".shop.build.json.{dead}.ab.tmp"]
    for p in stale:
        p.write_text("half")
    live = tmp_path / f".shop-build-{os.getppid()}-x1y2"  # a build still running: kept
    live.mkdir()
    other = tmp_path / f".hall-build-{dead}-x1y2"  # another map's: not this build's business
    other.mkdir()
    build_network(Grid.from_strings(ROWS, name="shop"), out_dir=tmp_path)
    assert not half.exists() and not any(p.exists() for p in stale)
    assert live.exists() and other.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".shop") and p != live]


# -- the store shared by runs (module docstring of networks.build) ----------------------------
def _network(path) -> str:
    """A net file without netconvert's header comment (its time and input file names)."""
    return path.read_text().split("-->", 1)[1]


def test_a_second_folder_copies_the_stores_network_instead_of_running_netconvert(
        tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    store = tmp_path / "store"
    first = build_network(grid, out_dir=tmp_path / "a", store=store)
    second = build_network(grid, out_dir=tmp_path / "b", store=store)
    assert len(count_netconvert) == 1
    assert (first.from_cache, second.from_cache) == (False, True)
    assert second.net_file.read_bytes() == first.net_file.read_bytes()
    assert (second.nodes, second.edges, second.connections, second.lane_length_m) == (
        first.nodes, first.edges, first.connections, first.lane_length_m)
    other = Grid.from_strings(["....", "..@.", "...."], name="shop")   # other cells: built
    assert not build_network(other, out_dir=tmp_path / "c", store=store).from_cache
    assert not build_network(grid, out_dir=tmp_path / "d", store=store, cache=False).from_cache
    assert len(count_netconvert) == 3
    assert not [p for p in store.rglob(".*")], "temporary files left in the store"


def test_a_damaged_store_entry_is_rebuilt_and_replaced(tmp_path, count_netconvert):
    grid = Grid.from_strings(ROWS, name="shop")
    store = tmp_path / "store"
    first = build_network(grid, out_dir=tmp_path / "a", store=store)
    (stored,) = store.glob("*/net.xml")
    stored.write_text(stored.read_text()[:100])   # cut short
    again = build_network(grid, out_dir=tmp_path / "b", store=store)
    assert not again.from_cache and len(count_netconvert) == 2
    assert _network(again.net_file) == _network(first.net_file)
    assert stored.read_bytes() == again.net_file.read_bytes()
    assert build_network(grid, out_dir=tmp_path / "c", store=store).from_cache
    assert len(count_netconvert) == 2


def test_a_store_that_cannot_be_written_is_skipped_with_a_warning(tmp_path, caplog):
    grid = Grid.from_strings(ROWS, name="shop")
    blocker = tmp_path / "store"
    blocker.write_text("a file, not a folder")
    net = build_network(grid, out_dir=tmp_path / "a", store=blocker)
    assert net.net_file.exists() and not net.from_cache
    assert any("network store" in r.getMessage() and "not written" in r.getMessage()
               for r in caplog.records)


def test_what_a_killed_writer_left_in_the_store_is_removed(tmp_path):
    grid = Grid.from_strings(ROWS, name="shop")
    store = tmp_path / "store"
    build_network(grid, out_dir=tmp_path / "a", store=store)
    (entry,) = store.iterdir()
    dead = 2**22 + 12345
    stale = [entry / f".net.xml.{dead}.tmp", entry / f".build.json.{dead}.ab12.tmp"]
    for p in stale:
        p.write_text("half")
    (entry / "net.xml").unlink()   # forces a build, which writes the entry again
    build_network(grid, out_dir=tmp_path / "b", store=store)
    assert not any(p.exists() for p in stale) and (entry / "net.xml").exists()


def test_the_store_folder_comes_from_the_environment(monkeypatch, tmp_path):
    from agv_des.sumo.start import STORE_ENV, network_store

    monkeypatch.setenv(STORE_ENV, str(tmp_path / "s"))
    assert network_store() == str(tmp_path / "s")
    for off in ("off", "", "OFF "):
        monkeypatch.setenv(STORE_ENV, off)
        assert network_store() is None
    monkeypatch.delenv(STORE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert network_store() == str(tmp_path / "xdg" / "agv-des" / "networks")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert network_store() == str(tmp_path / "home" / ".cache" / "agv-des" / "networks")
