"""KPIs of one shift: ``shift_summary.csv``, ``tasks.csv`` and ``vehicles.csv``.

Definitions (units are in the column names; ``reports/README.md`` lists every column):

* a task *arrives* when it is created; it is *completed* when its unloading ends inside the
  shift; *open at end* are the arrived tasks neither completed nor failed;
* ``throughput_per_hour`` = tasks completed after the warm-up / (shift hours - warm-up);
* lead time = delivered - created; queue wait = started - created (waiting for an AGV to
  start on it: open, then, for a task kept for an AGV about to be free, kept); kept =
  started - assigned (0 for a task given to a free AGV); approach = arrived at pickup -
  started (the empty drive alone); transport = arrived at drop - picked; the summary's
  statistics of these are over the tasks completed after the warm-up;
* with a due time, a task is *on time* when delivered at or before it, *late* when delivered
  after it, abandoned, or still open at the shift end past it; open tasks due after the shift
  end are not judged. ``on_time_pct`` = on time / judged, over the tasks delivered (or, if
  open, due) after the warm-up;
* ``utilisation_pct`` of an AGV = share of the shift it has a task, from assignment to the end
  of unloading (waits for traffic and stations on the way included; a task kept for it while
  it carries another overlaps that one, counted once); the summary's is the fleet mean;
* the state categories of ``vehicles.csv`` are those of :mod:`reports.states`; the summary's
  ``<category>_pct`` are fleet shares (all AGVs' seconds / (fleet x shift));
* ``min_soc_pct`` is the smallest SoC sampled on any AGV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from reports.energy import (CHARGE_COLUMNS, CHARGER_COLUMNS, SOC_COLUMNS, at_chargers,
                            charger_rows, charging_event_rows, soc_rows, soc_series)
from reports.hourly import HOURLY_COLUMNS, hourly_rows
from reports.log import STATES, RunLog, StateSpan, TaskRecord
from reports.states import CATEGORIES, AgvTime, agv_times, spans_by_agv
from reports.stations import STATION_COLUMNS, station_rows
from reports.stats import mean, percentile
from reports.traffic import (CONFLICT_COLUMNS, CONGESTION_COLUMNS, conflict_counts,
                             conflict_rows, congestion_rows)

# compatibility: these lived here before reports.files and reports.stats existed
from reports.files import write_csv, write_text_atomic  # noqa: F401  (re-exported)

__all__ = ["summary_row", "task_rows", "vehicle_rows", "write_csv", "write_text_atomic",
           "percentile", "Tables", "build_tables", "state_seconds", "WALL_COLUMNS",
           "TASK_COLUMNS", "VEHICLE_COLUMNS", "CLOCK_COLUMNS", "clock_column", "clock_time"]

#: Columns that depend on the machine, not on the simulation: excluded from determinism checks.
WALL_COLUMNS = ("planner_seconds", "wall_seconds")

TASK_COLUMNS = ("id", "from", "to", "agv", "created_s", "assigned_s", "started_s",
                "arrived_pickup_s", "picked_s", "arrived_drop_s", "delivered_s", "due_s",
                "queue_wait_s", "kept_s", "approach_s", "loading_s", "transport_s",
                "unloading_s", "lead_time_s", "lateness_s", "on_time", "failed", "priority",
                "from_group", "to_group")

VEHICLE_COLUMNS = (("agv", "depot", "tasks_done", "utilisation_pct")
                   + tuple(f"{c}_s" for c in CATEGORIES) + tuple(f"{c}_pct" for c in CATEGORIES)
                   + ("planned_wait_s", "plan_retry_s", "waits", "plans_failed",
                      "distance_m", "distance_loaded_m", "distance_empty_m",
                      "energy_consumed_wh", "energy_charged_wh", "wh_per_task",
                      "soc_start_pct", "soc_end_pct", "soc_min_pct", "charge_sessions",
                      "depletions", "turning_s", "delayed_s", "held_s"))


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a - b)


def _time(value: float | None) -> float | None:
    return None if value is None else float(value)


def on_time(task: TaskRecord, end_s: float) -> bool | None:
    """True/False as defined in the module docstring; None when not judged."""
    if task.due_s is None:
        return None
    if task.delivered_s is not None:
        return task.delivered_s <= task.due_s + 1e-9
    if task.failed or task.due_s < end_s:
        return False
    return None


def task_rows(log: RunLog) -> list[dict[str, object]]:
    end = log.shift_hours * 3600.0
    rows = []
    for t in sorted(log.tasks, key=lambda t: t.id):
        rows.append({
            "id": t.id, "from": t.origin, "to": t.destination, "agv": t.agv,
            "created_s": _time(t.created_s), "assigned_s": _time(t.assigned_s),
            "started_s": _time(t.started_s), "arrived_pickup_s": _time(t.arrived_pickup_s),
            "picked_s": _time(t.picked_s),
            "arrived_drop_s": _time(t.arrived_drop_s), "delivered_s": _time(t.delivered_s),
            "due_s": _time(t.due_s),
            "queue_wait_s": _diff(t.started_s, t.created_s),
            "kept_s": _diff(t.started_s, t.assigned_s),
            "approach_s": _diff(t.arrived_pickup_s, t.started_s),
            "loading_s": _diff(t.picked_s, t.arrived_pickup_s),
            "transport_s": _diff(t.arrived_drop_s, t.picked_s),
            "unloading_s": _diff(t.delivered_s, t.arrived_drop_s),
            "lead_time_s": _diff(t.delivered_s, t.created_s),
            "lateness_s": _diff(t.delivered_s, t.due_s),
            "on_time": on_time(t, end),
            "failed": t.failed,
            "priority": t.priority, "from_group": t.from_group, "to_group": t.group,
        })
    return rows


def state_seconds(log: RunLog) -> dict[int, dict[str, float]]:
    """Raw seconds per AGV and simulator state, from the state spans."""
    out = {v.agv: dict.fromkeys(STATES, 0.0) for v in log.vehicles}
    for span in log.spans:
        out.setdefault(span.agv, dict.fromkeys(STATES, 0.0))
        out[span.agv][span.state] = out[span.agv].get(span.state, 0.0) + span.end_s - span.start_s
    return out


def _busy_seconds(log: RunLog) -> dict[int, float]:
    """Seconds each AGV had a task (assignment to delivery, or to its last timestamp). A
    task kept for an AGV that finishes another first (the dispatcher's look-ahead) is
    assigned before that one is delivered: the time they overlap counts once."""
    end = log.shift_hours * 3600.0
    spans: dict[int, list[tuple[float, float]]] = {}
    for t in log.tasks:
        if t.agv is None or t.assigned_s is None:
            continue
        stop = t.delivered_s
        if stop is None:
            stop = end if not t.failed else max(
                x for x in (t.assigned_s, t.arrived_pickup_s, t.picked_s, t.arrived_drop_s)
                if x is not None)
        spans.setdefault(t.agv, []).append((t.assigned_s, min(stop, end)))
    out: dict[int, float] = {}
    for agv, each in spans.items():
        total, reach = 0.0, -math.inf
        for a, b in sorted(each):
            a = max(a, reach)
            if b > a:
                total += b - a
                reach = b
        out[agv] = total
    return out


@dataclass
class Tables:
    """Every table of the report, computed once from a log."""

    summary: dict[str, object]
    tasks: list[dict[str, object]]
    vehicles: list[dict[str, object]]
    soc: list[dict[str, object]]
    charging_events: list[dict[str, object]]
    chargers: list[dict[str, object]]
    conflicts: list[dict[str, object]]
    congestion: list[dict[str, object]]
    hourly: list[dict[str, object]]
    stations: list[dict[str, object]]
    times: dict[int, AgvTime]
    series: dict[int, np.ndarray]
    shift_start_s: float | None = None

    def columns(self, name: str) -> Sequence[str] | None:
        """The header of file ``name`` of :data:`CSV_FILES`: its fixed columns, with a
        ``<time>_clock`` column after each time column of :data:`CLOCK_COLUMNS` when the
        shift has a clock start (``None``: the row's own keys)."""
        cols = CSV_FILES[name][1]
        if cols is None or self.shift_start_s is None or name not in CLOCK_COLUMNS:
            return cols
        out: list[str] = []
        for c in cols:
            out.append(c)
            if c in CLOCK_COLUMNS[name]:
                out.append(clock_column(c))
        return tuple(out)


def vehicle_rows(log: RunLog, *, times: Mapping[int, AgvTime] | None = None,
                 series: Mapping[int, np.ndarray] | None = None,
                 spans: Mapping[int, Sequence[StateSpan]] | None = None) -> list[dict[str, object]]:
    if spans is None:
        spans = spans_by_agv(log)
    if times is None:
        times = agv_times(log, dict(spans))
    if series is None:
        series = soc_series(log)
    shift_s = max(log.shift_hours * 3600.0, 1e-9)
    busy = _busy_seconds(log)
    sessions: dict[int, int] = {}
    for c in log.charges:
        if c.reason != "station":   # (sessions at chargers: a station's contacts charge in passing)
            sessions[c.agv] = sessions.get(c.agv, 0) + 1
    rows = []
    for v in sorted(log.vehicles, key=lambda v: v.agv):
        at = times.get(v.agv) or AgvTime()
        soc = series.get(v.agv)
        row: dict[str, object] = {
            "agv": v.agv, "depot": v.depot, "tasks_done": v.tasks_done,
            "utilisation_pct": 100.0 * busy.get(v.agv, 0.0) / shift_s,
        }
        row.update({f"{c}_s": at.seconds[c] for c in CATEGORIES})
        row.update({f"{c}_pct": 100.0 * at.seconds[c] / shift_s for c in CATEGORIES})
        row.update({
            "planned_wait_s": at.planned_wait_s, "plan_retry_s": at.plan_retry_s,
            "waits": at.waits, "plans_failed": at.plans_failed,
            "distance_m": float(v.distance_m), "distance_loaded_m": float(v.distance_loaded_m),
            "distance_empty_m": float(v.distance_m - v.distance_loaded_m),
            "energy_consumed_wh": float(v.energy_consumed_wh),
            "energy_charged_wh": float(v.energy_charged_wh),
            "wh_per_task": v.energy_consumed_wh / v.tasks_done if v.tasks_done else math.nan,
            "soc_start_pct": float(v.soc_start_pct), "soc_end_pct": float(v.soc_end_pct),
            "soc_min_pct": float(soc[:, 1].min()) if soc is not None and len(soc) else math.nan,
            "charge_sessions": sessions.get(v.agv, 0), "depletions": v.depletions,
            "turning_s": float(v.turning_s), "delayed_s": float(v.delayed_s),
            "held_s": float(v.held_s),
        })
        rows.append(row)
    return rows


def summary_row(log: RunLog, *, tables: Tables | None = None,
                chargers: Mapping[str, Sequence[object]] | None = None) -> dict[str, object]:
    """The one row of ``shift_summary.csv``: the run's identity and every KPI as a scalar.

    Parameters
    ----------
    log : RunLog
        The log of a run (:func:`agv_des.run_shift` returns one).
    tables : Tables, optional
        Already computed tables (:func:`build_tables`); the row is theirs.
    chargers : mapping name -> point cells, optional
        Lists chargers that had no session.

    Returns
    -------
    dict
        Column -> value, in the file's column order (``reports/README.md`` defines each).

    Raises
    ------
    ReportError
        The log is inconsistent (e.g. a state span outside the shift).

    Examples
    --------
    >>> from reports import RunLog, TaskRecord
    >>> log = RunLog(scenario="demo", seed=1, fleet_size=1, shift_hours=1.0)
    >>> log.tasks.append(TaskRecord(id=1, origin="A", destination="B", created_s=0.0,
    ...                             delivered_s=120.0))
    >>> row = summary_row(log)
    >>> row["tasks_completed"], row["lead_time_mean_s"], row["complete"]
    (1, 120.0, True)
    """
    if tables is not None:
        return tables.summary
    return build_tables(log, chargers=chargers).summary


def _summary(log: RunLog, vehicles: list[dict[str, object]], events: list[dict[str, object]],
             chargers: list[dict[str, object]], hourly: list[dict[str, object]],
             times: Mapping[int, AgvTime]) -> dict[str, object]:
    warm = log.warmup_hours * 3600.0
    end = log.shift_hours * 3600.0
    done_all = [t for t in log.tasks if t.delivered_s is not None]
    failed = [t for t in log.tasks if t.failed]
    done = [t for t in done_all if t.delivered_s >= warm]  # type: ignore[operator]
    lead = [t.delivered_s - t.created_s for t in done]  # type: ignore[operator]
    hours = max(log.shift_hours - log.warmup_hours, 1e-9)
    soc_min = min((s.soc_pct for s in log.soc_samples), default=math.nan)
    queue = [t.started_s - t.created_s for t in done if t.started_s is not None]
    approach = [t.arrived_pickup_s - t.started_s for t in done
                if t.arrived_pickup_s is not None and t.started_s is not None]
    transport = [t.arrived_drop_s - t.picked_s for t in done
                 if t.arrived_drop_s is not None and t.picked_s is not None]
    judged = []
    for t in log.tasks:
        ok = on_time(t, end)
        if ok is not None and (t.delivered_s if t.delivered_s is not None else t.due_s) >= warm:
            judged.append(ok)
    consumed = float(sum(v.energy_consumed_wh for v in log.vehicles))
    distance = float(sum(v.distance_m for v in log.vehicles))
    loaded = float(sum(v.distance_loaded_m for v in log.vehicles))
    fleet_s = max(len(times), 1) * max(end, 1e-9)
    full_hours = [r for r in hourly if float(r["end_s"]) - float(r["start_s"]) >= 3600.0 - 1e-6]
    waits = [float(e["queue_wait_s"]) for e in at_chargers(events) if e["reason"] != "idle"]
    points = sum(int(c["points"]) for c in chargers)
    row: dict[str, object] = {
        "scenario": log.scenario,
        "seed": log.seed,
        "version": log.version,
        "scenario_hash": log.scenario_hash,
        "planner": log.planner,
        "fleet_size": log.fleet_size,
        "shift_hours": float(log.shift_hours),
        "warmup_h": float(log.warmup_hours),
        "tasks_arrived": len(log.tasks),
        "tasks_completed": len(done_all),
        "tasks_failed": len(failed),
        "tasks_open_at_end": len(log.tasks) - len(done_all) - len(failed),
        "throughput_per_hour": len(done) / hours,
        "lead_time_mean_s": mean(lead),
        "lead_time_p95_s": percentile(lead, 95),
        "distance_m": distance,
        "energy_consumed_wh": consumed,
        "energy_charged_wh": float(sum(v.energy_charged_wh for v in log.vehicles)),
        "min_soc_pct": float(soc_min),
        "charging_events": len(at_chargers(events)),
        "collisions": log.collisions,
        "min_separation_m": float(log.min_separation_m),
        "lag_min_s": min(log.arrival_lags) if log.arrival_lags else math.nan,
        "lag_p95_s": percentile(log.arrival_lags, 95),
        "lag_max_s": max(log.arrival_lags) if log.arrival_lags else math.nan,
        "teleports": log.teleports,
        "replans": log.replans,
        "planner_calls": log.planner_calls,
        "planner_seconds": float(log.planner_seconds),
        "wall_seconds": float(log.wall_seconds),
        "complete": log.complete,
        "reason": log.reason,
        # -- added with the full report (issue 6) --
        "tasks_on_time": sum(judged),
        "tasks_late": len(judged) - sum(judged),
        "on_time_pct": 100.0 * sum(judged) / len(judged) if judged else math.nan,
        "lead_time_p50_s": percentile(lead, 50),
        "lead_time_max_s": max(lead, default=math.nan),
        "queue_wait_mean_s": mean(queue),
        "queue_wait_p95_s": percentile(queue, 95),
        "approach_mean_s": mean(approach),
        "transport_mean_s": mean(transport),
        "throughput_peak_per_hour": max((int(r["tasks_completed"]) for r in full_hours),
                                        default=math.nan),
        "utilisation_pct": mean([float(v["utilisation_pct"]) for v in vehicles]),
    }
    for c in CATEGORIES:
        row[f"{c}_pct"] = 100.0 * sum(at.seconds[c] for at in times.values()) / fleet_s
    row.update({
        "distance_loaded_m": loaded,
        "distance_empty_m": distance - loaded,
        "wh_per_task": consumed / len(done_all) if done_all else math.nan,
        "depletions": sum(v.depletions for v in log.vehicles),
        "charge_queue_wait_mean_s": mean(waits),
        "charge_queue_wait_p95_s": percentile(waits, 95),
        "charger_occupancy_pct": (100.0 * sum(float(c["charge_s"]) for c in chargers)
                                  / (points * max(end, 1e-9))) if points else math.nan,
    })
    row.update(conflict_counts(log))
    row["planner_fallbacks"] = log.planner_fallbacks   # added with the SIPP fallback of pp-iac
    # added with the stations' charging contacts: what they put into the AGVs (Wh)
    row["station_charged_wh"] = float(sum(float(e["wh"]) for e in events
                                          if e["reason"] == "station"))
    return row


def clock_column(column: str) -> str:
    """``created_s`` -> ``created_clock``."""
    return column[:-2] + "_clock"


def clock_time(t_s: float | None, start_s: float) -> str | None:
    """Clock time of ``t_s`` seconds into a shift that starts ``start_s`` seconds after
    midnight: ``"HH:MM:SS"``, with ``"+Nd "`` before it on the N-th day after the start day.

    >>> clock_time(1980.0, 6 * 3600.0), clock_time(3600.5, 23 * 3600.0), clock_time(None, 0.0)
    ('06:33:00', '+1d 00:00:00', None)
    """
    if t_s is None or (isinstance(t_s, float) and math.isnan(t_s)):
        return None
    total = int(math.floor(start_s + float(t_s)))
    day, rest = divmod(total, 86400)
    text = f"{rest // 3600:02d}:{rest // 60 % 60:02d}:{rest % 60:02d}"
    return f"+{day}d {text}" if day else text


def _add_clock(rows: list[dict[str, object]], columns: Sequence[str], start_s: float) -> None:
    for row in rows:
        for c in columns:
            row[clock_column(c)] = clock_time(row.get(c), start_s)  # type: ignore[arg-type]


def build_tables(log: RunLog, *, chargers: Mapping[str, Sequence[object]] | None = None) -> Tables:
    """Compute every table of the report (``chargers``: name -> point cells, see
    :func:`reports.energy.charger_rows`). With ``log.shift_start_s`` the time columns of
    :data:`CLOCK_COLUMNS` get a clock-time column each (:meth:`Tables.columns`)."""
    spans = spans_by_agv(log)
    times = agv_times(log, spans)
    series = soc_series(log)
    vehicles = vehicle_rows(log, times=times, series=series, spans=spans)
    events = charging_event_rows(log, spans)
    charger_tab = charger_rows(log, events, chargers)
    hourly = hourly_rows(log, series)
    tables = Tables(
        summary=_summary(log, vehicles, events, charger_tab, hourly, times),
        tasks=task_rows(log), vehicles=vehicles, soc=soc_rows(series),
        charging_events=events, chargers=charger_tab, conflicts=conflict_rows(log),
        congestion=congestion_rows(log), hourly=hourly, stations=station_rows(log, spans),
        times=times, series=series, shift_start_s=log.shift_start_s)
    if log.shift_start_s is not None:
        for name, cols in CLOCK_COLUMNS.items():
            rows = getattr(tables, CSV_FILES[name][0])
            _add_clock(rows if isinstance(rows, list) else [rows],
                       cols, float(log.shift_start_s))
    return tables


#: file name -> (Tables attribute, fixed columns or None for the row's own keys)
CSV_FILES: dict[str, tuple[str, Sequence[str] | None]] = {
    "shift_summary.csv": ("summary", None),
    "tasks.csv": ("tasks", TASK_COLUMNS),
    "vehicles.csv": ("vehicles", VEHICLE_COLUMNS),
    "soc_trace.csv": ("soc", SOC_COLUMNS),
    "charging_events.csv": ("charging_events", CHARGE_COLUMNS),
    "chargers.csv": ("chargers", CHARGER_COLUMNS),
    "conflicts.csv": ("conflicts", CONFLICT_COLUMNS),
    "congestion.csv": ("congestion", CONGESTION_COLUMNS),
    "hourly.csv": ("hourly", HOURLY_COLUMNS),
    "stations.csv": ("stations", STATION_COLUMNS),
}

#: file name -> its time columns (seconds from the shift start) that get a clock twin
CLOCK_COLUMNS: dict[str, tuple[str, ...]] = {
    "tasks.csv": ("created_s", "assigned_s", "started_s", "arrived_pickup_s", "picked_s",
                  "arrived_drop_s", "delivered_s", "due_s"),
    "soc_trace.csv": ("t_s",),
    "charging_events.csv": ("queued_s", "start_s", "end_s"),
    "conflicts.csv": ("t_s",),
    "hourly.csv": ("start_s", "end_s"),
}
