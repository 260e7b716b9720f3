"""Where AGVs are served and where they wait: stations, chargers, queue cells, parking places.

The resource model
------------------
* A **server** is a station (one slot: its cell) or a charger (one slot per charging point).
  A slot is *held* by one AGV from the moment it is granted to that AGV until the AGV's route
  away from the slot is committed; the station counts as *occupied* (``stations.csv``
  utilisation) from the AGV's arrival on its cell to that commit.
* Every server keeps a **line** of the AGVs that asked for it and have no slot yet, first come
  first served (in the order they asked). The ``i``-th AGV in the line waits on the server's
  ``i``-th **queue cell** (``queue = [[x, y], ...]`` in the sites file, first in line first);
  AGVs beyond the queue cells wait at a **parking place**. When a slot frees, the first in line
  gets it and every other AGV moves up one place. A queue cell is claimed, like a parking
  place, by the AGV that drives to it and released once that AGV's route away is committed: an
  AGV moves up only into a queue cell that is free, and an AGV that must leave a slot while
  its queue cell is still taken waits at a parking place instead.
* **Parking places** are the waiting points (``[waiting]`` in the sites file) and the depots.
  Each holds at most one AGV, claimed before the AGV drives there. An AGV that must wait away
  from the queue cells, or has nothing to do, takes the *nearest free* parking place (path
  length), its own depot included but never preferred over a nearer one; with ``policy.park =
  "depot"`` an idle AGV goes to its own depot when that is free, with ``"waiting"`` to the
  nearest free waiting point, to a depot only when they are all taken (openTCS's parking
  position priorities, two levels). A loaded AGV never goes home to wait: it waits at the
  nearest free place.
* **The mover.** An AGV standing on a queue cell or a parking place (idle, parked, or waiting
  in a line) is *movable*. When a route request fails and movable AGVs stand on the
  requester's shortest path, they are sent to free parking places off that path and the
  request is planned again together with their moves (:mod:`agv_des.sim.traffic`); each move
  is a ``move_aside`` record in ``conflicts.csv``. An AGV waiting in a line keeps its place in
  the line and returns to its queue cell when it is free again.

Booking at departure (measured 2026-12-17 and 2026-12-18)
--------------------------------------------------------
An AGV asks for a station's slot when it sets off towards it, and a free slot is granted at
once: its route must end on the slot, and the planner reserves a route's goal from the arrival
on, so no second plan may end there (the fleet managers that reserve a destination station
when they dispatch an order do the same). The slot is therefore held during the drive: on
factory_20 (2 h, seed 1) a visit holds it 56.6 s on average, 35.8 s of them while its AGV
drives there and 20.8 s on the station; on warehouse_100 (1 h) 79.5 s, 58.7 s of them
driving. An AGV that asks later waits in the line even when it would arrive first, where a
station that serves the first to arrive (AnyLogic's) would let it in. What that costs,
measured as the time AGVs stand in a line while the slot's holder is still driving there:
2.2 of 6.0 s a visit on factory_20, 3.8 of 6.5 s on warehouse_100, and near a station's
capacity (factory_20 with 45 s loads and unloads, 3 h: the busiest station 62 % occupied)
2.5 of 24.2 s, 10 %. So the booking does not make a station saturate early: once a line
forms, the next AGV waits on the queue cell next to the slot and its drive is a cell or two;
the slot idles during a long drive only when it was free with nobody in line.

Serving the first to arrive was built and measured (git branch ``booking-on-arrival``,
commit 0c6c30b): a route to a free station committed up to the cell before the slot, the
slot asked for three plan steps before that cell, and the last leg (onto the slot, or to the
AGV's place in the line when another arrived first) planned as a continuation that SUMO drives
on without a stop. It hardly shortened the standing in line (factory_20, 5 seeds, 2 h: 5.9 /
6.7 / 5.0 / 4.8 / 7.8 s a visit booked at departure, 6.3 / 6.1 / 4.1 / 4.5 / 7.6 s on
arrival) and lengthened the mean lead time on every seed, by 1-5 % (174.3 against 178.7 s
over the five): 23 % of the approaches lost the station to an AGV that came nearer first and
then had to drive round the served station to its queue cells (the fleet turned 5-6 % longer,
6401 against 6043 s on seed 1), where an AGV booked at departure goes to the queue cells
directly. Its last legs were driven on without a stop unless they turned at the cell before
the slot, where a route booked at departure turns too (9 of 413 waited longer). On
warehouse_100 (1 h) it was worse (lead time 266 against 246 s, p95 455 against 360 s, 121
unresolved deadlocks): an approach holds, in the plan, the one-lane aisle cell in front of a
pocket station until its last leg is planned, and plans made meanwhile go round it or fail.
Booking at departure stays; a charging point is booked the same way.

Deadlock freedom
----------------
What is held: a slot, a parking place or a queue-cell position, at most one of each kind at a
time, and a place is released once the route away from it is committed. The waits: (1) for a
slot, in a line; (2) for a route; (3) idle, for work. The argument that every wait ends:

1. An AGV never waits for anything while it holds a slot: a slot holder works (load, unload,
   charge, repair) for a finite time and then takes its next place without waiting for it: a
   slot if one is free, else the next queue cell, else a free parking place, which always
   exists (there are at least as many depots as AGVs, every AGV claims at most one parking
   place, and one leaving a slot claims none: an AGV given a task on its way to park keeps
   its claim only until it leaves that route, ``policy.redirect_parking``, or, when it
   parks first, until it leaves the parking place). So every slot is released in finite time,
   provided its holder gets a route away (point 3).
2. Lines are first come first served and never skip: the head gets the next released slot.
   By point 1 every line moves; an AGV in a line reaches a slot after finitely many services.
3. Routes. The loader refuses a layout in which a place where AGVs wait (a queue cell, a
   waiting point, a depot) has no neighbour that is an aisle or a service cell
   (:mod:`agv_des.config.sites`: three depots in a corner), so every AGV can leave the place it
   stands on once the aisles next to it are clear. What stands in an aisle is either moving
   (its reservations end), working on a service cell (point 1: finite) or movable (the mover
   clears it). Two moving AGVs that block each other in a one-lane corridor are re-planned
   together by the deadlock resolution of :mod:`agv_des.sim.traffic`, with the movable AGVs
   on their paths sent aside.
4. Idle AGVs wait for work only while no open task can be served by them (the dispatcher).

So no cycle of waits can form among AGVs that hold something: the holders of slots never
wait, waiters hold only places that are never another site's only way out, and what blocks a
route either moves on its own or is moved. The watchdog (:mod:`agv_des.sim.world`) still ends
a run that makes no progress for 30 simulated minutes while any AGV has work or wants a
route, so a modelling gap shows as ``complete=false`` with the reason, never as a hang.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import simpy

from planner.grid import Cell
from reports.log import StationVisit

__all__ = ["Parking", "Server", "Ticket"]


@dataclass(eq=False)
class Ticket:
    """An AGV's request for a slot of a server: its place in the line, then its slot."""

    server: "Server"
    agv: int
    joined_s: float
    slot: int | None = None
    slot_s: float | None = None
    arrived_s: float | None = None
    overflow: Cell | None = None       # the parking place it waits at, beyond the queue cells
    changed: simpy.Event | None = field(default=None, repr=False)

    @property
    def cell(self) -> Cell:
        """The slot's cell (only once a slot is granted)."""
        assert self.slot is not None
        return self.server.slots[self.slot]

    def position(self) -> int:
        """0-based position in the line (only while waiting)."""
        return self.server.line.index(self)


