import pytest

from networks import ChargerSite, Sites, parse_sites, read_sites
from networks.errors import SitesError
from networks.sites import DEFAULT_CHARGER_EFFICIENCY, DEFAULT_CHARGER_POWER_KW, sites_path_for
from planner import read_map
from tests.networks.conftest import MAPS


@pytest.mark.parametrize("name", ["factory1", "factory2"])
def test_factory_sites_are_on_free_cells(name):
    sites = read_sites(sites_path_for(MAPS / f"{name}.map"))
    sites.check(read_map(MAPS / f"{name}.map"))
    assert sites.stations and sites.chargers and sites.depots


def test_parse_defaults_and_order():
    sites = parse_sites('[stations]\nB = [1, 2]\nA = [3, 4]\n[chargers.C]\ncells = [[0, 0]]\n'
                        '[chargers.K]\ncells = [[1, 0], [2, 0]]\npower_kw = 1.5\nefficiency = 0.8\n')
    assert list(sites.stations) == ["B", "A"] and sites.stations["A"] == (3, 4)
    assert sites.chargers["C"] == ChargerSite(((0, 0),), DEFAULT_CHARGER_POWER_KW,
                                              DEFAULT_CHARGER_EFFICIENCY)
    assert sites.chargers["K"].power_kw == 1.5 and sites.chargers["K"].cells == ((1, 0), (2, 0))
    assert dict(sites.depots) == {}
    with pytest.raises(TypeError):
        sites.stations["Z"] = (0, 0)  # read-only


@pytest.mark.parametrize("text, where", [
    ("[stations]\nS1 = [1, 2]\nS2 = [1]\n", "s.toml:3: stations.S2: expected a cell"),
    ("[stations]\nS1 = [1, 2]\n[depots]\nS1 = [2, 2]\n", "s.toml:4: depots.S1: the name is used"),
    ("[chargers.C1]\ncells = [[1, 1]]\npower_kw = -3\n", "s.toml:3: chargers.C1.power_kw: expected a positive"),
    ("[chargers.C1]\ncells = [[1, 1]]\nefficiency = 1.5\n", "s.toml:3: chargers.C1.efficiency:"),
    ("[chargers.C1]\ncells = []\n", "s.toml:2: chargers.C1.cells: expected at least one cell"),
    ("[chargers.C1]\ncell = [[1, 1]]\n", "s.toml:2: chargers.C1.cell: unknown key"),
    ("[stations]\n'S 1' = [1, 2]\n", "s.toml:1: stations.S 1: a site name may hold only"),
    ("[robots]\nR = [1, 1]\n", "s.toml:1: robots: unknown table"),
    ("[stations\n", "s.toml: not valid TOML"),
])
def test_malformed_sites_name_file_line_and_key(text, where):
    with pytest.raises(SitesError) as info:
        parse_sites(text, source="s.toml")
    assert str(info.value).startswith(where) and "\n" not in str(info.value)


def test_read_sites_missing_file(tmp_path):
    with pytest.raises(SitesError, match="cannot read sites"):
        read_sites(tmp_path / "none.sites.toml")


def test_constructed_sites_are_validated():
    with pytest.raises(SitesError, match="stations.S1: expected a cell"):
        Sites(stations={"S1": (1.5, 2)})
    with pytest.raises(SitesError, match="chargers.C1: expected a ChargerSite"):
        Sites(chargers={"C1": ((1, 1),)})
    assert sites_path_for("maps/f.map") == "maps/f.sites.toml"
