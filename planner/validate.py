"""The oracle of every multi-agent planner test: is a set of plans collision-free?

It knows nothing of how the plans were made. Each plan is taken as written: the agent is at
``cells[k]`` at step ``start_time + k``, absent before ``start_time``, and parked on its last
cell for good after ``end_time``. The checks, with dt the safety window of Eq. 2 in steps:

* continuity: every step stays or makes one legal move (:meth:`planner.grid.Grid.can_move`);
* free cells: every cell is on the map and not an obstacle;
* start and goal (when ``agents`` are given): the plan starts on the agent's start at its
  start time and ends on its goal;
* vertex conflicts within the window: two agents on one cell at steps at most dt apart;
* swap conflicts: two agents exchanging cells in one step;
* diagonal crossings (8-connected): the two diagonals of one 2x2 block traversed with
  departures at most dt apart;
* turns (when ``turn_steps`` is given, > 0): before a move whose direction differs from the
  heading (the direction of the previous move; the agent's ``heading`` at the start, when
  ``agents`` give one), the plan waits on the turn cell at least
  :func:`planner.grid.turn_cost` steps. An unknown start heading allows any first move.

:func:`validate` raises :class:`~planner.errors.ValidationError` for the earliest violation
(``agent`` and ``t`` set: ``t`` is the step at which the later agent is on the cell, or at
which the offending move starts); :func:`violations` lists them all.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from planner.errors import ParameterError, ValidationError
from planner.grid import Cell, Grid, _check_turn_steps, _move_heading, _turn, moves
from planner.reservations import FOREVER, Plan

__all__ = ["Violation", "validate", "violations"]


class Violation(NamedTuple):
    """One broken rule: at step ``t``, ``agent`` (and ``other``, for a conflict)."""

    t: int
    agent: object
    kind: str
    message: str
    other: object = None


def _as_plans(plans: Mapping[object, Plan] | Iterable[Plan]) -> list[Plan]:
    items = list(plans.values()) if isinstance(plans, Mapping) else list(plans)
    for p in items:
        if not isinstance(p, Plan):
            raise ParameterError(f"plans: expected Plan objects, got {type(p).__name__}")
    ids = [p.agent_id for p in items]
    if len(set(ids)) != len(ids):
        raise ParameterError("plans: two plans for the same agent")
    return items


def violations(grid: Grid, plans: Mapping[object, Plan] | Iterable[Plan], *,
               agents: Sequence[object] | None = None, connectivity: int = 4,
               dt_steps: int = 0, turn_steps: int = 0) -> list[Violation]:
    """Every violation, sorted by step (see the module docstring for the rules).

    ``agents`` are objects with ``id``, ``start``, ``goal`` and optionally ``start_time``
    and ``heading`` (e.g. :class:`planner.prioritized.Agent`).
    """
    moves(connectivity)
    turn_steps = _check_turn_steps(turn_steps)
    if isinstance(dt_steps, bool) or not isinstance(dt_steps, (int, np.integer)) or dt_steps < 0:
        raise ParameterError(f"dt_steps: expected a non-negative integer, got {dt_steps!r}")
    dt = int(dt_steps)
    items = _as_plans(plans)
    found: list[Violation] = []

    if agents is not None:
        by_id = {p.agent_id: p for p in items}
        for a in agents:
            p = by_id.get(a.id)
            if p is None:
                found.append(Violation(getattr(a, "start_time", 0), a.id, "missing",
                                       f"agent {a.id}: no plan"))
                continue
            t0 = getattr(a, "start_time", p.start_time)
            if p.start_time != t0 or p.cells[0] != tuple(a.start):
                found.append(Violation(p.start_time, a.id, "start",
                                       f"agent {a.id}: plan starts at {p.cells[0]} at t={p.start_time}, "
                                       f"expected {tuple(a.start)} at t={t0}"))
            if p.cells[-1] != tuple(a.goal):
                found.append(Violation(p.end_time, a.id, "goal",
                                       f"agent {a.id}: plan ends at {p.cells[-1]}, expected the goal "
                                       f"{tuple(a.goal)}"))

    if turn_steps:
        headings = {a.id: getattr(a, "heading", None) for a in agents or ()}
        for p in items:
            found.extend(_turn_violations(grid, p, headings.get(p.agent_id), turn_steps))

    occupancy: dict[Cell, list[tuple[int, int, int, object]]] = defaultdict(list)
    moved: dict[tuple[Cell, Cell, int], object] = {}
    diagonals: dict[Cell, list[tuple[int, int, object]]] = defaultdict(list)
    for rank, p in enumerate(items):
        a = p.agent_id
        bad_cell = False
        for k, c in enumerate(p.cells):
            if not grid.is_free(c):
                found.append(Violation(p.start_time + k, a, "cell",
                                       f"agent {a} at t={p.start_time + k}: cell {c} is blocked or "
                                       f"outside the map"))
                bad_cell = True
                break
        if bad_cell:
            continue
        for k in range(len(p.cells) - 1):
            u, v = p.cells[k], p.cells[k + 1]
            t = p.start_time + k
            if u == v:
                continue
            if not grid.can_move(u, v, connectivity=connectivity):
                found.append(Violation(t, a, "continuity",
                                       f"agent {a} at t={t}: {u} -> {v} is not a legal "
                                       f"{connectivity}-connected move"))
                continue
            moved[(u, v, t)] = a
            if u[0] != v[0] and u[1] != v[1]:
                block = (min(u[0], v[0]), min(u[1], v[1]))
                slope = 0 if (v[0] - u[0]) == (v[1] - u[1]) else 1
                diagonals[block].append((t, slope, a))
        runs = list(p.runs())
        for i, (c, lo, hi) in enumerate(runs):
            occupancy[c].append((lo, FOREVER if i == len(runs) - 1 else hi, rank, a))

    for c, runs in occupancy.items():
        runs.sort()
        # the two longest-reaching earlier runs of distinct agents are enough to find
        # whether a run starts inside someone else's window
        best: list[tuple[int, object, int]] = []  # (hi + dt, agent, lo)
        for lo, hi, _, a in runs:
            for reach, other, olo in best:
                if other != a and reach >= lo:
                    found.append(Violation(lo, a, "vertex",
                                           f"agent {a} at t={lo}: cell {c} is occupied by agent "
                                           f"{other} from t={olo} (window dt={dt})", other))
                    break
            reach = FOREVER if hi >= FOREVER else hi + dt
            entry = (reach, a, lo)
            best = sorted([b for b in best if b[1] != a] + [max([entry] + [b for b in best if b[1] == a])],
                          key=lambda b: -b[0])[:2]

    for (u, v, t), a in moved.items():
        b = moved.get((v, u, t))
        if b is not None and b != a and repr(a) < repr(b):
            found.append(Violation(t, b, "swap", f"agents {a} and {b} at t={t}: swap {u} <-> {v}", a))

    for block, entries in diagonals.items():
        entries.sort(key=lambda e: e[0])
        for i, (t1, s1, a1) in enumerate(entries):
            for t2, s2, a2 in entries[i + 1:]:
                if t2 - t1 > dt:
                    break
                if s1 != s2 and a1 != a2:
                    found.append(Violation(t2, a2, "diagonal",
                                           f"agent {a2} at t={t2}: crosses the diagonal move of agent "
                                           f"{a1} at t={t1} in the 2x2 block at {block} "
                                           f"(window dt={dt})", a1))
    found.sort(key=lambda v: (v.t, repr(v.agent), v.kind))
    return found


def _turn_violations(grid: Grid, plan: Plan, heading: int | None,
                     turn_steps: int) -> list[Violation]:
    """The moves of ``plan`` that turn without waiting long enough on the turn cell."""
    out = []
    arrived = 0     # index in the cells at which the agent reached its current cell
    cells = plan.cells
    for k in range(len(cells) - 1):
        u, v = cells[k], cells[k + 1]
        if u == v or not grid.in_bounds(u) or not grid.in_bounds(v):
            continue
        try:
            d = _move_heading(u, v)
        except ParameterError:
            continue    # not a move at all: the continuity check reports it
        if heading is not None:
            need = _turn(heading, d, turn_steps)
            if k - arrived < need:
                t = plan.start_time + k
                out.append(Violation(t, plan.agent_id, "turn",
                                     f"agent {plan.agent_id} at t={t}: turns from heading "
                                     f"{heading} to {d} on {u} after waiting {k - arrived} "
                                     f"step(s), needs {need} (turn_steps={turn_steps})"))
        heading = d
        arrived = k + 1
    return out


def validate(grid: Grid, plans: Mapping[object, Plan] | Iterable[Plan], *,
             agents: Sequence[object] | None = None, connectivity: int = 4,
             dt_steps: int = 0, turn_steps: int = 0) -> None:
    """Check plans against the conflict model; the test oracle of every planner.

    Parameters
    ----------
    grid : Grid
        The occupancy grid.
    plans : mapping id -> Plan, or iterable of Plan
        The plans; an agent stays on its goal after its plan ends.
    agents : sequence of Agent, optional
        When given, every agent must have a plan from its start to its goal.
    connectivity : 4 or 8
        The move rule.
    dt_steps : int
        The safety window: a cell is blocked for others ``dt_steps`` steps either side.
    turn_steps : int
        When > 0, every change of direction must wait the turn's steps on the turn cell
        (:func:`planner.grid.turn_cost`; the start heading is the agent's, if any). 0, the
        default: turns are not checked.

    Returns
    -------
    None

    Raises
    ------
    ValidationError
        The earliest violation (illegal move, vertex, swap or crossing conflict, window,
        a turn without its wait).

    Examples
    --------
    >>> from planner import Grid, Plan
    >>> grid = Grid.from_strings(["...."])
    >>> validate(grid, [Plan(1, 0, [(0, 0), (1, 0)]), Plan(2, 0, [(3, 0), (2, 0)])])
    >>> validate(grid, [Plan(1, 0, [(0, 0), (1, 0)]), Plan(2, 0, [(2, 0), (1, 0)])])
    Traceback (most recent call last):
    ...
    planner.errors.ValidationError: ...
    >>> validate(grid, [Plan(1, 0, [(0, 0), (1, 0), (0, 0)])], turn_steps=1)
    Traceback (most recent call last):
    ...
    planner.errors.ValidationError: agent 1 at t=1: turns from heading 0 to 2 on (1, 0) ...
    """
    found = violations(grid, plans, agents=agents, connectivity=connectivity, dt_steps=dt_steps,
                       turn_steps=turn_steps)
    if found:
        v = found[0]
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise ValidationError(v.message + more, agent=v.agent, t=v.t)
