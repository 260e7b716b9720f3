"""The SUMO side of the simulation: the only module that imports libsumo (or traci for --gui).

One clock: SUMO time equals SimPy time. The simulation calls :meth:`SumoBridge.advance` with
the SimPy time; the bridge steps SUMO up to it (one or more SUMO steps) and reports the AGVs
that reached the end of their route during those steps, read from SUMO's own stop-event list
(``getStopStartingVehiclesIDList``) rather than by polling every vehicle.

How a planned path is executed:

* an AGV standing at cell ``c`` is a SUMO vehicle stopped at the end of an edge that leads into
  ``c`` (position = edge length, so the front of the body is on the cell's node);
* :meth:`drive` gets the plan as one cell per planner step with the absolute time of each
  step. The route becomes ``[edge into c] + edges of the moves``; every planned wait at an
  intermediate cell becomes a stop at the end of the edge into that cell held ``until`` the
  planned departure; the goal gets an open-ended stop;
* the vehicle is released (``resume``) at the first SUMO step at or after its planned
  departure. SUMO's acceleration makes it a little late, never early; the planner's safety
  window dt absorbs the lag, and every wait re-aligns it to the plan.

Measured every SUMO step while any AGV moves (one batched subscription query):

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

import logging
import math
import os
from array import array
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from agv_des.errors import RunStopped, SimulationError
from agv_des.sumo.execution import Dependencies
from agv_des.sumo.separation import _all_pairs, _closest
from networks.build import sumo_binary

__all__ = ["Mover", "SumoBridge", "veh_id", "sumo_seed", "SUMO_MAX_SEED"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]

_PARK_S = 1.0e7  # an open-ended stop: longer than any shift
#: SUMO reads ``--seed`` as a 32-bit signed integer: larger values are "not a valid integer".
SUMO_MAX_SEED = 2**31 - 1
#: Stops sit this far before the end of the edge into their cell. SUMO passes over a stop
#: placed exactly at the lane end of a through route (measured with libsumo 1.28: the
#: vehicle slows down and drives on); 1 mm before it holds. 1 cm is safe against rounding.
STOP_BACKOFF_M = 0.01
#: SUMO keeps every edge a vehicle has driven and every past stop; a vehicle whose history
#: exceeds this many edges is re-inserted where it stands (at a standstill, before its next
#: route), which drops that history and keeps SUMO's memory flat over long shifts.
HISTORY_EDGES = 2000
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
    def advance(self, t: float, *, until_arrival: bool = False) -> list[int]: ...
    def distance_m(self, agv: int) -> float: ...
    def moving_count(self) -> int: ...
    def set_state_colour(self, agv: int, state: str) -> None: ...
    def stopped_at(self, agv: int) -> float: ...
    def halt(self, agv: int, until_s: float) -> None: ...
    def where(self, agv: int) -> str: ...
    def execution_times(self, agv: int) -> dict[str, float]: ...
    def close(self) -> None: ...


@dataclass
class _Node:
    """One distinct cell of a plan being executed."""

    cell: Cell
    edge: str            # the SUMO edge into the cell (its end is the cell's node)
    t_in: float          # planned arrival (s)
    t_out: float         # planned departure (s); t_in where the plan does not wait
    turn_s: float = 0.0  # rotation in place before the move out (s)
    delay_s: float = 0.0  # held there by an execution delay (s)


@dataclass
class _Vehicle:
    agv: int
    vid: str
    cell: Cell                   # where the vehicle stands, or the end of its plan
    edge_in: str                 # the edge the vehicle stands on (ends at ``cell``)
    route: list[str] = field(default_factory=list)  # SUMO route of the current leg
    moving: bool = False         # has a plan not finished yet
    route_base: int = 0          # SUMO's route index of ``route[0]`` (SUMO keeps the past)
    stopped_step: int = 1        # SUMO step in which the vehicle's current stop began
    still_pt: tuple[float, float] | None = None  # centre while standing (cached)
    history: int = 0             # edges driven since the vehicle was (re-)inserted
    odometer_m: float = 0.0      # distance driven before the last re-insertion
    subscribed: bool = False     # in SUMO's batched subscription answer (moving vehicles)
    heading: int | None = None   # direction of its last move (index into _DIRS)
    # the plan being executed (see SumoBridge's docstring)
    nodes: list[_Node] = field(default_factory=list)
    legs: list[tuple[int, int]] = field(default_factory=list)  # node ranges, no edge twice
    leg: int = -1                # the leg given to SUMO (-1: none yet)
    at: int = 0                  # the last node its front reached
    hold: int = 0                # the next node it stops at (a SUMO stop is set there)
    standing: bool = True        # stopped at ``hold``
    decide: int = 0              # the first node whose departure is not decided yet
    poll_step: int = 0           # SUMO step of its next position query
    arrived_s: float = 0.0       # when it came to a standstill at ``hold``
    broken_until: float = 0.0    # halted by a breakdown until then
    halted: bool = False         # a breakdown stopped it between nodes (speed set to 0)
    wait_since: float | None = None  # held by the dependency graph since then
    wait_for: int | None = None
    speed_factor: float = 1.0
    turning_s: float = 0.0       # totals over the shift, for vehicles.csv
    delayed_s: float = 0.0
    held_s: float = 0.0


#: Move directions of a 4-connected grid (index = heading): east, south, west, north.
_DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def _heading(a: Cell, b: Cell) -> int | None:
    d = (b[0] - a[0], b[1] - a[1])
    return _DIRS.index(d) if d in _DIRS else None


def _quarters(h1: int | None, h2: int | None) -> int:
    """Quarter turns from heading ``h1`` to ``h2`` (0, 1 or 2; 0 when either is unknown)."""
    if h1 is None or h2 is None:
        return 0
    d = (h2 - h1) % 4
    return 2 if d == 2 else (1 if d else 0)


class SumoBridge:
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
                 execution_seed: int = 0) -> None:
        self.step_s = float(step_s)
        self.max_speed = float(max_speed_mps)
        #: the dependency graph is used (``[execution] robust``); off: plans run by time only
        self.robust = bool(robust)
        self.turn_s = float(turn_s)
        self.delay_prob = float(delay_prob)
        self.delay_mean_s = float(delay_mean_s)
        self.speed_factor = speed_factor
        # one random stream per AGV for delays and speeds: fleets of any size share them
        self._exec_seed = int(execution_seed)
        self._exec_rngs: dict[int, np.random.Generator] = {}
        self.graph = Dependencies()
        # a stop decided this far before a node can always be kept: braking distance, two
        # steps at full speed and 5 cm
        self._decide_m = (self.max_speed ** 2 / (2.0 * float(decel_mps2))
                          + 2.0 * self.max_speed * self.step_s + 0.05)
        #: lateness (s) of every node reached against its planned arrival
        self.lags = array("d")
        #: called as (t_start, agv, seconds, detail) when the graph held an AGV
        self.on_graph_wait: Callable[[float, int, float, str], None] | None = None
        #: the graph allowed a move it had to take back (a vehicle too close to stop): 0
        self.missed_decisions = 0
        self.measure = bool(measure)  # False: no per-step safety queries (benchmark replays)
        #: a stop request the long idle catch-ups look at (set by the world)
        self.should_stop: Callable[[], bool] | None = None
        # two centres approach each other by at most this much per step
        self._closing_per_step = 2.0 * float(max_speed_mps) * self.step_s
        #: side of the separation buckets (m): pairs closer than this are always compared
        self.bucket_m = 2.0 * float(pitch_m)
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
        self._still_ids: list[int] = []
        self._still_pts: list[tuple[float, float]] = []
        self._still_min = math.inf                       # closest pair of standing vehicles
        self._reinserts = 0
        self.reinsertions = 0
        #: plans split where SUMO's stops would be ambiguous but the plan does not wait (the
        #: vehicle halts there and leaves at the planned time: a little late)
        self.forced_halts = 0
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
        from traci import constants as tc

        self._vars = (tc.VAR_ROAD_ID, tc.VAR_LANEPOSITION, tc.VAR_ROUTE_INDEX)
        self._tc = tc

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
        t = self._traci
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
        self._call(t.vehicle.setStop, v.vid, edge, pos=pos, laneIndex=0, duration=_PARK_S)
        v.subscribed = False
        self._subscribe(v)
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
        self._still = None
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
        # collapse waits: runs of equal cells -> [cell, arrival time, departure time]
        legs: list[list] = []
        for c, tc_ in zip(cells, times):
            if legs and legs[-1][0] == c:
                legs[-1][2] = tc_
            else:
                legs.append([c, tc_, tc_])
        if len(legs) == 1:
            return
        route = [v.edge_in]
        for (a, _, _), (b, _, _) in zip(legs, legs[1:]):
            try:
                route.append(self._edges[(a, b)])
            except KeyError:
                raise SimulationError(f"AGV {agv}: no SUMO edge for the move {a} -> {b}") from None
        self._set_plan(v, legs, route, float(times[0]))
        v.cell = legs[-1][0]
        v.edge_in = route[-1]
        v.moving = True
        v.still_pt = None
        self._subscribe(v)
        self._moving[agv] = v
        self._holding[agv] = v
        self._still = None

    def _set_plan(self, v: _Vehicle, legs: list[list], route: list[str], t0: float) -> None:
        """Nodes, legs, turns and delays of a new plan of ``v`` (which stands at its start)."""
        segments = _segments(route, [k for k in range(1, len(legs) - 1)
                                     if legs[k][2] > legs[k][1] + 1e-9])
        agv = v.agv
        rng = self._rng(agv) if (self.delay_prob > 0.0 or self.speed_factor) else None
        nodes: list[_Node] = []
        heading = v.heading
        for k, (c, t_in, t_out) in enumerate(legs):
            node = _Node(c, route[k], float(t_in), float(t_out))
            if k + 1 < len(legs):
                out = _heading(c, legs[k + 1][0])
                node.turn_s = _quarters(heading, out) * self.turn_s
                heading = out
                if self.delay_prob > 0.0 and rng.random() < self.delay_prob:
                    node.delay_s = float(rng.exponential(self.delay_mean_s))
            nodes.append(node)
        v.heading = heading
        v.nodes = nodes
        v.legs = [(a, b) for a, b, _, _ in segments]
        self.forced_halts += sum(f for _, _, _, f in segments)
        v.leg = -1
        v.at = 0
        v.hold = 0
        v.decide = 0
        v.standing = True
        v.arrived_s = t0   # a turn at the start begins with the plan
        v.speed_factor = (float(rng.uniform(*self.speed_factor)) if self.speed_factor else 1.0)
        if self.robust:
            self.graph.plan(agv, [n.cell for n in nodes], [n.t_in for n in nodes])

    def halt(self, agv: int, until_s: float) -> None:
        """A breakdown: AGV ``agv`` stops where it is, at once (braking at its deceleration,
        between two nodes if need be), and stays until ``until_s``. A standing AGV stays."""
        v = self._vehicles[agv]
        v.broken_until = max(v.broken_until, float(until_s))
        if v.moving and not v.standing and not v.halted:
            self._call(self._traci.vehicle.setSpeed, v.vid, 0.0)
            v.halted = True
            self._halted[agv] = v

    def where(self, agv: int) -> str:
        """Where AGV ``agv`` is along its plan, in words (for records)."""
        v = self._vehicles[agv]
        if not v.moving:
            return f"at {v.cell}"
        here = v.nodes[v.at].cell
        if v.standing and v.at == v.hold:
            return f"at {here}"
        return f"between {here} and {v.nodes[min(v.at + 1, len(v.nodes) - 1)].cell}"

    def execution_times(self, agv: int) -> dict[str, float]:
        """Seconds AGV ``agv`` spent turning in place, held by execution delays and held by
        the dependency graph (waiting for a late AGV), over the shift so far."""
        v = self._vehicles[agv]
        return {"turning_s": v.turning_s, "delayed_s": v.delayed_s, "held_s": v.held_s}

    def _rng(self, agv: int) -> np.random.Generator:
        rng = self._exec_rngs.get(agv)
        if rng is None:
            seq = np.random.SeedSequence(self._exec_seed, spawn_key=(3, agv))
            rng = self._exec_rngs[agv] = np.random.default_rng(seq)
        return rng

    # -- executing a plan: releases, decisions, progress -------------------------------------
    def _ready(self, v: _Vehicle, now: float) -> bool:
        """May ``v``, standing at its stop ``v.hold``, leave now?"""
        n = v.nodes[v.hold]
        if (now < n.t_out - 1e-9 or now < v.arrived_s + n.turn_s + n.delay_s - 1e-9
                or now < v.broken_until - 1e-9 or self._step <= v.stopped_step):
            return False
        if self.robust and not self.graph.may_enter(v.agv, v.hold + 1):
            if v.wait_since is None:
                v.wait_since = now
                v.wait_for = self.graph.blocker(v.agv, v.hold + 1)
            return False
        return self._traci.vehicle.getSpeed(v.vid) == 0.0

    def _release(self, v: _Vehicle, now: float) -> None:
        """Let ``v`` leave its stop: the next leg first where the stop ends one."""
        j = v.hold
        n = v.nodes[j]
        t = self._traci
        if v.leg < 0 or j == v.legs[v.leg][1]:
            if v.history > HISTORY_EDGES:
                self._reinsert(v)   # the leg follows once it stands again
                return
            v.leg += 1
            a, b = v.legs[v.leg]
            route = [v.nodes[k].edge for k in range(a, b + 1)]
            base = int(self._call(t.vehicle.getRouteIndex, v.vid))
            self._call(t.vehicle.setRoute, v.vid, route)
            last = route[-1]
            self._call(t.vehicle.setStop, v.vid, last, pos=self._stop_pos(last), laneIndex=0,
                       duration=_PARK_S)
            if v.leg == 0 and self.speed_factor:
                self._call(t.vehicle.setMaxSpeed, v.vid, self.max_speed * v.speed_factor)
            v.route = route
            v.route_base = max(base, 0)
            v.history += len(route)
            v.hold = b
        else:
            v.hold = v.legs[v.leg][1]
        self._call(t.vehicle.resume, v.vid)
        stood = now - v.arrived_s
        v.turning_s += min(n.turn_s, stood)
        v.delayed_s += min(n.delay_s, max(stood - n.turn_s, 0.0))
        if v.wait_since is not None:
            held = now - v.wait_since
            v.held_s += held
            if self.on_graph_wait is not None:
                self.on_graph_wait(v.wait_since, v.agv, held,
                                   f"waited for AGV {v.wait_for} at {v.nodes[j + 1].cell}")
            v.wait_since = v.wait_for = None
        if self.robust:
            self.graph.grant(v.agv, j + 1)
        v.standing = False
        v.decide = j + 1
        v.poll_step = self._step + 1
        del self._holding[v.agv]
        self._next_check = min(self._next_check, self._step + 1)

    def _reach(self, v: _Vehicle, k: int, t: float) -> None:
        """``v``'s front reached nodes up to ``k`` (at ``t``, for the last one)."""
        while v.at < k:
            v.at += 1
            self.lags.append(t - v.nodes[v.at].t_in)
            if self.robust:
                self.graph.left(v.agv, v.at - 1)

    def _poll(self, v: _Vehicle, now: float) -> None:
        """Where is ``v``: record the nodes passed, decide the next node's departure while
        the vehicle can still stop there, and plan the next query (never later than the
        vehicle, at its top speed, could pass a node or a decision point)."""
        t = self._traci
        a, b = v.legs[v.leg]
        idx = int(t.vehicle.getRouteIndex(v.vid)) - v.route_base
        if idx < 0:   # still on its way into the leg (cannot happen: legs start standing)
            v.poll_step = self._step + 1
            return
        j = min(a + idx, b)                  # the node ahead of the front
        length = self._geom[v.nodes[j].edge][4]
        rem = length - float(t.vehicle.getLanePosition(v.vid))
        if rem <= 2 * STOP_BACKOFF_M:
            self._reach(v, j, now)
        elif v.at < j - 1:
            speed = max(float(t.vehicle.getSpeed(v.vid)), 1e-6)
            self._reach(v, j - 1, max(now - (length - rem) / speed, now - self.step_s))
        if v.decide < j and v.decide < v.hold:  # passed undecided (cannot happen): let it go
            self.missed_decisions += 1
            while v.decide < min(j, v.hold):
                if self.robust:
                    self.graph.grant(v.agv, v.decide + 1)
                v.decide += 1
        if v.decide == j and j < v.hold and rem <= self._decide_m:
            self._decide(v, j, now, rem)
        next_edge = self._geom[v.nodes[min(j + 1, b)].edge][4]
        to_node = rem if rem > 2 * STOP_BACKOFF_M else next_edge
        if v.decide >= v.hold:
            # nothing left to decide before its stop, whose start is an event: only the
            # nodes passed on the way need looking at
            if j >= v.hold:
                v.poll_step = self._step + 10**9
                return
            dist = to_node
        else:
            to_decision = (rem if v.decide == j else rem + next_edge) - self._decide_m
            dist = min(to_node, to_decision) if to_decision > 0 else to_node
        per_step = self.max_speed * self.step_s
        v.poll_step = self._step + max(1, int(dist / per_step))

    def _decide(self, v: _Vehicle, j: int, now: float, rem: float) -> None:
        """``v`` comes within stopping distance of node ``j``: stop there, or pass it."""
        n = v.nodes[j]
        stop = (n.t_out > n.t_in + 1e-9 or n.turn_s > 0.0 or n.delay_s > 0.0
                or now + rem / self.max_speed < n.t_out - 1e-9)
        if not stop and self.robust and not self.graph.may_enter(v.agv, j + 1):
            stop = True
        if stop:
            self._call(self._traci.vehicle.setStop, v.vid, n.edge, pos=self._stop_pos(n.edge),
                       laneIndex=0, duration=_PARK_S)
            v.hold = j
        else:
            if self.robust:
                self.graph.grant(v.agv, j + 1)
            v.decide = j + 1

    def _stop_pos(self, edge: str) -> float:
        return self._geom[edge][4] - STOP_BACKOFF_M

    def distance_m(self, agv: int) -> float:
        """SUMO's odometer of the AGV (m driven since insertion; 0 before it is inserted,
        where SUMO answers with its invalid-value sentinel)."""
        v = self._vehicles[agv]
        d = float(self._call(self._traci.vehicle.getDistance, v.vid))
        return v.odometer_m + (d if d >= 0.0 else 0.0)

    def moving_count(self) -> int:
        return len(self._moving)

    def stopped_at(self, agv: int) -> float:
        """SUMO time (s) at which AGV ``agv`` last came to its goal stop."""
        return self._vehicles[agv].stopped_step * self.step_s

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
        (the caller then brings SimPy to :attr:`time`).
        """
        try:
            return self._advance(t, until_arrival)
        except SimulationError:
            raise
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
                    self._still = None
                    arrived.append(v.agv)
                else:
                    self._holding[v.agv] = v
            for v in self._moving.values():
                if not v.standing and v.poll_step <= self._step:
                    self._poll(v, now)
            if self.measure:
                self._check_events(tr)
                if self._step >= self._next_check:
                    self._check_separation(tr)
            if arrived and until_arrival:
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

        Pairs are found on a grid of square buckets of side :attr:`bucket_m` (two cell
        pitches, :func:`closest_pair`): only AGVs in the same or neighbouring buckets are
        compared, so a check costs O(n). Every pair closer than a bucket side is compared;
        when none is and the record is still above a bucket side (the first steps of a
        sparse fleet) all pairs are compared once.

        A check finds the closest pair that involves a moving AGV, ``d_now`` (or the bound
        "at least a bucket side"); since two centres approach each other by at most
        ``2 v_max`` per second, none of those pairs can fall below the record ``r`` within
        the next ``(d_now - r) / (2 v_max step)`` steps, and those are skipped. Two standing
        AGVs cannot approach each other until one is released, and every release forces a
        check at the next step. The record is therefore the same as with a check at every
        step, at a fraction of the cost.

        Only moving vehicles are subscribed (:meth:`drive` subscribes, the first check after
        a stop computes the standing centre once and unsubscribes), so SUMO's batched answer
        grows with the movers, not the fleet.
        """
        if len(self._vehicles) < 2:
            self._next_check = self._step + 10**9
            return
        results = tr.vehicle.getAllSubscriptionResults()
        cell = self.bucket_m
        if self._still is None:
            # standing vehicles do not move: their centres are computed once per standstill
            ids, pts = [], []
            for v in self._vehicles.values():
                if not v.moving:
                    if v.still_pt is None:
                        res = results.get(v.vid)
                        if res is None:
                            continue
                        v.still_pt = self._centre(v, res)
                        self._unsubscribe(v)
                    ids.append(v.agv)
                    pts.append(v.still_pt)
            self._still_ids = ids
            self._still_pts = pts
            self._still = np.array(pts, dtype=float).reshape(-1, 2)
            self._still_min = math.inf
            if len(pts) > 1:
                d, i, j = _closest(self._still, cell=cell)
                if math.isinf(d) and self.min_separation_m > cell:
                    d, i, j = _all_pairs(self._still)
                self._still_min = d
                if self._still_min < self.min_separation_m:  # two standing AGVs too close
                    self.min_separation_m = self._still_min
                    self.min_separation_at = (self.time, *sorted((ids[i], ids[j])))
        movers = [v for v in self._moving.values() if v.vid in results]
        mpts = [self._centre(v, results[v.vid]) for v in movers]
        mm, ms = math.inf, math.inf   # closest mover-mover and mover-standing pairs
        mm_pair = ms_pair = None
        if len(mpts) + len(self._still_ids) <= 8:  # small fleets: plain Python is faster
            still = list(zip(self._still_ids, self._still_pts))
            for i, (x, y) in enumerate(mpts):
                for j in range(i + 1, len(mpts)):
                    d = math.hypot(x - mpts[j][0], y - mpts[j][1])
                    if d < mm:
                        mm, mm_pair = d, (movers[i].agv, movers[j].agv)
                for agv, (sx, sy) in still:
                    d = math.hypot(x - sx, y - sy)
                    if d < ms:
                        ms, ms_pair = d, (movers[i].agv, agv)
        elif mpts:
            m = np.array(mpts)
            exhaustive = self.min_separation_m > cell   # no record below a bucket side yet
            if len(m) > 1:
                d, i, j = _closest(m, cell=cell)
                if math.isinf(d):
                    d, i, j = _all_pairs(m) if exhaustive else (cell, -1, -1)
                mm, mm_pair = d, (movers[i].agv, movers[j].agv) if i >= 0 else None
            if len(self._still):
                d, i, j = _closest(m, self._still, cell=cell)
                if math.isinf(d):
                    d, i, j = _all_pairs(m, self._still) if exhaustive else (cell, -1, -1)
                ms, ms_pair = d, (movers[i].agv, self._still_ids[j]) if i >= 0 else None
        pair = mm_pair if mm <= ms else ms_pair
        now_min = min(mm, ms)
        if now_min < self.min_separation_m:
            self.min_separation_m = now_min
            if pair is not None:
                self.min_separation_at = (self.time, *sorted(pair))
        # a moving pair closes in at up to 2 v_max, a mover and a standing AGV at up to v_max;
        # mm and ms are the closest distances, or a lower bound (a bucket side) of them
        record = self.min_separation_m
        skip = min((mm - record) / self._closing_per_step if math.isfinite(mm) else math.inf,
                   2.0 * (ms - record) / self._closing_per_step if math.isfinite(ms) else math.inf)
        self._next_check = self._step + max(1, int(skip) if math.isfinite(skip) else 1)

    def _subscribe(self, v: _Vehicle) -> None:
        # without the measurement nothing is subscribed: the bare replay is SUMO alone
        if not v.subscribed and self.measure:
            self._call(self._traci.vehicle.subscribe, v.vid, list(self._vars))
            v.subscribed = True

    def _unsubscribe(self, v: _Vehicle) -> None:
        if v.subscribed and self.measure:
            self._call(self._traci.vehicle.unsubscribe, v.vid)
            v.subscribed = False

    def _centre(self, v: _Vehicle, res: dict) -> tuple[float, float]:
        tc = self._tc
        edge = res.get(tc.VAR_ROAD_ID, "")
        pos = float(res.get(tc.VAR_LANEPOSITION, 0.0)) - self.half_length
        geom = self._geom.get(edge)
        if geom is not None and pos >= 0.0:  # the common case: the centre is on this edge
            return (geom[0] + geom[2] * pos, geom[1] + geom[3] * pos)
        idx = int(res.get(tc.VAR_ROUTE_INDEX, 0)) - v.route_base
        geom = self._geom.get(edge)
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


