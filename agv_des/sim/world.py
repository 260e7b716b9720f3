"""The world of one shift: what the SimPy processes share, and the processes that are not AGVs.

:class:`World` holds the clock (SimPy), SUMO (:mod:`agv_des.sumo`), the traffic planner
(:mod:`agv_des.sim.traffic`), the dispatcher, the resources, the log, and the processes of
arrivals, the SUMO stepper, the SoC sampler and the watchdog; every AGV is one
:class:`~agv_des.sim.agv.Agv` process that sees the world only through
:class:`~agv_des.sim.services.AgvServices`.

Randomness: one ``numpy.random.SeedSequence(seed)`` is spawned into independent children
for the task stream (one child per flow), initial SoC draws, the planner, the breakdowns
and the handling times at the stations (:mod:`agv_des.sim.handling`). The task
stream depends only on the seed and the flows, never on the fleet: sweeps over fleet size
use common random numbers.
"""

from __future__ import annotations

import logging
import math
import signal
import time
from typing import Callable

import numpy as np
import simpy

from agv_des.errors import RunStopped, SimulationError
from agv_des.sim.agv import Agv
from agv_des.sim.arrivals import task_stream
from agv_des.sim.battery import Battery
from agv_des.sim.charging import CONTACT_EFFICIENCY, idle_sessions
from agv_des.sim.handling import Handling
from agv_des.sim.dispatch import Dispatcher, affordable
from agv_des.sim.places import Parking, Server
from agv_des.sim.stop import StopRequest
from agv_des.sim.swap import Rack
from agv_des.sim.traffic import Route, Traffic
from agv_des.sumo.start import start_sumo
from agv_des.version import package_version
from planner.registry import single_agent
from planner.distance import distance_field
from planner.errors import PlanningInterrupted
from planner.grid import Cell
from reports.log import ConflictRecord, RunLog, SocSample, TaskRecord, VehicleRecord
from reports.spline import RouteBook

__all__ = ["World", "WATCHDOG_S", "SOC_SAMPLE_S"]

log = logging.getLogger(__name__)

SOC_SAMPLE_S = 60.0  #: interval of soc_trace samples (s)
#: The urgency of an AGV of ``policy.urgent_agvs``: above every task priority (0-100).
URGENT_AGV = 101
#: The watchdog ends a run after this many simulated seconds without progress (no arrival,
#: no load or unload finished, no charging) while tasks are open or AGVs wait for a route.
WATCHDOG_S = 30 * 60.0


