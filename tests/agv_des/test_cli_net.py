"""``agv-des net`` through ``main([...])``."""

import pathlib

import pytest

from agv_des import cli

MAPS = pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "maps"


@pytest.fixture(autouse=True)
def net_command(monkeypatch):
    # until the integrator lists "net" in COMMANDS; a no-op afterwards
    if "net" not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + ("net",))


def test_net_writes_files_and_prints_counts(capsys, tmp_path):
    assert cli.main(["net", str(MAPS / "factory1.map"), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "factory1.net.xml").is_file() and (tmp_path / "factory1.add.xml").is_file()
    assert "factory1: 495 nodes, 1642 edges, 2627.2 m of lanes (4-connected, pitch 1.6 m" in out
    assert "6 stations, 3 charging points, 4 depots" in out
    assert f"-n {tmp_path / 'factory1.net.xml'} -a {tmp_path / 'factory1.add.xml'}" in out
    assert "sumo-gui" in out
    assert cli.main(["net", str(MAPS / "factory1.map"), "--out", str(tmp_path)]) == 0
    assert "cached in" in capsys.readouterr().out


def test_net_options_pitch_and_connectivity(capsys, tmp_path):
    grid = tmp_path / "hall.map"
    grid.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n@..\n")
    args = ["net", str(grid), "--pitch", "2", "--connectivity", "8", "--out", str(tmp_path / "o")]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "hall: 5 nodes, 14 edges, 31.3 m of lanes (8-connected, pitch 2 m" in out
    assert "sites from" not in out  # no hall.sites.toml beside the map


@pytest.mark.parametrize("args, words", [
    (["--pitch", "0"], "argument --pitch: expected a positive number, got '0'"),
    (["--pitch", "-1.5"], "argument --pitch: expected a positive number, got '-1.5'"),
    (["--connectivity", "6"], "argument --connectivity: invalid choice"),
])
def test_bad_options_are_one_line_exit_2(capsys, tmp_path, args, words):
    assert cli.main(["net", str(MAPS / "factory1.map"), "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err


def test_map_without_free_cell_is_one_line_exit_2(capsys, tmp_path):
    walls = tmp_path / "walls.map"
    walls.write_text("type octile\nheight 2\nwidth 2\nmap\n@@\n@@\n")
    assert cli.main(["net", str(walls), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == "agv-des: error: map walls has no free cell: nothing to drive on\n"


def test_bad_sites_file_names_file_and_key(capsys, tmp_path):
    (tmp_path / "shop.map").write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.@.\n")
    (tmp_path / "shop.sites.toml").write_text("[stations]\nS1 = [1, 1]\n[depots]\nD1 = [0, 0]\n"
                                              "[chargers.C1]\ncells = [[2, 0]]\n")
    assert cli.main(["net", str(tmp_path / "shop.map"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == (f"agv-des: error: {tmp_path / 'shop.sites.toml'}:2: stations.S1: expected a "
                   f"free cell, got [1, 1], an obstacle of shop\n")


GOOD_SITES = ("[stations]\nS1 = [0, 0]\nS2 = [4, 0]\n[depots]\nD1 = [2, 0]\n"
              "[chargers.C1]\ncells = [[0, 2]]\ntaper_above_pct = 85\n")
BAD_SITES = [
    ("[stations]\nS1 = [0, 0]\nS2 = [1]\n[depots]\nD1 = [2, 0]\n[chargers.C1]\ncells = [[0, 2]]\n",
     ":3: stations.S2: expected a cell"),
    ("[stations]\nS1 = [0, 0]\nS2 = [4, 0]\n[depots]\nS1 = [2, 0]\n[chargers.C1]\ncells = [[0, 2]]\n",
     ":5: depots.S1: duplicate name"),
    ("[stations]\nS1 = [0, 0]\nS2 = [4, 0]\n[depots]\nD1 = [2, 0]\n[chargers.C1]\ncells = [[0, 2]]\n"
     "power_kw = -3\n", ":8: chargers.C1.power_kw: expected a number"),
    ("[stations]\nS1 = [0, 0]\nS2 = [4, 0]\n[depots]\nD1 = [2, 0]\n[chargers.C1]\ncell = [[0, 2]]\n",
     ":7: chargers.C1.cell: unknown key"),
    ("[stations]\nS1 = [0, 0]\nS2 = [1, 1]\n[depots]\nD1 = [2, 0]\n[chargers.C1]\ncells = [[0, 2]]\n",
     ":3: stations.S2: expected a free cell"),
    ("[robots]\nR = [1, 1]\n", ":1: robots: unknown table"),
    ("[stations\n", ":1: invalid TOML"),
]
HALL = "type octile\nheight 3\nwidth 5\nmap\n.....\n.@.@.\n.....\n"
SCENARIO = """[layout]
map = "hall.map"
[fleet]
count = 1
[tasks]
[[tasks.flow]]
from = "S1"
to = "S2"
rate_per_h = 10
[shift]
hours = 0.01
"""


def _both(tmp_path, sites: str) -> tuple[tuple[int, str], tuple[int, str]]:
    """(exit code, stderr) of ``net`` and of ``run`` on the same map and sites file."""
    (tmp_path / "hall.map").write_text(HALL)
    (tmp_path / "hall.sites.toml").write_text(sites)
    (tmp_path / "s.toml").write_text(SCENARIO)
    import contextlib
    import io

    out = []
    for args in (["net", str(tmp_path / "hall.map"), "--out", str(tmp_path / "n")],
                 ["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "r")]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = cli.main(args)
        out.append((code, err.getvalue()))
    return out[0], out[1]


@pytest.mark.slow
def test_net_and_run_accept_the_same_sites_file(tmp_path):
    net, run = _both(tmp_path, GOOD_SITES)
    assert net == (0, "") and run == (0, "")


@pytest.mark.parametrize("sites, words", BAD_SITES)
def test_net_and_run_reject_the_same_sites_files_with_the_same_line(tmp_path, sites, words):
    (net_code, net_err), (run_code, run_err) = _both(tmp_path, sites)
    assert net_code == run_code == 2
    where = str(tmp_path / "hall.sites.toml") + words
    for err in (net_err, run_err):
        assert err.count("\n") == 1 and where in err, err
