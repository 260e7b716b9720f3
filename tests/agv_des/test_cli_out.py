"""``--out`` folders that cannot be made are refused before any work, in one line, exit 2."""

from __future__ import annotations

import os
import pathlib

import pytest

import networks.build
from agv_des.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
MAP = SCEN / "maps" / "avoidance.map"


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a command got as far as netconvert or SUMO."""
    import agv_des.sim.world as world

    def refuse(*a, **kw):
        raise AssertionError("work started before --out was checked")

    monkeypatch.setattr(networks.build, "run_netconvert", refuse)
    monkeypatch.setattr(world, "start_sumo", refuse)


def _bad_outs(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    return {"a file": (str(afile), "not a folder"),
            "under a file": (str(afile / "sub"), "Not a directory"),
            "/dev/null": ("/dev/null", "not a folder"),
            "/proc": ("/proc/agvout", "No such file or directory"),
            "empty": ("", "expected a folder path, got ''")}


@pytest.mark.parametrize("case", ["a file", "under a file", "/dev/null", "/proc", "empty"])
@pytest.mark.parametrize("command", ["run", "net"])
def test_an_out_that_cannot_be_made_is_one_line_exit_2(command, case, tmp_path, capsys, no_work):
    out, reason = _bad_outs(tmp_path)[case]
    target = str(SCEN / "paper_avoidance.toml") if command == "run" else str(MAP)
    before = sorted(os.listdir(tmp_path))
    hours = ["--hours", "0.01"] if command == "run" else []
    assert main([command, target, "--out", out, *hours]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "--out" in err and repr(out) in err and reason in err, err
    assert sorted(os.listdir(tmp_path)) == before  # the check leaves no trace


def test_the_check_leaves_no_folder_behind(tmp_path, capsys, no_work):
    deep = tmp_path / "a" / "b" / "c"
    # passes the check, then fails at the scenario: the folders the check made are gone
    assert main(["run", str(tmp_path / "none.toml"), "--out", str(deep)]) == 2
    assert "none.toml" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused(tmp_path, capsys, no_work):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["net", str(MAP), "--out", str(ro / "net")]) == 2
        err = capsys.readouterr().err
        assert "Permission denied" in err and str(ro / "net") in err
    finally:
        ro.chmod(0o755)
