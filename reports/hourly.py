"""The shift hour by hour: tasks, lead times and energy per clock hour of simulated time.

Hour ``h`` covers ``[h * 3600, (h + 1) * 3600)`` seconds; the last one ends at the shift end
(and is shorter when the shift is not a whole number of hours). A task counts in the hour its
unloading ended; its lead time (delivered - created) goes to that hour's percentiles.
Energy per hour comes from the cumulative energies of the SoC trace
(:func:`reports.energy.energy_between`), so the hours add up to the shift's totals.
The warm-up is not cut out here: every hour of the shift is listed.

The backlog: ``open_at_end`` counts the tasks arrived by the hour's end and not yet delivered
(carried, kept for an AGV, or waiting), ``open_max`` the most of them at any moment of the
hour, ``waiting_at_end`` those of the open tasks no AGV had been given. A task given back
after a breakdown counts as given from its last assignment on, and an abandoned task
(``failed``) is never open, as in the sweep's backlog (:func:`agv_des.sweep.stats.backlog`).
A floor that keeps up ends each hour with about arrival rate x lead time open tasks
(Little's law); one that does not shows ``open_at_end`` growing hour by hour.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from reports.energy import energy_between
from reports.log import RunLog
from reports.stats import percentile

__all__ = ["HOURLY_COLUMNS", "hour_edges", "hourly_rows"]

HOURLY_COLUMNS = ("hour", "start_s", "end_s", "tasks_created", "tasks_completed",
                  "throughput_per_hour", "lead_time_p50_s", "lead_time_p95_s",
                  "energy_consumed_wh", "energy_charged_wh", "open_at_end", "open_max",
                  "waiting_at_end")


def hour_edges(shift_hours: float) -> np.ndarray:
    end = shift_hours * 3600.0
    n = max(int(math.ceil(shift_hours - 1e-9)), 1)
    return np.minimum(np.arange(n + 1, dtype=float) * 3600.0, end)


def hourly_rows(log: RunLog, series: Mapping[int, np.ndarray]) -> list[dict[str, object]]:
    edges = hour_edges(log.shift_hours)
    n = len(edges) - 1
    created = [0] * n
    leads: list[list[float]] = [[] for _ in range(n)]

    def slot(t: float) -> int:
        return min(max(int(t // 3600.0), 0), n - 1)

    for t in log.tasks:
        created[slot(t.created_s)] += 1
        if t.delivered_s is not None:
            leads[slot(t.delivered_s)].append(t.delivered_s - t.created_s)
    consumed, charged = energy_between(series, edges)
    open_end, open_max, waiting_end = _backlog(log, edges)
    rows = []
    for h in range(n):
        hours = (edges[h + 1] - edges[h]) / 3600.0
        rows.append({
            "hour": h, "start_s": float(edges[h]), "end_s": float(edges[h + 1]),
            "tasks_created": created[h], "tasks_completed": len(leads[h]),
            "throughput_per_hour": len(leads[h]) / hours if hours > 0 else math.nan,
            "lead_time_p50_s": percentile(leads[h], 50), "lead_time_p95_s": percentile(leads[h], 95),
            "energy_consumed_wh": float(consumed[h]), "energy_charged_wh": float(charged[h]),
            "open_at_end": open_end[h], "open_max": open_max[h], "waiting_at_end": waiting_end[h],
        })
    return rows


def _backlog(log: RunLog, edges: np.ndarray) -> tuple[list[int], list[int], list[int]]:
    """Per hour: the open tasks at its end, the most open at any moment of it, and the
    open tasks at its end that no AGV had been given (module docstring). An event exactly
    at an hour's end belongs to the next hour, as in ``tasks_created`` and
    ``tasks_completed`` (an event at the shift's end to the last hour)."""
    live = [t for t in log.tasks if not t.failed]
    created = np.sort(np.array([t.created_s for t in live], dtype=float))
    done = np.sort(np.array([math.inf if t.delivered_s is None else t.delivered_s
                             for t in live], dtype=float))
    given = np.sort(np.array([math.inf if t.assigned_s is None else t.assigned_s
                              for t in live], dtype=float))

    def upto(times: np.ndarray, at: np.ndarray) -> np.ndarray:
        """How many of ``times`` lie before each hour's end (at the shift's end: at or
        before it)."""
        n = np.searchsorted(times, at, side="left")
        n[-1] = np.searchsorted(times, at[-1], side="right")
        return n

    def open_at(times: np.ndarray) -> np.ndarray:
        """How many tasks are open just after each of ``times`` (its events done)."""
        return (np.searchsorted(created, times, side="right")
                - np.searchsorted(done, times, side="right"))

    ends = edges[1:]
    arrived = upto(created, ends)
    open_end = arrived - upto(done, ends)
    waiting_end = arrived - upto(given, ends)
    # the count rises only when a task arrives: the hour's most is at its start (the events
    # at its start done) or just after one of its arrivals
    at_arrival = open_at(created)
    first = open_at(edges[:-1])
    lo = np.searchsorted(created, edges[:-1], side="left")
    hi = upto(created, ends)
    peak = [int(max(first[h], at_arrival[lo[h]:hi[h]].max(initial=0)))
            for h in range(len(ends))]
    return [int(x) for x in open_end], peak, [int(x) for x in waiting_end]
