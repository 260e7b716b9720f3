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
* an AGV becomes free: it takes the task kept for it (below), else the first open task (in
  that order) it can afford; if there are open tasks but it can afford none, it goes to
  charge; if there are none, it may take a task kept for another (below).

Look-ahead (``policy.look_ahead``, on by default). The rule above chooses among free AGVs
only, so a task from a station where an AGV is unloading went to a parked AGV a minute away
while the one at the station drove off to park seconds later. A fleet manager sees the
vehicle about to be free. Here an AGV on its last leg (loaded, its drop's slot granted, or
unloading) is *finishing*: it expects to be free at the slot once it has driven there at
top speed and unloaded (the station's mean time). When the rule has picked a free AGV for a
task, a finishing AGV that can be at the pickup sooner (its time to be free plus its path
from the slot, over the top speed, against the free AGV's path over the top speed) and can
afford the task after its own (staying above ``charge_below_pct``, so it will not go to
charge first) gets the task *kept* for it instead, the soonest of them, one task an AGV.
A task from the station it unloads at is loaded on the same slot without moving (the visit
ends and the next starts: :meth:`agv_des.sim.places.Server.stay`). The task counts as
assigned when it is kept and as started when the AGV, free, starts on it
(``TaskRecord.started_s``): the report counts the time between as queue wait (``kept_s``),
the approach from the start on. A kept
task goes back to the open ones, in its place by age, when its AGV breaks down, runs flat
or must charge after all, or when it is :data:`LATE_S` past the time it expected to be
free (held up: it is then no candidate either); and an AGV that becomes free with no open
task takes a task kept for another whose pickup it reaches sooner (that one may then be
kept another). With ``look_ahead = false`` the free AGVs alone are seen; the stay on the
slot stays (it is no part of the look-ahead).

A task is kept only when some free AGV could take it. With none free (a saturated floor)
the first AGV to be free takes the oldest task, as before. That is openTCS's default
dispatcher too: with fewer free vehicles than orders it takes the vehicles in turn and
gives each the first of the orders it can do by deadline, then age
(``defaultdispatcher.orderCandidatePriorities = BY_DEADLINE`` in its kernel defaults), and
with one ``tasks.due_s`` for every task the earliest deadline is the oldest task. The first
build kept tasks then too, for whichever finishing AGV came first, a choice made a leg
earlier than the old rule makes it and with fewer AGVs to choose from: on factory_20 with
12 AGVs (8 h, seeds 0-2) the lead time's p95 rose from 631 to 703 s with it; as built, it
falls from 646 to 590 s (the mean from 271 to 246 s; 14 AGVs: p95 276 -> 257 s; 16: 240 ->
221 s; the README has the table, 2026-12-18).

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

__all__ = ["Dispatcher", "RULES", "affordable", "soonest", "LATE_S"]

#: A finishing AGV this many seconds past the time it expected to be free is held up (a
#: breakdown ahead of it, a jam): it is no candidate for a task, and a task kept for it goes
#: back to the open ones at the next dispatch moment. In runs without breakdowns a kept AGV
#: started its task at most 31 s after its estimate (a helper's review, 2026-12-18); with
#: them, a task kept for an AGV already 86 s late, stuck behind one broken down on a queue
#: cell, waited 467 s for it while free AGVs took younger tasks from the same station.
LATE_S = 60.0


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
        self.look_ahead = world.policy.look_ahead
        self.finishing: list[Agv] = []   # loaded, on their last leg: ``free_at`` known
        self.kept: list[Agv] = []   # those a task is kept for (``promised``), in that order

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
        self._offer_kept(agv)

    def agv_parking(self, agv: Agv) -> None:
        """``agv`` drives to a parking place and may be given a task on the way."""
        self.parking.append(agv)
        self._offer_kept(agv)

    def _offer_kept(self, agv: Agv) -> None:
        """``agv`` is free for work: work is assigned as usual; when it is still free and no
        task is open, it takes a task kept for another that it reaches sooner."""
        self._assign()
        if not self.open and self.kept and agv in self._free():
            task = self._take_back(agv)
            if task is not None:
                self._wake(agv, task)

    def _take_back(self, agv: Agv) -> TaskRecord | None:
        """The first task kept for another AGV whose pickup ``agv``, free now, reaches
        sooner than that AGV will (*Look-ahead*); that AGV may be kept another task. None
        when there is no such task."""
        if not self.kept:
            return None
        w = self.world
        cell, extra = agv.dispatch_cell()
        for other in self.kept:
            task = other.promised
            metres = min(w.distance_m(cell, w.stations[p]) for p in w.pickup_options(task))
            soon = soonest([other], task)   # (None: it could not afford it any more)
            if soon is not None and soon[1] <= (metres + extra) / w.fleet.speed_mps:
                continue
            if not w.affordable(task, [agv]):
                continue
            self._unkeep(other)
            self.finishing.append(other)
            task.agv = None
            return task
        return None

    def task_for(self, agv: Agv) -> TaskRecord | str | None:
        """The task kept for ``agv`` (*Look-ahead*), else the first open task (by priority,
        then age) it can afford, ``"charge"`` if it can afford none."""
        self.not_finishing(agv)
        kept = agv.promised
        if kept is not None:
            self._unkeep(agv)
            if agv.can_afford(kept):
                return kept
            self._reopen(kept)   # (its estimate was too low: someone else takes it)
            self._assign()
        for task in self.in_order():
            if agv.can_afford(task):
                self._take(task)
                return task
        if self.open:
            return "charge" if agv.soc < self.world.policy.resume_above_pct else None
        task = self._take_back(agv)
        if task is not None:
            task.assigned_s = self.world.env.now
        return task

    def _unkeep(self, agv: Agv) -> None:
        agv.promised = None
        self.kept.remove(agv)

    def requeue(self, task: TaskRecord) -> None:
        """A task given back (its AGV broke down before loading): first in line again."""
        self.open.appendleft(task)
        self._urgent_open += task.priority > 0
        self._assign()

    def _reopen(self, task: TaskRecord) -> None:
        """Put a task kept for an AGV back among the open ones, in the order of arrival."""
        task.assigned_s = None
        task.agv = None
        i = next((i for i, t in enumerate(self.open) if t.created_s > task.created_s),
                 len(self.open))
        self.open.insert(i, task)
        self._urgent_open += task.priority > 0

    def finishing_from(self, agv: Agv) -> None:
        """``agv`` is on its last leg: it expects to be free at ``agv.free_at`` (*Look-ahead*)."""
        if not self.look_ahead or agv.promised is not None:
            return
        if agv not in self.finishing:
            self.finishing.append(agv)
        if self.open:
            self._assign()

    def not_finishing(self, agv: Agv) -> None:
        if agv in self.finishing:
            self.finishing.remove(agv)

    def give_back(self, agv: Agv) -> None:
        """``agv`` cannot take the task kept for it (it broke down, must charge, ran flat):
        the task is open again for anyone."""
        self.not_finishing(agv)
        if agv.promised is not None:
            self._release(agv)
            self._assign()

    def _release(self, agv: Agv) -> None:
        """The task kept for ``agv`` is open again, in its place by age."""
        task = agv.promised
        self._unkeep(agv)
        self._reopen(task)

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
        for agv in [a for a in self.kept if self.world.env.now > a.free_at[1] + LATE_S]:
            self._release(agv)   # held up: no estimate to keep a task for
        ahead = self.finishing
        for task in self.in_order():
            able = self.world.affordable(task, free)
            if not able:
                continue
            pick = self._choose(able)
            if ahead:   # an AGV about to finish may get there sooner (*Look-ahead*)
                soon = soonest(ahead, task)
                if soon is not None and soon[1] < pick[1] / self.world.fleet.speed_mps:
                    self._keep(task, soon[0])
                    continue
            self._take(task)
            self._wake(pick[0], task)
            free.remove(pick[0])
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

    def _choose(self, able: list[tuple[Agv, float]]) -> tuple[Agv, float]:
        """``able``: the AGVs that can afford the task, each with its metres to the pickup;
        the rule's choice, with its metres."""
        if self.rule == "nearest":
            return min(able, key=lambda ad: (ad[1], ad[0].idx))
        if self.rule == "fcfs":
            return min(able, key=lambda ad: (ad[0].idle_since, ad[0].idx))
        return min(able, key=lambda ad: (-ad[0].soc, ad[0].idx))

    def _keep(self, task: TaskRecord, agv: Agv) -> None:
        """Keep ``task`` for ``agv``, which finishes its own first (*Look-ahead*)."""
        self._take(task)
        self.finishing.remove(agv)
        agv.promised = task
        self.kept.append(agv)
        task.assigned_s = self.world.env.now
        task.agv = agv.idx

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


def soonest(agvs: list, task: TaskRecord) -> tuple[object, float] | None:
    """Of ``agvs``, each finishing its task (``free_at``: the cell and the time it expects to
    be free there), the one that can reach ``task``'s pickup soonest, with the seconds from
    now until it is there; None when none of them can afford it after its own task and stay
    above ``charge_below_pct`` (it would go to charge first). Ties go to the lower number."""
    w = agvs[0].world
    now = w.env.now
    fleet = w.fleet
    options = w.pickup_options(task)
    best = None
    for a in agvs:
        cell, t_free = a.free_at
        if now > t_free + LATE_S:   # held up: its estimate says nothing
            continue
        wait = max(t_free - now, 0.0)
        to_p = {p: w.distance_m(cell, w.stations[p]) for p in options}
        eta = wait + min(to_p.values()) / fleet.speed_mps
        if best is not None and (eta, a.idx) >= (best[1], best[0].idx):
            continue
        a.book_now()
        cap = a.battery.capacity_wh
        left_m = w.distance_m(a.cell, cell)   # (from where it set off: an upper bound)
        soc = a.soc - 100.0 * (left_m * fleet.wh_per_m_loaded + fleet.idle_w * wait / 3600.0) / cap
        if soc < w.policy.charge_below_pct or \
                soc - _task_pct(w, task, to_p, cap) < w.policy.reserve_pct:
            continue
        best = (a, eta)
    return best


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
