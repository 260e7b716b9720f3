"""Counts, lengths and ids of tiny networks checked by hand, read back with sumolib."""

import math
import xml.etree.ElementTree as ET

import pytest
import sumolib

from networks import AgvType, ChargerSite, Sites, build_network
from networks.build import verify_network
from networks.errors import EmptyNetworkError, NetworkMismatchError, SitesError
from networks.geometry import cell_center
from networks.ids import edge_id, node_id
from networks.plainxml import grid_graph
from planner import Grid

RING = Grid.from_strings(["...", ".@.", "..."], pitch=1.0, name="ring")
# width 3, height 2; (0,1) blocked. 5 free cells, 5 orthogonal neighbour pairs; diagonals
# (1,0)-(2,1) and (2,0)-(1,1) are legal, (0,0)-(1,1) would cut the blocked corner (0,1).
NOTCH = Grid.from_strings(["...", "@.."], pitch=2.0, name="notch")


def _read(net):
    return sumolib.net.readNet(str(net.net_file), withFoes=False)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_3x3_with_a_block_in_the_middle(make_net, connectivity):
    # 8 free cells in a ring, each with 2 free orthogonal neighbours: 8 pairs, 16 edges.
    # No diagonal is legal: each one passes the blocked centre. 2 in x 2 out per node.
    net = make_net(RING, connectivity=connectivity)
    assert (net.nodes, net.edges, net.connections) == (8, 16, 32)
    assert net.lane_length_m == pytest.approx(16.0, abs=1e-9)
    sn = _read(net)
    assert {e.getID() for e in sn.getEdges()} == {
        edge_id(a, b) for a in RING.free_cells() for b in RING.free_cells()
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1}
    assert node_id((1, 1)) not in {n.getID() for n in sn.getNodes()}


def test_8_connected_map_with_a_blocked_corner(make_net):
    net = make_net(NOTCH, connectivity=8)
    assert (net.nodes, net.edges) == (5, 14)
    assert net.lane_length_m == pytest.approx(10 * 2.0 + 4 * 2.0 * math.sqrt(2.0), abs=1e-5)
    sn = _read(net)
    diagonals = {e.getID() for e in sn.getEdges() if e.getLength() > 2.5}
    assert diagonals == {"e1_0-2_1", "e2_1-1_0", "e2_0-1_1", "e1_1-2_0"}
    for e in sn.getEdges():
        want = 2.0 * (math.sqrt(2.0) if e.getID() in diagonals else 1.0)
        assert abs(e.getLength() - want) < 1e-6
    # connections: in x out per node, U-turns included: 2*2 + 4*4 + 3*3 + 3*3 + 2*2 (by hand)
    degree = {(0, 0): 1, (1, 0): 4, (2, 0): 3, (1, 1): 3, (2, 1): 3}
    assert net.connections == sum(d * d for d in degree.values()) == 44
    turn = sn.getEdge("e0_0-1_0").getOutgoing()
    assert {t.getID() for t in turn} == {"e1_0-0_0", "e1_0-2_0", "e1_0-1_1", "e1_0-2_1"}


def test_nodes_sit_at_cell_centres_the_right_way_up(make_net):
    net = make_net(NOTCH, connectivity=4)
    sn = _read(net)
    for cell in [(0, 0), (2, 0), (1, 1)]:
        assert sn.getNode(node_id(cell)).getCoord() == pytest.approx(cell_center(cell, 2.0, NOTCH))
    assert sn.getNode("n0_0").getCoord()[1] > sn.getNode("n1_1").getCoord()[1]  # row 0 on top
    assert {n.getType() for n in sn.getNodes()} == {"unregulated"}
    lane = sn.getEdge("e0_0-1_0").getLane(0)
    assert lane.allows("custom1") and not lane.allows("passenger")


def test_isolated_free_cells_get_no_node(make_net):
    grid = Grid.from_strings([".@.", "@@@", "..."], name="isolated")
    net = make_net(grid)
    assert (net.nodes, net.edges) == (3, 4)


@pytest.mark.parametrize("rows, words", [(["@@", "@@"], "no free cell"),
                                          ([".@", "@@"], "no two neighbouring free cells")])
def test_nothing_to_drive_on_is_an_error(tmp_path, rows, words):
    with pytest.raises(EmptyNetworkError, match=words):
        build_network(Grid.from_strings(rows), out_dir=tmp_path)


def test_a_network_that_is_not_the_grid_raises(make_net):
    net = make_net(RING)
    with pytest.raises(NetworkMismatchError, match=r"length 1\.000000 m, expected 2\.000000 m"):
        verify_network(net.net_file, grid_graph(RING, 4), 2.0)
    other = Grid.from_strings(["...", "...", "..."], name="ring")
    with pytest.raises(NetworkMismatchError, match="8 nodes, expected 9"):
        verify_network(net.net_file, grid_graph(other, 4), 1.0)


def test_additional_file_holds_vtype_sites_and_obstacles(make_net):
    grid = Grid.from_strings(["....", ".@@.", "...."], name="hall")
    sites = Sites(stations={"S1": (0, 1)},
                  chargers={"C1": ChargerSite(cells=((3, 0), (3, 2)), power_kw=2.5, efficiency=0.9)},
                  depots={"D1": (1, 2)})
    vtype = AgvType(length_m=0.8, width_m=0.6, max_speed_mps=1.2, accel_mps2=0.4, decel_mps2=0.6)
    net = make_net(grid, sites=sites, vtype=vtype)
    root = ET.parse(net.add_file).getroot()
    vt = root.find("vType")
    assert vt.attrib.items() >= {"id": "agv", "vClass": "custom1", "length": "0.8",
                                 "width": "0.6", "maxSpeed": "1.2", "accel": "0.4",
                                 "decel": "0.6", "sigma": "0"}.items()
    stops = {e.get("id"): e for e in root.iter("busStop")}
    assert set(stops) == {"S1@e0_0-0_1", "S1@e0_2-0_1"}  # every edge into (0, 1)
    assert stops["S1@e0_0-0_1"].attrib.items() >= {"lane": "e0_0-0_1_0", "startPos": "0.5",
                                                   "endPos": "1", "name": "S1"}.items()
    chargers = list(root.iter("chargingStation"))
    assert len(chargers) == 4 and {c.get("power") for c in chargers} == {"2500"}
    assert {c.get("efficiency") for c in chargers} == {"0.9"}
    assert {p.get("id") for p in root.iter("parkingArea")} == {
        "D1@e0_2-1_2", "D1@e2_2-1_2"}
    polys = list(root.iter("poly"))
    assert len(polys) == 1 and polys[0].get("shape") == "1,1 3,1 3,2 1,2"  # row 1, x 1..2
    assert {p.kind for p in net.places} == {"busStop", "chargingStation", "parkingArea"}


def test_sites_off_the_network_are_errors(tmp_path):
    grid = Grid.from_strings(["...", ".@.", "..."], name="g")
    with pytest.raises(SitesError, match=r"stations\.S1: cell \(1, 1\) is on an obstacle"):
        build_network(grid, out_dir=tmp_path, sites=Sites(stations={"S1": (1, 1)}))
    with pytest.raises(SitesError, match=r"depots\.D1: cell \(5, 0\) is outside"):
        build_network(grid, out_dir=tmp_path, sites=Sites(depots={"D1": (5, 0)}))
    lone = Grid.from_strings([".@.", "@@@", "..."], name="lone")
    with pytest.raises(SitesError, match="no free neighbour"):
        build_network(lone, out_dir=tmp_path, sites=Sites(stations={"S1": (0, 0)}))
