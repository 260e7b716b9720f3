"""Scenario files: the TOML format of ``scenarios/README.md``, validated and frozen.

:func:`load_scenario` reads a scenario file; :func:`parse_scenario` parses scenario text and
reads the files it references (map, sites, schedule). Both return a :class:`Scenario` whose
parts are frozen dataclasses validated in ``__post_init__``. Anything wrong raises
:class:`~agv_des.errors.ScenarioError` naming the file, the line and the dotted key, with what
was expected and what was found, e.g.::

    scenarios/x.toml:12: fleet.count: expected a positive integer, got -3

A map with a broken header or ragged rows raises :class:`planner.errors.MapFormatError`
(``file:line: ...``) unchanged.

Paper symbols: ``fleet.length_m`` is l, ``fleet.buffer_m`` is r and ``fleet.speed_mps`` is v of
Eq. 2, dt = (l + r) / v; :attr:`Scenario.step_s` is the planner's time step pitch / v and
:attr:`Scenario.dt_steps` = ceil(dt / step) the safety interval in planner steps.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import difflib
import hashlib
import io
import json
import math
import numbers
import os
import re
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from agv_des._tomlpos import KeyPath, TomlPositions, dotted, parse_dotted
from agv_des.errors import AgvDesError, ScenarioError, UsageError
from planner.distance import distance_field
from planner.grid import Cell, Grid, parse_map

__all__ = [
    "BreakdownSpec",
    "ChargerSpec",
    "FleetSpec",
    "FlowSpec",
    "FrozenMap",
    "InvalidField",
    "LayoutSpec",
    "PlannerSpec",
    "PolicySpec",
    "Scenario",
    "ScheduledTask",
    "ShiftSpec",
    "SumoSpec",
    "TaskSpec",
    "UniformSoc",
    "DISPATCH_RULES",
    "PARK_RULES",
    "PLANNERS",
    "load_scenario",
    "parse_param",
    "parse_scenario",
    "schema_keys",
]

#: Margin of the pitch rule (m): see the ``layout.pitch_m`` check in :func:`_build`.
MIN_PITCH_MARGIN_M = 0.05

DISPATCH_RULES = ("nearest", "fcfs", "battery")
PARK_RULES = ("depot",)
PLANNERS = ("pp-iac", "pp-sipp")
#: Names of stations, chargers and depots (they appear in CSV files and SUMO ids).
NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}\Z")
_SCENARIO_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}\Z")
#: Bumped when the meaning of the hashed content changes.
HASH_FORMAT = 1

K = TypeVar("K")
V = TypeVar("V")
S = TypeVar("S", bound="_Spec")


# ----------------------------------------------------------------------------------------
# errors of directly built specs
# ----------------------------------------------------------------------------------------
class InvalidField(AgvDesError, ValueError):
    """A spec field is invalid. ``path`` is the key path inside the spec, ``reason`` says why.

    Raised by the ``__post_init__`` of the spec dataclasses; the loader turns it into a
    :class:`ScenarioError` with file, line and the full dotted key.
    """

    def __init__(self, path: Iterable[str | int], reason: str, *, owner: str | None = None) -> None:
        self.path: KeyPath = tuple(path)
        self.reason = reason
        self.owner = owner
        super().__init__(reason)

    def within(self, *prefix: str | int, owner: str | None = None) -> "InvalidField":
        return InvalidField(prefix + self.path, self.reason, owner=owner or self.owner)

    def __str__(self) -> str:
        where = dotted(self.path)
        head = ".".join(p for p in (self.owner, where) if p)
        return f"{head}: {self.reason}" if head else self.reason


def _show(value: object) -> str:
    """A value as a message shows it: TOML-like and short."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, str):
        text = json.dumps(value, ensure_ascii=False)
        return text if len(text) <= 42 else text[:38] + '..."'
    if isinstance(value, numbers.Integral):
        return str(int(value)) if int(value).bit_length() < 100 else "a very large integer"
    if isinstance(value, numbers.Real):
        v = float(value)
        if math.isfinite(v):
            return repr(v)
        return "nan" if v != v else ("inf" if v > 0 else "-inf")
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        items = [_show(v) for v in value[:4]]
        text = "[" + ", ".join(items) + (", ...]" if len(value) > 4 else "]")
        return text if len(text) <= 60 else f"an array of {len(value)} values"
    if hasattr(value, "isoformat"):
        return f"a date/time {value.isoformat()}"  # type: ignore[union-attr]
    if value is None:
        return "nothing"
    return f"a {type(value).__name__}"


def _show_cell(cell: Cell) -> str:
    return f"[{cell[0]}, {cell[1]}]"


def _closest(word: str, options: Iterable[str]) -> str | None:
    found = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return found[0] if found else None


def _unknown_key(key: str, known: Iterable[str], what: str = "key") -> str:
    known = list(known)
    close = _closest(key, known)
    if close is not None:
        return f"unknown {what} (did you mean {close}?)"
    return f"unknown {what} (expected one of {', '.join(known)})"


def _unknown_name(kind: str, name: object, known: Iterable[str], where: str) -> str:
    known = list(known)
    if isinstance(name, str):
        close = _closest(name, known)
        hint = f"did you mean {close}?" if close else f"{kind}s: {', '.join(known[:12])}"
        return f"expected a {kind} of {where}, got {_show(name)} ({hint})"
    return f"expected a {kind} name, got {_show(name)}"


# ----------------------------------------------------------------------------------------
# value checks: callables value -> normalised value, raising InvalidField(())
# ----------------------------------------------------------------------------------------
class _Check:
    expect = "a value"

    def fail(self, value: object) -> InvalidField:
        return InvalidField((), f"expected {self.expect}, got {_show(value)}")

    def __call__(self, value: object) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


class _Int(_Check):
    def __init__(self, lo: int | None = None, hi: int | None = None) -> None:
        self.lo, self.hi = lo, hi
        if hi is None:
            names = {None: "an integer", 0: "a non-negative integer", 1: "a positive integer"}
            self.expect = names.get(lo, f"an integer of at least {lo}")
        else:
            self.expect = f"an integer from {lo} to {hi}"

    def __call__(self, value: object) -> int:
        if not _is_int(value):
            raise self.fail(value)
        v = int(value)  # type: ignore[arg-type]
        if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            raise self.fail(value)
        return v


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


