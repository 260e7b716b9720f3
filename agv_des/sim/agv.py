"""One AGV as a SimPy process: idle, to pickup, loading, to drop, unloading, to charger,
waiting for a charger, charging, parking.

Resources: every station cell and every charging point is held by at most one AGV (SimPy
resources of capacity 1 and the charger's number of points). An AGV asks for a station or a
charger before it plans a route there, and frees what it held once its route away is
committed (the reservation table then keeps the next AGV out until it has really left).

Deadlock freedom: an AGV never waits for a resource while it stands on a station or a
charging point. If the resource it needs next is taken, it first drives to its own depot
cell (owned by nobody else) and waits there. So no AGV holds one resource while waiting for
another, and no cycle of waits can form.

Charging: below ``charge_below_pct`` (checked whenever the AGV is free), or when it cannot
afford the oldest open task, the AGV queues for the charger that frees soonest (fewest queued,
then nearest), charges to ``resume_above_pct`` without interruption, then is free again.

Energy: driving is booked from SUMO's odometer at every leg end and SoC sample, at the empty
or loaded rate; the idle draw runs all the time (:mod:`agv_des.sim.battery`).

Breakdowns (optional ``[breakdowns]``): each AGV fails after an exponential time with mean
``mtbf_h`` (its own generator) and is repaired after an exponential time with mean
``mttr_min``. A failure takes effect at once when the AGV is idle, and otherwise when its
current activity ends (a leg arrives, a load or unload finishes, a charging session ends):
an AGV breaks down standing on a cell, where the reservation table already has it as an
obstacle, never between two cells. While broken it stays put (state ``broken``). A task not
yet loaded is re-dispatched (back to the front of the queue, its pickup station freed); a
load already on board is delivered after the repair. The station a broken AGV stands on stays
held until it drives away: the others wait for it, as they would in the workshop.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Generator

import simpy

from agv_des.sim.battery import Battery
from agv_des.sim.services import AgvServices
from reports.log import ChargeRecord, ConflictRecord, StateSpan, TaskRecord

__all__ = ["Agv"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]


@dataclass
class _Hold:
    """A resource an AGV holds for the site at ``cell``; freed when it drives away from it."""

    res: simpy.Resource
    req: simpy.Event
    cell: Cell
    on_release: Callable[[], None] | None = None


@dataclass
class _Charging:
    charger: str
    point: int
    queued_s: float
    start_s: float
    soc_in: float
    power_w: float           # into the AGV: charger power times efficiency
    taper_above_pct: float
    wh: float = 0.0


#: Longest stretch of charging booked at once (s): the SoC trace sees charging progress.
CHARGE_CHUNK_S = 60.0


class _TaskAbandoned(Exception):
    """Unwinds :meth:`Agv.do_task` after a breakdown before loading (the task is requeued)."""


class Agv:
    """State and behaviour of AGV ``idx`` (numbered from 1, as in the paper)."""

    def __init__(self, world: AgvServices, idx: int, depot: str, depot_cell: Cell, battery: Battery) -> None:
        self.world = world
        self.env = world.env
        self.idx = idx
        self.depot = depot
        self.depot_cell = depot_cell
        self.cell = depot_cell
        self.battery = battery
        self.soc_start = battery.soc
        self.state = "idle"
        self.state_since = 0.0
        self.loaded = False
        self.task: TaskRecord | None = None
        self.wake: simpy.Event | None = None
        self.idle_since = 0.0
        self.odometer_booked = 0.0
        self.distance_m = 0.0
        self.distance_loaded_m = 0.0
        self.tasks_done = 0
        self.routes: list[list[Cell]] = []   # distinct routes driven, waits collapsed
        self._route_keys: set[tuple[Cell, ...]] = set()
        self.held: list[_Hold] = []
        self.arrival: simpy.Event | None = None
        self.charging: _Charging | None = None
        self.broken_pending = False
        self.breakdowns = 0
        self.process = self.env.process(self.run())

    # -- bookkeeping ----------------------------------------------------------------------
    def set_state(self, state: str) -> None:
        now = self.env.now
        if state == self.state:
            return
        if now > self.state_since:
            self.world.log.spans.append(StateSpan(self.idx, self.state, self.state_since, now))
        self.state = state
        self.state_since = now

    def close_state(self, t_end: float) -> None:
        if t_end > self.state_since:
            self.world.log.spans.append(StateSpan(self.idx, self.state, self.state_since, t_end))
        self.state_since = t_end

    def book_energy(self) -> None:
        """Book driving energy from SUMO's odometer and the idle draw up to now."""
        odo = self.world.odometer_m(self.idx)
        d = max(odo - self.odometer_booked, 0.0)
        self.odometer_booked = odo
        fleet = self.world.fleet
        rate = fleet.wh_per_m_loaded if self.loaded else fleet.wh_per_m_empty
        self.battery.drive(self.env.now, d, rate)
        self.distance_m += d
        if self.loaded:
            self.distance_loaded_m += d

    @property
    def soc(self) -> float:
        return self.battery.soc

    # -- energy planning ------------------------------------------------------------------
    def energy_needed_pct(self, task: TaskRecord) -> float:
        """SoC a task costs from here, plus the way from its drop station to a charger."""
        w = self.world
        fleet = w.fleet
        pickup, drop = w.stations[task.origin], w.stations[task.destination]
        d_empty = w.distance_m(self.cell, pickup) + w.nearest_charger_m(drop)
        d_loaded = w.distance_m(pickup, drop)
        wh = d_empty * fleet.wh_per_m_empty + d_loaded * fleet.wh_per_m_loaded
        seconds = (d_empty + d_loaded) / fleet.speed_mps + w.load_s + w.unload_s
        wh += fleet.idle_w * seconds / 3600.0
        return 100.0 * wh / self.battery.capacity_wh

    def can_afford(self, task: TaskRecord) -> bool:
        self.battery.idle_until(self.env.now)
        return self.soc - self.energy_needed_pct(task) >= self.world.policy.reserve_pct

    def needs_charge(self) -> bool:
        self.battery.idle_until(self.env.now)
        return self.soc < self.world.policy.charge_below_pct

    # -- the process ----------------------------------------------------------------------
    def run(self) -> Generator:
        w = self.world
        while True:
            if self.needs_charge():
                yield from self.charge()
                continue
            if self.broken_pending:
                yield from self._repair()
                continue
            task = w.dispatcher.task_for(self)
            if task == "charge":
                yield from self.charge()
                continue
            if task is None:
                if self.cell != self.depot_cell:
                    yield from self.go(self.depot_cell, "parking")
                    continue
                self.set_state("idle")
                self.idle_since = self.env.now
                self.wake = self.env.event()
                w.dispatcher.agv_idle(self)
                task = yield self.wake
                self.wake = None
                if task is None or task == "broken":
                    continue
                if task == "charge":
                    yield from self.charge()
                    continue
            try:
                yield from self.do_task(task)
            except _TaskAbandoned:
                continue

    def fail(self) -> None:
        """A breakdown happens now (see the module docstring for when it takes effect)."""
        self.broken_pending = True
        if self.wake is not None and not self.wake.triggered:  # idle: at once
            self.world.dispatcher.withdraw(self)
            self.wake.succeed("broken")

    def _repair(self) -> Generator:
        w = self.world
        self.broken_pending = False
        self.breakdowns += 1
        self.set_state("broken")
        repair_s = w.repair_time_s(self.idx)
        w.log.conflicts.append(ConflictRecord(self.env.now, "breakdown", self.idx, repair_s,
                                              f"broken down at {self.cell}"))
        yield self.env.timeout(repair_s)
        w.note_progress()
        w.schedule_failure(self)

    def _checkpoint(self, task: TaskRecord) -> Generator:
        """Take a pending breakdown at a safe point of a task."""
        if not self.broken_pending:
            return
        if task.picked_s is None:  # not loaded yet: the task goes back to the queue
            # the station it stands on stays held until it drives away after the repair
            self.task = None
            task.agv = None
            task.assigned_s = None
            self.world.dispatcher.requeue(task)
            yield from self._repair()
            raise _TaskAbandoned
        yield from self._repair()

    def do_task(self, task: TaskRecord) -> Generator:
        w = self.world
        self.task = task
        task.agv = self.idx
        if task.assigned_s is None:
            task.assigned_s = self.env.now
        task.arrived_pickup_s = yield from self._visit(task, task.origin, "to_pickup",
                                                       "loading", w.load_s)
        self.loaded = True
        task.picked_s = self.env.now
        yield from self._checkpoint(task)
        task.arrived_drop_s = yield from self._visit(task, task.destination, "to_drop",
                                                     "unloading", w.unload_s)
        self.loaded = False
        task.delivered_s = self.env.now
        self.tasks_done += 1
        self.task = None
        yield from self._checkpoint(task)

    def _visit(self, task: TaskRecord, station: str, travel: str, work: str,
               seconds: float) -> Generator:
        """Hold ``station``, drive there, work ``seconds``; returns the arrival time."""
        w = self.world
        cell = w.stations[station]
        yield from self.acquire(w.station_res[station], cell, travel)
        yield from self.go(cell, travel)
        arrived = self.env.now
        yield from self._checkpoint(task)
        self.set_state(work)
        yield self.env.timeout(seconds)
        w.note_progress()
        return arrived

    def acquire(self, res: simpy.Resource, cell: Cell, state: str) -> Generator:
        """Hold ``res`` for the site at ``cell``; if taken, wait at the depot (module docstring)."""
        if any(h.res is res and h.cell == cell for h in self.held):
            return  # still held from before (it stands there)
        req = res.request()
        if not req.triggered:
            yield from self._to_depot_if_on_site(state)
            self.set_state("waiting_station")
            yield req
        self.held.append(_Hold(res, req, cell))

    def _to_depot_if_on_site(self, state: str) -> Generator:
        if self.cell != self.depot_cell and self.world.is_site(self.cell):
            yield from self.go(self.depot_cell, state)

    def charge(self) -> Generator:
        w = self.world
        queued = self.env.now
        charger, res = w.choose_charger(self)
        req = res.request()
        if not req.triggered:
            yield from self._to_depot_if_on_site("to_charger")
            self.set_state("waiting_charger")
            yield req
        point_idx, point = w.take_charging_point(charger)
        self.held.append(_Hold(res, req, point,
                               on_release=lambda: w.release_charging_point(charger, point_idx)))
        yield from self.go(point, "to_charger")
        self.set_state("charging")
        ch = w.chargers[charger]
        self.battery.idle_until(self.env.now)
        self.charging = _Charging(charger, point_idx, queued, self.env.now, self.soc,
                                  ch.power_kw * 1000.0 * ch.efficiency, ch.taper_above_pct)
        # in chunks, so that SoC samples see the charge rise; the CC/CV curve composes exactly
        while True:
            left = self.battery.time_to_charge_s(w.policy.resume_above_pct,
                                                 power_w=self.charging.power_w,
                                                 taper_above_pct=self.charging.taper_above_pct)
            left = min(left, w.max_charge_s - (self.env.now - self.charging.start_s))
            if left <= 1e-6:
                break
            chunk = min(left, CHARGE_CHUNK_S)
            yield self.env.timeout(chunk)
            self.charge_until(self.env.now)
            w.note_progress()
        self.end_charging(self.env.now)

    def charge_until(self, t: float) -> None:
        """Book charging from the last booking up to ``t``."""
        c = self.charging
        if c is not None and t > self.battery.last_t:
            c.wh += self.battery.charge(self.battery.last_t, t, power_w=c.power_w,
                                        taper_above_pct=c.taper_above_pct)

    def end_charging(self, t: float) -> None:
        """Close the charging session (at its end, or at the end of the shift)."""
        c = self.charging
        if c is None:
            return
        self.charge_until(t)
        self.world.log.charges.append(ChargeRecord(
            agv=self.idx, charger=c.charger, point=c.point, queued_s=c.queued_s,
            start_s=c.start_s, end_s=t, soc_in_pct=c.soc_in, soc_out_pct=self.soc, wh=c.wh))
        self.charging = None

    def go(self, goal: Cell, state: str) -> Generator:
        """Drive to ``goal`` along a planned route; frees held resources once it is committed."""
        w = self.world
        self.set_state(state)
        if goal == self.cell:
            return
        while True:
            route = yield w.traffic.request(self.idx, goal, battery=self.soc,
                                           urgent=w.is_urgent(self))
            if route is not None:
                break
            w.log.replans += 1
            w.log.conflicts.append(ConflictRecord(self.env.now, "plan_failed", self.idx,
                                                  w.retry_s, f"no route {self.cell} -> {goal}"))
            self.set_state("waiting_traffic")
            yield self.env.timeout(w.retry_s)
            self.set_state(state)
        self._leave(self.cell)
        if route.wait_steps:
            w.log.conflicts.append(ConflictRecord(
                self.env.now, "wait", self.idx, route.wait_steps * w.traffic.step_s,
                f"rank {route.priority_rank + 1}/{route.batch_size}"))
        self.record_route(route.cells)
        for c in route.cells:
            w.log.cell_visits[c] = w.log.cell_visits.get(c, 0) + 1
        self.arrival = self.env.event()
        w.drive(self.idx, route)
        yield self.arrival
        self.arrival = None
        self.cell = goal
        self.book_energy()

    def record_route(self, cells) -> None:
        """Keep each distinct route once (the route plot needs no more; memory stays flat)."""
        key = tuple(c for i, c in enumerate(cells) if i == 0 or c != cells[i - 1])
        if key not in self._route_keys:
            self._route_keys.add(key)
            self.routes.append(list(key))

    def _leave(self, cell: Cell) -> None:
        """A route away from ``cell`` is committed: free what was held for that site."""
        keep = []
        for h in self.held:
            if h.cell == cell:
                h.res.release(h.req)
                if h.on_release is not None:
                    h.on_release()
            else:
                keep.append(h)
        self.held = keep
