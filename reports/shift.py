"""KPIs of one shift and the CSV files of its report.

Definitions (units are in the column names):

* a task *arrives* when it is created; it is *completed* when its unloading ends inside the
  shift; *open at end* are the arrived tasks neither completed nor failed;
* ``throughput_per_hour`` = tasks completed after the warm-up / (shift hours - warm-up);
* lead time = delivered - created, over the tasks completed after the warm-up;
* ``utilisation_pct`` of an AGV = share of the shift spent on tasks (to pickup, loading,
  to drop, unloading);
* ``min_soc_pct`` is the smallest SoC sampled on any AGV.

Every file is written to a temporary name and renamed into place, so a reader never sees a
half-written CSV. Numbers are formatted deterministically (floats to 4 decimals), so the same
log gives byte-identical files.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from typing import Iterable, Sequence

import numpy as np

from reports.log import STATES, RunLog

__all__ = ["summary_row", "task_rows", "vehicle_rows", "write_csv", "write_report",
           "state_seconds", "percentile", "WALL_COLUMNS"]

#: Columns that depend on the machine, not on the simulation: excluded from determinism checks.
WALL_COLUMNS = ("planner_seconds", "wall_seconds")

TASK_WORK = ("to_pickup", "loading", "to_drop", "unloading")


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (linear interpolation), NaN for no values."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else math.nan


def state_seconds(log: RunLog) -> dict[int, dict[str, float]]:
    """Seconds per AGV and state, from the state spans."""
    out = {v.agv: {s: 0.0 for s in STATES} for v in log.vehicles}
    for span in log.spans:
        out.setdefault(span.agv, {s: 0.0 for s in STATES})[span.state] += span.end_s - span.start_s
    return out


def _completed(log: RunLog) -> list:
    warm = log.warmup_hours * 3600.0
    return [t for t in log.tasks if t.delivered_s is not None and t.delivered_s >= warm]


def summary_row(log: RunLog) -> dict[str, object]:
    """The one row of ``shift_summary.csv``."""
    done_all = [t for t in log.tasks if t.delivered_s is not None]
    failed = [t for t in log.tasks if t.failed]
    done = _completed(log)
    lead = [t.delivered_s - t.created_s for t in done]
    hours = max(log.shift_hours - log.warmup_hours, 1e-9)
    soc_min = min((s.soc_pct for s in log.soc_samples), default=math.nan)
    return {
        "scenario": log.scenario,
        "seed": log.seed,
        "version": log.version,
        "scenario_hash": log.scenario_hash,
        "planner": log.planner,
        "fleet_size": log.fleet_size,
        "shift_hours": log.shift_hours,
        "warmup_hours": log.warmup_hours,
        "tasks_arrived": len(log.tasks),
        "tasks_completed": len(done_all),
        "tasks_failed": len(failed),
        "tasks_open_at_end": len(log.tasks) - len(done_all) - len(failed),
        "throughput_per_hour": len(done) / hours,
        "lead_time_mean_s": float(np.mean(lead)) if lead else math.nan,
        "lead_time_p95_s": percentile(lead, 95),
        "distance_m": sum(v.distance_m for v in log.vehicles),
        "energy_consumed_wh": sum(v.energy_consumed_wh for v in log.vehicles),
        "energy_charged_wh": sum(v.energy_charged_wh for v in log.vehicles),
        "min_soc_pct": soc_min,
        "charging_events": len(log.charges),
        "collisions": log.collisions,
        "min_separation_m": log.min_separation_m,
        "teleports": log.teleports,
        "replans": log.replans,
        "planner_calls": log.planner_calls,
        "planner_seconds": log.planner_seconds,
        "wall_seconds": log.wall_seconds,
        "complete": log.complete,
        "reason": log.reason,
    }


def _time(value: float | None) -> float | None:
    return None if value is None else float(value)


def task_rows(log: RunLog) -> list[dict[str, object]]:
    rows = []
    for t in sorted(log.tasks, key=lambda t: t.id):
        rows.append({
            "id": t.id, "from": t.origin, "to": t.destination, "agv": t.agv,
            "created_s": _time(t.created_s), "assigned_s": _time(t.assigned_s),
            "picked_s": _time(t.picked_s), "delivered_s": _time(t.delivered_s),
            "lead_time_s": None if t.delivered_s is None else float(t.delivered_s - t.created_s),
            "failed": t.failed,
        })
    return rows


def vehicle_rows(log: RunLog) -> list[dict[str, object]]:
    secs = state_seconds(log)
    rows = []
    for v in sorted(log.vehicles, key=lambda v: v.agv):
        s = secs[v.agv]
        row: dict[str, object] = {
            "agv": v.agv, "depot": v.depot,
            "soc_start_pct": v.soc_start_pct, "soc_end_pct": v.soc_end_pct,
            "energy_consumed_wh": v.energy_consumed_wh, "energy_charged_wh": v.energy_charged_wh,
            "distance_m": v.distance_m, "distance_loaded_m": v.distance_loaded_m,
            "tasks_done": v.tasks_done, "depletions": v.depletions,
        }
        row.update({f"{state}_s": s[state] for state in STATES})
        row["utilisation_pct"] = 100.0 * sum(s[k] for k in TASK_WORK) / max(log.shift_hours * 3600.0, 1e-9)
        rows.append(row)
    return rows


def _fmt(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = f"{value:.4f}"
        return "0.0000" if text == "-0.0000" else text
    return str(value)


def write_csv(path: str | os.PathLike[str], rows: Iterable[dict[str, object]],
              columns: Sequence[str] | None = None) -> str:
    """Write ``rows`` as CSV atomically; returns the path. ``columns`` fixes the header."""
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_fmt(row.get(c)) for c in columns])
    return write_text_atomic(path, buf.getvalue())


def write_text_atomic(path: str | os.PathLike[str], text: str) -> str:
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_report(log: RunLog, out_dir: str | os.PathLike[str]) -> list[str]:
    """Write the CSV files of one run into ``out_dir``; returns their paths."""
    out_dir = os.fspath(out_dir)
    vehicle_cols = None
    paths = [
        write_csv(os.path.join(out_dir, "shift_summary.csv"), [summary_row(log)]),
        write_csv(os.path.join(out_dir, "tasks.csv"), task_rows(log),
                  columns=["id", "from", "to", "agv", "created_s", "assigned_s", "picked_s",
                           "delivered_s", "lead_time_s", "failed"]),
        write_csv(os.path.join(out_dir, "vehicles.csv"), vehicle_rows(log), columns=vehicle_cols),
    ]
    return paths