class _Num(_Check):
    """A finite real number within bounds; ints become floats."""

    def __init__(self, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 hi_open: bool = False, unit: str = "") -> None:
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open
        if hi is None:
            if lo == 0:
                desc = "a positive number" if lo_open else "a non-negative number"
            elif lo is None:
                desc = "a number"
            else:
                desc = f"a number {'above' if lo_open else 'of at least'} {_fmt(lo)}"
        elif lo_open or hi_open:
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            desc = f"a number in {left}{_fmt(lo)}, {_fmt(hi)}{right}"  # type: ignore[arg-type]
        else:
            desc = f"a number from {_fmt(lo)} to {_fmt(hi)}"  # type: ignore[arg-type]
        self.expect = f"{desc} ({unit})" if unit else desc

    def __call__(self, value: object) -> float:
        if not _is_real(value):
            raise self.fail(value)
        v = float(value)  # type: ignore[arg-type]
        if not math.isfinite(v):
            raise self.fail(value)
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            raise self.fail(value)
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            raise self.fail(value)
        return v


class _Bool(_Check):
    expect = "true or false"

    def __call__(self, value: object) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise self.fail(value)
        return bool(value)


class _Str(_Check):
    def __init__(self, expect: str = "a string", pattern: re.Pattern[str] | None = None,
                 nonempty: bool = False) -> None:
        self.expect, self.pattern, self.nonempty = expect, pattern, nonempty

    def __call__(self, value: object) -> str:
        if not isinstance(value, str) or (self.nonempty and not value.strip()) or \
                (self.pattern is not None and not self.pattern.match(value)):
            raise self.fail(value)
        return value


class _Path(_Str):
    def __init__(self, what: str) -> None:
        super().__init__(f"a path to {what}, relative to the scenario file", nonempty=True)

    def __call__(self, value: object) -> str:
        text = super().__call__(value)
        if "\0" in text:
            raise self.fail(value)
        return text


class _Choice(_Check):
    def __init__(self, options: tuple[str, ...]) -> None:
        self.options = options
        self.expect = "one of " + ", ".join(json.dumps(o) for o in options)

    def __call__(self, value: object) -> str:
        if value not in self.options or not isinstance(value, str):
            raise self.fail(value)
        return value


class _Optional(_Check):
    def __init__(self, inner: _Check) -> None:
        self.inner = inner
        self.expect = inner.expect

    def __call__(self, value: object) -> Any:
        return None if value is None else self.inner(value)


class _CellCheck(_Check):
    expect = "a cell [x, y] of two non-negative integers"

    def __call__(self, value: object) -> Cell:
        if not isinstance(value, (list, tuple)) or len(value) != 2 or \
                not all(_is_int(v) and int(v) >= 0 for v in value):
            raise self.fail(value)
        return (int(value[0]), int(value[1]))


class _Cells(_Check):
    expect = "a non-empty array of cells [[x, y], ...], one per charging point"

    def __call__(self, value: object) -> tuple[Cell, ...]:
        if not isinstance(value, (list, tuple)) or not value:
            raise self.fail(value)
        out: list[Cell] = []
        for i, item in enumerate(value):
            try:
                cell = _CELL(item)
            except InvalidField as exc:
                raise exc.within(i) from None
            if cell in out:
                raise InvalidField((i,), f"expected distinct cells, got {_show_cell(cell)} twice")
            out.append(cell)
        return tuple(out)


class _Names(_Check):
    expect = "a non-empty array of distinct depot names"

    def __call__(self, value: object) -> tuple[str, ...]:
        if not isinstance(value, (list, tuple)) or not value:
            raise self.fail(value)
        out: list[str] = []
        for i, item in enumerate(value):
            if not isinstance(item, str) or not NAME_RE.match(item):
                raise InvalidField((i,), f"expected a depot name, got {_show(item)}")
            if item in out:
                raise InvalidField((i,), f"expected distinct depot names, got {_show(item)} twice")
            out.append(item)
        return tuple(out)


class _SpecList(_Check):
    def __init__(self, cls: type["_Spec"], expect: str) -> None:
        self.cls, self.expect = cls, expect

    def __call__(self, value: object) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise self.fail(value)
        out = []
        for i, item in enumerate(value):
            try:
                out.append(item if isinstance(item, self.cls) else _from_mapping(self.cls, item))
            except InvalidField as exc:
                raise exc.within(i) from None
        return tuple(out)


_CELL = _CellCheck()
_PCT = _Num(0, 100, unit="%")


def _f(check: _Check, default: Any = MISSING, *, key: str | None = None, toml: bool = True) -> Any:
    """A spec field: its check, TOML key (default: the field name) and default."""
    meta = {"check": check, "key": key, "toml": toml}
    if default is MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("key") or f.name


class _Spec:
    """Base of the spec dataclasses: every field with a check is validated and normalised."""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            check = f.metadata.get("check")
            if check is None:
                continue
            try:
                value = check(getattr(self, f.name))
            except InvalidField as exc:
                raise exc.within(_key(f), owner=type(self).__name__) from None
            object.__setattr__(self, f.name, value)
        self._validate()

    def _validate(self) -> None:
        """Checks between fields; raise :meth:`_bad`."""

    def _bad(self, key: str, reason: str) -> InvalidField:
        return InvalidField((key,), reason, owner=type(self).__name__)

    @classmethod
    def toml_fields(cls) -> dict[str, dataclasses.Field]:
        """TOML key -> field, in declaration order."""
        return {_key(f): f for f in fields(cls) if f.metadata.get("toml")}  # type: ignore[arg-type]


def _from_mapping(cls: type[S], table: object, extra: Mapping[str, Any] | None = None) -> S:
    """Build ``cls`` from a TOML table; unknown and missing keys raise :class:`InvalidField`."""
    if not isinstance(table, Mapping):
        raise InvalidField((), f"expected a table, got {_show(table)}")
    known = cls.toml_fields()
    for k in table:
        if k not in known:
            raise InvalidField((k,), _unknown_key(k, known))
    kwargs: dict[str, Any] = dict(extra or {})
    for k, f in known.items():
        if k in table:
            kwargs[f.name] = table[k]
        elif f.default is MISSING and f.default_factory is MISSING:
            raise InvalidField((k,), f"missing: expected {f.metadata['check'].expect}")
    try:
        return cls(**kwargs)
    except InvalidField as exc:
        raise InvalidField(exc.path, exc.reason) from None


class FrozenMap(Mapping[K, V]):
    """A read-only, ordered, picklable mapping (names -> cells or specs, in file order)."""

    __slots__ = ("_d",)

    def __init__(self, items: Mapping[K, V] | Iterable[tuple[K, V]] = ()) -> None:
        self._d: dict[K, V] = dict(items)

    def __getitem__(self, key: K) -> V:
        return self._d[key]

    def __iter__(self) -> Iterator[K]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"FrozenMap({self._d!r})"


