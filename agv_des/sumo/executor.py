"""How the SUMO bridge executes a plan: stops, releases, turns, delays and the dependency
graph (the plan-executing half of :class:`agv_des.sumo.bridge.SumoBridge`).

* An AGV standing at cell ``c`` is a SUMO vehicle stopped at the end of an edge that leads into
  ``c`` (position = edge length - :data:`STOP_BACKOFF_M`, so the front of the body is on the
  cell's node).
* A plan (one cell per planner step with the absolute time of each step) becomes *nodes*: the
  distinct cells in order, with planned arrival ``t_in`` and departure ``t_out``, the time to
  turn in place before the move out (quarter turns x ``turn_s``, from the heading the AGV
  arrived with) and an execution delay drawn from the AGV's own random stream (chance
  ``delay_prob`` per node, exponential with mean ``delay_mean_s``).
* The route is cut into *legs* in which no edge appears twice (:func:`_segments`: SUMO's stops
  would be ambiguous otherwise). A leg is given to SUMO (``setRoute``) when the vehicle stands
  at its first node, with an open-ended stop at its last node.
* The bridge releases every stop itself (``resume``), never SUMO's clock: a standing vehicle
  leaves at the first SUMO step at which (1) the plan's departure time has come, less the
  turns' rounding it may save (below), (2) its turn and delay at the node have elapsed since
  it came to a standstill, (3) it is not broken down, and (4) with ``robust`` on, the
  dependency graph (:mod:`agv_des.sumo.execution`) lets it into the next cell.
* **The turns' rounding** (``robust`` only). The planner counts whole plan steps: a quarter
  turn ``ceil((turn_s + v/2a + v/2b) / step)`` of them (the rotation plus the braking and the
  start-up the stop implies), a U-turn twice that, a turn from a standstill at a plan's
  start the same. The turn itself takes ``turn_s`` per quarter, plus ``v/2a + v/2b`` once
  for the stop on the way (none at the start, where the AGV stands already). The difference,
  the turn's *surplus* (0 to a step, more for U-turns and starts), is time the AGV would
  stand only to keep to the plan's clock; it may leave that much earlier, and it keeps that
  lead along the rest of the plan (``_Node.early_s``, the surplus of the turns up to the
  node), so a pass through a node is not stopped for being early by it either. The order of
  the visits (the dependency graph) still holds it: an AGV ahead of its plan waits for those
  planned into a cell before it. With plans run by time only (``robust`` off) the plan's
  clock is the only separation and no turn is cut short. Before (measured by a helper's
  audit on 2026-12-18), the rounding was standing time: at ``turn_s`` = 1.6 s instead of the
  shipped 1.575 s (one step more per turn) factory_20 (2 h, seeds 1-3) had a mean lead time
  8.7 % and a p95 11.5 % longer, and 16 AGVs gave the p95 that 14 gave at 1.575 s; turns at
  a plan's start (61 % of the routes) stood 1.6 s (a quarter) or 3.3 s (a U-turn) longer
  than they turned, 1.6 % of the fleet's time.
* A node the plan passes without waiting is *decided* while the vehicle can still stop there:
  when its front is within ``v^2 / 2b + 2 v step + 5 cm`` of the node. It stops there (a SUMO
  stop is placed at that moment) when it has to turn, is delayed, would be early, or the graph
  does not let it on; otherwise it drives through. Only one such stop is set at a time.
* Vehicles are asked where they are only when they could have passed a node or a decision
  point since the last query (distance / top speed): a few queries per cell, not per step.
* A breakdown halts a driving vehicle where it is (``setSpeed(0)``: braking at its
  deceleration, between two nodes if need be) until the repair ends; a standing one stays.

* Re-planning (``replan_after_s``; ExecutionSpec.replan): once a second the executor looks for
  AGVs standing at a node of their plan more than ``replan_after_s`` after the plan's
  departure from there, with the AGVs standing held for them (transitively); SUMO's advance
  then returns, and the world re-plans them (:meth:`PlanExecutor.redrive` replaces the rest
  of a plan: the stop the vehicle stands at stays, a later stop of the old leg is removed).
  :meth:`PlanExecutor.late` gives the remaining routes of AGVs this late re-timed for the
  reservation table, and re-times their graph visits the same way.

Lateness is recorded at every node reached (:attr:`PlanExecutor.lags`: front at the node minus
the planned arrival, less the lead the turns' rounding gives it there: never negative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from agv_des.errors import SimulationError
from planner.grid import heading, turn_cost

__all__ = ["PlanExecutor", "STOP_BACKOFF_M", "HISTORY_EDGES", "PARK_S", "STALL_S"]

Cell = tuple[int, int]

PARK_S = 1.0e7  # an open-ended stop: longer than any shift
#: Stops sit this far before the end of the edge into their cell. SUMO passes over a stop
#: placed exactly at the lane end of a through route (measured with libsumo 1.28: the
#: vehicle slows down and drives on); 1 mm before it holds. 1 cm is safe against rounding.
STOP_BACKOFF_M = 0.01
#: SUMO keeps every edge a vehicle has driven and every past stop; a vehicle whose history
#: exceeds this many edges is re-inserted where it stands (at a standstill, before its next
#: route), which drops that history and keeps SUMO's memory flat over long shifts.
HISTORY_EDGES = 2000
#: An AGV under way that has not reached a node for this long (s) although its plan, its turn,
#: its delay and any repair let it move is *stalled*: it waits behind another AGV (by time:
#: in SUMO's lane; robust: in the dependency graph). Each episode is recorded once.
STALL_S = 600.0


@dataclass
class _Node:
    """One distinct cell of a plan being executed."""

    cell: Cell
    edge: str            # the SUMO edge into the cell (its end is the cell's node)
    t_in: float          # planned arrival (s)
    t_out: float         # planned departure (s); t_in where the plan does not wait
    turn_s: float = 0.0  # rotation in place before the move out (s)
    delay_s: float = 0.0  # held there by an execution delay (s)
    early_s: float = 0.0  # it may leave this much before t_out: the turns' surplus so far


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
    fresh: bool = False          # driven since the last full separation check
    history: int = 0             # edges driven since the vehicle was (re-)inserted
    odometer_m: float = 0.0      # distance driven before the last re-insertion
    heading: int | None = None   # direction of its last move (planner.grid.heading)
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
    progress_s: float = 0.0      # when it last reached a node, got a plan or was released
    stall_since: float | None = None  # stuck since then (see PlanExecutor._check_stalls)
    stall_detail: str = ""
    overtake_retry_s: float = 0.0  # when a refused overtake may be tried again
    replan_retry_s: float = 0.0    # when a refused re-plan may be tried again
    start_heading: int | None = None  # heading when the plan began


def _collapse(cells: Sequence[Cell], times: Sequence[float]) -> list[list]:
    """A plan's runs of equal cells as ``[cell, arrival time, departure time]``."""
    legs: list[list] = []
    for c, t in zip(cells, times):
        c = tuple(c)
        if legs and legs[-1][0] == c:
            legs[-1][2] = t
        else:
            legs.append([c, t, t])
    return legs


