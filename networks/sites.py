"""Workshop sites as the network draws them: stations, chargers and depots (data classes).

The ``<map>.sites.toml`` files are read by one loader only, :func:`agv_des.config.load_sites`
(the scenario loader's), so ``agv-des net`` and ``agv-des run`` accept exactly the same files
and share one set of defaults; this module holds the checked result that
:func:`networks.build_network` turns into SUMO stopping places.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from networks.errors import SitesError
from planner.grid import Cell, Grid

__all__ = [
    "ChargerSite",
    "Sites",
    "sites_path_for",
]

_NAME = re.compile(r"[A-Za-z0-9_.\-]+\Z")


def _cell(value: Any, key: str) -> Cell:
    ok = (isinstance(value, (list, tuple)) and len(value) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) for v in value))
    if not ok:
        raise SitesError(f"expected a cell [x, y] of two integers, got {value!r}", key=key)
    return (int(value[0]), int(value[1]))


def _name(name: Any, key: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise SitesError("a site name may hold only letters, digits and _ . -", key=key)
    return name


@dataclass(frozen=True)
class ChargerSite:
    """A charger with one charging point per cell; ``power_kw`` and ``efficiency`` per point."""

    cells: tuple[Cell, ...]
    power_kw: float
    efficiency: float

    def __post_init__(self) -> None:
        cells = tuple(_cell(c, "cells") for c in self.cells)
        if not cells:
            raise SitesError("expected at least one cell", key="cells")
        if len(set(cells)) != len(cells):
            raise SitesError("a cell is listed twice", key="cells")
        object.__setattr__(self, "cells", cells)
        p, e = self.power_kw, self.efficiency
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (math.isfinite(p) and p > 0):
            raise SitesError(f"expected a positive number of kW, got {p!r}", key="power_kw")
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not (0 < e <= 1):
            raise SitesError(f"expected a number in (0, 1], got {e!r}", key="efficiency")
        object.__setattr__(self, "power_kw", float(p))
        object.__setattr__(self, "efficiency", float(e))


@dataclass(frozen=True)
class Sites:
    """Named sites of a workshop. Names are unique across the three kinds."""

    stations: Mapping[str, Cell] = field(default_factory=dict)
    chargers: Mapping[str, ChargerSite] = field(default_factory=dict)
    depots: Mapping[str, Cell] = field(default_factory=dict)

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for kind in ("stations", "chargers", "depots"):
            items = {}
            for name, value in dict(getattr(self, kind)).items():
                key = f"{kind}.{name}"
                _name(name, key)
                if name in seen:
                    raise SitesError("the name is used by another site", key=key)
                seen.add(name)
                if kind == "chargers":
                    if not isinstance(value, ChargerSite):
                        raise SitesError(f"expected a ChargerSite, got {value!r}", key=key)
                    items[name] = value
                else:
                    items[name] = _cell(value, key)
            object.__setattr__(self, kind, MappingProxyType(items))

    def check(self, grid: Grid) -> None:
        """Raise :class:`SitesError` unless every site cell is free on ``grid``."""
        for key, cell in self.cells():
            if not grid.in_bounds(cell):
                raise SitesError(f"cell {cell} is outside the {grid.width}x{grid.height} map "
                                 f"{grid.name}", key=key)
            if not grid.is_free(cell):
                raise SitesError(f"cell {cell} is on an obstacle of map {grid.name}", key=key)

    def cells(self) -> list[tuple[str, Cell]]:
        """``(key, cell)`` for every site cell, keys like ``stations.S1`` or ``chargers.C1[0]``."""
        out = [(f"stations.{n}", c) for n, c in self.stations.items()]
        for n, ch in self.chargers.items():
            out += [(f"chargers.{n}[{i}]", c) for i, c in enumerate(ch.cells)]
        out += [(f"depots.{n}", c) for n, c in self.depots.items()]
        return out

    def as_dict(self) -> dict[str, object]:
        """Plain data, in file order (for cache keys and reports)."""
        return {
            "stations": {n: list(c) for n, c in self.stations.items()},
            "chargers": {n: {"cells": [list(c) for c in ch.cells], "power_kw": ch.power_kw,
                             "efficiency": ch.efficiency} for n, ch in self.chargers.items()},
            "depots": {n: list(c) for n, c in self.depots.items()},
        }


def sites_path_for(map_path: str | os.PathLike[str]) -> str:
    """``maps/factory1.map`` -> ``maps/factory1.sites.toml`` (the file beside the map)."""
    root, _ = os.path.splitext(os.fspath(map_path))
    return root + ".sites.toml"