# ----------------------------------------------------------------------------------------
# the specs, one per TOML table
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Meta(_Spec):
    """``[scenario]``."""

    name: str | None = _f(_Optional(_Str("a name of letters, digits, '_', '-' and '.' (at most "
                                         "64, starting with a letter or digit)",
                                         _SCENARIO_NAME_RE)), None)
    seed: int = _f(_Int(0, 2**63 - 1), 0)
    description: str = _f(_Str(), "")


class _Connectivity(_Check):
    expect = "4 or 8"

    def __call__(self, value: object) -> int:
        if not _is_int(value) or int(value) not in (4, 8):  # type: ignore[arg-type]
            raise self.fail(value)
        return int(value)  # type: ignore[arg-type]


@dataclass(frozen=True)
class LayoutSpec(_Spec):
    """``[layout]``: the map, its sites file, the cell pitch and the move rule."""

    map: str = _f(_Path("a MovingAI .map file"))
    sites: str | None = _f(_Optional(_Path("a sites .toml file")), None)
    pitch_m: float = _f(_Num(0, 100, lo_open=True, unit="m"), 1.6)
    connectivity: int = _f(_Connectivity(), 4)


@dataclass(frozen=True)
class ChargerSpec(_Spec):
    """A charger: one cell per charging point, its power and efficiency.

    Charging power is ``power_kw`` up to ``taper_above_pct`` of SoC, then falls linearly to
    0 at 100 %; ``efficiency`` is the share of grid energy that reaches the battery.
    """

    name: str = _f(_Str("a charger name", NAME_RE), toml=False)
    cells: tuple[Cell, ...] = _f(_Cells())
    power_kw: float = _f(_Num(0, 1000, lo_open=True, unit="kW"), 0.6)
    efficiency: float = _f(_Num(0, 1, lo_open=True), 0.92)
    taper_above_pct: float = _f(_PCT, 80.0)

    @property
    def points(self) -> int:
        """Number of charging points (one AGV each)."""
        return len(self.cells)


@dataclass(frozen=True)
class UniformSoc(_Spec):
    """Initial SoC drawn per AGV, uniformly in [low, high] %, by the simulation's seeded RNG."""

    low: float = _f(_PCT)
    high: float = _f(_PCT)

    def _validate(self) -> None:
        if self.high < self.low:
            raise self._bad("high", f"expected at least low ({_fmt(self.low)} %), "
                                    f"got {_fmt(self.high)}")


class _Soc(_Check):
    expect = "a percentage from 0 to 100, an array of them (one per AGV) or a table {low, high}"

    def __call__(self, value: object) -> float | tuple[float, ...] | UniformSoc:
        if isinstance(value, UniformSoc):
            return value
        if isinstance(value, Mapping):
            return _from_mapping(UniformSoc, value)
        if isinstance(value, (list, tuple)):
            if not value:
                raise self.fail(value)
            out = []
            for i, v in enumerate(value):
                try:
                    out.append(_PCT(v))
                except InvalidField as exc:
                    raise exc.within(i) from None
            return tuple(out)
        if not _is_real(value):
            raise self.fail(value)
        return _PCT(value)


@dataclass(frozen=True)
class FleetSpec(_Spec):
    """``[fleet]``: how many AGVs, their batteries, bodies, kinematics and consumption.

    ``length_m`` is l and ``buffer_m`` is r of Eq. 2; ``speed_mps`` is v. In a loaded
    :class:`Scenario`, ``depots`` is resolved: exactly ``count`` names, the depot of each AGV.
    """

    count: int = _f(_Int(1))
    initial_soc_pct: float | tuple[float, ...] | UniformSoc = _f(_Soc(), 100.0)
    capacity_wh: float = _f(_Num(0, 1e6, lo_open=True, unit="Wh"), 960.0)
    speed_mps: float = _f(_Num(0, 10, lo_open=True, unit="m/s"), 1.0)
    length_m: float = _f(_Num(0, 20, lo_open=True, unit="m"), 1.0)
    width_m: float = _f(_Num(0, 10, lo_open=True, unit="m"), 0.7)
    buffer_m: float = _f(_Num(0, 20, unit="m"), 0.5)
    accel_mps2: float = _f(_Num(0, 20, lo_open=True, unit="m/s^2"), 0.5)
    decel_mps2: float = _f(_Num(0, 20, lo_open=True, unit="m/s^2"), 0.8)
    wh_per_m_empty: float = _f(_Num(0, 100, unit="Wh/m"), 0.025)
    wh_per_m_loaded: float = _f(_Num(0, 100, unit="Wh/m"), 0.04)
    idle_w: float = _f(_Num(0, 1e5, unit="W"), 35.0)
    depots: tuple[str, ...] | None = _f(_Optional(_Names()), None)

    def _validate(self) -> None:
        soc = self.initial_soc_pct
        if isinstance(soc, tuple) and len(soc) != self.count:
            raise self._bad("initial_soc_pct", f"expected {self.count} numbers (one per AGV, "
                                               f"fleet.count = {self.count}), got {len(soc)}")
        if self.wh_per_m_loaded < self.wh_per_m_empty:
            raise self._bad("wh_per_m_loaded", f"expected at least wh_per_m_empty "
                                               f"({_fmt(self.wh_per_m_empty)} Wh/m), got "
                                               f"{_fmt(self.wh_per_m_loaded)}")

    def initial_socs(self, rng: np.random.Generator | None = None) -> tuple[float, ...]:
        """SoC in % of each AGV at the start; a :class:`UniformSoc` draws from ``rng``."""
        soc = self.initial_soc_pct
        if isinstance(soc, UniformSoc):
            if rng is None:
                raise TypeError("initial_socs: a uniform initial SoC needs the simulation's rng")
            return tuple(float(v) for v in rng.uniform(soc.low, soc.high, size=self.count))
        if isinstance(soc, tuple):
            return soc
        return (soc,) * self.count


@dataclass(frozen=True)
class FlowSpec(_Spec):
    """``[[tasks.flow]]``: Poisson task arrivals from station ``from_`` to station ``to``."""

    from_: str = _f(_Str("a station name", NAME_RE), key="from")
    to: str = _f(_Str("a station name", NAME_RE))
    rate_per_h: float = _f(_Num(0, 10000, lo_open=True, unit="tasks per hour"))
    priority: int = _f(_Int(0, 100), 0)

    def _validate(self) -> None:
        if self.to == self.from_:
            raise self._bad("to", f"expected a station other than from ({self.from_}), "
                                  f"got {_show(self.to)}")

    @property
    def origin(self) -> str:
        """Alias of ``from_``."""
        return self.from_

    @property
    def destination(self) -> str:
        """Alias of ``to``."""
        return self.to


