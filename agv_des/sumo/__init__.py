"""SUMO's side of a run: starting SUMO on a scenario's network, and the bridge.

:mod:`agv_des.sumo.bridge` is the only importer of libsumo (and traci, for sumo-gui) in the
product; :mod:`agv_des.sumo.start` builds the network with :mod:`networks` and starts it.
The SUMO binaries are found by :func:`networks.build.sumo_binary`, the one locator.
"""

from agv_des.sumo.bridge import Mover, SumoBridge, veh_id
from agv_des.sumo.start import start_sumo

__all__ = ["Mover", "SumoBridge", "start_sumo", "veh_id"]
