"""The world of one shift: what the SimPy processes share, and the processes that are not AGVs.

:class:`World` holds the clock (SimPy), SUMO (:mod:`agv_des.sumo`), the traffic planner
(:mod:`agv_des.sim.traffic`), the dispatcher, the resources, the log, and the processes of
arrivals, the SUMO stepper, the SoC sampler and the watchdog; every AGV is one
:class:`~agv_des.sim.agv.Agv` process that sees the world only through
:class:`~agv_des.sim.services.AgvServices`.

Randomness: one ``numpy.random.SeedSequence(seed)`` is spawned into independent children
for the task stream (one child per flow), initial SoC draws, and the planner. The task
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

from agv_des.errors import SimulationError
from agv_des.sim.agv import Agv
from agv_des.sim.arrivals import task_stream
from agv_des.sim.battery import Battery
from agv_des.sim.dispatch import Dispatcher
from agv_des.sim.stop import StopRequest
from agv_des.sim.traffic import Route, Traffic
from agv_des.sumo.start import start_sumo
from agv_des.version import package_version
from planner.registry import single_agent
from planner.astar import astar
from planner.distance import distance_field
from planner.errors import PlannerError
from planner.grid import Cell
from reports.log import ConflictRecord, RunLog, SocSample, TaskRecord, VehicleRecord

__all__ = ["World", "WATCHDOG_S", "SOC_SAMPLE_S"]

log = logging.getLogger(__name__)

SOC_SAMPLE_S = 60.0  #: interval of soc_trace samples (s)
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
        self.load_s = float(scenario.tasks.load_s)
        self.unload_s = float(scenario.tasks.unload_s)
        self.due_s = scenario.tasks.due_s
        self.stations: dict[str, Cell] = dict(scenario.stations)
        self.depots: dict[str, Cell] = dict(scenario.depots)
        self.chargers = dict(scenario.chargers)   # name -> ChargerSpec (cells, power, ...)
        self._site_cells = set(self.stations.values()) | {
            p for c in self.chargers.values() for p in c.cells}
        self.planner_name = planner or scenario.planner.name
        self.retry_s = max(5.0, 2 * scenario.plan_step_s)
        self.max_charge_s = 24 * 3600.0
        self._progress = progress
        #: when a list: every route handed to SUMO, as (t, agv, cells, times) (benchmarks)
        self.trace = trace
        self.stop = stop
        self.signum: int | None = None
        self.sumo_failed = False
        self._abort_reason: str | None = None
        self._last_progress = 0.0
        self._aside: dict[int, Route] = {}
        self._distance_cache: dict[Cell, np.ndarray] = {}

        self.env = simpy.Environment()
        self.log = RunLog(scenario=scenario.name, seed=self.seed, fleet_size=self.fleet.count,
                          shift_hours=self.hours, warmup_hours=scenario.shift.warmup_h,
                          scenario_hash=scenario.hash, version=package_version(),
                          planner=self.planner_name, soc_sample_s=SOC_SAMPLE_S)
        ss = np.random.SeedSequence([self.seed, 0])
        soc_seq, plan_seq, fault_seq = ss.spawn(3)
        # one failure stream per AGV: a fleet of 8 fails like the first 8 AGVs of a fleet of 20
        self._fault_rngs = [np.random.default_rng(c) for c in fault_seq.spawn(self.fleet.count)]
        self.breakdowns = scenario.breakdowns
        self.station_res = {name: simpy.Resource(self.env, capacity=1) for name in self.stations}
        self.charger_res = {name: simpy.Resource(self.env, capacity=len(c.cells))
                            for name, c in self.chargers.items()}
        self._free_points = {name: list(range(len(c.cells))) for name, c in self.chargers.items()}

        self.traffic = Traffic(self.env, self.grid, connectivity=scenario.connectivity,
                               dt_steps=scenario.dt_steps, step_s=scenario.plan_step_s,
                               planner=single_agent(self.planner_name),
                               planner_options=scenario.planner.options(self.planner_name),
                               seed=int(plan_seq.generate_state(1)[0] % (2**31)),
                               on_plan=self._on_plan, on_conflict=self._on_conflict,
                               blockers=self._blockers, on_aside=self._move_aside)
        self.dispatcher = Dispatcher(self, self.policy.dispatch)
        self.mover = start_sumo(scenario, out_dir, gui=gui, seed=self.seed)
        socs = self.fleet.initial_socs(np.random.default_rng(soc_seq))
        self.agvs: list[Agv] = []
        depot_names = list(self.fleet.depots)
        for i in range(self.fleet.count):
            name = depot_names[i]
            self.traffic.place(i + 1, self.depots[name])
            self.mover.add_agv(i + 1, self.depots[name])
            battery = Battery(capacity_wh=self.fleet.capacity_wh,
                              energy_wh=self.fleet.capacity_wh * socs[i] / 100.0,
                              idle_w=self.fleet.idle_w)
            self.agvs.append(Agv(self, i + 1, name, self.depots[name], battery))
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
        field = self._distance_cache.get(b)
        if field is None:
            field = distance_field(self.grid, b, connectivity=self.scenario.connectivity)
            self._distance_cache[b] = field
        return float(field[a[1], a[0]]) * self.grid.pitch

    def odometer_m(self, agv: int) -> float:
        """Metres AGV ``agv`` has driven in SUMO."""
        return self.mover.distance_m(agv)

    def nearest_charger_m(self, cell: Cell) -> float:
        return min(self.distance_m(cell, p) for c in self.chargers.values() for p in c.cells)

    def is_site(self, cell: Cell) -> bool:
        return cell in self._site_cells

    def is_urgent(self, agv: Agv) -> bool:
        return agv.idx in self.urgent

    def choose_charger(self, agv: Agv) -> tuple[str, simpy.Resource]:
        """The charger with the fewest AGVs ahead (queued + charging - points), then nearest."""
        def key(name: str):
            res = self.charger_res[name]
            ahead = len(res.queue) + res.count - res.capacity
            return (max(ahead, -1) if ahead < 0 else ahead,
                    min(self.distance_m(agv.cell, p) for p in self.chargers[name].cells), name)
        name = min(self.chargers, key=key)
        return name, self.charger_res[name]

    def take_charging_point(self, charger: str) -> tuple[int, Cell]:
        free = self._free_points[charger]
        if not free:  # the resource's capacity equals the number of points
            raise SimulationError(f"charger {charger}: granted with no free point")
        idx = free.pop(0)
        return idx, self.chargers[charger].cells[idx]

    def release_charging_point(self, charger: str, idx: int) -> None:
        self._free_points[charger].append(idx)
        self._free_points[charger].sort()

    def drive(self, agv: int, route: Route) -> None:
        """Hand a committed route to SUMO; wakes the stepper."""
        for done in self.mover.advance(self.env.now):  # catch SUMO up before the new route
            self._arrived(done)
        self.mover.drive(agv, route.cells, route.times)
        if self.trace is not None:
            self.trace.append((self.env.now, agv, route.cells, route.times))
        if not self._motion.triggered:
            self._motion.succeed()

    def _arrived(self, agv_idx: int) -> None:
        self._last_progress = self.env.now
        agv = self.agvs[agv_idx - 1]
        if self._aside.pop(agv_idx, None) is not None:  # back from stepping aside
            agv.book_energy()
            agv.set_state("idle")
            self.dispatcher.agv_idle(agv)
            return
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

    def _on_conflict(self, kind: str, agv: int, detail: str) -> None:
        self.log.conflicts.append(ConflictRecord(self.env.now, kind, agv, 0.0, detail))

    def _blockers(self, stuck: list[int], goals: list[Cell]) -> list[int]:
        """Idle AGVs standing on the stuck AGVs' shortest paths (they may step aside)."""
        on_paths: set[Cell] = set()
        for agv, goal in zip(stuck, goals):
            try:
                on_paths.update(astar(self.grid, self.traffic.cells[agv], goal,
                                      connectivity=self.scenario.connectivity).cells)
            except PlannerError:
                continue
        return [a.idx for a in self.dispatcher.idle
                if a.idx not in self._aside and a.cell in on_paths]

    def _move_aside(self, agv_idx: int, route: Route) -> None:
        """Drive an idle AGV out of the way and back (deadlock resolution)."""
        agv = self.agvs[agv_idx - 1]
        self.dispatcher.withdraw(agv)
        self._aside[agv_idx] = route
        agv.set_state("parking")
        agv.record_route(route.cells)
        self.drive(agv_idx, route)

    def _on_plan(self, t: float, n: int, seconds: float) -> None:
        self.log.planner_calls += 1
        self.log.planner_seconds += seconds

    # -- processes ------------------------------------------------------------------------
    def _arrivals(self):
        for i, (t, origin, dest) in enumerate(task_stream(self.scenario, self.seed, self.horizon_s)):
            if t > self.env.now:
                yield self.env.timeout(t - self.env.now)
            task = TaskRecord(id=i + 1, origin=origin, destination=dest, created_s=self.env.now,
                              due_s=None if self.due_s is None else self.env.now + self.due_s)
            self.log.tasks.append(task)
            self.dispatcher.add_task(task)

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

    def _sampler(self):
        while True:
            for a in self.agvs:
                if a.charging is None:
                    a.book_energy()
                if a.charging is not None:
                    a.charge_until(self.env.now)
                b = a.battery
                self.log.soc_samples.append(SocSample(self.env.now, a.idx, round(a.soc, 6),
                                                      round(b.consumed_wh, 6), round(b.charged_wh, 6)))
            if self._progress is not None:
                self._progress(self.env.now, sum(1 for t in self.log.tasks if t.delivered_s))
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
                    break
                env.step()
        except SimulationError as exc:
            self.abort(str(exc))
            self.sumo_failed = True
        finally:
            self.log.wall_seconds = time.perf_counter() - t0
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
        if sumo:
            self.mover.advance(end)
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
                tasks_done=a.tasks_done, depletions=a.battery.depleted))
            self.log.routes[a.idx] = a.routes
        self.log.collisions = self.mover.collisions
        self.log.teleports = self.mover.teleports
        self.log.min_separation_m = self.mover.min_separation_m

    def note_progress(self) -> None:
        """Something moved forward (an arrival, a load, a charge): feeds the watchdog."""
        self._last_progress = self.env.now

    def _watchdog(self):
        """End a run that makes no progress for WATCHDOG_S while work is waiting."""
        while True:
            yield self.env.timeout(60.0)
            waiting = [a.idx for a in self.agvs if a.state == "waiting_traffic"]
            if not (waiting or self.dispatcher.open):
                self._last_progress = self.env.now
                continue
            if self.env.now - self._last_progress >= WATCHDOG_S:
                who = (f"AGVs {', '.join(map(str, waiting))} waiting for a route" if waiting
                       else f"{len(self.dispatcher.open)} open tasks and no AGV serving them")
                self.log.conflicts.append(ConflictRecord(self.env.now, "watchdog", None,
                                                         self.env.now - self._last_progress, who))
                self.abort(f"watchdog: no progress for {WATCHDOG_S / 60:g} min; {who}")
                return

    def close(self) -> None:
        self.mover.close()