@dataclass(frozen=True)
class ScheduledTask(_Spec):
    """One row of a schedule CSV: a task from ``from_`` to ``to`` created at ``time_s``."""

    time_s: float = _f(_Num(0, unit="s"), toml=False)
    from_: str = _f(_Str("a station name", NAME_RE), key="from", toml=False)
    to: str = _f(_Str("a station name", NAME_RE), toml=False)
    priority: int = _f(_Int(0, 100), 0, toml=False)

    origin = FlowSpec.origin
    destination = FlowSpec.destination


@dataclass(frozen=True)
class TaskSpec(_Spec):
    """``[tasks]``: handling times and either Poisson ``flows`` or a schedule CSV.

    ``schedule_file`` is the CSV path as written (TOML key ``schedule``); the loader puts its
    checked rows in ``schedule``, in time order. With flows, ``schedule`` is empty.
    """

    load_s: float = _f(_Num(0, 86400, unit="s"), 20.0)
    unload_s: float = _f(_Num(0, 86400, unit="s"), 20.0)
    flows: tuple[FlowSpec, ...] = _f(_SpecList(FlowSpec, "an array of tables [[tasks.flow]]"), (),
                                     key="flow")
    schedule_file: str | None = _f(_Optional(_Path("a CSV file with columns time_s,from,to")),
                                   None, key="schedule")
    due_s: float | None = _f(_Optional(_Num(0, 1e7, lo_open=True, unit="s")), None)
    schedule: tuple[ScheduledTask, ...] = _f(_SpecList(ScheduledTask, "scheduled tasks"), (),
                                             toml=False)

    def _validate(self) -> None:
        if self.flows and (self.schedule_file is not None or self.schedule):
            raise self._bad("schedule", "expected either [[tasks.flow]] or schedule, got both")
        if not self.flows and self.schedule_file is None and not self.schedule:
            raise InvalidField((), "expected [[tasks.flow]] tables or schedule = \"file.csv\", "
                                   "found neither", owner=type(self).__name__)
        seen: dict[tuple[str, str], int] = {}
        for i, flow in enumerate(self.flows):
            pair = (flow.from_, flow.to)
            if pair in seen:
                raise InvalidField(("flow", i), f"duplicate flow {flow.from_} -> {flow.to} (also "
                                                f"tasks.flow[{seen[pair]}]); add up the rates",
                                   owner=type(self).__name__)
            seen[pair] = i

    @property
    def kind(self) -> str:
        """``"poisson"`` or ``"schedule"``."""
        return "poisson" if self.flows else "schedule"


class _AgvNumbers(_Check):
    expect = "an array of distinct AGV numbers (1 is the first AGV)"

    def __call__(self, value: object) -> tuple[int, ...]:
        if not isinstance(value, (list, tuple)):
            raise self.fail(value)
        out: list[int] = []
        for i, v in enumerate(value):
            if not _is_int(v) or int(v) < 1:  # type: ignore[arg-type]
                raise InvalidField((i,), f"expected an AGV number of at least 1, got {_show(v)}")
            if int(v) in out:  # type: ignore[arg-type]
                raise InvalidField((i,), f"expected distinct AGV numbers, got {int(v)} twice")
            out.append(int(v))  # type: ignore[arg-type]
        return tuple(out)


@dataclass(frozen=True)
class PolicySpec(_Spec):
    """``[policy]``: dispatch rule, charging thresholds, task reserve, parking, urgent AGVs.

    ``urgent_agvs`` (1-based AGV numbers) are always planned first, ahead of the battery
    order (the explicit override of Section 4.2).
    """

    dispatch: str = _f(_Choice(DISPATCH_RULES), "nearest")
    charge_below_pct: float = _f(_Num(0, 100, hi_open=True, unit="%"), 20.0)
    resume_above_pct: float = _f(_Num(0, 100, lo_open=True, hi_open=True, unit="%"), 80.0)
    reserve_pct: float = _f(_Num(0, 100, hi_open=True, unit="%"), 10.0)
    park: str = _f(_Choice(PARK_RULES), "depot")
    urgent_agvs: tuple[int, ...] = _f(_AgvNumbers(), ())

    def _validate(self) -> None:
        if self.resume_above_pct <= self.charge_below_pct:
            raise self._bad("resume_above_pct", f"expected more than charge_below_pct "
                                                f"({_fmt(self.charge_below_pct)} %), got "
                                                f"{_fmt(self.resume_above_pct)}")
        if self.reserve_pct >= self.resume_above_pct:
            raise self._bad("reserve_pct", f"expected less than resume_above_pct "
                                           f"({_fmt(self.resume_above_pct)} %), got "
                                           f"{_fmt(self.reserve_pct)}")


@dataclass(frozen=True)
class PlannerSpec(_Spec):
    """``[planner]``: prioritized planning over IAC (``pp-iac``) or SIPP (``pp-sipp``).

    ``ants`` m, ``iterations`` K, ``alpha`` (pheromone weight), ``beta`` (heuristic weight)
    and ``rho`` (evaporation) are the colony's (Eq. 7-10); ``max_attempts`` bounds the
    re-plans of pp-iac's conflict loop (Section 2.2): these five only matter for pp-iac.
    ``restarts`` bounds the retries of a failed batch with another priority order
    (``planner.prioritized.prioritized_plan``). ``seed_offset`` picks the planner's random
    stream independently of the task stream.
    """

    name: str = _f(_Choice(PLANNERS), "pp-iac")
    ants: int = _f(_Int(1, 10000), 20)
    iterations: int = _f(_Int(1, 100000), 30)
    alpha: float = _f(_Num(0, 100), 1.0)
    beta: float = _f(_Num(0, 100), 7.0)
    rho: float = _f(_Num(0, 1, lo_open=True, hi_open=True), 0.3)
    max_attempts: int = _f(_Int(1, 1000), 5)
    restarts: int = _f(_Int(0, 1000), 2)
    seed_offset: int = _f(_Int(0, 2**32 - 1), 0)

    def options(self, name: str | None = None) -> dict[str, object]:
        """Keyword options of ``prioritized_plan`` for planner ``name`` (default ``self.name``).

        ``restarts`` for both planners; the colony options (ants, iterations, alpha, beta,
        rho) and ``attempts`` (``max_attempts``: conflict-resolution rounds of
        :func:`planner.pp_iac.pp_iac`) for pp-iac only.
        """
        name = self.name if name is None else name
        out: dict[str, object] = {"restarts": self.restarts}
        if name == "pp-iac":
            out.update(ants=self.ants, iterations=self.iterations, alpha=self.alpha,
                       beta=self.beta, rho=self.rho, attempts=self.max_attempts)
        return out


