"""The workshop grid as an Eclipse SUMO network, with exact grid geometry and the sites.

Imports only :mod:`planner.grid` and :mod:`planner.errors` of this project. SUMO's tools
(netconvert from ``eclipse-sumo``, ``sumolib``) are used when a network is built.

- :func:`build_network` -> :class:`BuiltNetwork` (``.net.xml`` + ``.add.xml``, cached),
- :mod:`networks.ids`: SUMO ids from cells, cell path <-> edge list,
- :mod:`networks.geometry`: SUMO (edge, lane position) -> workshop metres and cell,
- :class:`AgvType`, :class:`Sites`, :class:`ChargerSite` (the sites files are read by
  :func:`agv_des.config.load_sites`).
"""

from networks.build import BuiltNetwork, build_network
from networks.errors import NetworksError
from networks.sites import ChargerSite, Sites
from networks.vtype import AgvType

__all__ = [
    "AgvType",
    "BuiltNetwork",
    "ChargerSite",
    "NetworksError",
    "Sites",
    "build_network",
]
