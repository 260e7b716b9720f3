"""Task dispatching: which AGV serves which task.

Open tasks wait in one queue, the highest ``priority`` first (flows' and schedule rows'
``priority``, 0-100), first come first served within a priority; a task given back after a
breakdown goes first among its priority. Two moments assign work:

* a task arrives while AGVs are idle: the rule picks one of the idle AGVs that can afford
  the task (finish it and still reach a charger with the reserve, see
  :meth:`agv_des.sim.agv.Agv.can_afford`):

  - ``nearest``: the shortest path (exact grid distance) from the AGV to the pickup station;
  - ``fcfs``: the AGV that has been idle longest;
  - ``battery``: the AGV with the most charge (spreads the wear, keeps low AGVs charging);

  ties go to the lower AGV number;
* an AGV becomes free: it takes the first open task (in that order) it can afford; if
  there are open tasks but it can afford none, it goes to charge.

The AGV carrying a task of priority > 0 is planned ahead of the battery order, the most
urgent first (:meth:`agv_des.sim.world.World.is_urgent`, Section 4.2).

A task on the way to park (``policy.redirect_parking``, on by default): openTCS gives an idle
vehicle a *dispensable* parking order, withdrawn as soon as the vehicle is wanted for a
transport order. So an AGV driving to its parking place counts as free for the dispatcher,
which sees it at the first node of its plan it reaches
:data:`agv_des.sim.lines.BRANCH_LEAD_STEPS` plan steps from now, the metres it drives at top
speed until then added to its path to the pickup (:meth:`agv_des.sim.agv.Agv.dispatch_cell`).
Given a task, it asks for the pickup's slot as any AGV setting off does, and its route from
that node (to the slot, or to its place in the line) is planned at the next step boundary as
a branch off the plan it drives (:meth:`agv_des.sim.traffic.Traffic.request`, ``branch``)
and handed to SUMO (:meth:`agv_des.sumo.branches.PlanBranches.redirect`): it drives on
through that node, or stops there when it turns or waits there. When no such route is found
it parks first and sets off from the parking place.

Measured on factory_20 (5 seeds, 2 h, against parking first): a nearer AGV on its way to
park had been passed over for 122 of 288 tasks, by 21 m each (seed 1). With the branch,
empty travel fell from 23.1 % to 21.0 % of AGV time, the distance driven by 8 % (41.7
against 45.2 km on seed 1) and utilisation from 46.1 % to 45.3 % (means over the seeds);
deliveries and lead times stayed (mean 173.2 against 174.3 s; p95 within 12 s either way,
24 s shorter on one seed). Of 128 tasks given on the way (seed 1), 103 left the route and 25
parked first; most branches stop at their node, since an AGV on its way to park usually has
to turn round for a pickup behind it. Without the drive to the branch node counted in, the
dispatcher chose such AGVs too eagerly and the lead time rose by 2 % (measured).

A task from or to a group of stations (``[groups]``): the AGV is chosen as for any task,
by its way to the pickup (from a group: to the group's nearest station); its pickup is
chosen when it is given the task, its drop once it has loaded, each where it expects to
start its work soonest (:meth:`agv_des.sim.world.World.choose_station`), so the energy check
counts the dearest pair of stations (:func:`_task_pct`). Measured on warehouse_100 in the README
(*Tasks to a group of stations*).

Decisions iterate over lists in task and AGV order, never over sets, so a run is
reproducible.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from agv_des.config.specs import DISPATCH_RULES as RULES
from agv_des.sim.services import DispatchedAgv as Agv
from agv_des.sim.services import DispatchServices
from reports.log import TaskRecord

__all__ = ["Dispatcher", "RULES", "affordable"]


class Dispatcher:
    def __init__(self, world: DispatchServices, rule: str) -> None:
        if rule not in RULES:
            raise ValueError(f"dispatch rule: expected one of {', '.join(RULES)}, got {rule!r}")
        self.world = world
        self.rule = rule
        self.open: deque[TaskRecord] = deque()
        self._urgent_open = 0   # open tasks of priority > 0 (none: the queue is in order)
        self.idle: list[Agv] = []
        self.parking: list[Agv] = []   # on their way to a parking place, open to a task

    def add_task(self, task: TaskRecord, assign: bool = True) -> None:
        """Queue ``task``; ``assign=False``: more tasks of this instant follow, and work is
        assigned once they are all queued (so a priority task among them goes first)."""
        self.open.append(task)
        self._urgent_open += task.priority > 0
        if assign:
            self._assign()

    def in_order(self) -> list[TaskRecord]:
        """The open tasks in dispatch order: the highest priority first, then the queue's
        order (a stable sort)."""
        if not self._urgent_open:
            return list(self.open)
        return sorted(self.open, key=lambda t: -t.priority)

    def _first(self) -> TaskRecord:
        """The first open task of :meth:`in_order` (without sorting the queue)."""
        if not self._urgent_open:
            return self.open[0]
        return max(self.open, key=lambda t: t.priority)   # (max keeps the first of a tie)

    def _take(self, task: TaskRecord) -> None:
        self.open.remove(task)
        self._urgent_open -= task.priority > 0

    def agv_idle(self, agv: Agv) -> None:
        self.idle.append(agv)
        self._assign()

    def agv_parking(self, agv: Agv) -> None:
        """``agv`` drives to a parking place and may be given a task on the way."""
        self.parking.append(agv)
        self._assign()

    def task_for(self, agv: Agv) -> TaskRecord | str | None:
        """The first open task (by priority, then age) ``agv`` can afford, ``"charge"`` if it
        can afford none."""
        for task in self.in_order():
            if agv.can_afford(task):
                self._take(task)
                return task
        return "charge" if self.open and agv.soc < self.world.policy.resume_above_pct else None

    def requeue(self, task: TaskRecord) -> None:
        """A task given back (its AGV broke down before loading): first in line again."""
        self.open.appendleft(task)
        self._urgent_open += task.priority > 0
        self._assign()

    def withdraw(self, agv: Agv) -> None:
        if agv in self.idle:
            self.idle.remove(agv)
        if agv in self.parking:
            self.parking.remove(agv)

    def _free(self) -> list[Agv]:
        """Who may take a task now: the idle AGVs (parked, or on a point in an opportunity
        charge), then those on their way to park or to such a point (not broken down on the
        way)."""
        return self.idle + [a for a in self.parking if a.state in ("parking", "to_charger")]

    def _assign(self) -> None:
        free = self._free()
        if not free:
            return
        for task in self.in_order():
            able = self.world.affordable(task, free)
            if not able:
                continue
            agv = self._choose(able)
            self._take(task)
            self._wake(agv, task)
            free.remove(agv)
            if not free:
                return
        if not self.idle:
            return
        # idle AGVs that cannot afford the oldest waiting task go and charge
        if self.open:
            able = {id(a) for a, _ in self.world.affordable(self._first(), self.idle)}
            for agv in list(self.idle):
                if id(agv) not in able and agv.soc < self.world.policy.resume_above_pct \
                        and agv.charging is None:  # (one charging already charges on)
                    self._wake(agv, "charge")

    def _choose(self, able: list[tuple[Agv, float]]) -> Agv:
        """``able``: the AGVs that can afford the task, each with its metres to the pickup."""
        if self.rule == "nearest":
            return min(able, key=lambda ad: (ad[1], ad[0].idx))[0]
        if self.rule == "fcfs":
            return min(able, key=lambda ad: (ad[0].idle_since, ad[0].idx))[0]
        return min(able, key=lambda ad: (-ad[0].soc, ad[0].idx))[0]

    def _wake(self, agv: Agv, what: TaskRecord | str) -> None:
        if isinstance(what, TaskRecord):
            what.assigned_s = self.world.env.now
        if agv in self.parking:   # a task for an AGV on its way to park
            self.parking.remove(agv)
            agv.offer.succeed(what)
            return
        self.idle.remove(agv)
        agv.wake.succeed(what)


def _task_pct(w, task: TaskRecord, to_pickup_m: dict, capacity_wh):
    """SoC % that ``task`` costs an AGV ``to_pickup_m[p]`` metres from each station ``p`` it
    may load at, the way from the drop station to the nearest charger included; for a task
    from or to a group of stations, the dearest pair (the pickup is chosen only when the
    task is given, the drop once loaded). The metres and ``capacity_wh`` are floats or numpy
    arrays: the same IEEE operations in the same order either way, so :func:`affordable`
    and :meth:`agv_des.sim.agv.Agv.can_afford` agree to the bit."""
    fleet = w.fleet
    worst = None
    for p, to_p in to_pickup_m.items():
        pickup = w.stations[p]
        for name in w.drop_options(task, p):
            drop = w.stations[name]
            d_empty = to_p + w.nearest_charger_m(drop)
            d_loaded = w.distance_m(pickup, drop)
            wh = d_empty * fleet.wh_per_m_empty + d_loaded * fleet.wh_per_m_loaded
            seconds = ((d_empty + d_loaded) / fleet.speed_mps + w.handling.mean(p, "load")
                       + w.handling.mean(name, "unload"))
            wh += fleet.idle_w * seconds / 3600.0
            pct = 100.0 * wh / capacity_wh
            worst = pct if worst is None else np.maximum(worst, pct)
    return worst


def affordable(agvs: list, task: TaskRecord) -> list[tuple[object, float]]:
    """The AGVs of ``agvs`` that can afford ``task`` (:meth:`agv_des.sim.agv.Agv.can_afford`), in order, each
    with its path length to the pickup (what the ``nearest`` rule compares).

    One numpy pass over the idle fleet instead of a method call chain per AGV: at 500 AGVs
    every task arrival asked some 400 idle AGVs, 566 000 calls an hour (3.7 s profiled).
    """
    if not agvs:
        return []
    w = agvs[0].world
    now = agvs[0].env.now
    soc = []
    for a in agvs:
        a.book_now()   # a charging AGV's charge, the idle draw of the others
        soc.append(a.battery.soc)
    at = [a.dispatch_cell() for a in agvs]
    xy = np.array([c for c, _ in at], dtype=np.int64)
    extra = np.array([m for _, m in at])
    each = {p: w.distance_field(w.stations[p])[xy[:, 1], xy[:, 0]] * w.grid.pitch + extra
            for p in w.pickup_options(task)}
    ways = list(each.values())
    to_pickup = ways[0] if len(ways) == 1 else np.minimum.reduce(ways)  # a group: its nearest
    need = _task_pct(w, task, each, np.array([a.battery.capacity_wh for a in agvs]))
    ok = (np.array(soc) - need >= w.policy.reserve_pct).tolist()
    return [(a, d) for a, d, k in zip(agvs, to_pickup.tolist(), ok) if k]
