"""The validated, frozen :class:`Scenario` and its content hash."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from agv_des.config.checks import FrozenMap, InvalidField, _show
from agv_des.config.specs import (BreakdownSpec, ChargerSpec, ExecutionSpec, FleetSpec,
                                  LayoutSpec, PlannerSpec, PolicySpec, ShiftSpec, StationSpec,
                                  SumoSpec, TaskSpec, Triangular)
from agv_des.config.tomlpos import TomlPositions
from agv_des.errors import AgvDesError
from planner.grid import Cell, Grid

__all__ = ["Scenario"]

#: Bumped when the meaning of the hashed content changes.
HASH_FORMAT = 1

# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _State:
    """What :meth:`Scenario.with_overrides` needs to rebuild: the document and file texts."""

    raw: dict
    positions: TomlPositions
    base_dir: str
    files: dict
    overridden: frozenset
    #: the loader's rebuild function (scenario, [(key, value), ...], params) -> Scenario
    rebuild: Callable[..., "Scenario"] | None = None


@dataclass(frozen=True, eq=False, repr=False)
class Scenario:
    """A validated scenario. Build it with :func:`load_scenario` or :func:`parse_scenario`.

    Mappings are in file order: ``stations``, ``depots`` and ``waiting`` map names to cells,
    ``station_queues`` station names to their queue cells, ``chargers`` names to
    :class:`ChargerSpec`. AGV ``i`` (0-based) starts at depot ``start_depots[i]``.
    ``content_hash`` (SHA-256 hex) covers every value that affects the results, including
    the map's cells, the sites and the schedule rows, but not the seed, the name, the
    description, file names or ``sumo.gui``: replications of one scenario share it.
    """

    path: Path
    name: str
    seed: int
    description: str
    layout: LayoutSpec
    map_path: Path
    sites_path: Path
    grid: Grid
    stations: Mapping[str, Cell]
    chargers: Mapping[str, ChargerSpec]
    depots: Mapping[str, Cell]
    fleet: FleetSpec
    tasks: TaskSpec
    schedule_path: Path | None
    policy: PolicySpec
    planner: PlannerSpec
    shift: ShiftSpec
    sumo: SumoSpec
    breakdowns: BreakdownSpec | None
    execution: ExecutionSpec
    start_depots: tuple[str, ...]
    #: station name -> its queue cells, first in line first (empty: no queue cells)
    station_queues: Mapping[str, tuple[Cell, ...]] = field(default_factory=dict)
    #: waiting points: where AGVs wait for a station, a charger or work, off the aisles
    waiting: Mapping[str, Cell] = field(default_factory=dict)
    #: ``[stations.<name>]``: stations with handling times of their own
    station_times: Mapping[str, StationSpec] = field(default_factory=dict)
    #: ``[groups]``: group name -> its stations; a task's ``to`` may name a group
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    content_hash: str = ""
    _state: _State | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("stations", "chargers", "depots", "station_queues", "waiting",
                     "station_times", "groups"):
            object.__setattr__(self, name, FrozenMap(getattr(self, name)))
        object.__setattr__(self, "start_depots", tuple(self.start_depots))
        if len(self.start_depots) != self.fleet.count or \
                any(d not in self.depots for d in self.start_depots):
            raise InvalidField(("start_depots",), f"expected {self.fleet.count} depot names, got "
                                                  f"{_show(self.start_depots)}", owner="Scenario")
        if not self.content_hash:
            object.__setattr__(self, "content_hash", _content_hash(self))

    def __repr__(self) -> str:
        return (f"Scenario(name={self.name!r}, path={str(self.path)!r}, fleet={self.fleet.count}, "
                f"planner={self.planner.name!r}, seed={self.seed})")

    # -- derived ----------------------------------------------------------------------
    def contact_kw(self, station: str) -> float:
        """The power of ``station``'s charging contacts (``[stations.<name>] charge_kw``; 0:
        none)."""
        own = self.station_times.get(station)
        return 0.0 if own is None or own.charge_kw is None else own.charge_kw

    def handling_s(self, station: str, kind: str) -> float | Triangular:
        """The time an AGV spends at ``station`` to ``kind`` (``"load"`` or ``"unload"``):
        the station's own (``[stations.<name>]``), else ``[tasks]``'s; a number, or a
        :class:`Triangular` drawn per visit."""
        own = self.station_times.get(station)
        value = None if own is None else getattr(own, f"{kind}_s")
        return getattr(self.tasks, f"{kind}_s") if value is None else value

    @property
    def pitch_m(self) -> float:
        return self.layout.pitch_m

    @property
    def connectivity(self) -> int:
        return self.layout.connectivity

    @property
    def step_s(self) -> float:
        """The planner's time step: seconds to drive one cell, pitch / v."""
        return self.layout.pitch_m / self.fleet.speed_mps

    @property
    def plan_step_s(self) -> float:
        """Alias of :attr:`step_s`."""
        return self.step_s

    @property
    def hash(self) -> str:
        """Alias of :attr:`content_hash`."""
        return self.content_hash

    @property
    def dt_s(self) -> float:
        """Eq. 2: the safety time interval dt = (l + r) / v in seconds."""
        return (self.fleet.length_m + self.fleet.buffer_m) / self.fleet.speed_mps

    @property
    def dt_steps(self) -> int:
        """dt in planner steps, ceil(dt / step), at least 1."""
        return max(1, math.ceil(self.dt_s / self.step_s - 1e-9))

    @property
    def turn_steps(self) -> int:
        """Planner steps a quarter turn costs: ``ceil((turn_s + v / 2a + v / 2b) / step)``,
        the rotation plus the braking to a halt and the acceleration after it that the
        stop at the turn cell implies (0 when ``fleet.turn_s`` is 0: omnidirectional)."""
        if self.fleet.turn_s <= 0.0:
            return 0
        return math.ceil((self.fleet.turn_s + self.stop_s) / self.step_s - 1e-9)

    @property
    def stop_s(self) -> float:
        """What a stop on the way costs beyond driving through: braking to a halt and
        starting again, ``v / 2b + v / 2a`` seconds."""
        f = self.fleet
        return f.speed_mps / (2 * f.decel_mps2) + f.speed_mps / (2 * f.accel_mps2)

    @property
    def start_cells(self) -> tuple[Cell, ...]:
        """The depot cell of each AGV."""
        return tuple(self.depots[d] for d in self.start_depots)

    @property
    def shift_s(self) -> float:
        return self.shift.hours * 3600.0

    @property
    def warmup_s(self) -> float:
        return self.shift.warmup_h * 3600.0

    def report_inputs(self) -> dict:
        """What :func:`reports.write_report` draws on: the map, the sites and the charging
        thresholds (``agv-des run`` and the sweep's runs pass the same)."""
        return dict(blocked=self.grid.blocked, pitch_m=self.grid.pitch,
                    stations=dict(self.stations), depots={**self.depots, **self.waiting},
                    chargers={n: tuple(map(tuple, c.cells)) for n, c in self.chargers.items()},
                    charge_below_pct=self.policy.charge_below_pct,
                    resume_above_pct=self.policy.resume_above_pct,
                    idle_charge_below_pct=self.policy.idle_charge_below_pct)

    # -- what-ifs ---------------------------------------------------------------------
    def with_overrides(self, *, seed: int | None = None, hours: float | None = None,
                       planner: str | None = None, fleet_count: int | None = None,
                       gui: bool | None = None,
                       params: Mapping[str, object] | Iterable[str] | None = None) -> "Scenario":
        """A new, fully re-validated scenario with some values replaced.

        ``params`` maps dotted keys (``fleet.speed_mps``, ``tasks.flow[0].rate_per_h``) to
        values; a string value is read as a TOML value (``1.2``, ``true``, ``[40, 50]``,
        ``{low = 20, high = 60}``), or taken as a plain string when it is not one
        (``fcfs``). An iterable of ``"KEY=VALUE"`` strings works too. Errors name the key and
        say the value came from an override.
        """
        items: list[tuple[str, object]] = []
        for key, value in (("scenario.seed", seed), ("shift.hours", hours),
                           ("planner.name", planner), ("fleet.count", fleet_count),
                           ("sumo.gui", gui)):
            if value is not None:
                items.append((key, value))
        if self._state is None or self._state.rebuild is None:
            raise AgvDesError("with_overrides: this scenario was not built by load_scenario")
        return self._state.rebuild(self, items, params)