class Server:
    """A station (one slot) or a charger (one slot per point) with its line and queue cells."""

    def __init__(self, env: simpy.Environment, name: str, kind: str, slots: tuple[Cell, ...],
                 queue: tuple[Cell, ...], log: list[StationVisit] | None) -> None:
        self.env = env
        self.name = name
        self.kind = kind
        self.slots = tuple(slots)
        self.queue = tuple(queue)
        self.holder: list[Ticket | None] = [None] * len(self.slots)
        self.line: list[Ticket] = []
        self.queue_holder: dict[Cell, int] = {}
        self._log = log

    # -- asking, granting, releasing ------------------------------------------------------
    def free_slots(self) -> int:
        return sum(1 for h in self.holder if h is None)

    def ahead(self) -> int:
        """AGVs that would be served before a newcomer, beyond the free slots (negative:
        slots to spare)."""
        return len(self.line) - self.free_slots()

    def join(self, agv: int) -> Ticket:
        """Ask for a slot; granted at once when one is free and nobody waits."""
        t = Ticket(self, agv, self.env.now)
        if not self.line and self._grant(t):
            return t
        self.line.append(t)
        return t

    def stay(self, agv: int, cell: Cell) -> Ticket | None:
        """``agv`` stands on ``cell``, a slot it holds from its last visit, and is served
        here again (it unloaded at a station and loads there): that visit ends now and the
        next starts on the same slot, granted now, ahead of the line, since it never left.
        None when it holds no slot at ``cell``. Before, it joined the line behind its own
        visit, drove to a queue cell to release the slot, and drove back. (A station has one
        slot; chargers, with a slot per point, never serve twice in a row.)"""
        for i, h in enumerate(self.holder):
            if h is not None and h.agv == agv and self.slots[i] == cell:
                self._log_visit(h)
                t = Ticket(self, agv, self.env.now, slot=i, slot_s=self.env.now)
                self.holder[i] = t
                return t
        return None

    def _grant(self, t: Ticket) -> bool:
        for i, h in enumerate(self.holder):
            if h is None:
                self.holder[i] = t
                t.slot, t.slot_s = i, self.env.now
                return True
        return False

    def _log_visit(self, t: Ticket) -> None:
        if self._log is not None:
            self._log.append(StationVisit(
                station=self.name, kind=self.kind, agv=t.agv, joined_s=t.joined_s,
                slot_s=t.slot_s, arrived_s=t.arrived_s, left_s=self.env.now))

    def arrived(self, t: Ticket) -> None:
        t.arrived_s = self.env.now

    def release(self, t: Ticket) -> None:
        """``t``'s route away from its slot is committed: the next in line gets the slot."""
        if t.slot is None or self.holder[t.slot] is not t:
            raise RuntimeError(f"{self.kind} {self.name}: release by AGV {t.agv}, which holds "
                               f"no slot")
        self.holder[t.slot] = None
        self._log_visit(t)
        if self.line and self._grant(self.line[0]):
            self.line.pop(0)
        self._notify()

    def _notify(self) -> None:
        for w in self.holder + self.line:  # everyone re-reads where to be
            if w is not None and w.changed is not None and not w.changed.triggered:
                w.changed.succeed()

    def take_queue(self, cell: Cell, agv: int) -> bool:
        """Claim queue cell ``cell`` for ``agv``; False when another AGV holds it."""
        owner = self.queue_holder.get(cell)
        if owner is not None and owner != agv:
            return False
        self.queue_holder[cell] = agv
        return True

    def release_queue(self, cell: Cell, agv: int) -> None:
        """``agv``'s route away from queue cell ``cell`` is committed."""
        if self.queue_holder.get(cell) == agv:
            del self.queue_holder[cell]
            self._notify()

    def unfinished(self) -> list[StationVisit]:
        """Visits still open at the end of the shift (for the report)."""
        out = []
        for t in [h for h in self.holder if h is not None] + self.line:
            out.append(StationVisit(station=self.name, kind=self.kind, agv=t.agv,
                                    joined_s=t.joined_s, slot_s=t.slot_s,
                                    arrived_s=t.arrived_s, left_s=None))
        return out

    def wait_place(self, t: Ticket) -> Cell | None:
        """The queue cell of a waiting ticket, or ``None`` beyond the queue cells."""
        i = t.position()
        return self.queue[i] if i < len(self.queue) else None

    def changed(self, t: Ticket) -> simpy.Event:
        """An event that fires when the line or the slots change."""
        t.changed = self.env.event()
        return t.changed


