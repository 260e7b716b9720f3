"""Real SUMO (libsumo) on built networks: route lengths, timing, stops, junction behaviour.

Timing model of a trip of L metres from rest (L long enough to reach cruise speed):
``T = L / v + v / (2 a)`` when the vehicle leaves the network at the end of its route, plus
``v / (2 b)`` when it brakes to a stop there. Tolerance: two simulation steps (0.2 s), for
SUMO's Euler integration and for events being reported at the end of a 0.1 s step; the
measured deviations were below 0.1 s. A stop counts as reached within SUMO's stop tolerance
(``POSITION_EPS`` = 0.1 m before the stop position); measured: 0 to 4 mm short.
"""

import math

import pytest
from traci import constants as tc

from networks import AgvType, ChargerSite, Sites
from networks.geometry import cell_center, edge_length, lane_cell, lane_point
from networks.ids import cells_to_edges, lane_id
from planner import Grid, read_map
from planner.astar import astar
from tests.networks.conftest import MAPS, STEP, sumo_session

TIME_TOL = 2 * STEP
STOP_TOL = 0.1
OPEN5 = Grid.from_strings(["....."] * 5, name="open5")


def _run(sumo, until=120.0):
    """Step until no vehicle is left; return {vehicle: time} of arrivals, stops and releases."""
    arrived, stopped, released, collisions = {}, {}, {}, []
    while sumo.simulation.getMinExpectedNumber() > 0 and sumo.simulation.getTime() < until:
        sumo.simulationStep()
        t = round(sumo.simulation.getTime(), 6)
        for v in sumo.simulation.getStopStartingVehiclesIDList():
            stopped[v] = (t, sumo.vehicle.getRoadID(v), sumo.vehicle.getLanePosition(v),
                          sumo.vehicle.getDistance(v), sumo.vehicle.getPosition(v))
        for v in sumo.simulation.getStopEndingVehiclesIDList():
            released[v] = t
        for v in sumo.simulation.getArrivedIDList():
            arrived[v] = t
        if sumo.simulation.getCollidingVehiclesNumber():
            collisions.append((t, sumo.simulation.getCollidingVehiclesIDList()))
    return arrived, stopped, released, collisions


@pytest.mark.parametrize("connectivity, pitch, v, a, b", [
    (4, 1.0, 1.0, 0.5, 0.5),
    (8, 2.0, 1.5, 0.8, 1.0),
])
def test_a_planned_path_is_a_route_of_its_length_and_time(make_net, connectivity, pitch, v, a, b):
    grid = read_map(MAPS / "factory1.map", pitch=pitch)
    vtype = AgvType(length_m=1.0, width_m=0.7, max_speed_mps=v, accel_mps2=a, decel_mps2=b)
    net = make_net(grid, connectivity=connectivity, vtype=vtype)
    path = astar(grid, (4, 28), (19, 14), connectivity=connectivity)
    edges = cells_to_edges(path.cells)
    length = path.length * pitch  # k * pitch for 4-connected paths
    assert len(edges) == len(path.cells) - 1
    assert length >= v * v / (2 * a) + v * v / (2 * b)  # reaches cruise speed
    times = {}
    for final_stop in (True, False):
        with sumo_session(net) as sumo:
            assert sum(sumo.lane.getLength(lane_id(e)) for e in edges) == pytest.approx(
                length, abs=1e-5)
            sumo.route.add("r", edges)
            sumo.vehicle.add("agv0", "r", typeID=net.vtype_id, depart="0", departPos="0",
                             departSpeed="0")
            if final_stop:
                sumo.vehicle.setStop("agv0", edges[-1], pos=edge_length(edges[-1], pitch),
                                     duration=1.0)
            arrived, stopped, _, collisions = _run(sumo)
        assert collisions == []
        if final_stop:
            t_stop, road, pos, dist, _ = stopped["agv0"]
            assert road == edges[-1] and dist == pytest.approx(length, abs=STOP_TOL)
            cell, offset = lane_cell(road, pos, pitch)
            assert cell == path.goal and -STOP_TOL <= offset <= 1e-6
            times["stop"] = t_stop
        else:
            times["leave"] = arrived["agv0"]
    assert times["stop"] == pytest.approx(length / v + v / (2 * a) + v / (2 * b), abs=TIME_TOL)
    assert times["leave"] == pytest.approx(length / v + v / (2 * a), abs=TIME_TOL)


