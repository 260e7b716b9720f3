"""The SUMO side of the simulation: the only module that imports libsumo (or traci for --gui).

One clock: SUMO time equals SimPy time. The simulation calls :meth:`SumoBridge.advance` with
the SimPy time; the bridge steps SUMO up to it (one or more SUMO steps) and reports the AGVs
that reached the end of their route during those steps, read from SUMO's own stop-event list
(``getStopStartingVehiclesIDList``) rather than by polling every vehicle.

How a planned path is executed (stops, releases, turning in place, delays, breakdowns and the
action dependency graph) is the business of :class:`agv_des.sumo.executor.PlanExecutor`
(and changing plans under way of :class:`agv_des.sumo.branches.PlanBranches`), which
this class extends: the bridge owns SUMO, its clock and the measurements.

Measured every SUMO step while any AGV moves (direct getters on the steps that can change
the record; see :meth:`SumoBridge._check_separation`):

* ``min_separation_m``: the smallest distance between two AGV *centres* in workshop
  coordinates. The centre is taken half a body length behind SUMO's front position along the
  route, on the grid's own geometry (cell centres at ``(x, y) * pitch``), not SUMO's lane
  shapes, which netconvert offsets and shortens;
* collisions as SUMO registers them (``--collision.action warn``, physical contact only:
  ``--collision.mingap-factor 0``), counted once per colliding pair and episode;
* teleports (``--time-to-teleport -1`` disables them, so any count is a fault).

libsumo exceptions become :class:`~agv_des.errors.SimulationError` carrying only the message
text, so they can cross process boundaries (sweeps) and print as one line.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import os
from typing import Callable, Protocol, Sequence

import numpy as np

from agv_des.errors import RunStopped, SimulationError
from agv_des.sumo.execution import Dependencies
from agv_des.sumo.branches import PlanBranches
from agv_des.sumo.executor import PARK_S, _collapse, _Vehicle
from agv_des.sumo.separation import (_all_pairs, _closest, _smallest, closest_involving,
                                     dist, within)
from networks.build import sumo_binary

__all__ = ["Mover", "SumoBridge", "veh_id", "sumo_seed", "SUMO_MAX_SEED"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]

#: SUMO reads ``--seed`` as a 32-bit signed integer: larger values are "not a valid integer".
SUMO_MAX_SEED = 2**31 - 1
#: Longest idle stretch SUMO catches up in one call (s of simulated time): a small fraction of
#: a second of wall time, so a stop request is seen at once even on a 720 h shift.
IDLE_CHUNK_S = 3600.0


def sumo_seed(seed: int) -> int:
    """SUMO's ``--seed`` for a run's ``seed`` (0 to 2**63 - 1): the seed itself up to
    :data:`SUMO_MAX_SEED`, so runs keep their SUMO seed; above it a value from
    ``numpy.random.SeedSequence(seed)`` in 0 .. SUMO_MAX_SEED (SUMO takes no more)."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed}")
    if seed <= SUMO_MAX_SEED:
        return seed
    return int(np.random.SeedSequence(seed).generate_state(1, np.uint32)[0] >> 1)


def veh_id(agv: int) -> str:
    """SUMO vehicle id of AGV ``agv``."""
    return f"agv{agv}"


