"""The scenario's specs, one frozen dataclass per TOML table, each validated in ``__post_init__``.

Paper symbols: ``fleet.length_m`` is l, ``fleet.buffer_m`` is r and ``fleet.speed_mps`` is v of
Eq. 2, dt = (l + r) / v.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from agv_des.config.checks import (NAME_RE, InvalidField, _Bool, _Cells, _Check, _Choice, _f,
                                   _fmt, _from_mapping, _Int, _is_int, _is_real, _Names, _Num,
                                   _Optional, _Path, _PCT, _QUEUE, _show, _Spec, _SpecList, _Str)
from planner.grid import Cell
from planner.registry import FLEET_PLANNERS, uses_colony

__all__ = [
    "BreakdownSpec", "ChargerSpec", "ExecutionSpec", "FleetSpec", "FlowSpec", "LayoutSpec", "PlannerSpec",
    "PolicySpec", "ScheduledTask", "ShiftSpec", "StationSpec", "SumoSpec", "TaskSpec", "Triangular",
    "UniformSoc", "mean_s",
    "DISPATCH_RULES", "PARK_RULES", "PLANNERS", "schema_keys",
]

#: The dispatch rules :class:`agv_des.sim.dispatch.Dispatcher` implements (the one table).
DISPATCH_RULES = ("nearest", "fcfs", "battery")
#: ``policy.idle_charge_below_pct`` stays this far below ``resume_above_pct``: an opportunity
#: session that ends at ``resume_above_pct`` then gains at least this much, and the drive away
#: cannot take the AGV straight back below the level. At the level itself (80 / 80 %) the fleet
#: of factory_20 shuttled between chargers and parking places: in 2 h with a long break, 566
#: sessions for 27 tasks, 534 of them under a minute, and 44 km driven against 2 km without.
IDLE_CHARGE_GAP_PCT = 5.0
#: where an AGV without work parks: the nearest free waiting point or depot, its own depot,
#: or the nearest free waiting point before any depot
PARK_RULES = ("nearest", "depot", "waiting")
#: Fleet planner names, from the one registry :data:`planner.registry.FLEET_PLANNERS`.
PLANNERS = tuple(FLEET_PLANNERS)
_CLOCK_RE = re.compile(r"([01][0-9]|2[0-3]):[0-5][0-9]\Z")
#: SUMO's shortest step (s): its clock counts whole milliseconds.
MIN_SUMO_STEP_S = 0.001
#: ``fleet.turn_s`` when a scenario does not set it: a MiR / Omron-class differential-drive
#: AGV turns in place at about 45 degrees per second, taking 2 s for a quarter turn.
DEFAULT_TURN_S = 2.0
_SCENARIO_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}\Z")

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
    """A charger: one cell per charging point, its power and efficiency, its queue cells.

    Charging power is ``power_kw`` up to ``taper_above_pct`` of SoC, then falls linearly to
    0 at 100 %; ``efficiency`` is the share of grid energy that reaches the battery. With
    ``swap_s`` > 0 it is a battery-swap station: a swap takes ``swap_s`` and gives the AGV
    the fullest of ``spares`` spare packs, which charge off board at ``power_kw`` each
    (:mod:`agv_des.sim.swap`).
    ``queue`` are the cells where AGVs wait for a point, first in line first. ``dock_s``:
    the time to dock at a point and undock again, once a session, booked at its start (no
    energy flows meanwhile; the AGV of an opportunity session is free for work all the same).
    """

    name: str = _f(_Str("a charger name", NAME_RE), toml=False)
    cells: tuple[Cell, ...] = _f(_Cells())
    power_kw: float = _f(_Num(0, 1000, lo_open=True, unit="kW"), 0.6)
    efficiency: float = _f(_Num(0, 1, lo_open=True), 0.92)
    taper_above_pct: float = _f(_PCT, 80.0)
    queue: tuple[Cell, ...] = _f(_QUEUE, ())
    dock_s: float = _f(_Num(0, 3600, unit="s"), 0.0)
    swap_s: float = _f(_Num(0, 3600, unit="s"), 0.0)
    spares: int = _f(_Int(0, 1000), 0)

    def _validate(self) -> None:
        if self.swap_s > 0 and self.spares < 1:
            raise self._bad("spares", "expected at least 1 spare pack for a swap station "
                                      f"(swap_s = {_fmt(self.swap_s)}), got {self.spares}")
        if self.spares > 0 and self.swap_s <= 0:
            raise self._bad("swap_s", f"expected the time of a swap (s) > 0 for a station "
                                      f"with {self.spares} spare packs, got {_fmt(self.swap_s)}")

    @property
    def swaps(self) -> bool:
        """A battery-swap station (``swap_s`` > 0), not a charger."""
        return self.swap_s > 0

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

    ``length_m`` is l and ``buffer_m`` is r of Eq. 2; ``speed_mps`` is v. ``turn_s`` is the
    time to rotate in place by 90 degrees (180 degrees take twice that; 0 = omnidirectional):
    the AGV stops at the node of every turn cell, turns and goes on, and the planner counts
    the turn as ``ceil(turn_s / step)`` steps of waiting there per quarter turn. In a loaded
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
    turn_s: float = _f(_Num(0, 120, unit="s"), DEFAULT_TURN_S)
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


#: a handling time (s), at most a day
_SECONDS = _Num(0, 86400, unit="s")


@dataclass(frozen=True)
class Triangular(_Spec):
    """A handling time drawn afresh for every visit from the triangular distribution on
    [``low``, ``high``] s with its peak at ``mode`` (AnyLogic's ``triangular(min, mode,
    max)``): the spread of real loading, unloading and machine hand-over times, which a line
    waits through. Mean (low + mode + high) / 3."""

    low: float = _f(_SECONDS)
    mode: float = _f(_SECONDS)
    high: float = _f(_SECONDS)

    def _validate(self) -> None:
        if self.mode < self.low:
            raise self._bad("mode", f"expected at least low ({_fmt(self.low)} s), got "
                                    f"{_fmt(self.mode)}")
        if self.high < self.mode:
            raise self._bad("high", f"expected at least mode ({_fmt(self.mode)} s), got "
                                    f"{_fmt(self.high)}")

    @property
    def mean(self) -> float:
        return (self.low + self.mode + self.high) / 3.0


class _Duration(_Check):
    expect = "a number from 0 to 86400 (s) or a table {low, mode, high} (s)"

    def __call__(self, value: object) -> float | Triangular:
        if isinstance(value, Triangular):
            return value
        if isinstance(value, Mapping):
            return _from_mapping(Triangular, value)
        if not _is_real(value):
            raise self.fail(value)
        try:
            return _SECONDS(value)
        except InvalidField:
            raise self.fail(value) from None


def mean_s(time: float | Triangular) -> float:
    """The mean of a handling time (a number is its own mean)."""
    return time.mean if isinstance(time, Triangular) else float(time)


@dataclass(frozen=True)
class StationSpec(_Spec):
    """``[stations.<name>]`` in a scenario: a station's own handling times, in place of
    ``[tasks]``'s ``load_s`` / ``unload_s`` (a press that takes 45 s to hand a part over, a
    rack that takes 10 s), each a number or a triangular table, as there; and its charging
    contacts: ``charge_kw`` charges the AGV while it loads or unloads there (in-process
    charging, :mod:`agv_des.sim.charging`), at a charger's default efficiency and taper."""

    name: str = _f(_Str("a station name", NAME_RE), toml=False)
    load_s: float | Triangular | None = _f(_Optional(_Duration()), None)
    unload_s: float | Triangular | None = _f(_Optional(_Duration()), None)
    charge_kw: float | None = _f(_Optional(_Num(0, 1000, lo_open=True, unit="kW")), None)


