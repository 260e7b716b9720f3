"""One AGV as a SimPy process: idle, to pickup, loading, to drop, unloading, to charger,
waiting in a line (on a queue cell or away from it), charging, parking.

Resources follow :mod:`agv_des.sim.places` (where the deadlock-freedom argument is written
down): a station or charger slot is held from its grant until the route away from it is
committed; an AGV that finds the slots taken joins the server's first-come-first-served line
and waits on the line's queue cell, or beyond the queue cells at the nearest free parking
place (waiting point or depot), and moves up as the line advances, on its way there too
(:mod:`agv_des.sim.lines`). No AGV waits for anything while it holds a slot. An AGV with
nothing to do parks at the nearest free parking place (``policy.park = "depot"``: its own
depot when free; ``"waiting"``: the nearest free waiting point before any depot).

A task on the way to park (``policy.redirect_parking``): an AGV driving to its parking place
may be given a task and leaves its route for the pickup at a node ahead
(:meth:`~agv_des.sim.lines.InLine._branch`; the model and its measurements:
:mod:`agv_des.sim.dispatch`).

Charging (:mod:`agv_des.sim.charging`): below ``charge_below_pct`` (checked whenever the AGV
is free), or when it cannot afford the oldest open task, the AGV goes to the charger where it
expects to start soonest, charges to ``resume_above_pct`` without interruption, then is free
again. With ``policy.idle_charge_below_pct`` an AGV without work below that SoC charges at a
free point instead of parking, free for work all the while (opportunity charging).

Energy: driving is booked from SUMO's odometer at every leg end and SoC sample, at the empty
or loaded rate; the idle draw runs all the time (:mod:`agv_des.sim.battery`).

Breakdowns (optional ``[breakdowns]``): each AGV fails after an exponential time with mean
``mtbf_h`` (its own generator) and is repaired after an exponential time with mean
``mttr_min``. A failure takes effect at once when the AGV stands waiting (idle, in a line)
or drives: a driving AGV stops where it is, between two nodes if need be, and the AGVs
planned through the cells it covers wait for it (the action dependency graph of
:mod:`agv_des.sumo.execution`) until it is repaired and drives on along its plan. During a
load, an unload or a charging session it takes effect when that activity ends. While
broken it stays put (state ``broken``). A task not yet loaded is re-dispatched (back to the front of the queue, the
pickup slot freed when it drives away); a load already on board is delivered after the
repair. The slot a broken AGV stands on stays held until it drives away.

Moves aside: while an AGV stands waiting it is *movable*; the world may interrupt it with a
committed route out of someone's way (:mod:`agv_des.sim.traffic`); it drives that route,
takes the parking place at its end, and goes on waiting.
"""

from __future__ import annotations

import logging
from typing import Generator

import numpy as np
import simpy

from agv_des.errors import SimulationError
from agv_des.sim.battery import Battery
from agv_des.sim.charging import ChargeSession, Charging
from agv_des.sim.dispatch import _task_pct
from agv_des.sim.lines import InLine, _Hold
from agv_des.sim.services import AgvServices
from reports.log import ConflictRecord, StateSpan, TaskRecord

__all__ = ["Agv"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]


#: A rescued AGV is topped up to this many % above ``charge_below_pct``.
RESCUE_MARGIN_PCT = 5.0

#: Routes recorded before they are folded into the AGV's route pieces (``record_route``).
ROUTE_FOLD = 64


class _TaskAbandoned(Exception):
    """Unwinds :meth:`Agv.do_task` after a breakdown before loading (the task is requeued)."""