@dataclass(frozen=True)
class ShiftSpec(_Spec):
    """``[shift]``: simulated hours (fractional allowed) and the warm-up not counted in KPIs."""

    hours: float = _f(_Num(0, 720, lo_open=True, unit="h"), 8.0)
    warmup_h: float = _f(_Num(0, 720, unit="h"), 0.0)

    def _validate(self) -> None:
        if self.warmup_h >= self.hours:
            raise self._bad("warmup_h", f"expected less than hours ({_fmt(self.hours)} h), "
                                        f"got {_fmt(self.warmup_h)}")


@dataclass(frozen=True)
class SumoSpec(_Spec):
    """``[sumo]``: SUMO's step length and whether to open sumo-gui."""

    step_s: float = _f(_Num(0, 1, lo_open=True, unit="s"), 0.1)
    gui: bool = _f(_Bool(), False)


@dataclass(frozen=True)
class BreakdownSpec(_Spec):
    """``[breakdowns]``: per-AGV failures every ``mtbf_h`` on average, repairs ``mttr_min``."""

    mtbf_h: float = _f(_Num(0, 1e6, lo_open=True, unit="h"))
    mttr_min: float = _f(_Num(0, 1e6, lo_open=True, unit="min"))


#: TOML table -> spec class, in validation order. ``chargers`` is name -> ChargerSpec keys.
_TABLES: dict[str, type[_Spec] | None] = {
    "scenario": _Meta, "layout": LayoutSpec, "fleet": FleetSpec, "tasks": TaskSpec,
    "policy": PolicySpec, "planner": PlannerSpec, "shift": ShiftSpec, "sumo": SumoSpec,
    "breakdowns": BreakdownSpec, "chargers": None,
}
_SITE_TABLES = ("stations", "chargers", "depots")


def schema_keys() -> list[str]:
    """Every dotted key of the scenario format (``chargers.<name>`` for charger keys)."""
    out = []
    for table, cls in _TABLES.items():
        if cls is None:
            out += [f"chargers.<name>.{k}" for k in ChargerSpec.toml_fields()]
            continue
        for k, f in cls.toml_fields().items():
            out.append(f"{table}.{k}")
            if cls is FleetSpec and k == "initial_soc_pct":
                out += [f"fleet.initial_soc_pct.{s}" for s in UniformSoc.toml_fields()]
            if cls is TaskSpec and k == "flow":
                out += [f"tasks.flow.{s}" for s in FlowSpec.toml_fields()]
    return out


# ----------------------------------------------------------------------------------------
# the scenario
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _State:
    """What :meth:`Scenario.with_overrides` needs to rebuild: the document and file texts."""

    raw: dict
    positions: TomlPositions
    base_dir: str
    files: dict
    overridden: frozenset


@dataclass(frozen=True, eq=False, repr=False)
class Scenario:
    """A validated scenario. Build it with :func:`load_scenario` or :func:`parse_scenario`.

    Mappings are in file order: ``stations`` and ``depots`` map names to cells, ``chargers``
    names to :class:`ChargerSpec`. AGV ``i`` (0-based) starts at depot ``start_depots[i]``.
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
    start_depots: tuple[str, ...]
    content_hash: str = ""
    _state: _State | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("stations", "chargers", "depots"):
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
    def start_cells(self) -> tuple[Cell, ...]:
        """The depot cell of each AGV."""
        return tuple(self.depots[d] for d in self.start_depots)

    @property
    def shift_s(self) -> float:
        return self.shift.hours * 3600.0

    @property
    def warmup_s(self) -> float:
        return self.shift.warmup_h * 3600.0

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
        items += _param_items(params)
        return _rebuild(self, items)


# ----------------------------------------------------------------------------------------
# sources: where a value came from, for messages
# ----------------------------------------------------------------------------------------
class _Source:
    """A TOML file being validated: its display path, key positions and overridden keys."""

    def __init__(self, path: str, positions: TomlPositions,
                 overridden: frozenset = frozenset()) -> None:
        self.path = path
        self.positions = positions
        self.overridden = overridden

    def error(self, key: KeyPath, message: str) -> ScenarioError:
        if any(key[:len(p)] == p for p in self.overridden):
            return ScenarioError(self.path, f"{message} (from an override)",
                                 key=dotted(key) or None)
        return ScenarioError(self.path, message, key=dotted(key) or None,
                             line=self.positions.line(key))

    def where(self, key: KeyPath) -> str:
        line = self.positions.line(key)
        return f"{self.path}:{line}" if line is not None else self.path


def _parse_toml(text: str, path: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)\s*$", msg)
        line = None
        if m:
            line = int(m.group(1))
            msg = msg[:m.start()] + f" (column {m.group(2)})"
        elif msg.endswith("(at end of document)"):
            line = max(1, text.count("\n") + (0 if text.endswith("\n") else 1))
            msg = msg[:-len("(at end of document)")].rstrip() + " (at end of file)"
        msg = msg[:1].lower() + msg[1:]
        raise ScenarioError(path, f"invalid TOML: {msg}", line=line) from None
    except RecursionError:
        raise ScenarioError(path, "invalid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise ScenarioError(path, f"invalid TOML: {exc}") from None


def _join(base_dir: str, rel: str) -> str:
    return os.path.normpath(os.path.join(base_dir, rel)) if base_dir else os.path.normpath(rel)


class _FileProblem(Exception):
    """A referenced file cannot be read; ``short`` says why without naming it."""

    def __init__(self, path: str, short: str) -> None:
        self.short = short
        super().__init__(f"{short}: {path}" if short == "file not found" else f"{path}: {short}")


def _read_text(files: dict, path: str) -> str:
    if path in files:
        return files[path]
    try:
        with open(path, encoding="utf-8-sig") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise _FileProblem(path, "file not found") from None
    except IsADirectoryError:
        raise _FileProblem(path, "expected a file, got a directory") from None
    except UnicodeDecodeError:
        raise _FileProblem(path, "not UTF-8 text") from None
    except (OSError, ValueError) as exc:
        raise _FileProblem(path, f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    files[path] = text
    return text


# ----------------------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------------------
def load_scenario(path: str | os.PathLike[str], *,
                  overrides: Mapping[str, object] | Iterable[str] | None = None) -> Scenario:
    """Read, validate and freeze the scenario file at ``path``.

    ``overrides`` are applied before validation, as ``params`` of
    :meth:`Scenario.with_overrides`.
    """
    path = os.fspath(path)
    try:
        text = _read_text({}, path)
    except _FileProblem as exc:
        raise ScenarioError(path, exc.short) from None
    return parse_scenario(text, path=path, overrides=overrides)


def parse_scenario(text: str, *, path: str | os.PathLike[str] = "<scenario>",
                   base_dir: str | os.PathLike[str] | None = None,
                   overrides: Mapping[str, object] | Iterable[str] | None = None) -> Scenario:
    """Validate scenario ``text``; ``path`` names it in messages, files resolve in ``base_dir``.

    ``base_dir`` defaults to the directory of ``path``. The map, sites and schedule files it
    references are read from disk.
    """
    path = os.fspath(path)
    base = os.fspath(base_dir) if base_dir is not None else os.path.dirname(path)
    raw = _parse_toml(text, path)
    state = _State(raw=raw, positions=TomlPositions(text), base_dir=base, files={},
                   overridden=frozenset())
    items = _param_items(overrides)
    if items:
        state = _with_items(state, path, items)
    return _build(path, state)


def parse_param(text: str) -> tuple[str, str]:
    """``"fleet.speed_mps=1.2"`` -> ``("fleet.speed_mps", "1.2")`` (for ``--param``)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"expected KEY=VALUE (e.g. fleet.speed_mps=1.2), got {text!r}")
    return key.strip(), value.strip()


