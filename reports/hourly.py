"""The shift hour by hour: tasks, lead times and energy per clock hour of simulated time.

Hour ``h`` covers ``[h * 3600, (h + 1) * 3600)`` seconds; the last one ends at the shift end
(and is shorter when the shift is not a whole number of hours). A task counts in the hour its
unloading ended; its lead time (delivered - created) goes to that hour's percentiles.
Energy per hour comes from the cumulative energies of the SoC trace
(:func:`reports.energy.energy_between`), so the hours add up to the shift's totals.
The warm-up is not cut out here: every hour of the shift is listed.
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
                  "energy_consumed_wh", "energy_charged_wh")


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
    rows = []
    for h in range(n):
        hours = (edges[h + 1] - edges[h]) / 3600.0
        rows.append({
            "hour": h, "start_s": float(edges[h]), "end_s": float(edges[h + 1]),
            "tasks_created": created[h], "tasks_completed": len(leads[h]),
            "throughput_per_hour": len(leads[h]) / hours if hours > 0 else math.nan,
            "lead_time_p50_s": percentile(leads[h], 50), "lead_time_p95_s": percentile(leads[h], 95),
            "energy_consumed_wh": float(consumed[h]), "energy_charged_wh": float(charged[h]),
        })
    return rows