@dataclass(frozen=True)
class TaskSpec(_Spec):
    """``[tasks]``: handling times and either Poisson ``flows`` or a schedule CSV.

    ``load_s`` / ``unload_s``: seconds at the pickup / drop station, a number, or a table
    ``{low, mode, high}`` drawn per visit (:class:`Triangular`); ``[stations.<name>]``
    overrides them per station (:class:`StationSpec`).

    ``schedule_file`` is the CSV path as written (TOML key ``schedule``); the loader puts its
    checked rows in ``schedule``, in time order. With flows, ``schedule`` is empty.
    """

    load_s: float | Triangular = _f(_Duration(), 20.0)
    unload_s: float | Triangular = _f(_Duration(), 20.0)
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
    order (the explicit override of Section 4.2). ``redirect_parking``: an AGV on its way to
    a parking place may be given a task, and turns towards the pickup from its route
    (openTCS's dispensable parking orders; :mod:`agv_des.sim.agv`); ``false``: it parks
    first. ``idle_charge_below_pct`` (0: off): an AGV without work below this SoC charges
    at a free point instead of parking, free for work all the while (opportunity charging,
    openTCS's "recharge idle vehicles"; :mod:`agv_des.sim.charging`). ``look_ahead``: a
    task a free AGV would take is kept instead for an AGV finishing its own task that gets
    to the pickup sooner (it loads on the slot it unloads on when the task starts there;
    :mod:`agv_des.sim.dispatch`, *Look-ahead*); ``false``: free AGVs only.
    """

    dispatch: str = _f(_Choice(DISPATCH_RULES), "nearest")
    charge_below_pct: float = _f(_Num(0, 100, hi_open=True, unit="%"), 20.0)
    resume_above_pct: float = _f(_Num(0, 100, lo_open=True, hi_open=True, unit="%"), 80.0)
    reserve_pct: float = _f(_Num(0, 100, hi_open=True, unit="%"), 10.0)
    idle_charge_below_pct: float = _f(_Num(0, 100, unit="%"), 0.0)
    park: str = _f(_Choice(PARK_RULES), "nearest")
    redirect_parking: bool = _f(_Bool(), True)
    look_ahead: bool = _f(_Bool(), True)
    rescue_min: float = _f(_Num(0, 1440, lo_open=True, unit="min"), 30.0)
    urgent_agvs: tuple[int, ...] = _f(_AgvNumbers(), ())

    def _validate(self) -> None:
        if self.resume_above_pct <= self.charge_below_pct:
            raise self._bad("resume_above_pct", f"expected more than charge_below_pct "
                                                f"({_fmt(self.charge_below_pct)} %), got "
                                                f"{_fmt(self.resume_above_pct)}")
        below = self.idle_charge_below_pct
        top = self.resume_above_pct - IDLE_CHARGE_GAP_PCT
        if below and not self.charge_below_pct < below <= top:
            raise self._bad("idle_charge_below_pct", f"expected 0 (off) or more than "
                                                     f"charge_below_pct ({_fmt(self.charge_below_pct)} %) "
                                                     f"and at most resume_above_pct - "
                                                     f"{_fmt(IDLE_CHARGE_GAP_PCT)} ({_fmt(top)} %), got "
                                                     f"{_fmt(below)}")
        if self.reserve_pct >= self.resume_above_pct:
            raise self._bad("reserve_pct", f"expected less than resume_above_pct "
                                           f"({_fmt(self.resume_above_pct)} %), got "
                                           f"{_fmt(self.reserve_pct)}")


@dataclass(frozen=True)
class PlannerSpec(_Spec):
    """``[planner]``: prioritized planning over IAC (``pp-iac``), SIPP (``pp-sipp``) or
    space-time A* (``pp-astar``), the names of :data:`planner.registry.FLEET_PLANNERS`.

    ``ants`` m, ``iterations`` K, ``alpha`` (pheromone weight), ``beta`` (heuristic weight)
    and ``rho`` (evaporation) are the colony's (Eq. 7-10); ``max_attempts`` bounds the
    re-plans of pp-iac's conflict loop (Section 2.2): these five only matter for pp-iac.
    ``restarts`` bounds the retries of a failed batch with another priority order
    (``planner.prioritized.prioritized_plan``). ``seed_offset`` picks the planner's random
    stream independently of the task stream. ``fallback`` (pp-iac): when the paper's conflict
    loop gives up, the AGV takes SIPP's plan on the whole map instead of waiting for its next
    try (:mod:`planner.pp_iac`; counted as ``planner_fallbacks`` in ``shift_summary.csv``).
    ``straighten`` (pp-iac, with turning in place on a 4-connected floor): each colony route
    loses its needless turns before it is timed, the grid's counterpart of the paper's
    B-spline smoothing (:mod:`planner.pp_iac`, *Straightening*); ``false`` keeps the colony's
    route as it is (the paper's planner to the letter, a what-if).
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
    fallback: bool = _f(_Bool(), True)
    straighten: bool = _f(_Bool(), True)

    def options(self, name: str | None = None) -> dict[str, object]:
        """Keyword options of ``prioritized_plan`` for planner ``name`` (default ``self.name``).

        ``restarts`` for both planners; the colony options (ants, iterations, alpha, beta,
        rho), ``attempts`` (``max_attempts``: conflict-resolution rounds of
        :func:`planner.pp_iac.pp_iac`) and ``fallback`` for pp-iac only.
        """
        name = self.name if name is None else name
        out: dict[str, object] = {"restarts": self.restarts}
        if uses_colony(name):
            out.update(ants=self.ants, iterations=self.iterations, alpha=self.alpha,
                       beta=self.beta, rho=self.rho, attempts=self.max_attempts,
                       fallback=self.fallback, straighten=self.straighten)
        return out


_HOURS = _Num(0, 720, unit="h")


class _Breaks(_Check):
    expect = "an array of [start_h, end_h] pairs (h after the shift start)"

    def __call__(self, value: object) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, (list, tuple)):
            raise self.fail(value)
        out = []
        for i, pair in enumerate(value):
            if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                raise InvalidField((i,), f"expected a pair [start_h, end_h], got {_show(pair)}")
            ends = []
            for j, v in enumerate(pair):
                try:
                    ends.append(_HOURS(v))
                except InvalidField as exc:
                    raise exc.within(j).within(i) from None
            a, b = ends
            if b <= a:
                raise InvalidField((i,), f"expected an end after the start ({_fmt(a)} h), got "
                                         f"{_fmt(b)}")
            if out and a < out[-1][1]:
                raise InvalidField((i,), f"expected a start at or after the previous break's "
                                         f"end ({_fmt(out[-1][1])} h), got {_fmt(a)}")
            out.append((a, b))
        return tuple(out)


@dataclass(frozen=True)
class ShiftSpec(_Spec):
    """``[shift]``: simulated hours (fractional allowed), the warm-up not counted in KPIs and,
    optionally, the clock time the shift starts at (``"06:00"``: the report's files get
    clock-time columns beside the seconds). ``breaks_h``: the shift's breaks, ``[start_h,
    end_h]`` pairs in hours after its start, in order: production stops, so the Poisson
    flows run on a clock that stands still during a break (:mod:`agv_des.sim.arrivals`).
    Breaks after the end of a (shortened, ``--hours``) shift do not happen."""

    hours: float = _f(_Num(0, 720, lo_open=True, unit="h"), 8.0)
    warmup_h: float = _f(_Num(0, 720, unit="h"), 0.0)
    start: str | None = _f(_Optional(_Str("a clock time \"HH:MM\" (00:00 to 23:59)",
                                          _CLOCK_RE)), None)
    breaks_h: tuple[tuple[float, float], ...] = _f(_Breaks(), ())

    @property
    def start_s(self) -> float | None:
        """``start`` in seconds after midnight, or None."""
        if self.start is None:
            return None
        hh, mm = self.start.split(":")
        return float(int(hh) * 3600 + int(mm) * 60)

    def _validate(self) -> None:
        if self.warmup_h >= self.hours:
            raise self._bad("warmup_h", f"expected less than hours ({_fmt(self.hours)} h), "
                                        f"got {_fmt(self.warmup_h)}")


@dataclass(frozen=True)
class SumoSpec(_Spec):
    """``[sumo]``: SUMO's step length and whether to open sumo-gui.

    SUMO counts time in whole milliseconds: a step below 1 ms is rounded to 0 and fails.
    """

    step_s: float = _f(_Num(MIN_SUMO_STEP_S, 1, unit="s"), 0.1)
    gui: bool = _f(_Bool(), False)


@dataclass(frozen=True)
class BreakdownSpec(_Spec):
    """``[breakdowns]``: per-AGV failures every ``mtbf_h`` on average, repairs ``mttr_min``."""

    mtbf_h: float = _f(_Num(0, 1e6, lo_open=True, unit="h"))
    mttr_min: float = _f(_Num(0, 1e6, lo_open=True, unit="min"))


class _Fraction2(_Check):
    expect = "two numbers [low, high] with 0 < low <= high <= 1"

    def __call__(self, value: object) -> tuple[float, float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2 or \
                not all(_is_real(v) and 0 < float(v) <= 1 for v in value) or \
                float(value[0]) > float(value[1]):
            raise self.fail(value)
        return (float(value[0]), float(value[1]))


@dataclass(frozen=True)
class ExecutionSpec(_Spec):
    """``[execution]``: how plans are carried out on the floor.

    ``delay_prob`` is the chance per cell move that the AGV is held at the node before it
    (a person crossing, a pallet, a safety field), for an exponential time of mean
    ``delay_mean_s``; ``speed_factor = [low, high]`` draws each route's top speed from
    ``uniform(low, high) x fleet.speed_mps``. Both come from a random stream of each AGV's
    own, so fleets of any size share the task stream and AGV k's delays. ``robust``
    executes plans through the action dependency graph (:mod:`agv_des.sumo.execution`);
    ``false`` executes them by their times only (the contrast).

    ``overtake``: an AGV the graph holds for one that runs more than ``overtake_after_s``
    behind its plan (broken down, badly delayed) goes first wherever the two share cells,
    when every pending event can still happen afterwards
    (:meth:`~agv_des.sumo.execution.Dependencies.overtake`); the late AGV follows. Without it
    a broken AGV's remaining route keeps its place in every cell's order and holds everyone
    due after it there until it is repaired.

    ``replan``: an AGV standing at a node of its plan more than ``replan_after_s`` after
    the plan's departure from there (broken down, held for a late AGV, badly delayed) is
    re-planned from where it stands to the same goal, together with the AGVs standing
    held for it (its dependants), against reservations that say where late AGVs really are
    (:meth:`agv_des.sim.traffic.Traffic.replan`). A new route is executed only when every
    pending event of the dependency graph can still happen; otherwise the old plan goes on
    and the AGV is tried again ``replan_after_s`` later. Needs ``robust``.
    """

    robust: bool = _f(_Bool(), True)
    delay_prob: float = _f(_Num(0, 1), 0.0)
    delay_mean_s: float = _f(_Num(0, 3600, unit="s"), 10.0)
    speed_factor: tuple[float, float] | None = _f(_Optional(_Fraction2()), None)
    overtake: bool = _f(_Bool(), True)
    overtake_after_s: float = _f(_Num(0, 3600, lo_open=True, unit="s"), 30.0)
    replan: bool = _f(_Bool(), True)
    replan_after_s: float = _f(_Num(0, 3600, lo_open=True, unit="s"), 60.0)


#: TOML table -> spec class, in validation order. ``chargers`` is name -> ChargerSpec keys.
_TABLES: dict[str, type[_Spec] | None] = {
    "scenario": _Meta, "layout": LayoutSpec, "fleet": FleetSpec, "tasks": TaskSpec,
    "policy": PolicySpec, "planner": PlannerSpec, "shift": ShiftSpec, "sumo": SumoSpec,
    "breakdowns": BreakdownSpec, "execution": ExecutionSpec, "chargers": None,
    "stations": None, "groups": None,
}


def schema_keys() -> list[str]:
    """Every dotted key of the scenario format (``chargers.<name>`` for charger keys)."""
    out = []
    for table, cls in _TABLES.items():
        if table == "groups":
            continue  # (``groups.<name>`` is an array of station names: no keys of its own)
        if cls is None:
            per = ChargerSpec if table == "chargers" else StationSpec
            out += [f"{table}.<name>.{k}" for k in per.toml_fields()]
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
