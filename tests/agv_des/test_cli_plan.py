import json
import pathlib

from agv_des.cli import main

MAP1 = str(pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "maps" / "factory1.map")


def test_plan_astar_json(capsys):
    assert main(["plan", MAP1, "--start", "4,28", "--goal", "19,14", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["path"][0] == [4, 28] and out["path"][-1] == [19, 14]
    assert abs(out["length"] - 26.0711) < 1e-3 and out["seconds"] >= 0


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
