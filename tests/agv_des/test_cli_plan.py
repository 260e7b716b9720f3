import json
import pathlib

import pytest

from agv_des.cli import main
from planner import read_map
from planner.path import check_path, path_length

MAP1 = str(pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "maps" / "factory1.map")


def test_plan_astar_json(capsys):
    assert main(["plan", MAP1, "--start", "4,28", "--goal", "19,14", "--algo", "astar",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["path"][0] == [4, 28] and out["path"][-1] == [19, 14]
    assert abs(out["length"] - 26.0711) < 1e-3 and out["seconds"] >= 0
    assert out["history"] == []


@pytest.mark.parametrize("algo", ["iac", "iac-paper", "mmas", "acs"])
def test_plan_colony_json(capsys, algo):
    assert main(["plan", MAP1, "--start", "4,28", "--goal", "19,14", "--algo", algo,
                 "--ants", "10", "--iterations", "15", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    cells = [tuple(c) for c in out["path"]]
    check_path(read_map(MAP1), cells, (4, 28), (19, 14))
    assert out["length"] == pytest.approx(path_length(cells)) and out["length"] >= 26.0711 - 1e-3
    assert out["algo"] == algo and out["seed"] == 3 and 0 <= out["seconds"] < 60
    assert len(out["history"]) in (15, 16)  # + the rescue iteration of discarding ants
    assert min(x for x in out["history"] if x is not None) == pytest.approx(out["length"])


def test_plan_defaults_to_iac_and_is_seeded(capsys):
    argv = ["plan", MAP1, "--start", "4,28", "--goal", "23,1", "--seed", "7",
            "--iterations", "20", "--json"]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    second = json.loads(capsys.readouterr().out)
    assert first["algo"] == "iac" and first["path"] == second["path"]
    assert first["history"] == second["history"]


def test_plan_text_output(capsys):
    assert main(["plan", MAP1, "--start", "4,28", "--goal", "19,14", "--iterations", "10",
                 "--connectivity", "4", "--seed", "1"]) == 0
    head, path = capsys.readouterr().out.splitlines()
    assert head.startswith("iac: length ") and " ms, best found in iteration " in head
    steps = [tuple(map(int, c.split(","))) for c in path.removeprefix("path: ").split()]
    check_path(read_map(MAP1), steps, (4, 28), (19, 14), connectivity=4)
    assert float(head.split()[2]) == len(steps) - 1  # 4-connected: unit steps only


def test_plan_errors_are_one_line_exit_2(capsys, tmp_path):
    assert main(["plan", MAP1, "--start", "0,0", "--goal", "19,14"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "start (0, 0) is on an obstacle" in err
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 1\nwidth 2\nmap\n.x\n")
    assert main(["plan", str(bad), "--start", "0,0", "--goal", "1,0"]) == 2
    assert f"{bad}:5: column 1: unknown character 'x'" in capsys.readouterr().err
    assert main(["plan", MAP1, "--start", "1", "--goal", "2,2"]) == 2
    assert "expected X,Y" in capsys.readouterr().err
    for flag, value in (("--ants", "0"), ("--iterations", "-3"), ("--seed", "x"),
                        ("--algo", "ga"), ("--connectivity", "6")):
        assert main(["plan", MAP1, "--start", "4,28", "--goal", "19,14", flag, value]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and flag.lstrip("-") in err


def test_plan_no_path_is_one_line_exit_2(capsys, tmp_path):
    walled = tmp_path / "walled.map"
    walled.write_text("type octile\nheight 3\nwidth 3\nmap\n.@.\n.@.\n.@.\n")
    for algo in ("iac", "astar"):
        assert main(["plan", str(walled), "--start", "0,0", "--goal", "2,2", "--algo", algo]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "no path from (0, 0) to (2, 2)" in err


@pytest.mark.parametrize("args, words", [
    (["--ants", "1000000000000", "--iterations", "1000000000000"],
     "--ants: expected at most 10000, got 1000000000000"),
    (["--iterations", "100001"], "--iterations: expected at most 100000, got 100001"),
    (["--ants", "10000", "--iterations", "100000"],
     "--ants x --iterations: expected at most 10000000 walks, got 10000 x 100000"),
])
def test_colony_limits_are_checked_before_any_work(capsys, monkeypatch, args, words):
    import agv_des.commands.plan as plan_cmd

    monkeypatch.setattr(plan_cmd, "read_map", lambda *a, **k: pytest.fail("work started"))
    assert main(["plan", str(MAP1), "--start", "4,28", "--goal", "19,14", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err


def test_ants_times_cells_is_bounded_on_big_maps(capsys, tmp_path):
    big = tmp_path / "big.map"
    big.write_text("type octile\nheight 1000\nwidth 1000\nmap\n" + ("." * 1000 + "\n") * 1000)
    assert main(["plan", str(big), "--start", "0,0", "--goal", "999,999", "--ants", "500",
                 "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "500 ants on a map of 1000000 cells" in err and "at most 200 ants" in err, err
