"""Measured SUMO behaviour the bridge (agv_des/sumo/bridge.py) is built on, pinned to the
SUMO minor release it was measured with. When SUMO is upgraded, these fail loudly: measure
again, then adapt the bridge (STOP_BACKOFF_M, when routes are applied) and the pins."""

from __future__ import annotations

import importlib.metadata

import pytest

from networks import AgvType
from networks.ids import cells_to_edges
from planner import Grid
from tests.networks.conftest import sumo_session

#: The SUMO minor release these facts were measured with (pyproject.toml pins it).
MEASURED = (1, 28)
STRIP = Grid.from_strings([".........."] * 3, name="strip10", pitch=1.6)
VTYPE = AgvType(length_m=1.0, width_m=0.7, max_speed_mps=1.0, accel_mps2=0.5, decel_mps2=0.5)


@pytest.mark.parametrize("package", ["eclipse-sumo", "libsumo", "sumolib"])
def test_the_installed_sumo_is_the_measured_minor_release(package):
    version = importlib.metadata.version(package)
    assert tuple(int(p) for p in version.split(".")[:2]) == MEASURED, (
        f"{package} {version}: the bridge relies on behaviour measured with SUMO "
        f"{MEASURED[0]}.{MEASURED[1]} (this file); measure again before upgrading")


def _held_until(make_net, back_m: float, until: float = 30.0) -> float:
    """Arrival time of an AGV on a through route with a wait stop ``back_m`` before the end
    of its second edge, held until ``until`` (as the bridge places its waits)."""
    net = make_net(STRIP, vtype=VTYPE)
    edges = cells_to_edges([(x, 1) for x in range(10)])
    with sumo_session(net) as sumo:
        sumo.route.add("r", edges)
        sumo.vehicle.add("agv0", "r", typeID=net.vtype_id, depart="0", departPos="0",
                         departSpeed="0")
        end = sumo.lane.getLength(edges[1] + "_0")
        sumo.vehicle.setStop("agv0", edges[1], pos=end - back_m, laneIndex=0, duration=0.0,
                             until=until)
        while sumo.simulation.getMinExpectedNumber() > 0 and sumo.simulation.getTime() < 120:
            sumo.simulationStep()
            if sumo.simulation.getArrivedIDList():
                return sumo.simulation.getTime()
    raise AssertionError("the AGV never arrived")


def test_a_stop_exactly_at_the_lane_end_is_passed_over_one_cm_before_holds(make_net):
    # 8 cells of 1.6 m at 1 m/s after the stop: about 13 s of driving
    passed = _held_until(make_net, 0.0)
    held = _held_until(make_net, 0.01)
    assert held > 30.0 + 12.0, "a stop 1 cm before the lane end no longer holds"
    assert passed < 30.0, ("SUMO now holds a stop exactly at the lane end: the bridge's 1 cm "
                           "back-off (STOP_BACKOFF_M) may no longer be needed")