# ----------------------------------------------------------------------------------------
# hash
# ----------------------------------------------------------------------------------------
def _plain(obj: object) -> object:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, Mapping):
        return [[k, _plain(v)] for k, v in obj.items()]
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _hashed(spec, *later: str, defaults: Mapping[str, object] | None = None) -> object:
    """``spec``'s hashed values without the keys in ``later`` while they are unset (``None``,
    0, empty), nor those of ``defaults`` while they have that value: keys added after the
    hash existed, so scenarios that do not use them keep the hashes they had before
    (``shift.start`` names the clock times of the report's files; ``shift.breaks_h``,
    ``policy.idle_charge_below_pct`` and ``look_ahead``, ``chargers.<name>.dock_s``,
    ``swap_s`` and ``spares``, and ``stations.<name>.charge_kw`` change the runs; the
    package's version tells runs of one scenario by different code apart)."""
    doc = _plain(spec)
    for key in later:
        if not doc.get(key):  # type: ignore[union-attr]
            doc.pop(key, None)  # type: ignore[union-attr]
    for key, value in (defaults or {}).items():
        if doc.get(key) == value:  # type: ignore[union-attr]
            doc.pop(key, None)  # type: ignore[union-attr]
    return doc


def _content_hash(s: Scenario) -> str:
    blocked = np.ascontiguousarray(s.grid.blocked, dtype=bool)
    doc = {
        "format": HASH_FORMAT,
        "grid": [s.grid.width, s.grid.height, hashlib.sha256(np.packbits(blocked)).hexdigest()],
        "layout": {"pitch_m": s.layout.pitch_m, "connectivity": s.layout.connectivity},
        "stations": _plain(s.stations),
        "chargers": [[n, _hashed(c, "dock_s", "swap_s", "spares")] for n, c in s.chargers.items()],
        "depots": _plain(s.depots), "start_depots": list(s.start_depots),
        "station_queues": _plain(s.station_queues), "waiting": _plain(s.waiting),
        "fleet": _plain(s.fleet),
        "tasks": [[k, _plain(getattr(s.tasks, k))] for k in
                  ("load_s", "unload_s", "flows", "due_s", "schedule")],
        "policy": _hashed(s.policy, "idle_charge_below_pct", defaults={"look_ahead": True}),
        "planner": _plain(s.planner),
        "shift": _hashed(s.shift, "start", "breaks_h"),
        "sumo": {"step_s": s.sumo.step_s}, "breakdowns": _plain(s.breakdowns),
        "execution": _plain(s.execution),
    }
    if s.station_times:  # (absent when empty, as the groups: older scenarios keep their hashes)
        doc["station_times"] = [[n, _hashed(v, "charge_kw")] for n, v in s.station_times.items()]
    if s.groups:
        doc["groups"] = _plain(s.groups)
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()