def _param_items(params: Mapping[str, object] | Iterable[str] | None) -> list[tuple[str, object]]:
    if params is None:
        return []
    if isinstance(params, Mapping):
        return list(params.items())
    if isinstance(params, str):
        return [parse_param(params)]
    return [parse_param(p) for p in params]


def _param_value(value: object) -> object:
    if not isinstance(value, str):
        return value
    if "\n" in value or "\r" in value:
        return value
    try:
        doc = tomllib.loads(f"v = {value}")
    except (ValueError, RecursionError):
        return value
    return doc["v"] if list(doc) == ["v"] else value


def _with_items(state: _State, path: str, items: list[tuple[str, object]]) -> _State:
    raw = copy.deepcopy(state.raw)
    overridden = set(state.overridden)
    src = _Source(path, state.positions, frozenset())
    for key, value in items:
        keypath = parse_dotted(key) if isinstance(key, str) else None
        if not keypath:
            raise ScenarioError(path, "expected a dotted key like fleet.speed_mps or "
                                      "tasks.flow[0].rate_per_h (from an override)",
                                key=str(key) or "''")
        _set_path(raw, keypath, _param_value(value), src)
        overridden.add(keypath)
    return dataclasses.replace(state, raw=raw, overridden=frozenset(overridden))


def _set_path(raw: dict, keypath: KeyPath, value: object, src: _Source) -> None:
    def fail(k: int, message: str) -> ScenarioError:
        return ScenarioError(src.path, f"{message} (from an override)", key=dotted(keypath[:k]))

    node: Any = raw
    for k, part in enumerate(keypath):
        last = k == len(keypath) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise fail(k, "expected an array here, got a table or a value")
            if not 0 <= part < len(node):
                raise fail(k + 1, f"expected an index below {len(node)} "
                                  f"({dotted(keypath[:k])} has {len(node)} elements), got {part}")
        elif not isinstance(node, dict):
            raise fail(k, f"expected a table here, got {_show(node)}")
        if last:
            node[part] = value
            return
        nxt = keypath[k + 1]
        if isinstance(part, str) and part not in node:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]


def _rebuild(scenario: Scenario, items: list[tuple[str, object]]) -> Scenario:
    old = scenario._state
    if old is None:
        raise AgvDesError("with_overrides: this scenario was not built by load_scenario")
    state = dataclasses.replace(old, files=dict(old.files))
    state = _with_items(state, os.fspath(scenario.path), items)
    return _build(os.fspath(scenario.path), state)


def _table(raw: dict, name: str, src: _Source) -> dict:
    table = raw.get(name, {})
    if not isinstance(table, dict):
        raise src.error((name,), f"expected a table [{name}], got {_show(table)}")
    return table


def _spec(cls: type[S], table: object, key: KeyPath, src: _Source,
          extra: Mapping[str, Any] | None = None) -> S:
    try:
        return _from_mapping(cls, table, extra)
    except InvalidField as exc:
        raise src.error(key + exc.path, exc.reason) from None