class World:
    """Everything the processes of one shift share."""

    def __init__(self, scenario, *, seed: int, hours: float, out_dir: str,
                 planner: str | None = None, gui: bool = False,
                 progress: Callable[[float, int], None] | None = None,
                 trace: list | None = None, stop: StopRequest | None = None) -> None:
        if scenario.connectivity != 4:
            # the planner gives every move one step; in SUMO a diagonal is sqrt(2) longer, so
            # execution would fall behind the plan on every diagonal
            raise SimulationError(f"{scenario.path}: layout.connectivity: the simulation moves "
                                  f"AGVs 4-connected, got {scenario.connectivity} (8 is for "
                                  "'agv-des plan' and 'agv-des mapf')")
        self.scenario = scenario
        self.seed = int(seed)
        self.hours = float(hours)
        self.horizon_s = self.hours * 3600.0
        self.grid = scenario.grid
        self.fleet = scenario.fleet
        self.policy = scenario.policy
        self.due_s = scenario.tasks.due_s
        self.stations: dict[str, Cell] = dict(scenario.stations)
        self.groups: dict[str, tuple[str, ...]] = dict(scenario.groups)
        #: stations with charging contacts -> W into the AGV while it works there
        self.contacts = {n: scenario.contact_kw(n) * 1000.0 * CONTACT_EFFICIENCY
                         for n in self.stations if scenario.contact_kw(n) > 0}
        self.depots: dict[str, Cell] = dict(scenario.depots)
        self.chargers = dict(scenario.chargers)   # name -> ChargerSpec (cells, power, ...)
        self.planner_name = planner or scenario.planner.name
        self.retry_s = max(5.0, 2 * scenario.plan_step_s)
        self.max_charge_s = 24 * 3600.0
        self._progress = progress
        #: when a list: every route handed to SUMO, as (t, agv, cells, times), and a branch
        #: off the plan under way as (t, agv, cells, times, "redirect", node) (benchmarks; a
        #: late AGV's re-planned route replaces one under way and is not in it: the replay
        #: of benchmarks/shift.py is the SUMO cost of runs without execution delays)
        self.trace = trace
        self.stop = stop
        self.signum: int | None = None
        self.sumo_failed = False
        self._abort_reason: str | None = None
        self._last_progress = 0.0
        self._distance_cache: dict[Cell, np.ndarray] = {}
        self._charger_m: dict[Cell, float] = {}

        self.env = simpy.Environment()
        self.log = RunLog(scenario=scenario.name, seed=self.seed, fleet_size=self.fleet.count,
                          shift_hours=self.hours, warmup_hours=scenario.shift.warmup_h,
                          scenario_hash=scenario.hash, version=package_version(),
                          planner=self.planner_name, soc_sample_s=SOC_SAMPLE_S,
                          shift_start_s=scenario.shift.start_s)
        ss = np.random.SeedSequence([self.seed, 0])
        soc_seq, plan_seq, fault_seq, handling_seq = ss.spawn(4)   # (more: append)
        self.handling = Handling(scenario, handling_seq)
        # one failure stream per AGV: a fleet of 8 fails like the first 8 AGVs of a fleet of 20
        self._fault_rngs = [np.random.default_rng(c) for c in fault_seq.spawn(self.fleet.count)]
        self.breakdowns = scenario.breakdowns
        visits = self.log.station_visits
        self.station_servers = {
            name: Server(self.env, name, "station", (cell,), scenario.station_queues.get(name, ()),
                         visits) for name, cell in self.stations.items()}
        #: swap stations -> their racks of spare packs (agv_des.sim.swap)
        self.racks = {name: Rack(c, self.fleet.capacity_wh)
                      for name, c in self.chargers.items() if c.swaps}
        self.charger_servers = {
            name: Server(self.env, name, "charger", tuple(c.cells), tuple(c.queue), visits)
            for name, c in self.chargers.items()}
        self.log.stations = tuple(self.stations)
        # waiting points first: on equal distance an AGV waits off the depots
        places = {cell: name for name, cell in scenario.waiting.items()}
        places.update({cell: name for name, cell in self.depots.items()})
        self.parking = Parking(places, self.distance_m, frozenset(scenario.waiting.values()))

        self.traffic = Traffic(self.env, self.grid, connectivity=scenario.connectivity,
                               dt_steps=scenario.dt_steps, step_s=scenario.plan_step_s,
                               planner=single_agent(self.planner_name),
                               planner_options=scenario.planner.options(self.planner_name),
                               seed=int(plan_seq.generate_state(1)[0] % (2**31)),
                               on_plan=self._on_plan, on_conflict=self._on_conflict,
                               blockers=self._blockers, on_aside=self._move_aside,
                               should_stop=self._should_stop, turn_steps=scenario.turn_steps)
        self.dispatcher = Dispatcher(self, self.policy.dispatch)
        self.mover = start_sumo(scenario, out_dir, gui=gui, seed=self.seed)
        self.mover.should_stop = self._should_stop
        self.mover.lags = self.log.arrival_lags   # kept on disk (reports.spool)
        self.mover.on_graph_wait = self._on_graph_wait
        self.mover.on_stall = self._on_stall
        self.mover.on_overtake = self._on_overtake
        if scenario.execution.robust:
            self.traffic.accept = self.mover.accepts
            if scenario.execution.replan:
                self.traffic.late = self.mover.late
        socs = self.fleet.initial_socs(np.random.default_rng(soc_seq))
        self.agvs: list[Agv] = []
        # the pieces of the routes driven, for the route plot
        self.route_book = RouteBook(agvs=range(1, self.fleet.count + 1))
        depot_names = list(self.fleet.depots)
        for i in range(self.fleet.count):
            name = depot_names[i]
            self.traffic.place(i + 1, self.depots[name])
            self.mover.add_agv(i + 1, self.depots[name])
            battery = Battery(capacity_wh=self.fleet.capacity_wh,
                              energy_wh=self.fleet.capacity_wh * socs[i] / 100.0,
                              idle_w=self.fleet.idle_w)
            agv = Agv(self, i + 1, name, self.depots[name], battery)
            agv.take_place(self.depots[name])
            self.agvs.append(agv)
        self.urgent = set(getattr(scenario.policy, "urgent_agvs", ()) or ())
        self._motion = self.env.event()
        self.env.process(self._arrivals())
        self.env.process(self._stepper())
        self.env.process(self._sampler())
        self.env.process(self._watchdog())
        if self.breakdowns is not None:
            for a in self.agvs:
                self.schedule_failure(a)

    # -- set-up ---------------------------------------------------------------------------
    # -- services for the AGVs --------------------------------------------------------------
    def distance_m(self, a: Cell, b: Cell) -> float:
        """Exact grid path length from ``a`` to ``b`` in metres (fields cached per target)."""
        return float(self.distance_field(b)[a[1], a[0]]) * self.grid.pitch

    def distance_field(self, b: Cell) -> np.ndarray:
        """Path lengths in cells from every cell to ``b`` (cached per target)."""
        field = self._distance_cache.get(b)
        if field is None:
            field = distance_field(self.grid, b, connectivity=self.scenario.connectivity)
            self._distance_cache[b] = field
        return field

    def affordable(self, task: TaskRecord, agvs: list) -> list[tuple[Agv, float]]:
        """The AGVs of ``agvs`` that can afford ``task``, each with its metres to the pickup
        (:func:`agv_des.sim.dispatch.affordable`)."""
        return affordable(agvs, task)

    def show_state(self, agv: int, state: str) -> None:
        """An AGV's state changed: sumo-gui colours it (a no-op without the GUI)."""
        self.mover.set_state_colour(agv, state)

    def odometer_m(self, agv: int) -> float:
        """Metres AGV ``agv`` has driven in SUMO."""
        return self.mover.distance_m(agv)

    def nearest_charger_m(self, cell: Cell) -> float:
        """Path length from ``cell`` to the nearest charging point (cached per cell: every
        dispatch asks it of every task's drop station for every idle AGV)."""
        got = self._charger_m.get(cell)
        if got is None:
            got = self._charger_m[cell] = min(self.distance_m(cell, p)
                                              for c in self.chargers.values() for p in c.cells)
        return got

    def pickup_options(self, task: TaskRecord) -> tuple[str, ...]:
        """The stations ``task`` may be loaded at: its origin, or, for a ``[groups]`` group,
        the group's stations other than a fixed destination (in the group's order)."""
        group = self.groups.get(task.origin)
        if group is None:
            return (task.origin,)
        # (a station from which the task has no drop left is none: ``to`` a group of it alone)
        return tuple(s for s in group if s != task.destination and self.drop_options(task, s))

    def drop_options(self, task: TaskRecord, pickup: str | None = None) -> tuple[str, ...]:
        """The stations ``task`` may be delivered to from ``pickup`` (default: its origin):
        its destination, or, for a group, the group's stations other than the pickup."""
        group = self.groups.get(task.destination)
        if group is None:
            return (task.destination,)
        pickup = task.origin if pickup is None else pickup
        return tuple(s for s in group if s != pickup)

    def choose_station(self, agv: Agv, options: tuple[str, ...], kind: str) -> str:
        """The station of ``options`` (a group's) where ``agv`` expects to start its work
        (``kind``: ``"load"`` when a task is given, ``"unload"`` once loaded) soonest: the
        later of its drive there (at top speed) and the mean handling times of the AGVs
        that hold the station or wait in its line; ties go to the shorter drive, then to
        the group's order. An estimate: a holder still driving there counts one handling
        time, as one already at work does."""
        def key(item):
            i, name = item
            server = self.station_servers[name]
            drive_s = self.distance_m(agv.cell, self.stations[name]) / self.fleet.speed_mps
            # (the slot it stands on itself is not in its way)
            ahead = len(server.line) + sum(h is not None and h.agv != agv.idx
                                           for h in server.holder)
            return (max(drive_s, ahead * self.handling.mean(name, kind)), drive_s, i)
        return min(enumerate(options), key=key)[1]

    def is_urgent(self, agv: Agv) -> int:
        """How far ahead of the battery order ``agv`` is planned (0: not at all): above any
        task priority for an AGV of ``policy.urgent_agvs``, else the priority of the task it
        carries (Section 4.2: a material shortage makes deliveries urgent)."""
        if agv.idx in self.urgent:
            return URGENT_AGV
        return agv.task.priority if agv.task is not None else 0

    def choose_charger(self, agv: Agv) -> str:
        """The charger where ``agv`` expects to start charging soonest.

        One rule: the fewest AGVs ahead of it per charging point (``(line - free points) /
        points``: negative while points are free, so a charger with a free point always
        wins over one without), then the shortest path to the charger's nearest point, then
        the name. A point in an opportunity session counts as free: that session yields
        (:mod:`agv_des.sim.charging`); between chargers equally near, one where no session
        must yield goes first.
        """
        def key(name: str):
            server = self.charger_servers[name]
            bumps = len(idle_sessions(server, self.agvs))
            ahead = (server.ahead() - bumps) / len(server.slots)
            near = min(self.distance_m(agv.cell, p) for p in server.slots)
            return (ahead, near, bumps > 0 and server.free_slots() == 0, name)
        return min(self.chargers, key=key)

    def drive(self, agv: int, route: Route) -> None:
        """Hand a committed route to SUMO; wakes the stepper."""
        for done in self.mover.advance(self.env.now):  # catch SUMO up before the new route
            self._arrived(done)
        self.mover.drive(agv, route.cells, route.times)
        if self.trace is not None:
            self.trace.append((self.env.now, agv, route.cells, route.times))
        if not self._motion.triggered:
            self._motion.succeed()

    def redirect(self, agv: int, node: int, route: Route) -> None:
        """Hand SUMO a branch off the plan AGV ``agv`` drives: cut at its node ``node`` and
        continued along ``route`` (``Traffic.request``'s ``branch``), driven on without a
        stop where it can be."""
        for done in self.mover.advance(self.env.now):  # catch SUMO up first
            self._arrived(done)
        self.mover.redirect(agv, node, route.cells, route.times)
        if self.trace is not None:
            self.trace.append((self.env.now, agv, route.cells, route.times, "redirect", node))

    def halt(self, agv: int, until_s: float) -> str:
        """A breakdown of a driving AGV: SUMO stops it at once until ``until_s``; returns
        where it was (for the record)."""
        for done in self.mover.advance(self.env.now):  # catch SUMO up first
            self._arrived(done)
        self.mover.halt(agv, until_s)
        return self.mover.where(agv)

    def _arrived(self, agv_idx: int) -> None:
        self._last_progress = self.env.now
        agv = self.agvs[agv_idx - 1]
        if agv.arrival is not None and not agv.arrival.triggered:
            agv.arrival.succeed()

    def schedule_failure(self, agv: Agv) -> None:
        """Draw the AGV's next time to failure (exponential, mean ``mtbf_h``)."""
        if self.breakdowns is None:
            return
        delay = float(self._fault_rngs[agv.idx - 1].exponential(self.breakdowns.mtbf_h * 3600.0))

        def fire():
            yield self.env.timeout(delay)
            agv.fail()

        self.env.process(fire())

    def repair_time_s(self, agv_idx: int) -> float:
        return float(self._fault_rngs[agv_idx - 1].exponential(self.breakdowns.mttr_min * 60.0))

    def _on_graph_wait(self, t: float, agv: int, seconds: float, detail: str) -> None:
        """The dependency graph held an AGV (it waited for a late one ahead of it)."""
        self.log.conflicts.append(ConflictRecord(t, "execution_wait", agv, seconds, detail))

    def _on_stall(self, t: float, agv: int, seconds: float, detail: str) -> None:
        """An AGV under way was stuck behind another for executor.STALL_S or longer."""
        self.log.conflicts.append(ConflictRecord(t, "stalled", agv, seconds, detail))

    def _on_overtake(self, t: float, agv: int, late: int, visits: int, lateness: float) -> None:
        """The graph let an AGV go before one running late (ExecutionSpec.overtake)."""
        self.log.conflicts.append(ConflictRecord(
            t, "overtake", agv, 0.0, f"went before AGV {late} ({lateness:.0f} s late) in "
                                     f"{visits} cell{'s' if visits != 1 else ''}"))

    def _on_conflict(self, kind: str, agv: int, detail: str) -> None:
        self.log.conflicts.append(ConflictRecord(self.env.now, kind, agv, 0.0, detail))

    def _blockers(self, stuck: list[int], on_paths: set[Cell]) -> list[tuple[int, Cell]]:
        """Movable AGVs (standing waiting: idle, parked, in a line) on the stuck AGVs'
        shortest paths (the cells ``on_paths``), each with the free parking place it is sent
        to (the nearest one off those paths; its own cell when there is none: it steps aside
        and comes back)."""
        out = []
        taken: set[Cell] = set()
        for a in self.agvs:
            if a.idx in stuck or not a.movable or a.cell not in on_paths:
                continue
            place = self.parking.nearest_free(a.cell, avoid=on_paths | taken)
            out.append((a.idx, a.cell if place is None else place))
            if place is not None:
                taken.add(place)
        return out

    def _move_aside(self, agv_idx: int, route: Route) -> None:
        """A movable AGV was planned out of the way: its process drives the route."""
        agv = self.agvs[agv_idx - 1]
        place = route.cells[-1]
        if place != agv.cell and self.parking.claimed_by(place) is None:
            self.parking.take(place, agv_idx)  # claimed now, before anyone else plans there
        self.log.conflicts.append(ConflictRecord(
            self.env.now, "move_aside", agv_idx, route.arrival_s - self.env.now,
            f"from {agv.cell} to {place} ({agv.state})"))
        agv.movable = False
        agv.process.interrupt(("aside", route, place))

    def _should_stop(self) -> bool:
        return self.stop is not None and self.stop.signum is not None

    def _on_plan(self, t: float, n: int, seconds: float) -> None:
        self.log.planner_calls += 1
        self.log.planner_seconds += seconds

    # -- processes ------------------------------------------------------------------------
    def _arrivals(self):
        stream = task_stream(self.scenario, self.seed, self.horizon_s)
        for i, (t, origin, dest, priority) in enumerate(stream):
            if t > self.env.now:
                yield self.env.timeout(t - self.env.now)
            task = TaskRecord(id=i + 1, origin=origin, destination=dest, created_s=self.env.now,
                              priority=priority,
                              due_s=None if self.due_s is None else self.env.now + self.due_s)
            self.log.tasks.append(task)
            # tasks of one instant are queued together, then assigned in priority order
            self.dispatcher.add_task(task, assign=i + 1 == len(stream) or stream[i + 1][0] > t)

    def _stepper(self):
        """Advance SUMO in lock-step with SimPy.

        SUMO runs ahead, step by step, up to the next SimPy event (nothing can change a route
        before it) or the first arrival, whichever comes first; then SimPy is brought to
        SUMO's time and the arrivals become SimPy events. While no AGV moves, the stepper
        sleeps and SUMO catches up in one call when the next route is handed over.
        """
        mover = self.mover
        step = mover.step_s
        while True:
            if mover.moving_count() == 0:
                self._motion = self.env.event()
                yield self._motion
            limit = min(self.env.peek(), self.horizon_s)
            if math.floor(limit / step + 1e-9) <= mover.step_index:
                # the next SimPy event comes before the next SUMO step: let it happen first
                nxt = (mover.step_index + 1) * step
                yield self.env.timeout(max(min(limit, nxt) - self.env.now, 0.0))
                if self.env.now >= nxt - 1e-9:
                    for agv in mover.advance(self.env.now):
                        self._arrived(agv)
                continue
            arrived = mover.advance(limit, until_arrival=True)
            yield self.env.timeout(max(mover.time - self.env.now, 0.0))
            for agv in arrived:
                self._arrived(agv)
            if mover.replan_ready:
                self._replan_late()

    def _replan_late(self) -> None:
        """Re-plan the AGVs the executor found late, with their dependants, from where they
        stand (ExecutionSpec.replan); SimPy and SUMO are at the same time here."""
        mover = self.mover
        agvs, mover.replan_ready = mover.replan_ready, []
        starts = mover.replan_starts(agvs)
        try:
            routes = self.traffic.replan(starts) if starts else {}
            for agv, route in routes.items():
                mover.redrive(agv, route.cells, route.times)
        finally:
            mover.end_replan()
        for agv, cell, _, _ in starts:
            route = routes.get(agv)
            if route is None:
                mover.refused(agv)
                continue
            self.agvs[agv - 1].record_route(route.cells)
            others = ", ".join(map(str, sorted(set(routes) - {agv})))
            self.log.conflicts.append(ConflictRecord(
                self.env.now, "reroute", agv, route.arrival_s - self.env.now,
                f"re-planned late from {cell} to {route.cells[-1]}"
                + (f" with {others}" if others else "")))

    def _sampler(self):
        while True:
            for a in self.agvs:
                if a.charging is None:
                    a.book_energy()
                if a.charging is not None:
                    a.charge_until(self.env.now)
                if a.movable and a.battery.flat and a.state != "stranded":
                    a.movable = False
                    a.process.interrupt(("flat", None, None))
                elif a.movable and a.wake is not None and not a.wake.triggered \
                        and a.needs_charge():
                    # an idle AGV whose idle draw took it below the threshold goes to charge
                    self.dispatcher.withdraw(a)
                    a.wake.succeed("charge")
                elif a.movable and a.state == "idle" and a.wake is not None \
                        and not a.wake.triggered and a.idle_charger() is not None:
                    # a parked AGV below idle_charge_below_pct: a point is free now
                    self.dispatcher.withdraw(a)
                    a.wake.succeed("idle_charge")
                b = a.battery
                self.log.soc_samples.append(SocSample(self.env.now, a.idx, round(a.soc, 6),
                                                      round(b.consumed_wh, 6), round(b.charged_wh, 6)))
            if self._progress is not None:
                # (the tasks are a spool, mostly on disk: counted by the AGVs instead)
                self._progress(self.env.now, sum(a.tasks_done for a in self.agvs))
            yield self.env.timeout(SOC_SAMPLE_S)

    # -- run ------------------------------------------------------------------------------
    def run(self) -> RunLog:
        """Simulate the shift; returns the log, also when the run was stopped early.

        The run stops early, with ``complete = False`` and the reason in the log, when a
        signal was received (``stop``), when SUMO failed, or when the watchdog saw no
        progress for :data:`WATCHDOG_S` simulated seconds while work was waiting.
        """
        t0 = time.perf_counter()
        env = self.env
        end = self.horizon_s
        try:
            while self._abort_reason is None:
                if self.stop is not None and self.stop.signum is not None:
                    self.abort(f"interrupted by {signal.Signals(self.stop.signum).name}",
                               signum=self.stop.signum)
                    break
                if env.peek() >= end:
                    env.run(until=end)
                    # SUMO catches up to the end of the shift here, where a stop request
                    # still ends the run (an idle stretch can be hundreds of hours)
                    self.mover.advance(end)
                    break
                env.step()
        except SimulationError as exc:
            self.abort(str(exc))
            self.sumo_failed = True
        except (PlanningInterrupted, RunStopped):
            signum = self.stop.signum if self.stop is not None else None
            self.abort(f"interrupted by {signal.Signals(signum).name}" if signum else
                       "planning interrupted", signum=signum)
        except OSError as exc:    # the run log's spool could not be written (reports.spool)
            self.abort(str(exc))
        except Exception as exc:  # a defect: the run ends with its partial report and why
            log.exception("t=%.1f s: the simulation raised", self.env.now)
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            self.abort(f"internal error: {type(exc).__name__}" + (f": {text}" if text else ""))
        finally:
            self.log.wall_seconds = time.perf_counter() - t0
            cache = self.traffic.colony_cache
            self.log.planner_fallbacks = cache.stats["fallbacks"] if cache is not None else 0
        self._finish(env.now if self._abort_reason is not None else end)
        return self.log

    def abort(self, reason: str, *, signum: int | None = None) -> None:
        """End the run at the current time with ``complete = False`` and ``reason``."""
        if self._abort_reason is None:
            self._abort_reason = reason
            self.signum = signum
            log.info("t=%.1f s: run stopped: %s", self.env.now, reason)

    def _finish(self, end: float) -> None:
        if self._abort_reason is not None:
            self.log.complete = False
            self.log.reason = (f"{self._abort_reason} (at {end / 3600.0:.3f} h of "
                               f"{self.hours:g} h)")
            self.log.shift_hours = end / 3600.0  # the KPIs cover the simulated part
        sumo = not self.sumo_failed
        if sumo and (self._abort_reason is None or self.mover.moving_count()):
            # (a run stopped while SUMO caught up an idle stretch has nothing left to move)
            self.mover.should_stop = None
            self.mover.advance(end)
        if sumo:
            self.mover.close_stalls(end)
        for a in self.agvs:
            if a.charging is not None:
                a.end_charging(end)  # the partial charge up to the end of the shift
            if sumo:
                a.book_energy()
            a.battery.idle_until(end)
            a.close_state(end)
            self.log.vehicles.append(VehicleRecord(
                agv=a.idx, depot=a.depot, soc_start_pct=a.soc_start, soc_end_pct=a.soc,
                energy_consumed_wh=a.battery.consumed_wh, energy_charged_wh=a.battery.charged_wh,
                distance_m=a.distance_m, distance_loaded_m=a.distance_loaded_m,
                tasks_done=a.tasks_done, depletions=a.battery.depleted,
                **(self.mover.execution_times(a.idx) if sumo else {})))
            a.fold_routes()
        self.log.routes = self.route_book   # each AGV's pieces built when the report asks
        for server in list(self.station_servers.values()) + list(self.charger_servers.values()):
            self.log.station_visits.extend(server.unfinished())
        self.log.collisions = self.mover.collisions
        self.log.teleports = self.mover.teleports
        self.log.min_separation_m = self.mover.min_separation_m
        self.log.arrival_lags = self.mover.lags

    def note_progress(self) -> None:
        """Something moved forward (an arrival, a load, a charge): feeds the watchdog."""
        self._last_progress = self.env.now

    def _watchdog(self):
        """End a run that makes no progress for WATCHDOG_S while work is waiting."""
        while True:
            yield self.env.timeout(60.0)
            # every AGV that has work or wants something, whatever its state
            waiting = [a.idx for a in self.agvs
                       if a.task is not None or a.ticket is not None or a.arrival is not None
                       or a.state in ("waiting_traffic", "parking")]
            if not (waiting or self.dispatcher.open):
                self._last_progress = self.env.now
                continue
            if self.env.now - self._last_progress >= WATCHDOG_S:
                states = ", ".join(f"{a.idx} ({a.state})" for a in self.agvs if a.idx in waiting)
                who = (f"AGVs {states} with work or waiting for a route" if waiting
                       else f"{len(self.dispatcher.open)} open tasks and no AGV serving them")
                self.log.conflicts.append(ConflictRecord(self.env.now, "watchdog", None,
                                                         self.env.now - self._last_progress, who))
                self.abort(f"watchdog: no progress for {WATCHDOG_S / 60:g} min; {who}")
                return

    def close(self) -> None:
        self.mover.close()