class Mover(Protocol):
    """What the SimPy side (:class:`agv_des.sim.World`) uses of whatever moves the
    vehicles; :class:`SumoBridge` is the implementation."""

    step_s: float
    collisions: int
    teleports: int
    min_separation_m: float
    lags: Sequence[float]
    on_graph_wait: Callable[[float, int, float, str], None] | None

    @property
    def time(self) -> float: ...
    @property
    def step_index(self) -> int: ...
    def add_agv(self, agv: int, cell: Cell) -> None: ...
    def drive(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> None: ...
    def extend(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> bool: ...
    def branch_point(self, agv: int, not_before_s: float) -> tuple | None: ...
    def redirect(self, agv: int, j: int, cells: Sequence[Cell], times: Sequence[float]) -> bool: ...
    def advance(self, t: float, *, until_arrival: bool = False) -> list[int]: ...
    def distance_m(self, agv: int) -> float: ...
    def moving_count(self) -> int: ...
    def set_state_colour(self, agv: int, state: str) -> None: ...
    def halt(self, agv: int, until_s: float) -> None: ...
    def where(self, agv: int) -> str: ...
    def execution_times(self, agv: int) -> dict[str, float]: ...
    def close_stalls(self, now: float) -> None: ...
    def accepts(self, plans: list[tuple[int, Sequence[Cell], Sequence[float]]], *,
                trust_order: bool = True, cutting: dict[int, int] | None = None) -> bool: ...
    def close(self) -> None: ...


class SumoBridge(PlanBranches):
    """Runs one SUMO simulation (libsumo: one per process) for the AGVs of a shift.

    ``edges`` maps ``(cell_a, cell_b)`` to SUMO edge ids (``networks.ids``); ``into`` maps a
    cell to one edge that ends in it (where a standing vehicle waits).
    """

    def __init__(self, *, net_file: str, add_file: str | None, edges: dict[tuple[Cell, Cell], str],
                 pitch_m: float, length_m: float, vtype_id: str, step_s: float = 0.1,
                 gui: bool = False, seed: int = 0, extra_args: Sequence[str] = (),
                 measure: bool = True, max_speed_mps: float = 1.0, decel_mps2: float = 0.8,
                 robust: bool = True, turn_s: float = 0.0, delay_prob: float = 0.0,
                 delay_mean_s: float = 0.0, speed_factor: tuple[float, float] | None = None,
                 overtake_after_s: float | None = None, replan_after_s: float | None = None,
                 plan_step_s: float = 1.0, execution_seed: int = 0,
                 plan_turn_steps: int = 0, stop_s: float = 0.0) -> None:
        self.step_s = float(step_s)
        self.max_speed = float(max_speed_mps)
        #: the dependency graph is used (``[execution] robust``); off: plans run by time only
        self.robust = bool(robust)
        self.turn_s = float(turn_s)
        self.delay_prob = float(delay_prob)
        self.delay_mean_s = float(delay_mean_s)
        self.speed_factor = speed_factor
        #: AGVs held for a visit of one this late (s) go first (None: never; ExecutionSpec)
        self.overtake_after_s = None if overtake_after_s is None else float(overtake_after_s)
        #: AGVs standing this late (s) at a node are re-planned (None: never; ExecutionSpec)
        self.replan_after_s = None if replan_after_s is None else float(replan_after_s)
        self.plan_step_s = float(plan_step_s)
        #: plan steps of a quarter turn, and the braking and start-up (v/2b + v/2a, s) a stop
        #: costs: the turns' rounding (agv_des.sumo.executor)
        self.plan_turn_steps = int(plan_turn_steps)
        self.stop_s = float(stop_s)
        #: AGVs found late enough to re-plan (the world takes them between SUMO steps)
        self.replan_ready: list[int] = []
        self.replans = 0
        self.retimes = 0   # late AGVs whose graph visits were re-timed (and others let first)
        self._retime_after: dict[int, dict[int, float]] = {}   # see PlanExecutor.late
        self._late_every = max(1, int(round(1.0 / self.step_s)))  # look every second
        #: called as (t, agv, late_agv, visits moved, lateness s) for each overtake
        self.on_overtake: Callable[[float, int, int, int, float], None] | None = None
        # one random stream per AGV for delays and speeds: fleets of any size share them
        self._exec_seed = int(execution_seed)
        self._exec_rngs: dict[int, np.random.Generator] = {}
        self.graph = Dependencies()
        # a stop decided this far before a node can always be kept: braking distance, two
        # steps at full speed and 5 cm
        self._decide_m = (self.max_speed ** 2 / (2.0 * float(decel_mps2))
                          + 2.0 * self.max_speed * self.step_s + 0.05)
        #: lateness (s) of every node reached against its planned arrival (the simulation
        #: puts its run log's spool here: on disk but for its newest chunk)
        self.lags: Sequence[float] = []
        #: called as (t_start, agv, seconds, detail) when the graph held an AGV
        self.on_graph_wait: Callable[[float, int, float, str], None] | None = None
        #: the graph allowed a move it had to take back (a vehicle too close to stop): 0
        self.missed_decisions = 0
        #: called as (t_start, agv, seconds, detail) for each stall (executor.STALL_S)
        self.on_stall: Callable[[float, int, float, str], None] | None = None
        self._stall_every = max(1, int(round(10.0 / self.step_s)))  # look every 10 s
        self.measure = bool(measure)  # False: no per-step safety queries (benchmark replays)
        #: a stop request the long idle catch-ups look at (set by the world)
        self.should_stop: Callable[[], bool] | None = None
        # two centres approach each other by at most this much per step
        self._closing_per_step = 2.0 * float(max_speed_mps) * self.step_s
        #: side of the separation buckets (m): pairs closer than this are always compared.
        #: Three pitches: the full checks come half as often as with two (warehouse_100, 1 h:
        #: 2332 against 4271, near-pair checks 25 902 against 22 110) and the measured
        #: replay took 14.5-14.6 s against 16.5-17.8 s (at 500 AGVs 52-59 s against 56-60 s),
        #: with the same records to the bit; four pitches gained nothing more.
        self.bucket_m = 3.0 * float(pitch_m)
        self._next_check = 0
        self.pitch = float(pitch_m)
        self.half_length = 0.5 * float(length_m)
        self.vtype_id = vtype_id
        self._edges = edges
        self._into: dict[Cell, str] = {}
        for (a, b), e in sorted(edges.items()):
            self._into.setdefault(b, e)
        # edge id -> (ax, ay, ux, uy, length) in workshop metres, y down as in the grid
        self._geom: dict[str, tuple[float, float, float, float, float]] = {}
        for (a, b), e in edges.items():
            dx, dy = (b[0] - a[0]) * self.pitch, (b[1] - a[1]) * self.pitch
            length = math.hypot(dx, dy)
            self._geom[e] = (a[0] * self.pitch, a[1] * self.pitch, dx / length, dy / length, length)
        self._vehicles: dict[int, _Vehicle] = {}
        self._by_vid: dict[str, _Vehicle] = {}
        self._step = 0
        self._idle_chunk = max(1, int(IDLE_CHUNK_S / self.step_s))
        self.collisions = 0
        self.teleports = 0
        self.min_separation_m = math.inf
        self.min_separation_at: tuple[float, int, int] | None = None  # (t, agv, agv)
        self.collision_log: list[tuple[float, int, int]] = []
        self._colliding: set[tuple[str, str]] = set()
        self._moving: dict[int, _Vehicle] = {}       # agv -> vehicle, in drive order
        self._holding: dict[int, _Vehicle] = {}      # standing at a stop short of their goal
        self._halted: dict[int, _Vehicle] = {}       # stopped between nodes by a breakdown
        self._still: np.ndarray | None = None          # cached centres of standing vehicles
        self._still_changed = False   # some stopped or left: None measures all pairs again
        self._still_ids: list[int] = []
        self._still_pts: list[tuple[float, float]] = []
        #: pairs closer than a bucket side at the last full check: (step due, agv, agv, rate)
        self._near: list[tuple[int, int, int, float]] = []
        self._reinserts = 0
        self.reinsertions = 0
        #: plans split where SUMO's stops would be ambiguous but the plan does not wait (the
        #: vehicle halts there and leaves at the planned time: a little late)
        self.forced_halts = 0
        #: plans re-directed while driven (:meth:`redirect`)
        self.redirects = 0
        self._traci = None
        self._gui = False
        self._start(net_file, add_file, gui, seed, extra_args)

    # -- life cycle -----------------------------------------------------------------------
    def _start(self, net_file: str, add_file: str | None, gui: bool, seed: int,
               extra_args: Sequence[str]) -> None:
        args = ["-n", net_file, "--step-length", f"{self.step_s}", "--begin", "0",
                "--time-to-teleport", "-1", "--collision.action", "warn",
                "--collision.mingap-factor", "0", "--collision.check-junctions", "true",
                "--no-step-log", "true", "--no-warnings", "true", "--seed", str(sumo_seed(seed)),
                "--default.action-step-length", f"{self.step_s}"]
        if add_file:
            args += ["-a", add_file]
        args += list(extra_args)
        if gui:
            import contextlib
            import io
            import subprocess

            import traci  # sumo-gui needs a socket connection; libsumo has no GUI

            from agv_des.sumo.gui import gui_command, options_of, write_gui_settings

            options = options_of(gui)
            settings = write_gui_settings(options)
            try:
                # traci prints "Could not connect ... Retrying" to stdout while sumo-gui
                # starts up; sumo-gui's own stdout is chatter too (errors go to stderr)
                with contextlib.redirect_stdout(io.StringIO()):
                    traci.start(gui_command(sumo_binary("sumo-gui"), args, options, settings),
                                label=f"agv-des-{id(self)}", stdout=subprocess.DEVNULL)
            finally:
                os.unlink(settings)  # read at start
            self._traci = _GuiTraci(traci)
            self._gui = True
        else:
            import libsumo

            libsumo.start([sumo_binary("sumo")] + args)
            self._traci = libsumo
        # libsumo's raw step skips traci's step-listener bookkeeping (none are used here)
        self._sim_step = (self._traci.simulation.step if self._traci.__name__ == "libsumo"
                          else self._traci.simulationStep)

    def close(self) -> None:
        if self._traci is not None:
            try:
                self._traci.close()
            except Exception:  # closing an already failed simulation: nothing left to save
                pass
            self._traci = None

    def __enter__(self) -> "SumoBridge":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # libsumo.TraCIException and friends: text only
            if isinstance(exc, SimulationError):
                raise
            raise SimulationError(f"SUMO: {exc}") from None

    def set_state_colour(self, agv: int, state: str) -> None:
        """Colour AGV ``agv`` by its ``state`` in sumo-gui (:data:`agv_des.sumo.gui.STATE_COLOURS`);
        does nothing without the GUI. The simulation calls it on every state change."""
        if not self._gui or agv not in self._vehicles:
            return
        from agv_des.sumo.gui import STATE_COLOURS, UNKNOWN_COLOUR

        self._call(self._traci.vehicle.setColor, self._vehicles[agv].vid,
                   STATE_COLOURS.get(state, UNKNOWN_COLOUR))

    # -- vehicles -------------------------------------------------------------------------
    def add_agv(self, agv: int, cell: Cell) -> None:
        """Insert AGV ``agv`` standing at ``cell`` (its depot)."""
        edge = self._into.get(tuple(cell))
        if edge is None:
            raise SimulationError(f"cell {cell} has no edge leading into it in the SUMO network")
        vid = veh_id(agv)
        v = _Vehicle(agv=agv, vid=vid, cell=tuple(cell), edge_in=edge, route=[edge])
        self._vehicles[agv] = v
        self._by_vid[vid] = v
        self._insert(v, edge)
        self.graph.place(agv, tuple(cell), self.time)

    def _insert(self, v: _Vehicle, edge: str, *, generation: int = 0) -> None:
        """Put ``v`` into SUMO standing at the end of ``edge``, parked."""
        t = self._traci
        pos = self._stop_pos(edge)
        rid = f"r_{v.vid}" if generation == 0 else f"r_{v.vid}_{generation}"
        self._call(t.route.add, rid, [edge])
        self._call(t.vehicle.add, v.vid, rid, typeID=self.vtype_id, depart="now",
                   departPos=f"{pos:.3f}", departSpeed="0")
        self._call(t.vehicle.setStop, v.vid, edge, pos=pos, laneIndex=0, duration=PARK_S)
        v.route = [edge]
        v.route_base = 0
        v.history = 0

    def _reinsert(self, v: _Vehicle) -> None:
        """Drop SUMO's history of a standing vehicle by removing and re-adding it in place."""
        t = self._traci
        standing_on = v.route[-1]
        v.odometer_m += max(float(t.vehicle.getDistance(v.vid)), 0.0)
        t.vehicle.remove(v.vid)
        self._reinserts += 1
        self._insert(v, standing_on, generation=self._reinserts)
        v.stopped_step = self._step + 1   # it is inserted, and its stop begins, next step
        self._still_changed = True
        self.reinsertions += 1

    def drive(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> None:
        """Execute a plan: ``cells[i]`` is to be reached at absolute time ``times[i]`` (s).

        ``cells[0]`` must be where the AGV stands. A plan without a move does nothing.
        """
        v = self._vehicles[agv]
        cells = [tuple(c) for c in cells]
        if cells[0] != v.cell:
            raise SimulationError(f"AGV {agv}: plan starts at {cells[0]}, vehicle stands at {v.cell}")
        if v.moving:
            raise SimulationError(f"AGV {agv}: a new plan while the last one is under way")
        legs = _collapse(cells, times)   # runs of equal cells: [cell, arrival, departure]
        if len(legs) == 1:
            return
        route = self._route_edges(agv, v.edge_in, legs)
        self._set_plan(v, legs, route, float(times[0]))
        v.cell = legs[-1][0]
        v.edge_in = route[-1]
        v.moving = True
        v.still_pt = None
        v.fresh = True   # its pairs with standing AGVs are not watched until a full check
        self._moving[agv] = v
        self._holding[agv] = v
        self._still_changed = True

    def distance_m(self, agv: int) -> float:
        """SUMO's odometer of the AGV (m driven since insertion; 0 before it is inserted,
        where SUMO answers with its invalid-value sentinel)."""
        v = self._vehicles[agv]
        d = float(self._call(self._traci.vehicle.getDistance, v.vid))
        return v.odometer_m + (d if d >= 0.0 else 0.0)

    def moving_count(self) -> int:
        return len(self._moving)

    @property
    def step_index(self) -> int:
        """SUMO's current step (time = ``step_index * step_s``)."""
        return self._step

    # -- time -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._step * self.step_s

    def advance(self, t: float, *, until_arrival: bool = False) -> list[int]:
        """Step SUMO up to simulated time ``t``; returns the AGVs that reached their goal.

        With ``until_arrival`` it returns right after the first step in which an AGV arrived
        or AGVs were found late enough to re-plan (:attr:`replan_ready`; the caller then
        brings SimPy to :attr:`time`).
        """
        try:
            return self._advance(t, until_arrival)
        except SimulationError:
            raise
        except OSError as exc:    # ours, not SUMO's: the run log's spool (reports.spool)
            raise SimulationError(str(exc)) from None
        except Exception as exc:  # libsumo.TraCIException and friends: text only
            raise SimulationError(f"SUMO: {exc}") from None

    def _advance(self, t: float, until_arrival: bool) -> list[int]:
        arrived: list[int] = []
        target = int(math.floor(t / self.step_s + 1e-9))
        tr = self._traci
        sim_step = self._sim_step
        while self._step < target:
            now = self._step * self.step_s
            for v in list(self._halted.values()):
                if now >= v.broken_until - 1e-9:   # repaired: drives on
                    tr.vehicle.setSpeed(v.vid, -1.0)
                    v.halted = False
                    del self._halted[v.agv]
            for v in list(self._holding.values()):
                if self._ready(v, now):
                    self._release(v, now)
            if not self._moving:
                # nobody moves until the next departure: SUMO runs that stretch in few calls
                # (IDLE_CHUNK_S each), looking at the stop request between them
                while self._step < target:
                    if self.should_stop is not None and self.should_stop():
                        raise RunStopped("stop requested while SUMO caught up an idle stretch")
                    self._step = min(target, self._step + self._idle_chunk)
                    sim_step(self._step * self.step_s)
                break
            self._step += 1
            now = self._step * self.step_s
            sim_step(now)
            for vid in tr.simulation.getStopStartingVehiclesIDList():
                v = self._by_vid.get(vid)
                if (v is None or not v.moving or v.standing
                        or tr.vehicle.getRoadID(vid) != v.nodes[v.hold].edge):
                    continue
                self._reach(v, v.hold, now)
                v.standing = True
                v.stopped_step = self._step
                v.arrived_s = now
                if v.hold == len(v.nodes) - 1:   # the goal
                    v.moving = False
                    del self._moving[v.agv]
                    self._still_changed = True
                    arrived.append(v.agv)
                else:
                    self._holding[v.agv] = v
            for v in self._moving.values():
                if not v.standing and v.poll_step <= self._step:
                    self._poll(v, now)
            if self._step % self._stall_every == 0:
                self._check_stalls(now)
            if (self.replan_after_s is not None and not self.replan_ready
                    and self._step % self._late_every == 0):
                self._find_late(now)
            if self.measure:
                self._check_events(tr)
                if self._step >= self._next_check or (self._near
                                                      and self._near[0][0] <= self._step):
                    self._check_separation(tr)
            if (arrived or self.replan_ready) and until_arrival:
                break
        return arrived

    def _check_events(self, tr) -> None:
        """Teleports and collisions, as SUMO registers them (every step)."""
        n_tel = tr.simulation.getStartingTeleportNumber()
        if n_tel:
            self.teleports += n_tel
        if tr.simulation.getCollidingVehiclesNumber():
            pairs = {tuple(sorted((c.collider, c.victim))) for c in tr.simulation.getCollisions()}
            for a, b in sorted(pairs - self._colliding):
                self.collision_log.append((self.time, self._by_vid[a].agv, self._by_vid[b].agv))
            self.collisions += len(pairs - self._colliding)
            self._colliding = pairs
        elif self._colliding:
            self._colliding = set()

    def _check_separation(self, tr) -> None:
        """The smallest distance between AGV centres, exact over every step.

        A *full check* reads the centre of every moving AGV and finds, on a grid of square
        buckets of side :attr:`bucket_m` (three cell pitches, :func:`within`), every pair closer
        than a bucket side that involves a moving AGV (standing pairs are measured once per
        standstill): O(n) per check. Two centres approach each other by at most ``2 v_max``
        per second (``v_max`` when one stands), so a pair at distance ``d`` cannot fall below
        the record ``r`` within ``(d - r) / (2 v_max step)`` steps:

        * pairs at least a bucket side apart cannot within ``(side - r) / (2 v_max step)``
          steps (18 on warehouse_100): the next full check comes then;
        * each pair closer than that is kept with the step at which it could first beat the
          record, and only that pair's two centres are read again then (:meth:`_check_near`).

        A standing AGV's pairs with other standing ones do not change until it moves: they
        are measured once, when it stops (its pairs with every standing AGV,
        :func:`~agv_des.sumo.separation.closest_involving`: O(n) for one AGV, where measuring
        all standing pairs again cost 1.2 s of a 500-AGV half hour); the first release after
        :meth:`drive` forces a full check at the next step. Until the
        record is below a bucket side (the first steps of a sparse fleet) every check is
        full and compares all pairs. The record is therefore the same as with a full check at
        every step (a test compares both, bit for bit), at a fraction of the cost.

        Positions are read with direct getters (road and lane position, the route index only
        for a body across a node), of a standing AGV once per standstill. Subscriptions were
        measured to cost more: SUMO computes every subscribed value at every step, read or
        not (warehouse_100, 1 h: SUMO's step 14.7 s with the movers subscribed against 8.3 s
        without).
        """
        if self._step >= self._next_check:
            self._check_full(tr)
        elif self._near and self._near[0][0] <= self._step:
            self._check_near(tr)

    #: the reference the tests compare with: a full check at every step, no pair skipped
    check_every_step = False

    def _check_full(self, tr) -> None:
        if len(self._vehicles) < 2:
            self._next_check = self._step + 10**9
            return
        cell = self.bucket_m
        road, lanepos = tr.vehicle.getRoadID, tr.vehicle.getLanePosition
        unseen = False   # a vehicle not yet in the network, or settling: again next step
        settling = False
        if self._still is None or self._still_changed:
            # standing vehicles do not move: their centres are computed once per standstill,
            # from the step after the stop began (in that step SUMO still creeps the last
            # 0.3 mm to the stop position: measured). Pairs of two of them are measured when
            # the second stops: only the new ones' pairs, unless all are asked for.
            every = self._still is None or self.check_every_step
            ids, pts, new = [], [], []
            for v in self._vehicles.values():
                if not v.moving:
                    pt = v.still_pt
                    if pt is None:
                        edge = road(v.vid)
                        if not edge:   # inserted, but not yet in the network
                            unseen = True
                            continue
                        pt = self._centre(v, edge, lanepos(v.vid))
                        if self._step > v.stopped_step:
                            v.still_pt = pt
                        else:
                            settling = True
                        new.append(len(ids))
                    ids.append(v.agv)
                    pts.append(pt)
            self._still_ids = ids
            self._still_pts = pts
            self._still = np.array(pts, dtype=float).reshape(-1, 2)
            self._still_changed = unseen or settling   # read those again at the next step
            d = math.inf
            if every and len(pts) > 1:
                d, i, j = _closest(self._still, cell=cell)
                if math.isinf(d) and self.min_separation_m > cell:
                    d, i, j = _all_pairs(self._still)
            elif new:
                d, i, j = closest_involving(self._still, new)
            if d < self.min_separation_m:  # two standing AGVs too close
                self.min_separation_m = d
                self.min_separation_at = (self.time, *sorted((ids[i], ids[j])))
        movers, mpts = [], []
        centre = self._centre
        for v in self._moving.values():
            edge = road(v.vid)
            if edge:
                movers.append(v)
                mpts.append(centre(v, edge, lanepos(v.vid)))
                v.fresh = False
            else:
                unseen = True
        rate = self._closing_per_step
        near: list[tuple[float, int, int, float]] = []   # (distance, agv, agv, rate)
        mm, ms = math.inf, math.inf   # closest mover-mover and mover-standing pairs
        mm_pair = ms_pair = None
        if len(mpts) + len(self._still_ids) <= 8:  # small fleets: plain Python is faster
            still = list(zip(self._still_ids, self._still_pts))
            for i, (x, y) in enumerate(mpts):
                a = movers[i].agv
                for j in range(i + 1, len(mpts)):
                    d = dist(x - mpts[j][0], y - mpts[j][1])
                    if d < cell:
                        near.append((d, a, movers[j].agv, rate))
                    if d < mm:
                        mm, mm_pair = d, (a, movers[j].agv)
                for agv, (sx, sy) in still:
                    d = dist(x - sx, y - sy)
                    if d < cell:
                        near.append((d, a, agv, 0.5 * rate))
                    if d < ms:
                        ms, ms_pair = d, (a, agv)
        elif mpts:
            m = np.array(mpts)
            exhaustive = self.min_separation_m > cell   # no record below a bucket side yet
            if len(m) > 1:
                ia, jb, dd = within(m, cell=cell)
                near += zip(dd.tolist(), (movers[i].agv for i in ia.tolist()),
                            (movers[j].agv for j in jb.tolist()), itertools.repeat(rate))
                d, i, j = _smallest(ia, jb, dd, len(m))
                if math.isinf(d):
                    d, i, j = _all_pairs(m) if exhaustive else (cell, -1, -1)
                mm, mm_pair = d, (movers[i].agv, movers[j].agv) if i >= 0 else None
            if len(self._still):
                ia, jb, dd = within(m, self._still, cell=cell)
                ids = self._still_ids
                near += zip(dd.tolist(), (movers[i].agv for i in ia.tolist()),
                            (ids[j] for j in jb.tolist()), itertools.repeat(0.5 * rate))
                d, i, j = _smallest(ia, jb, dd, len(self._still))
                if math.isinf(d):
                    d, i, j = _all_pairs(m, self._still) if exhaustive else (cell, -1, -1)
                ms, ms_pair = d, (movers[i].agv, ids[j]) if i >= 0 else None
        pair = mm_pair if mm <= ms else ms_pair
        now_min = min(mm, ms)
        if now_min < self.min_separation_m:
            self.min_separation_m = now_min
            if pair is not None:
                self.min_separation_at = (self.time, *sorted(pair))
        record = self.min_separation_m
        step = self._step
        if record <= cell:
            # pairs a bucket side apart or more: the next full check; closer ones: their own
            skip = (cell - record) / rate
            heap = [(step + max(1, int((d - record) / r)), a, b, r) for d, a, b, r in near]
            heapq.heapify(heap)
            self._near = heap
        else:
            # no record below a bucket side yet: mm and ms are exact, every check is full
            skip = min((mm - record) / rate if math.isfinite(mm) else math.inf,
                       2.0 * (ms - record) / rate if math.isfinite(ms) else math.inf)
            self._near = []
        if unseen or settling or self.check_every_step:
            skip = 1
        self._next_check = step + max(1, int(skip) if math.isfinite(skip) else 1)

    def _check_near(self, tr) -> None:
        """Read again the two centres of every kept pair whose step has come (see
        :meth:`_check_separation`), and keep it with its next step."""
        heap = self._near
        step = self._step
        due = []
        while heap and heap[0][0] <= step:
            due.append(heapq.heappop(heap))
        pts: dict[int, tuple[float, float] | None] = {}
        road, lanepos = tr.vehicle.getRoadID, tr.vehicle.getLanePosition
        best, pair = math.inf, None
        seen = []
        for _, a, b, rate in due:
            for agv in (a, b):
                if agv not in pts:
                    v = self._vehicles[agv]
                    if not v.moving and v.still_pt is not None:
                        pts[agv] = v.still_pt
                    else:
                        edge = road(v.vid)
                        pts[agv] = self._centre(v, edge, lanepos(v.vid)) if edge else None
            pa, pb = pts[a], pts[b]
            if pa is None or pb is None:   # re-inserted this step: look again at the next
                heapq.heappush(heap, (step + 1, a, b, rate))
                continue
            d = dist(pa[0] - pb[0], pa[1] - pb[1])
            seen.append((d, a, b, rate))
            if d < best:
                best, pair = d, (a, b)
        if best < self.min_separation_m:
            self.min_separation_m = best
            self.min_separation_at = (self.time, *sorted(pair))
        record = self.min_separation_m
        for d, a, b, rate in seen:
            heapq.heappush(heap, (step + max(1, int((d - record) / rate)), a, b, rate))

    def _centre(self, v: _Vehicle, edge: str, lanepos: float) -> tuple[float, float]:
        """The centre of ``v``, whose front is ``lanepos`` metres along ``edge``."""
        pos = lanepos - self.half_length
        geom = self._geom.get(edge)
        if geom is not None and pos >= 0.0:  # the common case: the centre is on this edge
            return (geom[0] + geom[2] * pos, geom[1] + geom[3] * pos)
        idx = int(self._traci.vehicle.getRouteIndex(v.vid)) - v.route_base
        if geom is None:  # on no known edge (cannot happen without internal lanes)
            geom = self._geom[v.edge_in]
            pos = geom[4] - self.half_length
        while pos < 0 and idx > 0 and idx - 1 < len(v.route):
            idx -= 1
            geom = self._geom[v.route[idx]]
            pos += geom[4]
        pos = max(pos, 0.0)
        ax, ay, ux, uy, _ = geom
        return (ax + ux * pos, ay + uy * pos)


class _GuiTraci:
    """traci for sumo-gui, closed without waiting: the window stays open at the end (no
    ``--quit-on-end``) while the run writes its report and the command ends."""

    __name__ = "traci"

    def __init__(self, traci) -> None:
        self._mod = traci

    def __getattr__(self, name: str):
        return getattr(self._mod, name)

    def close(self) -> None:
        self._mod.close(wait=False)

