"""Plans changed while they are driven: a continuation past a plan's goal and a branch off a
plan at a node ahead (the plan-changing half of :class:`agv_des.sumo.bridge.SumoBridge`,
beside :mod:`agv_des.sumo.executor`).

* :meth:`PlanBranches.branch_point`: where an AGV under way can still leave its plan, the
  first node it reaches from a given time on by the plan's times, less the lead its turns'
  rounding gives it (:mod:`agv_des.sumo.executor`). A vehicle is never earlier than that at
  a node, so at that time it is at least that far from it, and a plan made at the next step
  boundary reaches SUMO while the vehicle is more than its braking distance away.
* :meth:`PlanBranches.redirect`: the plan is cut at that node (its later nodes, legs and
  dependency-graph visits dropped, SUMO's stop moved there) and continued along a new plan
  from there, as :meth:`PlanBranches.extend` continues a plan past its goal.
* :meth:`PlanBranches.extend`: the new nodes get their turns and delays as a plan's do; where
  the old end is passed without a wait, a turn or a delay, and the new moves repeat no edge of
  the leg being driven (:func:`agv_des.sumo.executor._segments`), the stop there is lifted and
  SUMO's route runs on (the old end is then decided like any node on the way); otherwise the
  vehicle stops there and the rest follows as further legs.

Used for AGVs on their way to park that are given a task (``policy.redirect_parking``,
:mod:`agv_des.sim.agv`).
"""

from __future__ import annotations

from typing import Sequence

from agv_des.errors import SimulationError
from agv_des.sumo.executor import PARK_S, PlanExecutor, _collapse, _Node, _segments, _Vehicle

__all__ = ["PlanBranches"]

Cell = tuple[int, int]


