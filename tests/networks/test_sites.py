import pytest

from agv_des.config import load_sites
from networks import ChargerSite, Sites
from networks.errors import SitesError
from networks.sites import sites_path_for
from planner import read_map
from tests.networks.conftest import MAPS


@pytest.mark.parametrize("name", ["factory1", "factory2"])
def test_factory_sites_are_on_free_cells(name):
    grid = read_map(MAPS / f"{name}.map")
    sites = load_sites(sites_path_for(MAPS / f"{name}.map"), grid)
    assert sites.stations and sites.chargers and sites.depots
    for cell in list(sites.stations.values()) + list(sites.depots.values()):
        assert grid.is_free(cell)


def test_constructed_sites_are_validated():
    with pytest.raises(SitesError, match="stations.S1: expected a cell"):
        Sites(stations={"S1": (1.5, 2)})
    with pytest.raises(SitesError, match="chargers.C1: expected a ChargerSite"):
        Sites(chargers={"C1": ((1, 1),)})
    with pytest.raises(SitesError, match="power_kw: expected a positive"):
        ChargerSite(((0, 0),), power_kw=-1.0, efficiency=0.9)
    with pytest.raises(TypeError):  # no default power here: the scenario loader owns it
        ChargerSite(((0, 0),))  # type: ignore[call-arg]
    assert sites_path_for("maps/f.map") == "maps/f.sites.toml"
