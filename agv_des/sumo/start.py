"""Starting SUMO for a scenario: its network built (cached) by :mod:`networks`, then the bridge.

Networks are kept in a store shared by every run on the machine (:func:`network_store`), so
the second run of a map, and every run of a sweep after the first, copies its network instead
of running netconvert (the same network: :mod:`networks.build`)."""

from __future__ import annotations

import os

from agv_des.config.sites import network_sites
from agv_des.sumo.bridge import SumoBridge
from networks import AgvType, build_network
from networks.ids import edge_id
from planner.grid import Cell

__all__ = ["start_sumo", "network_store", "STORE_ENV"]

#: environment variable naming the network store's folder; ``off`` (or empty) disables it
STORE_ENV = "AGV_DES_NET_STORE"


def network_store() -> str | None:
    """The folder of the shared network store: ``$AGV_DES_NET_STORE`` when set (``off`` or
    empty: no store), else ``$XDG_CACHE_HOME/agv-des/networks`` (``~/.cache`` by default)."""
    value = os.environ.get(STORE_ENV)
    if value is not None:
        return None if value.strip().lower() in ("", "off") else value
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "agv-des", "networks")


def start_sumo(scenario, out_dir: str, *, gui: bool = False, seed: int = 0,
               measure: bool = True) -> SumoBridge:
    """Build (or reuse) the scenario's SUMO network in ``out_dir/net`` and start SUMO on it."""
    f = scenario.fleet
    ex = scenario.execution
    grid = scenario.grid
    vtype = AgvType(length_m=f.length_m, width_m=f.width_m, max_speed_mps=f.speed_mps,
                    accel_mps2=f.accel_mps2, decel_mps2=f.decel_mps2)
    sites = network_sites(scenario.stations, scenario.chargers, scenario.depots)
    net = build_network(grid, connectivity=scenario.connectivity,
                        out_dir=os.path.join(out_dir, "net"), sites=sites, vtype=vtype, cache=True,
                        store=network_store())
    nbr, _ = grid.neighbor_table(scenario.connectivity)
    edges: dict[tuple[Cell, Cell], str] = {}
    for i in range(nbr.shape[0]):
        a = grid.cell(i)
        for j in nbr[i]:
            if j >= 0:
                b = grid.cell(int(j))
                edges[(a, b)] = edge_id(a, b)
    return SumoBridge(net_file=str(net.net_file), add_file=str(net.add_file), edges=edges,
                      pitch_m=grid.pitch, length_m=f.length_m, vtype_id=net.vtype_id,
                      step_s=scenario.sumo.step_s, gui=gui, seed=seed, measure=measure,
                      max_speed_mps=f.speed_mps, decel_mps2=f.decel_mps2,
                      robust=ex.robust, turn_s=f.turn_s, delay_prob=ex.delay_prob,
                      delay_mean_s=ex.delay_mean_s, speed_factor=ex.speed_factor,
                      overtake_after_s=ex.overtake_after_s if ex.overtake else None,
                      replan_after_s=(ex.replan_after_s if ex.replan and ex.robust else None),
                      plan_step_s=scenario.plan_step_s,
                      execution_seed=seed, plan_turn_steps=scenario.turn_steps,
                      stop_s=scenario.stop_s)