class PlanBranches(PlanExecutor):
    """Continuations and branches of plans under way (module docstring); a mixin on the
    bridge's state, as :class:`~agv_des.sumo.executor.PlanExecutor` is."""

    def extend(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> bool:
        """Continue ``agv``'s plan under way past its goal along a further plan (``cells[0]``
        is that goal, ``times`` absolute as for :meth:`drive`), executed as if the two had
        been planned as one. Returns whether the vehicle drives on through the old goal.

        It does when the old goal is passed without a wait, a turn or an execution delay,
        its stop can still be lifted (the vehicle is not within deciding distance of it) and
        the new moves repeat no edge of the leg being driven (:func:`_segments`): the stop at
        the old goal is removed, SUMO's route runs on, and the old goal is decided like any
        node on the way. Otherwise the vehicle stops there as it would have, and the plan's
        rest follows as further legs, released as any stop is (:meth:`_ready`)."""
        v = self._vehicles[agv]
        cells = [tuple(c) for c in cells]
        last = len(v.nodes) - 1
        if not v.moving or cells[0] != v.nodes[last].cell:
            raise SimulationError(f"AGV {agv}: a plan from {cells[0]} continues one that "
                                  f"{'ends at ' + str(v.nodes[last].cell) if v.moving else 'has ended'}")
        legs = _collapse(cells, times)
        if len(legs) == 1:
            return True
        edges = self._route_edges(agv, v.nodes[last].edge, legs)
        goal = v.nodes[last]
        goal.t_out = float(legs[0][2])
        new = [_Node(c, edges[k], float(t_in), float(t_out))
               for k, (c, t_in, t_out) in enumerate(legs) if k]
        rng = self._rng(agv) if self.delay_prob > 0.0 else None
        v.heading = self._time_nodes([goal] + new, legs, v.heading, rng)
        v.nodes.extend(new)
        v.cell = legs[-1][0]
        v.edge_in = edges[-1]
        if self.robust:
            self.graph.extend(agv, [c for c, _, _ in legs], [t for _, t, _ in legs])
        segs = _segments(edges, [k for k in range(1, len(legs) - 1)
                                 if legs[k][2] > legs[k][1] + 1e-9])
        self.forced_halts += sum(f for _, _, _, f in segs)
        more = [(last + a, last + b) for a, b, _, _ in segs]
        a, b = v.legs[-1]
        through = (goal.t_out <= goal.t_in + 1e-9 and goal.turn_s == 0.0 and goal.delay_s == 0.0
                   and not {v.nodes[k].edge for k in range(a, b + 1)}
                   & set(edges[1:more[0][1] - last + 1]))
        if through and v.leg == len(v.legs) - 1:   # the leg is SUMO's now: change its route
            through = self._drive_on(v, last, edges[1:more[0][1] - last + 1])
        if through:
            v.legs[-1] = (a, more[0][1])
            v.legs += more[1:]
        else:
            v.legs += more
        return through

    def branch_point(self, agv: int, not_before_s: float) -> tuple[int, Cell, float, int | None] | None:
        """Where ``agv``, under way, can still leave its plan for another: the first node of
        the plan it reaches at or after ``not_before_s`` by the plan's times less its lead
        (it is never earlier at a node, so it is at least that far away), as ``(node index, cell,
        planned arrival s, heading on arrival)``; None when it stands or runs behind its plan
        (breakdowns, traffic) or the plan ends before."""
        v = self._vehicles.get(agv)
        if v is None or not v.moving or v.halted or v.broken_until > self.time:
            return None
        if self._lateness(v, self.time) > self.plan_step_s:
            return None
        for j in range(max(v.decide, v.at + 1, v.hold if v.standing else 0), len(v.nodes)):
            n = v.nodes[j]
            if n.t_in - v.nodes[j - 1].early_s >= not_before_s - 1e-9:
                return j, n.cell, n.t_in, self._heading_at(v, j)
        return None

    def redirect(self, agv: int, j: int, cells: Sequence[Cell], times: Sequence[float]) -> bool:
        """``agv``'s plan is cut at its node ``j`` (:meth:`branch_point`, still ahead) and
        goes on along a new plan from there (``cells[0]`` is node ``j``'s cell): executed as
        :meth:`extend` executes a continuation. Returns whether it drives through node ``j``."""
        v = self._vehicles[agv]
        if not (v.moving and max(v.decide, v.at + 1) <= j < len(v.nodes)):
            raise SimulationError(f"AGV {agv}: re-directed at node {j} of its plan, which it "
                                  "has passed or cannot reach")
        n = v.nodes[j]
        n.t_out = n.t_in
        n.turn_s = n.delay_s = 0.0
        n.early_s = v.nodes[j - 1].early_s if j else 0.0   # the lead it arrives with
        del v.nodes[j + 1:]
        legs = [(a, min(b, j)) for a, b in v.legs if a < j or (a == j == 0)]
        cut_sumo = v.leg == len(legs) - 1 and v.legs[v.leg][1] > j
        v.legs = legs
        if v.hold > j:
            v.hold = j
        v.cell = n.cell
        v.edge_in = n.edge
        v.heading = self._heading_at(v, j)
        if self.robust:
            self.graph.cut(agv, j)
        if cut_sumo:   # the leg SUMO drives ends at node j now: its stop moves there
            # (first, even when the continuation lifts it again: left to the continuation,
            # the vehicle kept its old route and stop in the branch test, cause not traced)
            t = self._traci
            stops = self._call(t.vehicle.getStops, v.vid)
            self._call(t.vehicle.replaceStop, v.vid, len(stops) - 1, "")
            v.route = v.route[:j - v.legs[v.leg][0] + 1]
            self._call(t.vehicle.setStop, v.vid, n.edge, pos=self._stop_pos(n.edge),
                       laneIndex=0, duration=PARK_S)
            v.poll_step = self._step + 1
        self.redirects += 1
        return self.extend(agv, cells, times)

    def _drive_on(self, v: _Vehicle, last: int, extra: list[str]) -> bool:
        """Lift the stop at node ``last``, the end of the leg ``v`` drives, and let SUMO's
        route run on over ``extra`` to a stop at their end; False (nothing changed) when the
        vehicle is already too close to that stop to pass it for sure."""
        t = self._traci
        if v.standing and v.hold == last:   # pragma: no cover - that is its arrival
            return False
        idx = int(self._call(t.vehicle.getRouteIndex, v.vid)) - v.route_base
        j = v.legs[v.leg][0] + idx           # the node ahead of the front
        to_go = (self._geom[v.nodes[j].edge][4]
                 - float(self._call(t.vehicle.getLanePosition, v.vid))
                 + sum(self._geom[v.nodes[k].edge][4] for k in range(j + 1, last + 1)))
        if to_go <= self._decide_m:
            return False
        stops = self._call(t.vehicle.getStops, v.vid)
        self._call(t.vehicle.replaceStop, v.vid, len(stops) - 1, "")
        route = v.route[idx:] + extra
        self._call(t.vehicle.setRoute, v.vid, route)
        end = route[-1]
        self._call(t.vehicle.setStop, v.vid, end, pos=self._stop_pos(end), laneIndex=0,
                   duration=PARK_S)
        v.route_base = int(self._call(t.vehicle.getRouteIndex, v.vid)) - idx
        v.route = v.route + extra
        v.history += len(extra)
        if v.hold == last:
            v.hold = last + len(extra)
        v.poll_step = self._step + 1   # the old goal is a node to decide now
        return True
