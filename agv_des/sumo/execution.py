"""Robust execution of planned routes: the action dependency graph (Hönig, Kiesel, Tinka,
Durham and Ayanian, "Persistent and robust execution of MAPF schedules in warehouses",
RA-L 2019), kept incrementally over a whole shift.

Every plan the simulation commits is a sequence of *visits*: the AGV enters a cell, maybe
waits there, and leaves it when its front reaches the next cell's node. For every cell the
visits are kept in the order of their planned arrival times; an AGV may start the move into
a cell only once every visit ordered before its own there has ended (that AGV's front has
reached the node after the cell). A late AGV therefore delays only the AGVs that come after
it in some cell, by exactly as long as they would otherwise meet it.

Why it cannot deadlock, and why that is also checked: a visit's entry waits only for visits
whose planned times are earlier, and an AGV's own visits follow each other in planned time.
The dependencies therefore point from earlier to later planned times and form no cycle; the
pending event with the earliest planned time always has every dependency met, so some AGV can
always move (unless it is broken down, in which case the ones after it wait until it is
repaired). The argument holds for plans made against reservations that match where the AGVs
are; a plan made while others run late (their reservations lie in the past) can break it.
So every batch of new plans is checked before it runs (:meth:`Dependencies.would_accept`):
:meth:`Dependencies.acyclic` runs Kahn's algorithm over the pending entries (an entry waits
for the AGV's previous entry and for the end of each other AGV's visit queued before it; the
last visit of a plan, its goal, never ends by itself, since only the AGV's next plan moves
it). A batch that would leave an event that can never happen is re-planned later.

Overtaking (:meth:`Dependencies.overtake`): an AGV held for one that runs far behind its plan
(broken down) goes first wherever the two share cells: the late AGV's visits not yet let in
are moved to just after the held AGV's. The new order is kept only if it passes the same
check; it is refused, for instance, when the two would meet head-on in a corridor, or when
the held AGV's goal lies on the late AGV's way.

Re-timing (:meth:`Dependencies.retime`): an AGV running far behind its plan is expected at
its remaining cells later than planned; its visits not let in yet take those times and move
back in each cell's order accordingly, so the AGVs due there in between go first (an overtake
of every AGV at once). Reservations are re-timed the same way before plans are made against
them (:mod:`agv_des.sim.traffic`), so a plan that passes a cell before a late AGV's new time
is ordered before it there. Kept only if every pending event can still happen; a trial
(:meth:`Dependencies.would_accept` with ``retimes``) checks new plans and re-timings together
when the old plans of the re-planned AGVs would stand in the way of the re-timing. Every
planning batch re-times all late AGVs at once with one check (:meth:`retime_many`); when
they cannot all be kept, the ones whose events cannot happen are left out and re-timed one
by one, each checked.

Plans are added while others execute: prioritized planning plans a new route against the
reservations of AGVs under way, so its visits slot in by planned time between theirs. A
visit whose AGV has already been allowed in (``granted``: it is in the cell or committed to
the move, too close to stop) is never overtaken: a new visit of that cell goes after it.
That differs from the planned-time order when a new visit is planned into a cell that an AGV
is already entering. The reservation table's window forbids that for AGVs on their plans'
times, but an AGV may run ahead of them by its turns' rounding (:mod:`agv_des.sumo.executor`)
and be let in before its reserved time; the count of such inversions is kept
(:attr:`Dependencies.inversions`), and a batch of plans that would make one is checked in
full (:meth:`Dependencies.would_accept`).

Pure bookkeeping: no SUMO, no SimPy. :class:`agv_des.sumo.bridge.SumoBridge` asks
:meth:`Dependencies.may_enter` before it lets an AGV leave a node, and reports progress
with :meth:`grant` (allowed in) and :meth:`left` (front reached the next node).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, replace

__all__ = ["Dependencies", "RETIME_ROUNDS"]

#: rounds of :meth:`Dependencies.retime_many` that leave out the AGVs that cannot be re-timed
RETIME_ROUNDS = 3

Cell = tuple[int, int]


@dataclass(eq=False)
class _Visit:
    agv: int
    cell: Cell
    t_in: float          # planned arrival (s)
    order: int           # insertion counter: ties of t_in keep the order plans came in
    granted: bool = False


class Dependencies:
    """The per-cell visit orders of every committed plan (module docstring)."""

    def __init__(self) -> None:
        self._queues: dict[Cell, list[_Visit]] = {}   # pending visits per cell, in order
        self._keys: dict[Cell, list[tuple[float, int]]] = {}
        self._mine: dict[int, list[_Visit | None]] = {}  # agv -> visits by node index
        self._count = 0
        #: new visits placed after a granted visit that was planned later (see docstring)
        self.inversions = 0
        self._cow: set[Cell] | None = None   # a trial copy: cells whose queues it owns
        #: pending visits queued out of planned-time order (overtaken, or inverted behind a
        #: granted visit), by id: while there are none, the planned-time argument of the
        #: module docstring holds and new plans need no check
        self._unordered: set[int] = set()

    def place(self, agv: int, cell: Cell, t: float = 0.0) -> None:
        """An AGV stands at ``cell`` from time ``t`` on (inserted there, in the cell)."""
        v = self._new(agv, cell, t)
        v.granted = True
        self._insert(v)
        self._mine[agv] = [v]

    def plan(self, agv: int, cells: list[Cell], t_in: list[float]) -> None:
        """A new plan of ``agv``: ``cells[0]`` is where it stands (its current visit goes on),
        ``cells[k]`` (consecutive cells differ) is entered at planned time ``t_in[k]``."""
        old = self._mine.get(agv, [])
        # the AGV is in the first visit not ended (visits end in order)
        current = next((v for v in old if v is not None), None)
        for v in old:  # visits of an earlier plan not made yet are dropped
            if v is not None and v is not current:
                self._remove(v)
        if current is None or current.cell != cells[0]:
            current = self._new(agv, cells[0], t_in[0])
            current.granted = True
            self._insert(current)
        visits: list[_Visit | None] = [current]
        for c, t in zip(cells[1:], t_in[1:]):
            v = self._new(agv, c, t)
            self._insert(v)
            visits.append(v)
        self._mine[agv] = visits

    def extend(self, agv: int, cells: list[Cell], t_in: list[float]) -> None:
        """``agv``'s plan goes on past its goal: ``cells[0]`` is the plan's last cell (its
        visit goes on, no longer a goal), ``cells[k]`` is entered at ``t_in[k]`` after it. The
        new visits take the node indexes after the old plan's (the executor's nodes)."""
        visits = list(self._mine[agv])   # a new list: a trial copy shares the old one
        if not visits or visits[-1] is None or visits[-1].cell != tuple(cells[0]):
            raise ValueError(f"AGV {agv}: extended from {tuple(cells[0])}, which is not the "
                             "goal of its plan")
        for c, t in zip(cells[1:], t_in[1:]):
            v = self._new(agv, c, t)
            self._insert(v)
            visits.append(v)
        self._mine[agv] = visits

    def cut(self, agv: int, k: int) -> None:
        """``agv``'s plan ends at its node ``k`` now: its visits after it, none let in yet,
        are dropped (a continuation from node ``k`` follows, :meth:`extend`)."""
        visits = list(self._mine[agv])   # a new list: a trial copy shares the old one
        for v in visits[k + 1:]:
            if v is not None:
                self._remove(v)
        self._mine[agv] = visits[:k + 1]

    def may_enter(self, agv: int, k: int) -> bool:
        """May ``agv`` start the move into node ``k`` of its plan (every earlier visit of that
        cell has ended)?"""
        visits = self._mine[agv]
        v = visits[k] if k < len(visits) else None
        if v is None:
            return True
        q = self._queues[v.cell]
        for w in q:
            if w is v:
                return True
            if w.agv != agv:
                return False
        return True

    def blocker(self, agv: int, k: int) -> int | None:
        """The AGV whose visit ``agv`` waits for at node ``k`` (None when it may enter)."""
        visits = self._mine[agv]
        v = visits[k] if k < len(visits) else None
        if v is None:
            return None
        for w in self._queues[v.cell]:
            if w is v:
                return None
            if w.agv != agv:
                return w.agv
        return None

    def grant(self, agv: int, k: int) -> None:
        """``agv`` is committed to the move into node ``k``."""
        visits = self._mine[agv]
        if k < len(visits) and visits[k] is not None:
            visits[k].granted = True

    def left(self, agv: int, k: int) -> None:
        """``agv``'s front reached node ``k + 1``: its visit of node ``k`` has ended."""
        visits = self._mine.get(agv)
        if visits is None or not 0 <= k < len(visits) or visits[k] is None:
            return
        self._remove(visits[k])
        visits[k] = None

    def overtake(self, agv: int, late: int) -> int:
        """Let ``agv`` go before ``late`` wherever ``late`` is ordered first: each visit of
        ``late`` not granted yet that precedes one of ``agv``'s pending visits in a cell is
        moved to just after it. The new order is kept only if the dependencies stay acyclic
        (:meth:`acyclic`); returns the number of visits moved (0: refused, or nothing to
        move).

        This is how a broken-down or badly delayed AGV stops holding everyone planned after
        it: the ones waiting for it pass first, and it follows them when it moves again.
        """
        if agv == late:
            return 0
        undo: list[tuple[Cell, list[_Visit], list[tuple[float, int]]]] = []
        moved = 0
        moved_visits: list[_Visit] = []
        for v in self._mine.get(agv, []):
            if v is None or v.granted:
                continue
            q = self._queues[v.cell]
            i_v = next(i for i, w in enumerate(q) if w is v)
            ahead = [i for i in range(i_v) if q[i].agv == late and not q[i].granted]
            if not ahead:
                continue
            keys = self._keys[v.cell]
            undo.append((v.cell, list(q), list(keys)))
            key_v = keys[i_v]
            for i in reversed(ahead):   # after v, in their own order
                w = q.pop(i)
                keys.pop(i)
                j = next(k for k, x in enumerate(q) if x is v) + 1
                q.insert(j, w)
                keys.insert(j, key_v)
                moved += 1
                moved_visits.append(w)
                self._unordered.add(id(w))
        index = self._indexer() if moved else None
        if moved and not self._can_happen([index(w) for w in moved_visits], index):
            for cell, q, keys in undo:
                self._queues[cell] = q
                self._keys[cell] = keys
            for w in moved_visits:
                self._unordered.discard(id(w))
            return 0
        return moved

    def retime(self, agv: int, t_in: dict[int, float]) -> int:
        """``agv`` runs late: its visits by node index ``k`` not granted yet are expected at
        ``t_in[k]`` (later than planned). Each moves back in its cell's order to where that
        time puts it (never before a granted visit): the AGVs due there before it now go
        first, as :meth:`overtake` lets one AGV go first. Kept only if every pending event
        can still happen afterwards; returns the number of visits that moved behind others
        (0: refused, or nothing to move).

        Plans made against reservations re-timed the same way
        (:meth:`agv_des.sim.traffic.Traffic.late`) are then ordered as they were planned."""
        undo, moved, passed = self._retime(agv, t_in)
        if passed and not self._can_happen([(agv, k) for k, _, _ in moved], self._indexer()):
            for cell, q, keys in reversed(undo):
                self._queues[cell] = q
                self._keys[cell] = keys
            for _, v, t in moved:
                v.t_in = t
                self._unordered.discard(id(v))
            return 0
        return passed

    def retime_many(self, items: list[tuple[int, dict[int, float]]]) -> int:
        """:meth:`retime` for several AGVs, in order, with one check of them all (every
        batch re-times every late AGV, and on a jammed floor of 1000 AGVs one check per AGV
        had been half the run). When the whole fails the check, the AGVs of the events that
        cannot happen are left out and the rest tried again, at most :data:`RETIME_ROUNDS`
        times; those left out (or all, when the rounds run out) are then re-timed and
        checked one by one, as :meth:`retime` does. Returns the number of AGVs whose visits
        moved behind others."""
        unordered = set(self._unordered)
        apart: list[tuple[int, dict[int, float]]] = []   # left out: each checked alone
        for _ in range(RETIME_ROUNDS):
            undo: list = []
            moved: list = []
            starts: list[tuple[int, int]] = []
            passed = 0
            for agv, t_in in items:
                u, m, p = self._retime(agv, t_in)
                undo += u
                moved += m
                starts += [(agv, k) for k, _, _ in m]
                passed += p > 0
            stuck: set[int] = set()
            if not passed or self._can_happen(starts, self._indexer(), stuck=stuck):
                return passed + sum(self.retime(agv, t_in) > 0 for agv, t_in in apart)
            for cell, q, keys in reversed(undo):
                self._queues[cell] = q
                self._keys[cell] = keys
            for _, v, t in moved:
                v.t_in = t
            self._unordered = set(unordered)
            left = [(agv, t_in) for agv, t_in in items if agv not in stuck]
            if len(left) == len(items):
                break
            apart += [(agv, t_in) for agv, t_in in items if agv in stuck]
            items = left
        return sum(self.retime(agv, t_in) > 0 for agv, t_in in items + apart)

    def _retime(self, agv: int, t_in: dict[int, float]):
        """:meth:`retime` without the check: (undo, [(k, visit, old t_in)], visits passed)."""
        visits = self._mine.get(agv, [])
        undo: list[tuple[Cell, list[_Visit], list[tuple[float, int]]]] = []
        moved: list[tuple[int, _Visit, float]] = []
        passed = 0   # visits that moved behind others
        for k, t in sorted(t_in.items()):
            v = visits[k] if 0 <= k < len(visits) else None
            if v is None or v.granted or t <= v.t_in + 1e-9:
                continue
            self._writable(v.cell)
            q, keys = self._queues[v.cell], self._keys[v.cell]
            i = next(i for i, w in enumerate(q) if w is v)
            if self._cow is not None:   # a trial copy changes copies of the visits
                v = replace(v)
                q[i] = visits[k] = v
            key = (float(t), v.order)
            j = bisect_right(keys, key, lo=i + 1)  # after every earlier key behind it
            undo.append((v.cell, list(q), list(keys)))
            moved.append((k, v, v.t_in))
            v.t_in = float(t)
            if j == i + 1:  # nobody to let go first: only the time changes
                keys[i] = key
                continue
            q.insert(j, v)
            keys.insert(j, key)
            del q[i]
            del keys[i]
            passed += 1
            self._unordered.add(id(v))
        return undo, moved, passed

    def would_accept(self, plans: list[tuple[int, list[Cell], list[float]]], *,
                     trust_order: bool = True,
                     retimes: dict[int, dict[int, float]] | None = None,
                     cutting: dict[int, int] | None = None) -> bool:
        """Could every pending event still happen with these new plans (``(agv, cells,
        t_in)`` as for :meth:`plan`, applied in order; for the AGVs in ``cutting`` a
        :meth:`cut` at their node there, then :meth:`extend` from it), followed
        by ``retimes`` (AGV -> ``t_in`` of :meth:`retime`)?
        Nothing is changed.

        With ``trust_order`` (plans made against reservations of these very planned times),
        every queue in planned-time order and none put out of it by the new plans, the
        module docstring's argument answers yes without a look; otherwise the events the
        new plans reach are checked. (A new plan is put out of order where an AGV running
        ahead of its plan, by the turns' rounding of :mod:`agv_des.sumo.executor`, has
        already been let into a cell the plan passes before it: measured, such a first
        inversion taken on trust closed a cycle, and factory_20 with ``turn_s`` = 2 s and
        no overtaking or re-planning stopped by the watchdog after 1.7 h.)"""
        trial = Dependencies.__new__(Dependencies)
        trial._unordered = set()
        trial._queues = dict(self._queues)   # copied on write, per cell (_writable)
        trial._keys = dict(self._keys)
        trial._mine = dict(self._mine)       # plan() gives each planned AGV a new list
        trial._count = self._count
        trial.inversions = 0
        trial._cow = set()
        starts: list[tuple[int, int]] = []
        for agv, cells, t_in in plans:
            if cutting and agv in cutting:
                trial.cut(agv, cutting[agv])
                first = len(trial._mine[agv])
                trial.extend(agv, cells, t_in)
                starts += [(agv, k) for k in range(first, first + len(cells))]
            else:
                trial.plan(agv, cells, t_in)
                starts += [(agv, k) for k in range(1, len(cells) + 1)]
        if trust_order and not self._unordered and not retimes and not trial.inversions:
            return True
        for agv, t_in in (retimes or {}).items():
            trial._mine[agv] = list(trial._mine.get(agv, []))
            starts += [(agv, k) for k, _, _ in trial._retime(agv, t_in)[1]]
        return trial._can_happen(starts, trial._indexer())

    # -- the check -------------------------------------------------------------------------
    def _indexer(self):
        """visit -> (agv, its index in the AGV's visit list), looked up once per AGV."""
        cache: dict[int, tuple[int, int]] = {}

        def index(v: _Visit) -> tuple[int, int]:
            got = cache.get(id(v))
            if got is None:
                for i, w in enumerate(self._mine.get(v.agv, [])):
                    if w is not None:
                        cache[id(w)] = (v.agv, i)
                got = cache[id(v)]
            return got
        return index

    def _can_happen(self, starts: list[tuple[int, int]], index, *,
                    stuck: set[int] | None = None) -> bool:
        """Can every event that depends on one of ``starts`` still happen, given that every
        other pending event can (the state before a change was checked)? Kahn's algorithm
        on the events reachable from ``starts``; an event they do not reach is unchanged.

        Event ``(agv, i)``: AGV ``agv``'s front reaches node ``i`` (the entry of its visit
        ``i``, the end of its visit ``i - 1``). It waits for the AGV's event ``i - 1`` and
        for the end of the visit ordered before its visit ``i`` in that cell, if another
        AGV's. A visit's place in its cell's order is looked up once per cell and call (on
        a jammed floor of 1000 AGVs a check reaches some 1700 events, and scanning the
        queues for each had been most of the run). ``stuck``, when given, receives the AGVs
        of the events that cannot happen.

        Without ``stuck`` the same answer comes from a depth-first search that stops at the
        first event found waiting for a plan's end or on a cycle (:meth:`_first_stuck`): on a
        jammed floor nearly every re-timing is refused, and the search finds why long before
        Kahn's algorithm would have visited every event the change reaches."""
        place = self._placer()
        if stuck is None:
            return not self._first_stuck(starts, index, place)
        mine = self._mine
        succ: dict[tuple[int, int], list[tuple[int, int]]] = {}
        stack = list(starts)
        while stack:
            n = stack.pop()
            if n in succ:
                continue
            out = self._after(n, index, place)
            succ[n] = out
            stack.extend(out)
        indeg: dict[tuple[int, int], int] = {}
        ends = 0   # ends of plans: they wait for the next plan, never for these events
        for n in succ:
            agv, j = n
            visits = mine.get(agv, ())
            # a predecessor the change does not reach can happen, unless it is a plan's end
            d = never = int(j == len(visits))
            if 0 < j <= len(visits) and visits[j - 1] is not None and not visits[j - 1].granted:
                d += (agv, j - 1) in succ
            p = self._before(n, index, place)
            if p is not None:
                d += p in succ or p[1] == len(mine.get(p[0], ()))
            indeg[n] = d
            ends += never
        ready = [n for n, d in indeg.items() if d == 0]
        seen = 0
        while ready:
            n = ready.pop()
            seen += 1
            for m in succ[n]:
                indeg[m] -= 1
                if indeg[m] == 0:
                    ready.append(m)
        if seen != len(indeg) - ends:
            stuck.update(agv for (agv, j), d in indeg.items()
                         if d > (j == len(mine.get(agv, ()))))
        return seen == len(indeg) - ends

    def _placer(self):
        """visit -> its place in its cell's queue, each queue scanned once per call."""
        queues = self._queues
        at: dict[int, int] = {}

        def place(v: _Visit) -> int:
            k = at.get(id(v))
            if k is None:
                for i, w in enumerate(queues[v.cell]):
                    at[id(w)] = i
                k = at[id(v)]
            return k
        return place

    def _after(self, n: tuple[int, int], index, place) -> list[tuple[int, int]]:
        """The events that wait for event ``n`` (see :meth:`_can_happen`): the AGV's next
        event, and the entry of the visit ordered after ``n``'s ending visit in its cell."""
        agv, i = n
        visits = self._mine.get(agv, ())
        out = []
        if i < len(visits) and visits[i] is not None and not visits[i].granted:
            out.append((agv, i + 1))
        if 0 < i <= len(visits) and visits[i - 1] is not None:
            v = visits[i - 1]
            q = self._queues[v.cell]
            k = place(v) + 1
            if k < len(q) and q[k].agv != agv and not q[k].granted:
                out.append(index(q[k]))
        return out

    def _before(self, n: tuple[int, int], index, place) -> tuple[int, int] | None:
        """The event that event ``n``'s entry waits for in its cell (the end of the visit
        of another AGV ordered just before it there), or None."""
        agv, j = n
        visits = self._mine.get(agv, ())
        if j >= len(visits) or visits[j] is None or visits[j].granted:
            return None
        v = visits[j]
        k = place(v)
        if k == 0:
            return None
        w = self._queues[v.cell][k - 1]
        if w.agv == agv:
            return None
        p_agv, p_i = index(w)
        return (p_agv, p_i + 1)

    def _first_stuck(self, starts: list[tuple[int, int]], index, place) -> bool:
        """Is some event reachable from ``starts`` unable to happen? Exactly when one waits
        for the end of another AGV's plan (its visit is queued right behind a goal) or the
        events form a cycle: the two ways an event of :meth:`_can_happen` keeps a positive
        in-degree. Depth first, with the three colours of cycle detection, stopping at the
        first such event."""
        mine = self._mine

        def behind_goal(n: tuple[int, int]) -> bool:
            p = self._before(n, index, place)
            return p is not None and p[1] == len(mine.get(p[0], ()))

        colour: dict[tuple[int, int], int] = {}   # 1: on the search path, 2: done
        for s in starts:
            if s in colour:
                continue
            if behind_goal(s):
                return True
            colour[s] = 1
            path = [(s, iter(self._after(s, index, place)))]
            while path:
                n, todo = path[-1]
                m = next(todo, None)
                if m is None:
                    colour[n] = 2
                    path.pop()
                    continue
                c = colour.get(m)
                if c == 1:
                    return True
                if c is None:
                    if behind_goal(m):
                        return True
                    colour[m] = 1
                    path.append((m, iter(self._after(m, index, place))))
        return False

    def acyclic(self) -> bool:
        """Can every pending event happen? (Kahn's algorithm over entries into cells: an
        entry waits for the AGV's previous entry and for the end of every other AGV's visit
        ordered before it in the cell; a plan's last visit never ends by itself.) False when
        the dependencies have a cycle or a visit waits behind an AGV's goal."""
        index: dict[int, tuple[int, int]] = {}
        succ: dict[tuple[int, int], list[tuple[int, int]]] = {}
        indeg: dict[tuple[int, int], int] = {}
        parked = 0
        for agv, visits in self._mine.items():
            for i, v in enumerate(visits):
                if v is None:
                    continue
                index[id(v)] = (agv, i)
                end = (agv, i + 1)
                # the last visit of a plan (its goal) ends only with the AGV's next plan, which
                # nothing guarantees: its end never comes, and a visit queued behind it waits
                # for good (only an overtake or an inconsistent plan can queue one there)
                indeg.setdefault(end, 1 if i == len(visits) - 1 else 0)
                parked += i == len(visits) - 1
                if not v.granted:
                    indeg.setdefault((agv, i), 0)
                    succ.setdefault((agv, i), []).append(end)
                    indeg[end] += 1
        for q in self._queues.values():
            for a, b in zip(q, q[1:]):
                if a.agv == b.agv or b.granted:
                    continue
                ia, ib = index.get(id(a)), index.get(id(b))
                if ia is None or ib is None:
                    continue
                src = (ia[0], ia[1] + 1)
                succ.setdefault(src, []).append(ib)
                indeg[ib] = indeg.get(ib, 0) + 1
        ready = [n for n, d in indeg.items() if d == 0]
        seen = 0
        while ready:
            n = ready.pop()
            seen += 1
            for m in succ.get(n, ()):
                indeg[m] -= 1
                if indeg[m] == 0:
                    ready.append(m)
        return seen == len(indeg) - parked

    def pending(self, cell: Cell) -> list[int]:
        """The AGVs of the visits of ``cell`` not ended yet, in order (tests, reports)."""
        return [v.agv for v in self._queues.get(cell, [])]

    # -- internals ---------------------------------------------------------------------------
    def _new(self, agv: int, cell: Cell, t: float) -> _Visit:
        self._count += 1
        return _Visit(agv, tuple(cell), float(t), self._count)

    def _writable(self, cell: Cell) -> None:
        """In a trial copy, give ``cell`` its own queue before changing it."""
        if self._cow is not None and cell not in self._cow:
            self._cow.add(cell)
            if cell in self._queues:
                self._queues[cell] = list(self._queues[cell])
                self._keys[cell] = list(self._keys[cell])

    def _insert(self, v: _Visit) -> None:
        self._writable(v.cell)
        q = self._queues.setdefault(v.cell, [])
        keys = self._keys.setdefault(v.cell, [])
        key = (v.t_in, v.order)
        i = bisect_right(keys, key)
        granted_end = 0
        while granted_end < len(q) and q[granted_end].granted:
            granted_end += 1
        if i < granted_end:
            self.inversions += 1
            self._unordered.add(id(v))
            i = granted_end
            key = (max(v.t_in, keys[i - 1][0]), v.order)  # keep the keys sorted
        q.insert(i, v)
        keys.insert(i, key)

    def _remove(self, v: _Visit) -> None:
        if self._cow is None:
            self._unordered.discard(id(v))
        self._writable(v.cell)
        q = self._queues.get(v.cell)
        if not q:
            return
        for i, w in enumerate(q):
            if w is v:
                del q[i]
                del self._keys[v.cell][i]
                break
        if not q:
            del self._queues[v.cell]
            del self._keys[v.cell]
