"""netconvert missing or failing: errors name the eclipse-sumo package or show its message."""

import os
import sys

import pytest

from networks import build, build_network
from networks.errors import NetworksError, NetconvertError, SumoNotFoundError
from planner import Grid

GRID = Grid.from_strings(["..", ".."], name="two")


@pytest.fixture
def fresh_resolution():
    build._sumo_home.cache_clear()
    build.netconvert_binary.cache_clear()
    build.sumo_binary.cache_clear()
    yield
    build._sumo_home.cache_clear()
    build.netconvert_binary.cache_clear()
    build.sumo_binary.cache_clear()


def test_binary_is_resolved_once_from_the_eclipse_sumo_package(fresh_resolution):
    import sumo

    path = build.netconvert_binary()
    assert path == os.path.join(sumo.SUMO_HOME, "bin", "netconvert") and os.access(path, os.X_OK)
    assert build.netconvert_binary() is path


def test_missing_package_names_eclipse_sumo(fresh_resolution, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "sumo", None)  # `import sumo` now raises ImportError
    with pytest.raises(SumoNotFoundError, match=r"eclipse-sumo package \(pip install eclipse-sumo\)"):
        build_network(GRID, out_dir=tmp_path, cache=False)


def test_missing_binary_names_eclipse_sumo(fresh_resolution, monkeypatch, tmp_path):
    monkeypatch.setattr(build, "_sumo_home", lambda: str(tmp_path))
    with pytest.raises(SumoNotFoundError, match=r"netconvert not found at .*eclipse-sumo"):
        build_network(GRID, out_dir=tmp_path / "out", cache=False)


def test_failing_netconvert_shows_its_message_on_one_line(tmp_path):
    with pytest.raises(NetconvertError) as info:
        build.run_netconvert(["--node-files", str(tmp_path / "none.nod.xml"),
                              "--output-file", str(tmp_path / "x.net.xml")])
    err = info.value
    assert err.returncode != 0 and isinstance(err, NetworksError)
    assert "Could not open nodes-file" in err.stderr_tail
    assert "Could not open nodes-file" in str(err) and "\n" not in str(err)
    assert err.command[0] == build.netconvert_binary()


def test_a_build_whose_netconvert_fails_keeps_no_output(monkeypatch, tmp_path):
    monkeypatch.setattr(build, "NETCONVERT_OPTIONS", ("--no-such-option", "1"))
    with pytest.raises(NetconvertError, match="no-such-option"):
        build_network(GRID, out_dir=tmp_path, cache=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
