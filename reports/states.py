"""Where each AGV's time went: the simulator's states folded into report categories.

The simulator logs :class:`~reports.log.StateSpan` s in its own states
(:data:`reports.log.STATES`). The report folds them into :data:`CATEGORIES`:

==================  =====================================================================
category            states, and what is moved between them
==================  =====================================================================
travel_loaded       ``to_drop`` minus the planned waits of its routes
travel_empty        ``to_pickup`` and ``parking`` (to a parking place) minus their planned waits
loading             ``loading``
unloading           ``unloading``
waiting_traffic     ``waiting_traffic`` (no route, retried after a delay) plus every planned
                    wait inside a route (steps spent standing because a higher-priority
                    AGV goes first; the ``"wait"`` :class:`~reports.log.ConflictRecord` s)
waiting_queue       ``waiting_queue`` (on a queue cell of the next station, in its line)
waiting_station     ``waiting_station`` (in a station's line away from its queue cells)
to_charger          ``to_charger`` minus its planned waits
waiting_charger     ``waiting_charger`` (queued for a charging point)
charging            ``charging`` (a needed session: uninterrupted, out of service)
idle                ``idle`` (at a parking place with nothing to do)
broken              ``broken`` (fault model)
stranded            ``stranded`` (ran flat where it stands, until its rescue)
idle_charging       ``idle_charging`` (an opportunity session: on a point, free for work)
==================  =====================================================================

A planned wait is booked on the span of that AGV that holds the wait's time ``t_s`` (the
moment the route was committed; the wait happens later in the same span). It is capped at
what is left of the span after ``t_s``, so a route cut by the end of the shift never books
more than the shift holds, and the categories of an AGV always add up to its spans.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Sequence

from reports.errors import ReportError
from reports.log import STATES, RunLog, StateSpan

__all__ = ["CATEGORIES", "STATE_CATEGORY", "AgvTime", "agv_times", "spans_by_agv", "time_within"]

CATEGORIES: tuple[str, ...] = (
    "travel_loaded", "travel_empty", "loading", "unloading", "waiting_traffic",
    "waiting_queue", "waiting_station", "to_charger", "waiting_charger", "charging", "idle", "broken",
    "stranded", "idle_charging",
)

STATE_CATEGORY: dict[str, str] = {
    "idle": "idle", "to_pickup": "travel_empty", "loading": "loading",
    "to_drop": "travel_loaded", "unloading": "unloading", "to_charger": "to_charger",
    "waiting_charger": "waiting_charger", "charging": "charging", "parking": "travel_empty",
    "waiting_traffic": "waiting_traffic", "waiting_queue": "waiting_queue",
    "waiting_station": "waiting_station",
    "broken": "broken", "stranded": "stranded", "idle_charging": "idle_charging",
}
if set(STATE_CATEGORY) != set(STATES):  # pragma: no cover - caught by the tests
    raise ImportError("reports.states: STATE_CATEGORY must map exactly reports.log.STATES")


@dataclass
class AgvTime:
    """Seconds of one AGV per category, and the two parts of ``waiting_traffic``."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(CATEGORIES, 0.0))
    planned_wait_s: float = 0.0   # waits inside routes, as booked (see module docstring)
    plan_retry_s: float = 0.0     # time in the ``waiting_traffic`` state
    waits: int = 0                # routes with planned waits
    plans_failed: int = 0         # ``plan_failed`` records


def spans_by_agv(log: RunLog) -> dict[int, list[StateSpan]]:
    """Each AGV's spans sorted by start time (AGVs of ``log.vehicles`` always present)."""
    out: dict[int, list[StateSpan]] = {v.agv: [] for v in log.vehicles}
    for span in log.spans:
        out.setdefault(span.agv, []).append(span)
    for spans in out.values():
        spans.sort(key=lambda s: (s.start_s, s.end_s))
    return out


def time_within(spans: Sequence[StateSpan], t0: float, t1: float,
                starts: Sequence[float] | None = None) -> list[tuple[float, float]]:
    """The parts of ``spans`` (one AGV's, sorted by start, not overlapping) that lie inside
    ``[t0, t1]``, as ``(start, end)``; ``starts``: their start times, to begin at the first
    span that can reach ``t0`` instead of the first of all."""
    out = []
    for k in range(0 if starts is None else max(bisect_right(starts, t0) - 1, 0), len(spans)):
        s = spans[k]
        if s.start_s >= t1:
            break
        a, b = max(s.start_s, t0), min(s.end_s, t1)
        if b > a:
            out.append((a, b))
    return out


def agv_times(log: RunLog, spans: dict[int, list[StateSpan]] | None = None) -> dict[int, AgvTime]:
    """Category seconds per AGV (module docstring). Raises :class:`ReportError` on a state
    the report does not know."""
    if spans is None:
        spans = spans_by_agv(log)
    out = {agv: AgvTime() for agv in spans}
    for agv, lst in spans.items():
        secs = out[agv].seconds
        for s in lst:
            cat = STATE_CATEGORY.get(s.state)
            if cat is None:
                raise ReportError(f"AGV {agv}: unknown state {s.state!r} in a span at "
                                  f"t={s.start_s:g} s (known: {', '.join(STATES)})")
            secs[cat] += s.end_s - s.start_s
        out[agv].plan_retry_s = secs["waiting_traffic"]
    starts = {agv: [s.start_s for s in lst] for agv, lst in spans.items()}
    booked: dict[tuple[int, int], float] = defaultdict(float)
    for c in log.conflicts:
        if c.agv is None or c.agv not in out:
            continue
        if c.kind == "plan_failed":
            out[c.agv].plans_failed += 1
            continue
        if c.kind != "wait" or c.seconds <= 0:
            continue
        at = out[c.agv]
        at.waits += 1
        i = bisect_right(starts[c.agv], c.t_s) - 1
        if i < 0:
            continue
        span = spans[c.agv][i]
        cat = STATE_CATEGORY[span.state]
        if cat == "waiting_traffic":
            continue
        room = span.end_s - max(c.t_s, span.start_s) - booked[(c.agv, i)]
        moved = min(c.seconds, max(room, 0.0))
        if moved <= 0:
            continue
        booked[(c.agv, i)] += moved
        at.seconds[cat] -= moved
        at.seconds["waiting_traffic"] += moved
        at.planned_wait_s += moved
    return out