class Parking:
    """The parking places (waiting points and depots): at most one AGV claims each."""

    def __init__(self, places: dict[Cell, str], distance_m: Callable[[Cell, Cell], float],
                 waiting: frozenset[Cell] = frozenset()) -> None:
        self.names = dict(places)           # cell -> name, waiting points first, then depots
        self.waiting = waiting              # the cells of the waiting points
        self.claim: dict[Cell, int] = {}
        self._distance = distance_m

    def claimed_by(self, cell: Cell) -> int | None:
        return self.claim.get(cell)

    def take(self, cell: Cell, agv: int) -> None:
        owner = self.claim.get(cell)
        if owner is not None and owner != agv:
            raise RuntimeError(f"parking place {self.names.get(cell, cell)}: taken by AGV "
                               f"{owner}, wanted by AGV {agv}")
        self.claim[cell] = agv

    def release(self, cell: Cell, agv: int) -> None:
        if self.claim.get(cell) == agv:
            del self.claim[cell]

    def nearest_free(self, near: Cell, *,
                     avoid: set[Cell] = frozenset(),  # type: ignore[assignment]
                     among: frozenset[Cell] | None = None) -> Cell | None:
        """The free parking place (of ``among``, when given) with the shortest path from
        ``near`` (ties: file order)."""
        best, best_d = None, float("inf")
        for cell in self.names:
            if cell in self.claim or cell in avoid or (among is not None and cell not in among):
                continue
            d = self._distance(near, cell)
            if d < best_d:
                best, best_d = cell, d
        return best
