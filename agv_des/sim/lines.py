"""An AGV in a server's line: how it waits for a station or charger slot and moves up
(a mixin of :class:`agv_des.sim.agv.Agv`; the resource model and its deadlock-freedom
argument are in :mod:`agv_des.sim.places`).

* It joins the line when it sets off for the server (booking at departure) and waits on the
  line position's queue cell, or beyond the queue cells at the free parking place nearest to
  the server (:meth:`InLine._spot`); a slot holder never waits, so an AGV leaving a slot whose
  queue cell is still taken drives towards a parking place.
* **Moving up on the way** (:meth:`InLine._line_drive`). An AGV driving to its place in the
  line does not drive it to the end when the line moves meanwhile: when its slot is granted,
  or a queue cell nearer the front is free for it, it leaves its route for there at the first
  node it reaches :data:`BRANCH_LEAD_STEPS` plan steps from now (the branch of an AGV on its
  way to park that is given a task, :meth:`InLine._try_branch`), and gives up the place it
  no longer drives to. Where no branch is found it drives on and moves up from its place, as
  a fleet manager that cannot withdraw an order in time would. Before (measured on
  factory_20, 14 AGVs, 8 h, seed 1, by a helper's audit on 2026-12-18) every such trip was
  driven to the end: 477 trips to a parking place beyond a station's queue cells took 5.4 %
  of the fleet's time, 309 of them left that place at the next plan step, 160 of those for
  the station itself, whose slot had been granted a median of 19 s before the AGV got to the
  parking place; a task's loaded metres were 19 % above the shortest paths between its
  stations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Generator

from agv_des.errors import SimulationError

__all__ = ["InLine", "BRANCH_LEAD_STEPS"]

Cell = tuple[int, int]

#: An AGV on its way to park that is given a task, or on its way to its place in a line that
#: moves, leaves its route at the first node it reaches this many plan steps from now (its new
#: route is planned at the next step boundary, at least two steps before that node: the
#: vehicle is still a cell or more away from it).
BRANCH_LEAD_STEPS = 3


@dataclass
class _Hold:
    """A place an AGV holds at ``cell`` (a slot, a parking place); ``release`` runs once its
    route away from ``cell`` is committed."""

    cell: Cell
    release: Callable[[], None]


class InLine:
    """Waiting in servers' lines (module docstring); a mixin on the AGV's state (``world``,
    ``idx``, ``cell``, ``held``, ``arrival``, ``ticket``) and its driving (``_plan_to``,
    ``_set_off``, ``_arrived``, ``_leave``, ``_note_route``, ``_standby``, ``set_state``, and
    ``_granted``, told when a slot is granted)."""

    def _enter(self, server, travel: str, queue_state: str, away_state: str,
               under_way=None) -> Generator:
        """Join ``server``'s line, wait on its queue cells (in ``queue_state``) or a parking
        place (``away_state``) as the line advances, then drive onto the granted slot;
        returns the ticket (the slot is released when the route away from it is committed).
        A charger's queue cell is waiting for the charger, as beyond it: both states are
        ``waiting_charger``, which ``charging_events.csv`` counts. ``under_way``: the route
        to a parking place it is driving (:meth:`_branch`)."""
        t = server.stay(self.idx, self.cell) if under_way is None else None
        if t is not None:   # served here again on the slot it holds: its hold is the new visit's
            self.held = [h for h in self.held if h.cell != self.cell]
        else:
            t = server.join(self.idx)
        self.ticket = t
        try:
            if under_way is not None:
                if t.slot is not None:
                    self._hold_slot(server, t)
                    goal = t.cell
                else:
                    goal = self._spot(server, t)
                yield from self._branch(under_way, goal, travel, t)
            while t.slot is None:
                spot = self._spot(server, t)
                if self.cell != spot:
                    yield from self._line_drive(server, t, spot, travel)
                    continue  # where it stands now: read the line again
                self.set_state(queue_state if spot in server.queue else away_state)
                yield from self._standby(server.changed(t), self.state)
            self._hold_slot(server, t)
            self._granted(server, t, travel)
            self._drop_overflow(t)
            yield from self.go(t.cell, travel)
            server.arrived(t)
            return t
        finally:
            self.ticket = None

    def _hold_slot(self, server, t) -> None:
        """Hold ``t``'s granted slot until the route away from it is committed."""
        if not any(h.cell == t.cell for h in self.held):
            self.held.append(_Hold(t.cell, lambda: server.release(t)))

    def _spot(self, server, t) -> Cell:
        """Where to wait for ``server`` in its line now (ticket ``t`` has no slot): the line
        position's queue cell, claimed, or a parking place beyond the queue cells."""
        w = self.world
        spot = server.wait_place(t)
        if spot is not None and not server.take_queue(spot, self.idx):
            # its queue cell is still taken by the AGV ahead: wait where it stands if that
            # is a place to wait, else at a parking place
            spot = self.cell if self._waiting_here(server) else None
        if spot is None:  # beyond the queue cells: a parking place
            if t.overflow is None or w.parking.claimed_by(t.overflow) != self.idx:
                t.overflow = self._wait_place(server.slots[0])
                self.take_place(t.overflow)
            spot = t.overflow
        else:
            self._drop_overflow(t)
            if spot in server.queue:
                self._hold_queue(server, spot)
        return spot

    def _hold_queue(self, server, cell: Cell) -> None:
        """Hold ``server``'s queue cell ``cell`` (claimed) until the route away from it is
        committed."""
        if not any(h.cell == cell for h in self.held):
            self.held.append(_Hold(cell, lambda: server.release_queue(cell, self.idx)))

    def _drop_overflow(self, t, at: Cell | None = None) -> None:
        """Give up the parking place ``t`` waits for beyond the queue cells unless the AGV
        stands on it (or will, ``at``): an AGV given a task on its way to park claims one
        before it knows whether it can leave its route, and may park first
        (:meth:`_branch`), then move up or get the slot from there. Kept, the claim had
        leaked: on warehouse_100 24 AGVs held two places after 7.5 h, and the lead time's
        p95 rose from 366 to 499 s by the eighth hour (measured)."""
        if t.overflow is not None and t.overflow != (self.cell if at is None else at):
            self._leave(t.overflow)
            t.overflow = None

    def _branch(self, route, goal: Cell, travel: str, t) -> Generator:
        """Leave ``route`` (to a parking place, under way) for ``goal`` (:meth:`_try_branch`);
        the parking place is given up. Where no such route is found it parks first, and
        drives to ``goal`` from there as usual (a parking place ``goal`` beyond the queue
        cells of ticket ``t`` is then given up at once)."""
        bp = None if self.arrival.triggered else self._branch_point()
        ext = None if bp is None else (yield from self._try_branch(goal, bp))
        if ext is None:
            self._drop_overflow(t, at=route.cells[-1])   # it parks first
            if goal in t.server.queue and goal != route.cells[-1]:
                # and claims its queue cell again from there: held meanwhile, a claim it
                # never drove to had leaked when the slot came first (measured: a queue
                # cell of factory_20 held for 1895 s by an AGV working elsewhere)
                self._leave(goal)
            yield self.arrival
            yield from self._arrived(route.cells[-1])
            return
        self._leave(route.cells[-1])   # the parking place it no longer drives to
        self.set_state(travel)
        yield self.arrival
        yield from self._arrived(ext.cells[-1])

    def _branch_point(self) -> tuple | None:
        """Where the route under way can still be left: the first node it reaches
        :data:`BRANCH_LEAD_STEPS` plan steps from now
        (:meth:`agv_des.sumo.bridge.SumoBridge.branch_point`); None when it runs late, is
        broken down, or arrives before that."""
        w = self.world
        return w.mover.branch_point(self.idx, self.env.now + BRANCH_LEAD_STEPS * w.traffic.step_s)

    def _try_branch(self, goal: Cell, bp: tuple) -> Generator:
        """Leave the route under way for ``goal`` at ``bp`` (:meth:`_branch_point`), planned
        ahead and driven on without a stop where it can be
        (:meth:`agv_des.sumo.bridge.SumoBridge.redirect`). Returns the committed route from
        that node, or None when no route was found: it drives on as it was."""
        w = self.world
        j, cell, t_in, h = bp
        ext = yield w.traffic.request(self.idx, goal, battery=self.soc, urgent=w.is_urgent(self),
                                      branch=(cell, w.traffic.step_at(t_in), h, j))
        if ext is None:
            return None
        if self.arrival.triggered:  # pragma: no cover - the branch lies ahead of it
            raise SimulationError(f"AGV {self.idx}: arrived before its branch at {cell}")
        w.redirect(self.idx, j, ext)
        self._note_route(ext, first=1)
        return ext

    def _line_drive(self, server, t, spot: Cell, travel: str) -> Generator:
        """Drive to ``spot``, ticket ``t``'s place in ``server``'s line (a queue cell, or a
        parking place beyond them), turning on the way for a place nearer the front as the
        line moves (module docstring, *Moving up on the way*)."""
        self.set_state(travel)
        route = yield from self._plan_to(spot, travel)
        self._set_off(route, travel)
        goal = route.cells[-1]
        # read the line at once (a grant made while the route was planned: 3 of 621 drives
        # in a review), then whenever it moves
        look = True
        failed = None  # when a branch was last not found: not tried again in that instant
        while True:
            if not look:
                yield self.arrival | server.changed(t)
            look = False
            if self.arrival.triggered:
                break
            new = self._moved_up(server, t, goal)
            bp = None if new is None or failed == self.env.now else self._branch_point()
            if bp is None:
                continue
            # the place is taken before the branch is planned (the planning takes time, in
            # which the line moves on), and given back when no route is found, which wakes
            # the line: two AGVs could hand a cell to and fro in one instant for ever but
            # for the rule above
            claimed = self._claim(server, t, new)
            ext = yield from self._try_branch(new, bp)
            if ext is None:
                failed = self.env.now
                if claimed:   # it drives on to its old place: the queue cell is not its
                    self._leave(new)
                continue
            self._leave(goal)   # the place it no longer drives to
            if t.overflow == goal:
                t.overflow = None
            goal, look = new, True
        yield from self._arrived(goal)

    def _moved_up(self, server, t, goal: Cell) -> Cell | None:
        """Where ticket ``t``, driving to ``goal``, belongs now that ``server``'s line moved:
        its slot once granted, or its line position's queue cell when that is free for it;
        None to drive on."""
        if t.slot is not None:
            return t.cell if t.cell != goal else None
        q = server.wait_place(t)
        if q is None or q == goal or server.queue_holder.get(q) not in (None, self.idx):
            return None
        return q

    def _claim(self, server, t, cell: Cell) -> bool:
        """Hold ``cell`` (``t``'s granted slot, or a queue cell of ``server``, claimed) until
        the route away from it is committed; True for a queue cell claimed anew."""
        if t.slot is not None and cell == t.cell:
            self._hold_slot(server, t)
            return False
        claimed = server.queue_holder.get(cell) is None
        server.take_queue(cell, self.idx)
        self._hold_queue(server, cell)
        return claimed

    def _waiting_here(self, server) -> bool:
        """Whether it stands on a place it may wait on for ``server``: one of the server's
        queue cells or a parking place, held by it."""
        return any(h.cell == self.cell for h in self.held) and (
            self.cell in server.queue or self.cell in self.world.parking.names)

    def _wait_place(self, site: Cell) -> Cell:
        """Where to wait for a server beyond its queue cells: the free parking place nearest
        to the server (so that it moves up quickly), or where it is parked now when that is
        no farther."""
        w = self.world
        best = w.parking.nearest_free(site)
        if self._parked() and (best is None or w.distance_m(self.cell, site) <=
                               w.distance_m(best, site)):
            return self.cell
        if best is None:  # pragma: no cover - there are at least as many depots as AGVs
            raise SimulationError(f"AGV {self.idx}: no free parking place")
        return best