class Agv(InLine, Charging):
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
        self.offer: simpy.Event | None = None   # on its way to park: a task may come
        self.idle_since = 0.0
        self.odometer_booked = 0.0
        self.distance_m = 0.0
        self.distance_loaded_m = 0.0
        self.tasks_done = 0
        self._new_routes: list[np.ndarray] = []   # driven, not yet in the world's route book
        self.held: list[_Hold] = []
        self.arrival: simpy.Event | None = None
        self.charging: ChargeSession | None = None
        self.open_goal: Cell | None = None   # where it drives open to a task (offer)
        self.broken_pending = False
        self.breakdowns = 0
        self.movable = False
        self.ticket = None
        self.free_at: tuple[Cell, float] | None = None   # on its last leg: where, when free
        self.promised: TaskRecord | None = None   # the task kept for it (look-ahead)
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
        self.world.show_state(self.idx, state)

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
        to_pickup = {p: w.distance_m(self.cell, w.stations[p]) for p in w.pickup_options(task)}
        return _task_pct(w, task, to_pickup, self.battery.capacity_wh)

    def can_afford(self, task: TaskRecord) -> bool:
        self.book_now()
        return self.soc - self.energy_needed_pct(task) >= self.world.policy.reserve_pct

    def needs_charge(self) -> bool:
        self.book_now()
        return self.soc < self.world.policy.charge_below_pct

    # -- the process ----------------------------------------------------------------------
    def run(self) -> Generator:
        w = self.world
        while True:
            if self.promised is not None and self.needs_charge():
                w.dispatcher.give_back(self)   # (a breakdown or a flat pack gave it back already)
            if self.battery.flat:
                yield from self.strand()
                continue
            if self.needs_charge():
                yield from self.charge("low")
                continue
            if self.broken_pending:
                yield from self._repair()
                continue
            task = w.dispatcher.task_for(self)
            if task == "charge":
                yield from self.charge("task")
                continue
            if task is None:
                charger = self.idle_charger()
                if charger is not None or not self._parked():
                    # an opportunity charge, or to a parking place: a task may come meanwhile
                    offer = yield from (self.idle_charge(charger) if charger is not None
                                        else self._park())
                    if isinstance(offer, tuple):
                        try:
                            yield from self.do_task(*offer)
                        except _TaskAbandoned:
                            pass
                    continue
                self.set_state("idle")
                self.idle_since = self.env.now
                self.wake = self.env.event()
                w.dispatcher.agv_idle(self)
                task = yield from self._standby(self.wake, "idle")
                self.wake = None
                if task is None or task in ("broken", "idle_charge"):
                    continue
                if task == "charge":  # its idle draw took it low, or it cannot afford a task
                    yield from self.charge("low" if self.needs_charge() else "task")
                    continue
            try:
                yield from self.do_task(task)
            except _TaskAbandoned:
                continue

    def _parked(self) -> bool:
        """Whether it stands on a parking place it holds."""
        return any(h.cell == self.cell and h.cell in self.world.parking.names for h in self.held)

    def _park(self) -> Generator:
        """Drive to a parking place: the nearest free one, or (``policy.park = "depot"``) its
        own depot when that is free, or (``"waiting"``) the nearest free waiting point while
        there is one."""
        w = self.world
        place = None
        if w.policy.park == "depot" and w.parking.claimed_by(self.depot_cell) is None:
            place = self.depot_cell
        elif w.policy.park == "waiting":
            place = w.parking.nearest_free(self.cell, among=w.parking.waiting)
        if place is None:
            place = w.parking.nearest_free(self.cell)
        if place is None:  # cannot happen: there are at least as many depots as AGVs
            raise SimulationError(f"AGV {self.idx}: no free parking place")
        self.take_place(place)
        if not w.policy.redirect_parking or place == self.cell:
            yield from self.go(place, "parking")
            return None
        return (yield from self._drive_open(place, "parking"))

    def _drive_open(self, goal: Cell, state: str) -> Generator:
        """Drive to ``goal`` (a parking place, a point for an opportunity charge) open to a
        task on the way (``policy.redirect_parking``, the dispatcher): returns ``(task,
        route)`` when one is given, ``None`` once it has arrived."""
        w = self.world
        self.set_state(state)
        route = yield from self._plan_to(goal, state)
        self._set_off(route, state)
        self.offer = self.env.event()
        self.open_goal = goal
        self.idle_since = self.env.now
        w.dispatcher.agv_parking(self)
        yield self.arrival | self.offer
        w.dispatcher.withdraw(self)
        offer, self.offer = self.offer, None
        if offer.triggered and offer.value is not None:
            return offer.value, route
        yield from self._arrived(route.cells[-1])
        return None

    def dispatch_cell(self) -> tuple[Cell, float]:
        """Where the dispatcher sees this AGV, with the metres it drives before it can set off
        from there: where it stands (0 m); on its way to park, the cell at which it can still
        leave its route (``policy.redirect_parking``), and the metres it drives there at top
        speed in the time it takes; else the place it drives to (its time there as well)."""
        if self.offer is None or self.offer.triggered:
            return self.cell, 0.0
        bp = self._branch_point()
        if bp is not None:
            return bp[1], (bp[2] - self.env.now) * self.world.fleet.speed_mps
        return self.open_goal, 0.0

    def take_place(self, place: Cell) -> None:
        """Hold the parking place ``place`` (claimed in the registry) until it drives away."""
        w = self.world
        w.parking.take(place, self.idx)
        if not any(h.cell == place for h in self.held):
            self.held.append(_Hold(place, lambda: w.parking.release(place, self.idx)))

    def _standby(self, event: simpy.Event, state: str) -> Generator:
        """Wait for ``event`` standing where it is; returns its value.

        Meanwhile the AGV is movable: the world may interrupt it with a committed route out of
        someone's way (``cause = ("aside", route, place)``); it drives that route, holds the
        parking place at its end, and waits on. A breakdown while it waits is repaired here.
        """
        while True:
            if self.broken_pending and state != "idle":
                yield from self._repair()
                self.set_state(state)
            if event.triggered:
                return event.value
            self.movable = True
            try:
                value = yield event
                self.movable = False
                return value
            except simpy.Interrupt as intr:
                self.movable = False
                kind, route, place = intr.cause
                if kind == "flat":  # the idle draw emptied the pack while it waited
                    if state == "idle":
                        self.world.dispatcher.withdraw(self)
                    yield from self.strand()
                    if state == "idle":
                        return None  # back to the main loop: charge, then idle again
                    continue
                if kind != "aside":  # pragma: no cover - only the world interrupts
                    raise
                if place in self.world.parking.names:
                    self.take_place(place)
                yield from self._drive(route, "parking")
                self.set_state(state)

    def strand(self) -> Generator:
        """The pack ran flat: the AGV stays where it stands (an obstacle, holding what it
        holds) until it is rescued after ``policy.rescue_min``: a mobile charger or a battery
        swap tops it up in place to :data:`RESCUE_MARGIN_PCT` above ``charge_below_pct``,
        enough to finish what it was doing and reach a charger, and it carries on.

        Counted once per event (``depletions``); a ``stranded`` record in ``conflicts.csv``.
        Today a pack found flat while the AGV drives is noticed at the end of that leg.
        """
        w = self.world
        w.dispatcher.give_back(self)
        state = self.state
        self.set_state("stranded")
        rescue_s = w.policy.rescue_min * 60.0
        w.log.conflicts.append(ConflictRecord(self.env.now, "stranded", self.idx, rescue_s,
                                              f"ran flat at {self.cell}"))
        yield self.env.timeout(rescue_s)
        self.battery.top_up(self.env.now, min(w.policy.charge_below_pct + RESCUE_MARGIN_PCT,
                                              100.0))
        w.note_progress()
        self.set_state(state)

    def fail(self) -> None:
        """A breakdown happens now (see the module docstring for when it takes effect)."""
        self.broken_pending = True
        self.world.dispatcher.give_back(self)   # a task kept for it goes to another
        if self.wake is not None and not self.wake.triggered and (
                self.movable or self.state == "idle_charging"):  # idle: at once
            self.world.dispatcher.withdraw(self)
            self.wake.succeed("broken")
        elif self.ticket is not None and self.movable and self.ticket.changed is not None \
                and not self.ticket.changed.triggered:  # waiting in a line: at once
            self.ticket.changed.succeed()
        elif self.arrival is not None and not self.arrival.triggered:  # on its way: at once
            self.broken_pending = False
            self.env.process(self._break_on_the_way())

    def _break_on_the_way(self) -> Generator:
        """A breakdown while driving: the AGV stops where it is (between two nodes if need
        be) and blocks the cells it covers until repaired; AGVs due through them wait for
        it (the dependency graph), then it drives on along its plan."""
        w = self.world
        self.breakdowns += 1
        resume_state = self.state
        self.set_state("broken")
        repair_s = w.repair_time_s(self.idx)
        where = w.halt(self.idx, self.env.now + repair_s)
        w.log.conflicts.append(ConflictRecord(self.env.now, "breakdown", self.idx, repair_s,
                                              f"broken down on the way, {where}"))
        yield self.env.timeout(repair_s)
        w.note_progress()
        if self.state == "broken":
            self.set_state(resume_state)
        w.schedule_failure(self)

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
            task.assigned_s = task.started_s = None
            if task.from_group:   # its pickup is chosen again by the AGV that takes it
                task.origin, task.from_group = task.from_group, ""
            self.world.dispatcher.requeue(task)
            yield from self._repair()
            raise _TaskAbandoned
        yield from self._repair()

    def do_task(self, task: TaskRecord, under_way=None) -> Generator:
        """Carry ``task``; ``under_way``: the route to a parking place it is driving, which
        it leaves for the pickup where it still can."""
        self.task = task
        task.agv = self.idx
        if task.assigned_s is None:
            task.assigned_s = self.env.now
        task.started_s = self.env.now
        w = self.world
        if task.origin in w.groups:  # from a group: the station decided now
            task.from_group = task.origin
            task.origin = w.choose_station(self, w.pickup_options(task), "load")
        task.arrived_pickup_s = yield from self._visit(task, task.origin, "to_pickup",
                                                       "loading", "load", under_way)
        self.loaded = True
        task.picked_s = self.env.now
        yield from self._checkpoint(task)
        if task.destination in w.groups:  # to a group: the station decided now
            task.group = task.destination
            task.destination = w.choose_station(self, w.drop_options(task), "unload")
        task.arrived_drop_s = yield from self._visit(task, task.destination, "to_drop",
                                                     "unloading", "unload")
        self.loaded = False
        task.delivered_s = self.env.now
        w.dispatcher.not_finishing(self)   # (it may go to charge next: no task kept from now)
        self.tasks_done += 1
        self.task = None
        yield from self._checkpoint(task)

    def _visit(self, task: TaskRecord, station: str, travel: str, work: str,
               kind: str, under_way=None) -> Generator:
        """Get the station's slot (its line), drive there, do the work (``kind`` ``"load"``
        or ``"unload"``, its time drawn as it starts: :mod:`agv_des.sim.handling`); returns
        the arrival time."""
        w = self.world
        yield from self._enter(w.station_servers[station], travel, "waiting_queue",
                               "waiting_station", under_way)
        arrived = self.env.now
        yield from self._checkpoint(task)
        self.set_state(work)
        if kind == "unload":
            self._finishing(station, self.cell, 0.0)
        contact_w = w.contacts.get(station)
        if contact_w:   # charging contacts: it charges while it works (agv_des.sim.charging)
            self.start_contact(station, contact_w)
        yield self.env.timeout(w.handling.draw(station, kind))
        if contact_w:
            self.end_charging(self.env.now)
        w.note_progress()
        return arrived

    def _granted(self, server, t, travel: str) -> None:
        """``t``'s slot is granted (the drive onto it follows): on the way to the drop, the
        dispatcher may keep a task for the AGV from now (:mod:`agv_des.sim.dispatch`,
        *Look-ahead*)."""
        if travel == "to_drop":
            self._finishing(server.name, t.cell, self.world.distance_m(self.cell, t.cell))

    def _finishing(self, station: str, cell: Cell, metres: float) -> None:
        """It expects to be free at ``cell`` (``station``'s slot) once it has driven
        ``metres`` there at top speed and unloaded (the station's mean time)."""
        w = self.world
        if not w.dispatcher.look_ahead or self.broken_pending or self.state == "broken":
            return   # (a breakdown to be repaired first: no estimate, it is not finishing)
        self.free_at = (cell, self.env.now + metres / w.fleet.speed_mps
                        + w.handling.mean(station, "unload"))
        w.dispatcher.finishing_from(self)

    def go(self, goal: Cell, state: str) -> Generator:
        """Drive to ``goal`` along a planned route; frees what was held for the cell it leaves
        once the route is committed."""
        self.set_state(state)
        if goal == self.cell:
            return
        route = yield from self._plan_to(goal, state)
        yield from self._drive(route, state)

    def _plan_to(self, goal: Cell, state: str) -> Generator:
        """A committed route from where it stands to ``goal``, asked for again every
        ``retry_s`` while none is found."""
        w = self.world
        while True:
            route = yield w.traffic.request(self.idx, goal, battery=self.soc,
                                           urgent=w.is_urgent(self))
            if route is not None:
                return route
            w.log.replans += 1
            w.log.conflicts.append(ConflictRecord(self.env.now, "plan_failed", self.idx,
                                                  w.retry_s, f"no route {self.cell} -> {goal}"))
            self.set_state("waiting_traffic")
            yield self.env.timeout(w.retry_s)
            self.set_state(state)

    def _drive(self, route, state: str) -> Generator:
        """Drive a committed route to its end (the route's first cell is where it stands)."""
        self._set_off(route, state)
        yield self.arrival
        yield from self._arrived(route.cells[-1])

    def _set_off(self, route, state: str) -> None:
        """Hand a committed route to SUMO; ``self.arrival`` fires at its end."""
        self.set_state(state)
        if route.cells[-1] != self.cell:  # a step aside and back keeps what it holds here
            self._leave(self.cell)
        self._note_route(route)
        self.arrival = self.env.event()
        self.world.drive(self.idx, route)

    def _note_route(self, route, first: int = 0) -> None:
        """Record a route for the reports (its planned waits, the route plot, the cells'
        visits and waits), from its cell ``first`` on (1: a branch, whose first cell the
        route before it passes)."""
        w = self.world
        if route.wait_steps:
            w.log.conflicts.append(ConflictRecord(
                self.env.now, "wait", self.idx, route.wait_steps * w.traffic.step_s,
                f"rank {route.priority_rank + 1}/{route.batch_size}"))
        cells = route.cells
        self.record_route(cells)
        for i in range(first, len(cells)):
            c = cells[i]
            if i and c == cells[i - 1]:
                w.log.cell_waits[c] = w.log.cell_waits.get(c, 0) + 1
            else:
                w.log.cell_visits[c] = w.log.cell_visits.get(c, 0) + 1

    def _arrived(self, cell: Cell) -> Generator:
        """It stands at ``cell``, the end of its drive: book the energy driven."""
        self.arrival = None
        self.cell = cell
        self.book_energy()
        if self.battery.flat and self.charging is None:
            yield from self.strand()

    def record_route(self, cells) -> None:
        """Keep what the route plot draws of a route: it goes, as an ``(n, 2)`` int16 array,
        waits collapsed, into the world's :class:`reports.spline.RouteBook`, a
        :data:`ROUTE_FOLD` at a time, where the fleet's pieces stay in bounded memory. Kept
        whole, the distinct routes had grown by 0.75 MB an hour on warehouse_100 (some 3400
        an hour, 0.5 kB each) and before that, as lists of cell tuples, by 7 MB."""
        a = np.asarray(cells, dtype=np.int16).reshape(-1, 2)
        if len(a) > 1:
            a = a[np.r_[True, np.any(a[1:] != a[:-1], axis=1)]]
        self._new_routes.append(a)
        if len(self._new_routes) >= ROUTE_FOLD:
            self.fold_routes()

    def fold_routes(self) -> None:
        """Give the routes recorded so far to the world's route book."""
        if self._new_routes:
            self.world.route_book.add(self.idx, self._new_routes)
            self._new_routes = []

    def _leave(self, cell: Cell) -> None:
        """A route away from ``cell`` is committed: free what was held for that cell."""
        keep = []
        for h in self.held:
            if h.cell == cell:
                h.release()
            else:
                keep.append(h)
        self.held = keep