def _segments(route: Sequence[str], waits: Sequence[int]) -> list[tuple[int, int, list[int], int]]:
    """Split a route (``route[0]``: the edge the vehicle stands on) into legs in which no
    edge appears twice.

    SUMO places a stop on the first occurrence of its edge after the previous stop, and
    ``setStop`` on a lane and position where the vehicle already has a stop *changes* that
    stop instead of adding one (``MSBaseVehicle::addTraciStop``). A plan that comes back to
    an edge (wait in a pocket, step out, step back in) would so park the vehicle at the
    first visit for good, and the simulation would wait for an arrival that never comes
    while others are planned through the cell (measured: two AGVs 0.02 m apart). Legs
    without repeated edges are unambiguous; they are given to SUMO one after another, each
    once the vehicle stands at the end of the one before.

    ``waits`` are the route indexes where the plan waits. A leg ends at the latest wait
    that makes the next leg free of repeats; where there is none, at the cell before the
    repeat (a *forced* halt: the vehicle stops there and leaves at the planned time).

    Returns ``(first, last, waits inside, forced)`` per leg: the leg is ``route[first:last +
    1]``, ``forced`` is 1 when the leg ends without a planned wait.
    """
    wait_set = set(waits)
    out: list[tuple[int, int, list[int], int]] = []
    start, seen = 0, {route[0]: 0}
    for k in range(1, len(route)):
        e = route[k]
        if e in seen:
            first_e = seen[e]   # e occurs once in route[start:k]
            split = next((w for w in range(k - 1, first_e, -1) if w in wait_set), None)
            forced = split is None
            if forced:
                split = k - 1
            out.append((start, split, [w for w in waits if start < w < split], int(forced)))
            start = split
            seen = {route[j]: j for j in range(split, k)}
        seen[e] = k
    out.append((start, len(route) - 1, [w for w in waits if start < w < len(route) - 1], 0))
    return out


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