def _build(path: str, state: _State) -> Scenario:
    raw = state.raw
    src = _Source(path, state.positions, state.overridden)
    for name in raw:
        if name not in _TABLES:
            raise src.error((name,), _unknown_key(name, _TABLES, "table"))

    # 1. what the scenario file alone can tell
    specs: dict[str, Any] = {}
    for name, cls in _TABLES.items():
        if cls is None or (name == "breakdowns" and name not in raw):
            continue
        specs[name] = _spec(cls, _table(raw, name, src), (name,), src)
    meta: _Meta = specs["scenario"]
    layout: LayoutSpec = specs["layout"]
    fleet: FleetSpec = specs["fleet"]
    tasks: TaskSpec = specs["tasks"]
    own_chargers = _table(raw, "chargers", src)
    for cname, table in own_chargers.items():
        if not isinstance(table, dict):
            raise src.error(("chargers", cname), f"expected a table [chargers.{cname}], "
                                                 f"got {_show(table)}")
        for k in table:
            if k not in ChargerSpec.toml_fields():
                raise src.error(("chargers", cname, k), _unknown_key(k, ChargerSpec.toml_fields()))
    step_s = layout.pitch_m / fleet.speed_mps
    if specs["sumo"].step_s > step_s + 1e-12:
        raise src.error(("sumo", "step_s"), f"expected at most the planner step layout.pitch_m / "
                                            f"fleet.speed_mps = {_fmt(step_s)} s, got "
                                            f"{_fmt(specs['sumo'].step_s)}")
    if fleet.width_m > layout.pitch_m:
        raise src.error(("fleet", "width_m"), f"expected at most layout.pitch_m "
                                              f"({_fmt(layout.pitch_m)} m, one lane), got "
                                              f"{_fmt(fleet.width_m)}")
    # A standing AGV has its front on its cell's node and its body half a length back
    # towards a neighbour cell; an AGV passing that neighbour then keeps pitch - l/2 between
    # centres, which must stay at least l (plus the bridge's 1 cm stop back-off and 4 cm of
    # SUMO's stopping tolerance).
    min_pitch = 1.5 * fleet.length_m + MIN_PITCH_MARGIN_M
    if layout.pitch_m < min_pitch - 1e-12:
        raise src.error(("layout", "pitch_m"),
                        f"expected at least 1.5 x fleet.length_m + {MIN_PITCH_MARGIN_M:g} = "
                        f"{_fmt(round(min_pitch, 9))} m (a standing AGV reaches half its length into "
                        f"the next cell), got {_fmt(layout.pitch_m)}")

    # 2. the map and its sites
    map_path = _join(state.base_dir, layout.map)
    try:
        map_text = _read_text(state.files, map_path)
    except _FileProblem as exc:
        raise src.error(("layout", "map"), str(exc)) from None
    grid = parse_map(map_text, source=map_path, pitch=layout.pitch_m)
    if layout.sites is not None:
        sites_path, sites_key = _join(state.base_dir, layout.sites), ("layout", "sites")
    else:
        sites_path, sites_key = os.path.splitext(map_path)[0] + ".sites.toml", ("layout", "map")
    try:
        sites_text = _read_text(state.files, sites_path)
    except _FileProblem as exc:
        hint = "" if layout.sites is not None else " (the default sites file; set layout.sites)"
        raise src.error(sites_key, f"{exc}{hint}") from None
    sites = _Sites(sites_path, sites_text, src, grid, os.path.basename(map_path),
                   layout.connectivity)
    sites.read(own_chargers)

    # 3. the fleet at its depots, the tasks between stations
    start_depots = _start_depots(fleet, sites, src)
    fleet = dataclasses.replace(fleet, depots=start_depots)
    policy: PolicySpec = specs["policy"]
    for i, n in enumerate(policy.urgent_agvs):
        if n > fleet.count:
            raise src.error(("policy", "urgent_agvs", i), f"expected an AGV number from 1 to "
                                                          f"{fleet.count} (fleet.count), got {n}")
    station_names = list(sites.stations)
    for i, flow in enumerate(tasks.flows):
        for k, name in (("from", flow.from_), ("to", flow.to)):
            if name not in sites.stations:
                raise src.error(("tasks", "flow", i, k),
                                _unknown_name("station", name, station_names, sites_path))
    schedule_path = None
    if tasks.schedule_file is not None:
        schedule_path = _join(state.base_dir, tasks.schedule_file)
        try:
            csv_text = _read_text(state.files, schedule_path)
        except _FileProblem as exc:
            raise src.error(("tasks", "schedule"), str(exc)) from None
        rows = _read_schedule(csv_text, schedule_path, sites.stations, sites_path)
        tasks = dataclasses.replace(tasks, schedule=rows)

    name = meta.name
    if name is None:
        stem = os.path.splitext(os.path.basename(path))[0]
        name = re.sub(r"[^A-Za-z0-9_.-]", "_", stem).lstrip("_.-")[:64] or "scenario"
    return Scenario(
        path=Path(path), name=name, seed=meta.seed, description=meta.description,
        layout=layout, map_path=Path(map_path), sites_path=Path(sites_path), grid=grid,
        stations=sites.stations, chargers=sites.chargers, depots=sites.depots, fleet=fleet,
        tasks=tasks, schedule_path=Path(schedule_path) if schedule_path else None,
        policy=policy, planner=specs["planner"], shift=specs["shift"],
        sumo=specs["sumo"], breakdowns=specs.get("breakdowns"), start_depots=start_depots,
        _state=state)


def _start_depots(fleet: FleetSpec, sites: "_Sites", src: _Source) -> tuple[str, ...]:
    names = list(sites.depots)
    if fleet.depots is None:
        if fleet.count > len(names):
            raise src.error(("fleet", "count"), f"expected at most {len(names)} AGVs (one per "
                                                f"depot cell of {sites.path}), got {fleet.count}")
        return tuple(names[:fleet.count])
    for i, d in enumerate(fleet.depots):
        if d not in sites.depots:
            raise src.error(("fleet", "depots", i), _unknown_name("depot", d, names, sites.path))
    if len(fleet.depots) < fleet.count:
        raise src.error(("fleet", "depots"), f"expected at least {fleet.count} depots (one per "
                                             f"AGV, fleet.count = {fleet.count}), got "
                                             f"{len(fleet.depots)}")
    return fleet.depots[:fleet.count]


@dataclass
class _Site:
    path: KeyPath
    cell: Cell
    src: _Source


