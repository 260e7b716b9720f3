"""Traffic: the conflict records, their counts, and how often each cell was used.

* ``conflicts.csv`` has one row per :class:`~reports.log.ConflictRecord`, in log order (which
  is time order): ``wait`` (a committed route with planned waits, imposed by higher-priority
  AGVs; ``seconds`` = waiting steps x step; ``detail`` = its place in the priority order of
  the requests planned together, "planned 2nd of 3 in its batch"), ``plan_failed`` (no conflict-free route; the AGV
  retries after ``seconds``), and the kinds the fault model adds (``deadlock``, ``watchdog``,
  ``breakdown``).
* ``congestion.csv``: per cell, ``visits`` = route steps planned on it (waits and the start
  cell of each route included, as ``RunLog.cell_visits`` counts them), ``wait_steps`` = the
  steps of those that were waits (the route stays on the cell), from ``RunLog.routes``.
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Iterable, Sequence

from reports.log import RunLog
from reports.spline import RoutePieces

__all__ = ["CONFLICT_COLUMNS", "CONGESTION_COLUMNS", "KNOWN_KINDS", "conflict_rows",
           "conflict_counts", "congestion_rows", "wait_steps_per_cell"]

CONFLICT_COLUMNS = ("t_s", "kind", "agv", "seconds", "detail")
CONGESTION_COLUMNS = ("x_cell", "y_cell", "visits", "wait_steps")
#: conflict kinds with their own column in ``shift_summary.csv`` (count column, seconds column)
KNOWN_KINDS = {
    "wait": ("waits", "wait_s"),
    "plan_failed": ("plans_failed", "plan_retry_s"),
    "deadlock": ("deadlocks", None),
    "watchdog": ("watchdogs", None),
    "breakdown": ("breakdowns", "breakdown_s"),
    "execution_wait": ("execution_waits", "execution_wait_s"),
    "stalled": ("stalls", "stall_s"),
    "overtake": ("overtakes", None),
    "reroute": ("reroutes", None),
}


_RANK = re.compile(r"rank (\d+)/(\d+)\Z")


def _detail(kind: str, detail: str) -> str:
    """The ``detail`` as written: a ``wait``'s terse ``rank R/N`` from the simulator is
    spelled out (``planned 2nd of 3 in its batch``: the AGV's place in the battery order of
    the route requests planned together, 1st = highest priority)."""
    m = _RANK.match(detail) if kind == "wait" else None
    if m is None:
        return detail
    r, n = int(m.group(1)), int(m.group(2))
    suffix = "th" if 10 <= r % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(r % 10, "th")
    return f"planned {r}{suffix} of {n} in its batch"


def conflict_rows(log: RunLog) -> list[dict[str, object]]:
    return [{"t_s": float(c.t_s), "kind": c.kind, "agv": c.agv, "seconds": float(c.seconds),
             "detail": _detail(c.kind, c.detail)} for c in log.conflicts]


def conflict_counts(log: RunLog) -> dict[str, object]:
    """The conflict columns of ``shift_summary.csv`` (always all of them, zeros included)."""
    out: dict[str, object] = {}
    for count_col, secs_col in KNOWN_KINDS.values():
        out[count_col] = 0
        if secs_col:
            out[secs_col] = 0.0
    other = 0
    for c in log.conflicts:
        cols = KNOWN_KINDS.get(c.kind)
        if cols is None:
            other += 1
            continue
        out[cols[0]] = int(out[cols[0]]) + 1  # type: ignore[call-overload]
        if cols[1]:
            out[cols[1]] = float(out[cols[1]]) + float(c.seconds)  # type: ignore[arg-type]
    out["conflicts_other"] = other
    return out


def wait_steps_per_cell(routes: Iterable[Sequence[Sequence[Sequence[int]]]]) -> Counter:
    """Planned wait steps per cell: a route repeating a cell stands on it for one step."""
    waits: Counter = Counter()
    for agv_routes in routes:
        if isinstance(agv_routes, RoutePieces):   # the simulator's: waits collapsed
            continue
        for cells in agv_routes:
            prev = None
            for c in map(tuple, cells):   # cell tuples or the rows of an (n, 2) array
                if c == prev:
                    waits[(int(c[0]), int(c[1]))] += 1
                prev = c
    return waits


def congestion_rows(log: RunLog) -> list[dict[str, object]]:
    """Rows of ``congestion.csv``, busiest cell first (ties by row, then column)."""
    # the planned waits per cell as the simulator counted them on the routes it drove (the
    # logged routes have their waits collapsed); logs without that count fall back to them
    waits = Counter(log.cell_waits) if log.cell_waits else \
        wait_steps_per_cell(log.routes.values())
    cells = set(log.cell_visits) | set(waits)
    rows = [{"x_cell": int(c[0]), "y_cell": int(c[1]), "visits": int(log.cell_visits.get(c, 0)),
             "wait_steps": int(waits.get(c, 0))} for c in cells]
    rows.sort(key=lambda r: (-r["visits"], -r["wait_steps"], r["y_cell"], r["x_cell"]))
    return rows