def test_a_wait_is_a_stop_at_the_end_of_the_incoming_edge(make_net):
    grid = Grid.from_strings(["......"] * 3, name="strip", pitch=1.0)
    net = make_net(grid)
    plan = [(0, 1), (1, 1), (2, 1)] + [(2, 1)] * 8 + [(3, 1), (4, 1), (5, 1)]  # waits at (2, 1)
    edges = cells_to_edges(plan)
    with sumo_session(net) as sumo:
        sumo.route.add("r", edges)
        sumo.vehicle.add("agv0", "r", typeID="agv", depart="0", departPos="0", departSpeed="0")
        # duration=0 matters: left at its default, a stop set before the vehicle is inserted
        # gets an endless duration and `until` never releases it (measured with SUMO 1.28)
        sumo.vehicle.setStop("agv0", "e1_1-2_1", pos=edge_length("e1_1-2_1", 1.0),
                             duration=0.0, until=10.0)
        arrived, stopped, released, _ = _run(sumo)
    t, road, pos, dist, sumo_xy = stopped["agv0"]
    assert road == "e1_1-2_1" and pos == pytest.approx(1.0, abs=STOP_TOL)
    assert lane_cell(road, pos, 1.0).cell == (2, 1)
    centre = cell_center((2, 1), 1.0, grid)
    assert math.dist(lane_point(road, pos, 1.0, grid), centre) <= STOP_TOL
    # SUMO's own drawn position is off the cell axis (lane offset, junction cut): use lane_point
    assert 0.1 < math.dist(sumo_xy, centre) < 0.5
    assert t == pytest.approx(2.0 + 1.0 + 1.0, abs=TIME_TOL)  # 2 m: accelerate, cruise, brake
    assert 10.0 <= released["agv0"] <= 10.0 + STEP + 1e-9
    assert arrived["agv0"] == pytest.approx(10.0 + 3.0 + 1.0, abs=TIME_TOL)


def test_sumo_loads_the_sites_and_stops_at_a_station_by_id(make_net):
    grid = Grid.from_strings(["....", ".@@.", "...."], name="hall")
    sites = Sites(stations={"S1": (3, 1)}, chargers={"C1": ChargerSite(cells=((0, 2),), power_kw=0.6, efficiency=0.92)},
                  depots={"D1": (1, 0)})
    net = make_net(grid, sites=sites)
    with sumo_session(net) as sumo:
        assert set(sumo.chargingstation.getIDList()) == {"C1@e0_1-0_2", "C1@e1_2-0_2"}
        assert set(sumo.parkingarea.getIDList()) == {"D1@e0_0-1_0", "D1@e2_0-1_0"}
        assert "S1@e3_0-3_1" in sumo.busstop.getIDList()
        edges = cells_to_edges([(1, 0), (2, 0), (3, 0), (3, 1), (3, 2)])
        sumo.route.add("r", edges)
        sumo.vehicle.add("agv0", "r", typeID="agv", depart="0", departPos="0", departSpeed="0")
        sumo.vehicle.setStop("agv0", "S1@e3_0-3_1", duration=2.0, flags=tc.STOP_BUS_STOP)
        arrived, stopped, released, _ = _run(sumo)
    t, road, pos, _, _ = stopped["agv0"]
    assert road == "e3_0-3_1" and lane_cell(road, pos, 1.0).cell == (3, 1)
    assert "agv0" in arrived and released["agv0"] >= t + 2.0 - 1e-9


def test_crossing_a_junction_at_different_planned_times_costs_no_time(make_net):
    net = make_net(OPEN5)
    with sumo_session(net) as sumo:
        sumo.route.add("we", cells_to_edges([(x, 2) for x in range(5)]))
        sumo.route.add("ns", cells_to_edges([(2, y) for y in range(5)]))
        # free flow passes the centre (2 m) at 3.0 s; B reaches it 1.5 s after A, when A's
        # 1 m body has left it
        sumo.vehicle.add("A", "we", typeID="agv", depart="0", departPos="0", departSpeed="0")
        sumo.vehicle.add("B", "ns", typeID="agv", depart="1.5", departPos="0", departSpeed="0")
        arrived, _, _, collisions = _run(sumo)
    free = 4.0 / 1.0 + 1.0 / (2 * 0.5)
    assert arrived["A"] == pytest.approx(free, abs=1e-6)  # no right-of-way wait, no turn slowdown
    assert arrived["B"] == pytest.approx(1.5 + free, abs=1e-6)
    assert collisions == []


@pytest.mark.parametrize("routes, counted", [
    # both enter e2_2-3_2 at the same time: one lane, SUMO sees the overlap
    (([(0, 2), (1, 2), (2, 2), (3, 2), (4, 2)], [(2, 0), (2, 1), (2, 2), (3, 2), (4, 2)]), True),
    # both cross node (2, 2) at the same time on different edges: not counted
    (([(0, 2), (1, 2), (2, 2), (3, 2), (4, 2)], [(2, 0), (2, 1), (2, 2), (2, 3), (2, 4)]), False),
    # head-on swap of (1, 2) and (2, 2), on the two lanes of one aisle: not counted
    (([(0, 2), (1, 2), (2, 2), (3, 2)], [(3, 2), (2, 2), (1, 2), (0, 2)]), False),
])
def test_what_sumo_counts_as_a_collision_without_internal_links(make_net, routes, counted):
    net = make_net(OPEN5)
    with sumo_session(net) as sumo:
        for k, cells in enumerate(routes):
            sumo.route.add(f"r{k}", cells_to_edges(cells))
            sumo.vehicle.add(f"v{k}", f"r{k}", typeID="agv", depart="0", departPos="0",
                             departSpeed="0")
        _, _, _, collisions = _run(sumo)
    assert bool(collisions) is counted