class _Sites:
    """Reads and checks a sites file together with the scenario's own chargers."""

    def __init__(self, path: str, text: str, scenario: _Source, grid: Grid, map_name: str,
                 connectivity: int) -> None:
        self.path = path
        self.raw = _parse_toml(text, path)
        self.src = _Source(path, TomlPositions(text))
        self.scenario = scenario
        self.grid = grid
        self.map_name = map_name
        self.connectivity = connectivity
        self.stations: dict[str, Cell] = {}
        self.chargers: dict[str, ChargerSpec] = {}
        self.depots: dict[str, Cell] = {}
        self.cells: list[_Site] = []
        self.owner: dict[str, tuple[str, _Source, KeyPath]] = {}

    def read(self, own_chargers: dict) -> None:
        raw, src = self.raw, self.src
        for k in raw:
            if k not in _SITE_TABLES:
                raise src.error((k,), _unknown_key(k, _SITE_TABLES, "table"))
        for k in _SITE_TABLES:
            if not isinstance(raw.get(k, {}), dict):
                raise src.error((k,), f"expected a table [{k}], got {_show(raw[k])}")
        for k in ("stations", "depots"):
            if not raw.get(k):
                raise src.error((k,), f"expected a table [{k}] with at least one {k[:-1]} "
                                      f"name = [x, y], found none")
        for kind in ("stations", "depots"):
            target = self.stations if kind == "stations" else self.depots
            for name, value in raw[kind].items():
                key = (kind, name)
                self._name(name, key, src)
                try:
                    cell = _CELL(value)
                except InvalidField as exc:
                    raise src.error(key, exc.reason) from None
                target[name] = cell
                self.cells.append(_Site(key, cell, src))
        self._chargers(raw.get("chargers", {}), own_chargers)
        self._check_cells()

    def _name(self, name: str, key: KeyPath, src: _Source) -> None:
        if not NAME_RE.match(name):
            raise src.error(key, f"expected a name of letters, digits, '_' or '-' (at most 64), "
                                 f"got {_show(name)}")
        if name in self.owner:
            kind, other, okey = self.owner[name]
            raise src.error(key, f"duplicate name: {name} is also {dotted(okey)} "
                                 f"({other.where(okey)}); names must be unique across stations, "
                                 f"chargers and depots")
        self.owner[name] = (key[0], src, key)

    def _chargers(self, site_chargers: dict, own: dict) -> None:
        known = ChargerSpec.toml_fields()
        for name, table in site_chargers.items():
            if not isinstance(table, dict):
                raise self.src.error(("chargers", name),
                                     f"expected a table [chargers.{name}] with cells = [[x, y], "
                                     f"...], got {_show(table)}")
            for k in table:
                if k not in known:
                    raise self.src.error(("chargers", name, k), _unknown_key(k, known))
        names = list(site_chargers) + [n for n in own if n not in site_chargers]
        for name in names:
            merged: dict[str, Any] = {}
            origin: dict[str, _Source] = {}
            for source, tables in ((self.src, site_chargers), (self.scenario, own)):
                for k, v in tables.get(name, {}).items():
                    merged[k] = v
                    origin[k] = source
            first = self.src if name in site_chargers else self.scenario
            self._name(name, ("chargers", name), first)
            if "cells" not in merged:
                raise self.scenario.error(("chargers", name, "cells"),
                                          f"missing: {name} is not a charger of {self.path}, so it "
                                          f"needs cells = [[x, y], ...]")
            try:
                spec = ChargerSpec(name=name, **{known[k].name: v for k, v in merged.items()})
            except InvalidField as exc:
                key = exc.path
                where = origin.get(str(key[0]) if key else "", first)
                raise where.error(("chargers", name) + key, exc.reason) from None
            self.chargers[name] = spec
            for i, cell in enumerate(spec.cells):
                self.cells.append(_Site(("chargers", name, "cells", i), cell, origin["cells"]))
        if not self.chargers:
            raise self.src.error(("chargers",), "expected at least one charger [chargers.<name>] "
                                                "with cells = [[x, y], ...] (here or in the "
                                                "scenario), found none")

    def _check_cells(self) -> None:
        grid = self.grid
        taken: dict[Cell, _Site] = {}
        for site in self.cells:
            cell = site.cell
            if not grid.in_bounds(cell):
                raise site.src.error(site.path, f"expected a cell inside the {grid.width}x"
                                                f"{grid.height} map {self.map_name} (x 0-"
                                                f"{grid.width - 1}, y 0-{grid.height - 1}), got "
                                                f"{_show_cell(cell)}")
            if grid.blocked[cell[1], cell[0]]:
                raise site.src.error(site.path, f"expected a free cell, got {_show_cell(cell)}, "
                                                f"an obstacle of {self.map_name}")
            if cell in taken:
                other = taken[cell]
                raise site.src.error(site.path, f"cell {_show_cell(cell)} is already used by "
                                                f"{dotted(other.path)} "
                                                f"({other.src.where(other.path)})")
            taken[cell] = site
        origin = next(s for s in self.cells if s.path[0] == "depots")
        dist = distance_field(grid, origin.cell, connectivity=self.connectivity)
        for site in self.cells:
            x, y = site.cell
            if not math.isfinite(dist[y, x]):
                raise site.src.error(site.path, f"cell {_show_cell(site.cell)} cannot be reached "
                                                f"from {dotted(origin.path)} "
                                                f"{_show_cell(origin.cell)} ({self.connectivity}-"
                                                f"connected moves)")


def _read_schedule(text: str, path: str, stations: Mapping[str, Cell],
                   sites_path: str) -> tuple[ScheduledTask, ...]:
    """Rows of a schedule CSV (``time_s,from,to[,priority]``), checked line by line."""
    required = ("time_s", "from", "to")
    columns = required + ("priority",)
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    header_line = 1
    rows: list[ScheduledTask] = []
    last = 0.0

    def err(line: int, key: str | None, message: str) -> ScenarioError:
        return ScenarioError(path, message, key=key, line=line)

    try:
        for record in reader:
            line = reader.line_num
            if not record or not "".join(record).strip() or record[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in record]
            if header is None:
                header, header_line = cells, line
                for name in header:
                    if name not in columns:
                        raise err(line, name or '""', "unknown column " + _unknown_key(
                            name, columns, "column").removeprefix("unknown column "))
                    if header.count(name) > 1:
                        raise err(line, name, "duplicate column")
                for name in required:
                    if name not in header:
                        raise err(line, name, f"missing column (expected the header "
                                              f"{','.join(required)}[,priority])")
                continue
            if len(cells) != len(header):
                raise err(line, None, f"expected {len(header)} fields ({','.join(header)}), "
                                      f"found {len(cells)}")
            row = dict(zip(header, cells))
            try:
                t = float(row["time_s"])
            except ValueError:
                t = math.nan
            if not math.isfinite(t) or t < 0:
                raise err(line, "time_s", f"expected a non-negative number (s), got "
                                          f"{row['time_s'] or 'nothing'}")
            if t < last:
                raise err(line, "time_s", f"expected a time not before the previous row's "
                                          f"{_fmt(last)} s, got {_fmt(t)}")
            last = t
            for k in ("from", "to"):
                if row[k] not in stations:
                    raise err(line, k, _unknown_name("station", row[k], stations, sites_path))
            if row["to"] == row["from"]:
                raise err(line, "to", f"expected a station other than from ({row['from']}), "
                                      f"got {_show(row['to'])}")
            priority = 0
            if "priority" in row:
                try:
                    priority = int(row["priority"]) if row["priority"] else 0
                except ValueError:
                    priority = -1
                if not 0 <= priority <= 100:
                    raise err(line, "priority", f"expected an integer from 0 to 100, got "
                                                f"{_show(row['priority'])}")
            rows.append(ScheduledTask(time_s=t, from_=row["from"], to=row["to"], priority=priority))
    except csv.Error as exc:
        raise err(reader.line_num or 1, None, f"malformed CSV: {exc}") from None
    if header is None:
        raise err(1, None, f"expected a header {','.join(required)}[,priority], "
                           f"found an empty file")
    if not rows:
        raise err(header_line, None, "expected at least one task row after the header, found none")
    return tuple(rows)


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


def _content_hash(s: Scenario) -> str:
    blocked = np.ascontiguousarray(s.grid.blocked, dtype=bool)
    doc = {
        "format": HASH_FORMAT,
        "grid": [s.grid.width, s.grid.height, hashlib.sha256(np.packbits(blocked)).hexdigest()],
        "layout": {"pitch_m": s.layout.pitch_m, "connectivity": s.layout.connectivity},
        "stations": _plain(s.stations), "chargers": _plain(s.chargers),
        "depots": _plain(s.depots), "start_depots": list(s.start_depots),
        "fleet": _plain(s.fleet),
        "tasks": [[k, _plain(getattr(s.tasks, k))] for k in
                  ("load_s", "unload_s", "flows", "due_s", "schedule")],
        "policy": _plain(s.policy), "planner": _plain(s.planner), "shift": _plain(s.shift),
        "sumo": {"step_s": s.sumo.step_s}, "breakdowns": _plain(s.breakdowns),
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()
