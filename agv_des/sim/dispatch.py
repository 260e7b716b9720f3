"""Task dispatching: which AGV serves which task.

Open tasks wait in one first-come-first-served queue. Two moments assign work:

* a task arrives while AGVs are idle: the rule picks one of the idle AGVs that can afford
  the task (finish it and still reach a charger with the reserve, see
  :meth:`agv_des.sim.agv.Agv.can_afford`):

  - ``nearest``: the shortest path (exact grid distance) from the AGV to the pickup station;
  - ``fcfs``: the AGV that has been idle longest;
  - ``battery``: the AGV with the most charge (spreads the wear, keeps low AGVs charging);

  ties go to the lower AGV number;
* an AGV becomes free: it takes the oldest open task it can afford; if there are open tasks
  but it can afford none, it goes to charge.

Decisions iterate over lists in task and AGV order, never over sets, so a run is
reproducible.
"""

from __future__ import annotations

from collections import deque

from agv_des.config.specs import DISPATCH_RULES as RULES
from agv_des.sim.services import DispatchedAgv as Agv
from agv_des.sim.services import DispatchServices
from reports.log import TaskRecord

__all__ = ["Dispatcher", "RULES"]


class Dispatcher:
    def __init__(self, world: DispatchServices, rule: str) -> None:
        if rule not in RULES:
            raise ValueError(f"dispatch rule: expected one of {', '.join(RULES)}, got {rule!r}")
        self.world = world
        self.rule = rule
        self.open: deque[TaskRecord] = deque()
        self.idle: list[Agv] = []

    def add_task(self, task: TaskRecord) -> None:
        self.open.append(task)
        self._assign()

    def agv_idle(self, agv: Agv) -> None:
        self.idle.append(agv)
        self._assign()

    def task_for(self, agv: Agv) -> TaskRecord | str | None:
        """The oldest open task ``agv`` can afford, ``"charge"`` if it can afford none."""
        for task in self.open:
            if agv.can_afford(task):
                self.open.remove(task)
                return task
        return "charge" if self.open and agv.soc < self.world.policy.resume_above_pct else None

    def requeue(self, task: TaskRecord) -> None:
        """A task given back (its AGV broke down before loading): first in line again."""
        self.open.appendleft(task)
        self._assign()

    def withdraw(self, agv: Agv) -> None:
        if agv in self.idle:
            self.idle.remove(agv)

    def _assign(self) -> None:
        if not self.idle:
            return
        for task in list(self.open):
            able = self.world.affordable(task, self.idle)
            if not able:
                continue
            agv = self._choose(able)
            self.open.remove(task)
            self._wake(agv, task)
            if not self.idle:
                return
        # idle AGVs that cannot afford the oldest waiting task go and charge
        if self.open:
            able = {id(a) for a, _ in self.world.affordable(self.open[0], self.idle)}
            for agv in list(self.idle):
                if id(agv) not in able and agv.soc < self.world.policy.resume_above_pct:
                    self._wake(agv, "charge")

    def _choose(self, able: list[tuple[Agv, float]]) -> Agv:
        """``able``: the AGVs that can afford the task, each with its metres to the pickup."""
        if self.rule == "nearest":
            return min(able, key=lambda ad: (ad[1], ad[0].idx))[0]
        if self.rule == "fcfs":
            return min(able, key=lambda ad: (ad[0].idle_since, ad[0].idx))[0]
        return min(able, key=lambda ad: (-ad[0].soc, ad[0].idx))[0]

    def _wake(self, agv: Agv, what: TaskRecord | str) -> None:
        self.idle.remove(agv)
        if isinstance(what, TaskRecord):
            what.assigned_s = self.world.env.now
        agv.wake.succeed(what)