def _quarter_turns(h_from: int | None, h_to: int) -> float:
    """Quarter turns in place from heading ``h_from`` to ``h_to`` (:func:`planner.grid.heading`;
    0 when ``h_from`` is unknown): the planner's own turn rule, so SUMO turns where and as long
    as the plan does (half a quarter for 45 degrees on 8-connected grids). With two steps per
    quarter turn, :func:`planner.grid.turn_cost` counts eighths of a full turn."""
    return 0.5 * turn_cost(h_from, h_to, 2)



class PlanExecutor:
    """Plan execution for :class:`~agv_des.sumo.bridge.SumoBridge` (module docstring).

    A mixin: it works on the bridge's vehicles (``_vehicles``, ``_holding``, ``_halted``), its
    SUMO handle (``_traci``, ``_call``, ``_step``, ``step_s``), its edge geometry (``_geom``)
    and the execution settings the bridge's constructor stores (``robust``, ``turn_s``,
    ``delay_prob``, ``delay_mean_s``, ``speed_factor``, ``graph``, ``_decide_m``, ``lags``,
    ``on_graph_wait``, ``on_stall``).
    """

    def _set_plan(self, v: _Vehicle, legs: list[list], route: list[str], t0: float) -> None:
        """Nodes, legs, turns and delays of a new plan of ``v`` (which stands at its start)."""
        segments = _segments(route, [k for k in range(1, len(legs) - 1)
                                     if legs[k][2] > legs[k][1] + 1e-9])
        agv = v.agv
        rng = self._rng(agv) if (self.delay_prob > 0.0 or self.speed_factor) else None
        nodes = [_Node(c, route[k], float(t_in), float(t_out))
                 for k, (c, t_in, t_out) in enumerate(legs)]
        v.start_heading = v.heading
        v.heading = self._time_nodes(nodes, legs, v.heading, rng, standing=True)
        v.nodes = nodes
        v.legs = [(a, b) for a, b, _, _ in segments]
        self.forced_halts += sum(f for _, _, _, f in segments)
        v.leg = -1
        v.at = 0
        v.hold = 0
        v.decide = 0
        v.standing = True
        v.arrived_s = t0   # a turn at the start begins with the plan
        v.progress_s = t0
        v.speed_factor = (float(rng.uniform(*self.speed_factor)) if self.speed_factor else 1.0)
        if self.robust:
            self.graph.plan(agv, [n.cell for n in nodes], [n.t_in for n in nodes])

    def _route_edges(self, agv: int, first: str, legs: list[list]) -> list[str]:
        """``first`` (the edge into the plan's first cell) and the SUMO edge of each move of
        ``legs`` (:func:`_collapse`)."""
        route = [first]
        for (a, _, _), (b, _, _) in zip(legs, legs[1:]):
            try:
                route.append(self._edges[(a, b)])
            except KeyError:
                raise SimulationError(f"AGV {agv}: no SUMO edge for the move {a} -> {b}") from None
        return route

    def _time_nodes(self, nodes: list[_Node], legs: list[list], h: int | None,
                    rng: np.random.Generator | None, *, standing: bool = False) -> int | None:
        """Give each node of ``nodes`` (one per run of ``legs``) the turn in place before its
        move out, from heading ``h`` on arrival at the first, the lead its turns' rounding
        gives it (module docstring; the first node's ``early_s`` is the lead it has on
        arrival there, ``standing``: it stands there already) and its execution delay drawn
        from ``rng``; returns the heading at the last."""
        early = nodes[0].early_s
        for k in range(len(legs) - 1):
            out = heading(legs[k][0], legs[k + 1][0])
            n = nodes[k]
            n.turn_s = _quarter_turns(h, out) * self.turn_s
            if n.turn_s > 0.0 and self.robust:
                planned = turn_cost(h, out, self.plan_turn_steps) * self.plan_step_s
                early += max(0.0, planned - n.turn_s
                             - (0.0 if standing and k == 0 else self.stop_s))
            n.early_s = early
            h = out
            if self.delay_prob > 0.0 and rng.random() < self.delay_prob:
                n.delay_s = float(rng.exponential(self.delay_mean_s))
        nodes[-1].early_s = early
        return h

    def accepts(self, plans: list[tuple[int, Sequence[Cell], Sequence[float]]], *,
                trust_order: bool = True, cutting: dict[int, int] | None = None) -> bool:
        """Would executing these plans (``(agv, cells, times)`` as for :meth:`drive`, or for
        the AGVs in ``cutting`` as a branch off their plans at that node, as
        :meth:`~agv_des.sumo.branches.PlanBranches.redirect` runs it) keep the graph free of
        cycles? Always true with ``robust`` off. ``trust_order=False``: the plans were not
        made against reservations of the graph's planned times (re-timed or re-planned
        AGVs): check them in full."""
        if not self.robust:
            return True
        nodes = []
        for agv, cells, times in plans:
            legs = _collapse(cells, times)
            if len(legs) > 1:
                nodes.append((agv, [c for c, _, _ in legs], [float(t) for _, t, _ in legs]))
        if not nodes:
            return True
        return self.graph.would_accept(nodes, trust_order=trust_order,
                                       retimes=self._retime_after, cutting=cutting)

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
        if (now < n.t_out - n.early_s - 1e-9 or now < v.arrived_s + n.turn_s + n.delay_s - 1e-9
                or now < v.broken_until - 1e-9 or self._step <= v.stopped_step):
            return False
        if self.robust and not self.graph.may_enter(v.agv, v.hold + 1):
            if v.wait_since is None:
                v.wait_since = now
                v.wait_for = self.graph.blocker(v.agv, v.hold + 1)
            if not (self.overtake_after_s is not None and now >= v.overtake_retry_s
                    and self._overtake(v, now)):
                return False
        # SUMO has it at its stop (not merely at speed 0: a vehicle re-inserted where it
        # stands may take a step longer to reach its stop, and resume() would then fail)
        return bool(self._traci.vehicle.isStopped(v.vid))

    def _overtake(self, v: _Vehicle, now: float) -> bool:
        """``v`` is held at its stop for a late AGV: let it go first (ExecutionSpec.overtake)
        when that AGV is more than ``overtake_after_s`` behind its plan where ``v`` waits
        for it. True when ``v`` may now enter its next cell."""
        k = v.hold + 1
        late = self.graph.blocker(v.agv, k)
        x = self._vehicles.get(late) if late is not None else None
        v.overtake_retry_s = now + 5.0   # a refused order is tried again 5 s later
        if x is None or not x.moving:
            return False
        cell = v.nodes[k].cell
        planned = [n.t_in for n in x.nodes[x.at + 1:] if n.cell == cell]
        if not planned or now - planned[0] <= self.overtake_after_s:
            return False
        moved = self.graph.overtake(v.agv, late)
        if not moved:
            return False
        if self.on_overtake is not None:
            self.on_overtake(now, v.agv, late, moved, now - planned[0])
        if self.graph.may_enter(v.agv, k):
            return True
        v.overtake_retry_s = now       # held by another AGV as well: look again next step
        return False

    def _release(self, v: _Vehicle, now: float) -> None:
        """Let ``v`` leave its stop: the next leg first where the stop ends one."""
        j = v.hold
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
                       duration=PARK_S)
            if v.leg == 0 and self.speed_factor:
                self._call(t.vehicle.setMaxSpeed, v.vid, self.max_speed * v.speed_factor)
            v.route = route
            v.route_base = max(base, 0)
            v.history += len(route)
            v.hold = b
        else:
            v.hold = v.legs[v.leg][1]
        self._call(t.vehicle.resume, v.vid)
        self._end_stop(v, j, now)
        if self.robust:
            self.graph.grant(v.agv, j + 1)
        self._progress(v, now)
        v.standing = False
        v.decide = j + 1
        v.poll_step = self._step + 1
        del self._holding[v.agv]
        if v.fresh:   # its pairs with standing AGVs were not watched: look at all of them
            self._next_check = min(self._next_check, self._step + 1)

    def _end_stop(self, v: _Vehicle, j: int, now: float) -> None:
        """``v``'s stop at node ``j`` ends now (released, or re-planned): book its turn, its
        delay and the graph's hold on it (for the move into node ``j + 1``)."""
        n = v.nodes[j]
        stood = now - v.arrived_s
        v.turning_s += min(n.turn_s, stood)
        v.delayed_s += min(n.delay_s, max(stood - n.turn_s, 0.0))
        if v.wait_since is not None:
            cell = v.nodes[j + 1].cell
            held = now - v.wait_since
            v.held_s += held
            if self.on_graph_wait is not None:
                self.on_graph_wait(v.wait_since, v.agv, held,
                                   f"waited for AGV {v.wait_for} at {cell}")
            v.wait_since = v.wait_for = None

    def _reach(self, v: _Vehicle, k: int, t: float) -> None:
        """``v``'s front reached nodes up to ``k`` (at ``t``, for the last one)."""
        if v.at < k:
            self._progress(v, t)
        while v.at < k:
            v.at += 1
            self.lags.append(t - v.nodes[v.at].t_in + v.nodes[v.at - 1].early_s)
            if self.robust:
                self.graph.left(v.agv, v.at - 1)

    # -- late AGVs: re-timing and re-planning (ExecutionSpec.replan) ------------------------
    def _lateness(self, v: _Vehicle, now: float) -> float:
        """How far ``v`` runs behind its plan now (s): past the planned departure from the
        node it stands at, or past the planned arrival at the node it drives to."""
        if v.standing:
            return now - v.nodes[v.hold].t_out
        return now - v.nodes[min(v.at + 1, len(v.nodes) - 1)].t_in

    def _find_late(self, now: float) -> None:
        """AGVs to re-plan (``replan_ready``): each standing at a node of its plan more than
        ``replan_after_s`` late, with every AGV standing held by the graph for one of them."""
        late = {v.agv: v for v in self._holding.values()
                if v.standing and now >= v.replan_retry_s
                and self._lateness(v, now) > self.replan_after_s}
        if not late:
            return
        grew = True
        while grew:   # dependants: held for one of the group, directly or through others
            grew = False
            for v in self._holding.values():
                if (v.agv not in late and v.standing and v.wait_since is not None
                        and v.wait_for in late and now >= v.replan_retry_s):
                    late[v.agv] = v
                    grew = True
        self.replan_ready = sorted(late)

    def replan_starts(self, agvs: Sequence[int]) -> list[tuple[int, Cell, float, int | None]]:
        """``(agv, cell, earliest start s, heading)`` of AGVs standing at a node of their
        plans, for :meth:`agv_des.sim.traffic.Traffic.replan`."""
        now = self.time
        out = []
        for agv in agvs:
            v = self._vehicles[agv]
            if not (v.moving and v.standing and self._holding.get(agv) is v):
                continue
            j = v.hold
            h = self._heading_at(v, j)
            out.append((agv, v.nodes[j].cell, max(now, v.broken_until), h))
        return out

    @staticmethod
    def _heading_at(v: _Vehicle, j: int) -> int | None:
        """``v``'s heading on arriving at node ``j`` of its plan."""
        return heading(v.nodes[j - 1].cell, v.nodes[j].cell) if j else v.start_heading

    def refused(self, agv: int) -> None:
        """No new route for ``agv`` now: it goes on with its plan, and is looked at again
        ``replan_after_s`` later."""
        v = self._vehicles[agv]
        v.replan_retry_s = self.time + self.replan_after_s

    def redrive(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> None:
        """Replace the rest of ``agv``'s plan (it stands at a node of it, ``cells[0]``) by a
        new plan, executed as :meth:`drive` executes one."""
        v = self._vehicles[agv]
        now = self.time
        j = v.hold
        n = v.nodes[j]
        if not (v.moving and v.standing and tuple(cells[0]) == n.cell):
            raise SimulationError(f"AGV {agv}: re-planned from {tuple(cells[0])}, but it "
                                  f"{'stands at ' + str(n.cell) if v.standing else 'drives'}")
        self._end_stop(v, j, now)
        t = self._traci
        # SUMO keeps the stop it stands at (the new leg's first edge); a later one (the old
        # leg's end) would halt the vehicle where the new plan does not stop
        while len(self._call(t.vehicle.getStops, v.vid)) > 1:
            self._call(t.vehicle.replaceStop, v.vid, 1, "")
        v.heading = self._heading_at(v, j)
        v.cell = n.cell
        v.edge_in = n.edge
        v.route = [n.edge]
        v.moving = False
        del self._moving[agv]
        del self._holding[agv]
        self.replans += 1
        self.drive(agv, cells, times)

    def late(self, k0: int, leave_out: set, *,
             graph: bool = True) -> list[tuple[int, list[Cell], Cell | None]]:
        """Remaining routes of AGVs more than ``replan_after_s`` late, re-timed from planner
        step ``k0`` (``plan_step_s`` apart): each AGV stands at (or is committed to) node
        ``j`` until it can move on, then follows its plan shifted by its lateness. Returns
        ``(agv, cell per step from k0, the other cell a body between two nodes covers until
        it reaches node j, or None)`` (:meth:`agv_des.sim.traffic.Traffic.late`).

        The dependency graph is re-timed the same way (:meth:`Dependencies.retime`: AGVs due
        in its cells before its new times go first there), when every pending event can
        still happen afterwards; plans made against these reservations are then ordered in
        the graph as they were planned. ``graph=False`` (re-planning AGVs whose old plans
        are still in the graph): the graph is re-timed by :meth:`end_replan` instead, and
        :meth:`accepts` checks new plans with those times."""
        self._retime_after = {}
        if self.replan_after_s is None:
            return []
        now = self.time
        step = self.plan_step_s
        out = []
        retimes: list[tuple[int, dict[int, float]]] = []
        for v in self._moving.values():
            if v.agv in leave_out or self._lateness(v, now) <= self.replan_after_s:
                continue
            nodes = v.nodes
            if v.standing:
                j, extra = v.hold, None
                n = nodes[j]
                free = max(now, v.broken_until, v.arrived_s + n.turn_s + n.delay_s)
                until = max(k0, math.ceil(free / step - 1e-9))
            else:
                j = min(v.at + 1, len(nodes) - 1)
                extra = nodes[v.at].cell
                free = max(now, v.broken_until) + step
                until = max(k0, math.ceil(free / step - 1e-9))
                until += int(round((nodes[j].t_out - nodes[j].t_in) / step))
            cells = [nodes[j].cell] * (until - k0 + 1)
            for n in nodes[j + 1:]:
                cells += [n.cell] * (int(round((n.t_out - n.t_in) / step)) + 1)
            out.append((v.agv, cells, extra))
            if self.robust and j + 1 < len(nodes):
                shift = (until + 1) * step - nodes[j + 1].t_in
                times = {k: nodes[k].t_in + shift for k in range(j + 1, len(nodes))}
                if not graph:
                    self._retime_after[v.agv] = times
                else:
                    retimes.append((v.agv, times))
        if retimes:
            self.retimes += self.graph.retime_many(retimes)
        return out

    def end_replan(self) -> None:
        """The re-planned routes are executed: re-time the late AGVs' graph visits that
        :meth:`late` held back (``graph=False``) now that the old plans are gone."""
        if self._retime_after:
            self.retimes += self.graph.retime_many(list(self._retime_after.items()))
        self._retime_after = {}

    # -- stalls ---------------------------------------------------------------------------
    def _progress(self, v: _Vehicle, t: float) -> None:
        """``v`` moved on at ``t``: a stall it was in ends (and is reported)."""
        v.progress_s = t
        if v.stall_since is not None:
            self._report_stall(v, t)

    def _report_stall(self, v: _Vehicle, t: float) -> None:
        if self.on_stall is not None:
            self.on_stall(v.stall_since, v.agv, t - v.stall_since, v.stall_detail)
        v.stall_since = None
        v.stall_detail = ""

    def _may_move_since(self, v: _Vehicle) -> float:
        """Since when nothing of its own keeps ``v`` from moving on (plan, turn, delay,
        repair)."""
        since = max(v.progress_s, v.broken_until)
        if v.standing:
            n = v.nodes[v.hold]
            since = max(since, n.t_out - n.early_s, v.arrived_s + n.turn_s + n.delay_s)
        return since

    def _check_stalls(self, now: float) -> None:
        """Mark AGVs under way that have been stuck for :data:`STALL_S` (``stall_since``)."""
        for v in self._moving.values():
            if v.stall_since is not None or v.halted:
                continue
            since = self._may_move_since(v)
            if now - since < STALL_S:
                continue
            here = self.where(v.agv)
            if v.standing and v.wait_since is not None:
                why = f"held by the dependency graph for AGV {v.wait_for}"
            else:
                leader = self._call(self._traci.vehicle.getLeader, v.vid, 2.0 * self.pitch)
                other = self._by_vid.get(leader[0]) if leader else None
                why = (f"behind AGV {other.agv} in SUMO" if other is not None
                       else "not moving in SUMO")
            v.stall_since = since
            v.stall_detail = f"stuck {here}, {why}"

    def close_stalls(self, now: float) -> None:
        """Report the stalls still open at ``now`` (the end of the shift)."""
        for v in self._vehicles.values():
            if v.stall_since is not None:
                self._report_stall(v, now)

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
                or now + rem / self.max_speed < n.t_out - n.early_s - 1e-9)
        if not stop and self.robust and not self.graph.may_enter(v.agv, j + 1):
            stop = True
        if stop:
            self._call(self._traci.vehicle.setStop, v.vid, n.edge, pos=self._stop_pos(n.edge),
                       laneIndex=0, duration=PARK_S)
            v.hold = j
        else:
            if self.robust:
                self.graph.grant(v.agv, j + 1)
            v.decide = j + 1

    def _stop_pos(self, edge: str) -> float:
        return self._geom[edge][4] - STOP_BACKOFF_M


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
