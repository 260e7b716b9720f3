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
    assert "factory1: 495 nodes, 1642 edges, 1642.0 m of lanes (4-connected, pitch 1 m" in out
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
    (tmp_path / "shop.sites.toml").write_text("[stations]\nS1 = [1, 1]\n")
    assert cli.main(["net", str(tmp_path / "shop.map"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == (f"agv-des: error: {tmp_path / 'shop.sites.toml'}: stations.S1: cell (1, 1) "
                   f"is on an obstacle of map shop\n")
