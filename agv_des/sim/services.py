"""The narrow interfaces between the processes of a shift.

An AGV process (:class:`~agv_des.sim.agv.Agv`) sees the world only through
:class:`AgvServices`; the dispatcher sees the world through :class:`DispatchServices` and the
AGVs through :class:`DispatchedAgv`. :class:`~agv_des.sim.world.World` implements the first two.
These are structural types (``typing.Protocol``): nothing here imports the world or the AGV,
so the modules of :mod:`agv_des.sim` import each other in one direction only
(world -> agv, dispatch -> services).
"""

from __future__ import annotations

from typing import Any, Protocol

import simpy

from planner.grid import Cell
from reports.log import RunLog, TaskRecord

__all__ = ["AgvServices", "DispatchServices", "DispatchedAgv", "TaskSource", "RouteSource"]


class DispatchedAgv(Protocol):
    """What the dispatcher reads of an AGV."""

    idx: int
    cell: Cell
    idle_since: float
    wake: simpy.Event | None
    offer: simpy.Event | None    # on its way to a parking place, open to a task
    state: str
    charging: Any                # its charging session, or None
    free_at: tuple[Cell, float] | None   # on its last leg: where and when it expects to be free
    promised: TaskRecord | None  # the task kept for it (the dispatcher's look-ahead)

    def book_now(self) -> None: ...

    def dispatch_cell(self) -> Cell: ...

    @property
    def soc(self) -> float: ...

    def can_afford(self, task: TaskRecord) -> bool: ...


class TaskSource(Protocol):
    """The dispatcher as an AGV sees it."""

    def task_for(self, agv: Any) -> TaskRecord | str | None: ...

    def agv_idle(self, agv: Any) -> None: ...

    def agv_parking(self, agv: Any) -> None: ...

    def withdraw(self, agv: Any) -> None: ...

    def requeue(self, task: TaskRecord) -> None: ...

    look_ahead: bool

    def finishing_from(self, agv: Any) -> None: ...

    def not_finishing(self, agv: Any) -> None: ...

    def give_back(self, agv: Any) -> None: ...


class RouteSource(Protocol):
    """The traffic planner as an AGV sees it: a route request is an event."""

    step_s: float

    def request(self, agv: int, goal: Cell, *, battery: float, urgent: int,
                branch: tuple | None = None) -> simpy.Event: ...

    def step_at(self, t: float) -> int: ...


class DispatchServices(Protocol):
    """What the dispatcher reads of the world."""

    env: simpy.Environment
    policy: Any
    stations: dict[str, Cell]
    groups: dict[str, tuple[str, ...]]   # [groups]: name -> its stations

    def distance_m(self, a: Cell, b: Cell) -> float: ...

    def affordable(self, task: TaskRecord, agvs: list) -> list[tuple[Any, float]]: ...

    def pickup_options(self, task: TaskRecord) -> tuple[str, ...]: ...

    def drop_options(self, task: TaskRecord, pickup: str | None = None) -> tuple[str, ...]: ...


class AgvServices(DispatchServices, Protocol):
    """Everything an AGV process may use: the clock, specs, sites, resources, routes, log."""

    log: RunLog
    fleet: Any
    chargers: dict[str, Any]
    station_servers: dict[str, Any]
    charger_servers: dict[str, Any]
    parking: Any
    handling: Any                  # agv_des.sim.handling.Handling: draw(), mean()
    contacts: dict[str, float]     # stations with charging contacts -> W into the AGV
    racks: dict[str, Any]          # swap stations -> agv_des.sim.swap.Rack
    retry_s: float
    max_charge_s: float
    dispatcher: TaskSource
    traffic: RouteSource

    def odometer_m(self, agv: int) -> float: ...

    def nearest_charger_m(self, cell: Cell) -> float: ...

    def is_urgent(self, agv: Any) -> int: ...

    def choose_charger(self, agv: Any) -> str: ...

    def choose_station(self, agv: Any, options: tuple[str, ...], kind: str) -> str: ...

    def drive(self, agv: int, route: Any) -> None: ...

    def redirect(self, agv: int, node: int, route: Any) -> None: ...

    def note_progress(self) -> None: ...

    def show_state(self, agv: int, state: str) -> None: ...

    def repair_time_s(self, agv: int) -> float: ...

    def schedule_failure(self, agv: Any) -> None: ...
