"""The two factory maps and the 161x63 MovingAI warehouse, built from scratch.

The brief's budget is 30 s for the three together; this test asserts correctness only (the
read-back check of build_network, plus counts derived here from the move rule) and logs the
time, because CI machines are shared. Measured on a 2-core machine shared with other jobs
(load about 2): 3.6-5.0 s for the three 4-connected, 9.5-10.2 s 8-connected.
"""

import logging
import math
import time

import numpy as np
import pytest

from agv_des.config import load_sites
from agv_des.config.sites import network_sites
from networks import build_network
from networks.sites import sites_path_for
from planner import read_map
from tests.networks.conftest import MAPS, WAREHOUSE

log = logging.getLogger(__name__)


def _expected(grid, connectivity):
    nbr, _ = grid.neighbor_table(connectivity)
    ok = nbr >= 0
    out_deg = ok.sum(axis=1)
    in_deg = np.bincount(nbr[ok], minlength=nbr.shape[0])
    diagonal = np.zeros(nbr.shape[1], dtype=bool)
    diagonal[4:] = True
    length = grid.pitch * (ok[:, ~diagonal].sum() + math.sqrt(2.0) * ok[:, diagonal].sum())
    return int((out_deg > 0).sum()), int(ok.sum()), int((in_deg * out_deg).sum()), length


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
def test_factory_and_warehouse_maps_build(tmp_path, connectivity):
    if not WAREHOUSE.exists():
        pytest.skip(f"MovingAI map not found at {WAREHOUSE}")
    t0 = time.perf_counter()
    for path in (MAPS / "factory1.map", MAPS / "factory2.map", WAREHOUSE):
        grid = read_map(path)
        if path == WAREHOUSE:
            assert (grid.width, grid.height) == (161, 63)
        sites_file = sites_path_for(path)
        sites = None
        if path.parent == MAPS:
            checked = load_sites(sites_file, grid, connectivity=connectivity)
            sites = network_sites(checked.stations, checked.chargers, checked.depots)
        net = build_network(grid, connectivity=connectivity, out_dir=tmp_path, sites=sites,
                            cache=False)
        nodes, edges, connections, length = _expected(grid, connectivity)
        assert (net.nodes, net.edges, net.connections) == (nodes, edges, connections)
        # lengths are written with 6 decimals: sqrt(2) * pitch is off by up to 5e-7 m per edge
        assert net.lane_length_m == pytest.approx(length, abs=1e-6 * edges)
        assert not net.from_cache and net.add_file.exists()
    seconds = time.perf_counter() - t0
    log.warning("three maps, %d-connected, built in %.1f s (budget 30 s)", connectivity, seconds)
