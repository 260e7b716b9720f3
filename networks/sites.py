"""Workshop sites: stations, chargers and depots, and their ``<map>.sites.toml`` files.

File format (cells are ``[x, y]``, x = column, y = row from the top)::

    [stations]
    S1 = [9, 5]

    [chargers.C1]
    cells = [[23, 1], [25, 1]]   # one charging point per cell
    power_kw = 3.0               # optional, default DEFAULT_CHARGER_POWER_KW
    efficiency = 0.92            # optional, default DEFAULT_CHARGER_EFFICIENCY

    [depots]
    D1 = [2, 28]

:func:`parse_sites` is pure (text in, :class:`Sites` out); :func:`read_sites` reads a file.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from networks.errors import SitesError
from planner.grid import Cell, Grid

__all__ = [
    "ChargerSite",
    "Sites",
    "DEFAULT_CHARGER_POWER_KW",
    "DEFAULT_CHARGER_EFFICIENCY",
    "parse_sites",
    "read_sites",
    "sites_path_for",
]

#: Opportunity charging through floor contacts of a small AGV (24-48 V, about 60-120 A).
DEFAULT_CHARGER_POWER_KW = 3.0
#: Charger-to-battery efficiency of such a charger.
DEFAULT_CHARGER_EFFICIENCY = 0.92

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
    power_kw: float = DEFAULT_CHARGER_POWER_KW
    efficiency: float = DEFAULT_CHARGER_EFFICIENCY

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


def parse_sites(text: str, *, source: str = "<sites>") -> Sites:
    """Parse a sites TOML text; errors name ``source``, the line when known, and the key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SitesError(f"not valid TOML: {exc}", source=source) from None
    try:
        return _from_data(data)
    except SitesError as exc:
        line = _line_of(text, exc.key)
        where = f"{source}:{line}" if line is not None else source
        raise SitesError(exc.reason, key=exc.key, source=where) from None


def _from_data(data: dict[str, Any]) -> Sites:
    unknown = sorted(set(data) - {"stations", "chargers", "depots"})
    if unknown:
        raise SitesError("unknown table (expected stations, chargers, depots)", key=unknown[0])
    tables = {}
    for kind in ("stations", "chargers", "depots"):
        table = data.get(kind, {})
        if not isinstance(table, dict):
            raise SitesError("expected a table", key=kind)
        tables[kind] = table
    stations = {n: _cell(v, f"stations.{n}") for n, v in tables["stations"].items()}
    depots = {n: _cell(v, f"depots.{n}") for n, v in tables["depots"].items()}
    chargers = {}
    for name, spec in tables["chargers"].items():
        key = f"chargers.{name}"
        if not isinstance(spec, dict):
            raise SitesError("expected a table with cells = [[x, y], ...]", key=key)
        extra = sorted(set(spec) - {"cells", "power_kw", "efficiency"})
        if extra:
            raise SitesError("unknown key (expected cells, power_kw, efficiency)",
                             key=f"{key}.{extra[0]}")
        if not isinstance(spec.get("cells"), list):
            raise SitesError("expected cells = [[x, y], ...]", key=f"{key}.cells")
        try:
            chargers[name] = ChargerSite(
                cells=tuple(spec["cells"]),
                power_kw=spec.get("power_kw", DEFAULT_CHARGER_POWER_KW),
                efficiency=spec.get("efficiency", DEFAULT_CHARGER_EFFICIENCY))
        except SitesError as exc:
            raise SitesError(exc.reason, key=f"{key}.{exc.key}") from None
    return Sites(stations=stations, chargers=chargers, depots=depots)


def _line_of(text: str, key: str | None) -> int | None:
    """Best-effort 1-based line of ``key`` (``stations.S1``, ``chargers.C1.cells``)."""
    if not key:
        return None
    parts = key.split(".")
    if parts[0] == "chargers" and len(parts) >= 2:
        table, leaf = f"chargers.{parts[1]}", (parts[2] if len(parts) > 2 else None)
    elif len(parts) >= 2:
        table, leaf = parts[0], parts[1]
    else:
        table, leaf = parts[0], None
    leaf = leaf.split("[")[0] if leaf else None
    in_table = False
    header = None
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.startswith("["):
            in_table = line.strip("[] ") == table
            if in_table:
                header = n
            continue
        if in_table and leaf and re.match(rf"{re.escape(leaf)}\s*=", line):
            return n
    return header


def sites_path_for(map_path: str | os.PathLike[str]) -> str:
    """``maps/factory1.map`` -> ``maps/factory1.sites.toml`` (the file beside the map)."""
    root, _ = os.path.splitext(os.fspath(map_path))
    return root + ".sites.toml"


def read_sites(path: str | os.PathLike[str]) -> Sites:
    """Read a sites file; see :func:`parse_sites`."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise SitesError(f"cannot read sites: {getattr(exc, 'strerror', None) or exc}",
                         source=path) from None
    return parse_sites(text, source=path)
