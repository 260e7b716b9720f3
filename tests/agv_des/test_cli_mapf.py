import csv
import json
import pathlib

import pytest

from agv_des.cli import main
from agv_des.commands.mapf_io import parse_scen
from agv_des.errors import ScenarioError
from planner.grid import read_map
from planner.prioritized import Agent
from planner.reservations import Plan
from planner.validate import validate

BENCH = pathlib.Path(__file__).resolve().parents[1] / "fixtures" / "movingai"
MAP = str(BENCH / "maps" / "random-32-32-10.map")
SCEN = str(BENCH / "scen" / "random-32-32-10-random-1.scen")


def test_mapf_json_and_solution_csv(capsys, tmp_path):
    out = tmp_path / "sol" / "solution.csv"
    assert main(["mapf", MAP, SCEN, "--agents", "40", "--out", str(out), "--json",
                 "--time-limit", "1"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["solved"] is True and rep["agents"] == 40 and rep["failed_agent"] is None
    assert rep["sum_of_costs"] >= rep["lower_bound"] > 0 and rep["makespan"] > 0
    assert rep["seconds"] >= 0
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["agent", "t", "x", "y"]
    paths: dict[int, list] = {}
    for r in rows:
        paths.setdefault(int(r["agent"]), []).append((int(r["t"]), int(r["x"]), int(r["y"])))
    assert sorted(paths) == list(range(40))
    assert sum(len(p) - 1 for p in paths.values()) == rep["sum_of_costs"]
    entries = parse_scen(pathlib.Path(SCEN).read_text(), limit=40)
    agents = [Agent(i, e.start, e.goal) for i, e in enumerate(entries)]
    plans = {}
    for a, steps in paths.items():
        assert [t for t, _, _ in steps] == list(range(len(steps)))
        plans[a] = Plan(a, 0, [(x, y) for _, x, y in steps])
    validate(read_map(MAP), plans, agents=agents)


def test_mapf_text_output_and_options(capsys):
    assert main(["mapf", MAP, SCEN, "--agents", "10", "--planner", "pp-astar", "--no-improve",
                 "--priority", "given", "--connectivity", "8", "--dt-steps", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("pp-astar: 10 agents solved") and "lower bound" in out


def test_mapf_gives_up_with_exit_1(capsys):
    # room-32-32-4 with 50 agents needs restarts; with the battery order there are none
    room = str(BENCH / "maps" / "room-32-32-4.map")
    scen = str(BENCH / "scen" / "room-32-32-4-random-1.scen")
    assert main(["mapf", room, scen, "--agents", "50", "--priority", "battery", "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["solved"] is False and isinstance(rep["failed_agent"], int) and rep["reason"]
    assert rep["sum_of_costs"] is None


def test_mapf_errors_are_one_line_exit_2(capsys, tmp_path):
    assert main(["mapf", MAP, SCEN, "--agents", "5000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has only" in err
    bad = tmp_path / "bad.scen"
    bad.write_text("version 1\n0\trandom-32-32-10.map\t32\t32\t1\t2\t3\t4\t5.0\n"
                   "0\trandom-32-32-10.map\t32\t32\tx\t2\t3\t4\t5.0\n")
    assert main(["mapf", MAP, str(bad), "--agents", "2"]) == 2
    assert f"{bad}:3: start_x: expected a non-negative integer, got 'x'" in capsys.readouterr().err
    bad.write_text("version 1\n0\trandom-32-32-10.map\t32\t32\t99\t2\t3\t4\t5.0\n")
    assert main(["mapf", MAP, str(bad), "--agents", "1"]) == 2
    assert f"{bad}:2: start (99, 2) is outside the map" in capsys.readouterr().err
    bad.write_text("0\tm\t32\t32\t1\t2\t3\t4\t5.0\n")
    assert main(["mapf", MAP, str(bad), "--agents", "1"]) == 2
    assert f"{bad}:1: expected the header line 'version 1'" in capsys.readouterr().err
    bad.write_text("version 1\n0\tm\t32\t32\t1\t2\t3\n")
    assert main(["mapf", MAP, str(bad), "--agents", "1"]) == 2
    assert "expected 9 tab-separated fields" in capsys.readouterr().err
    # two agents with one goal: unsolvable input
    bad.write_text("version 1\n0\tm\t32\t32\t0\t0\t5\t5\t1\n0\tm\t32\t32\t1\t0\t5\t5\t1\n")
    assert main(["mapf", MAP, str(bad), "--agents", "2"]) == 2
    assert "share the goal cell (5, 5)" in capsys.readouterr().err
    assert main(["mapf", MAP, SCEN]) == 2                       # --agents is required
    assert main(["mapf", MAP, SCEN, "--agents", "0"]) == 2
    assert main(["mapf", MAP, SCEN, "--agents", "2", "--dt-steps", "1000000000"]) == 2
    assert "--dt-steps: expected at most 100, got 1000000000" in capsys.readouterr().err
    assert main(["mapf", MAP, SCEN, "--agents", "2", "--time-limit", "1e9"]) == 2
    assert main(["mapf", MAP, str(tmp_path / "missing.scen"), "--agents", "1"]) == 2
    assert "cannot read scen" in capsys.readouterr().err


def test_parse_scen_reports_file_and_line():
    with pytest.raises(ScenarioError, match=r"s.scen:2: optimal_length: expected a number"):
        parse_scen("version 1\n0\tm\t3\t3\t0\t0\t1\t1\tabc\n", source="s.scen")
    assert len(parse_scen("version 1\n\n0\tm\t3\t3\t0\t0\t1\t1\t1.4\n", source="s")) == 1


def test_mapf_keeps_improving_until_the_time_limit(capsys):
    # room-32-32-4 x 50: prioritized planning leaves a lot to gain (1629 vs LaCAM3's 1434)
    room = str(BENCH / "maps" / "room-32-32-4.map")
    scen = str(BENCH / "scen" / "room-32-32-4-random-1.scen")
    assert main(["mapf", room, scen, "--agents", "50", "--time-limit", "2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["solved"] and rep["lns_iterations"] > 10
    assert rep["sum_of_costs"] < rep["initial_sum_of_costs"]
    assert 1.9 <= rep["seconds"] <= 2.2  # the whole budget used, and honoured within 10 %
    assert rep["sum_of_costs"] >= rep["lower_bound"]
