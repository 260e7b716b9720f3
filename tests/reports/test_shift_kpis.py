"""KPI arithmetic on a hand-made two-AGV log of 1.5 h, with the answers worked out by hand.

AGV 1 does task 1 (0-300 s, a 16 s planned wait while loaded) and task 5 (3700-3940 s);
AGV 2 does task 2 (600-1020 s, one failed plan retried after 10 s), then queues 100 s for
charger C1 and charges from 1250 s to the shift end. Task 3 is open past its due time, task 4
open with its due time after the shift end.
"""

import csv
import math
import os

import pytest

from reports import (CATEGORIES, ChargeRecord, ConflictRecord, ReportError, RunLog, SocSample,
                     StateSpan, TaskRecord, VehicleRecord, build_tables, summary_row, vehicle_rows,
                     write_report)
from reports.shift import CSV_FILES

END = 5400.0
CHARGERS = {"C1": [(5, 0), (6, 0)], "C2": [(9, 9)]}


def toy() -> RunLog:
    log = RunLog(scenario="toy", seed=1, fleet_size=2, shift_hours=1.5, version="9.9",
                 scenario_hash="abc")
    log.tasks = [
        TaskRecord(1, "S1", "S2", created_s=0, assigned_s=0, started_s=0, arrived_pickup_s=60,
                   picked_s=100, arrived_drop_s=260, delivered_s=300, agv=1, due_s=900),
        TaskRecord(2, "S2", "S1", created_s=590, assigned_s=600, started_s=600,
                   arrived_pickup_s=700, picked_s=720, arrived_drop_s=1000, delivered_s=1020,
                   agv=2, due_s=1000),
        TaskRecord(3, "S1", "S2", created_s=3000, due_s=3300),
        TaskRecord(4, "S1", "S2", created_s=5000, due_s=6000),
        TaskRecord(5, "S2", "S1", created_s=3650, assigned_s=3700, started_s=3700,
                   arrived_pickup_s=3760, picked_s=3800, arrived_drop_s=3900, delivered_s=3940,
                   agv=1, due_s=4550),
    ]
    s = StateSpan
    log.spans = [s(1, "to_pickup", 0, 60), s(1, "loading", 60, 100), s(1, "to_drop", 100, 260),
                 s(1, "unloading", 260, 300), s(1, "idle", 300, 3700),
                 s(1, "to_pickup", 3700, 3760), s(1, "loading", 3760, 3800),
                 s(1, "to_drop", 3800, 3900), s(1, "unloading", 3900, 3940),
                 s(1, "idle", 3940, END),
                 s(2, "idle", 0, 600), s(2, "to_pickup", 600, 620),
                 s(2, "waiting_traffic", 620, 630), s(2, "to_pickup", 630, 700),
                 s(2, "loading", 700, 720), s(2, "to_drop", 720, 1000),
                 s(2, "unloading", 1000, 1020), s(2, "to_charger", 1020, 1100),
                 s(2, "waiting_charger", 1100, 1200), s(2, "to_charger", 1200, 1250),
                 s(2, "charging", 1250, END)]
    log.conflicts = [ConflictRecord(100, "wait", 1, 16.0, "rank 2/2"),
                     ConflictRecord(620, "plan_failed", 2, 10.0, "no route"),
                     ConflictRecord(2000, "deadlock", None, 0.0, "AGVs 1, 2")]
    log.charges = [ChargeRecord(2, "C1", 1, queued_s=1020, start_s=1250, end_s=END,
                                soc_in_pct=30, soc_out_pct=70, wh=55)]
    log.vehicles = [VehicleRecord(1, "D1", 80, 70, 10, 0, 120, 80, 2),
                    VehicleRecord(2, "D2", 50, 70, 15, 55, 200, 150, 1)]
    log.soc_samples = [SocSample(0, 1, 80), SocSample(0, 2, 50),
                       SocSample(3600, 1, 72, 8, 0), SocSample(3600, 2, 60, 12, 30)]
    log.routes = {1: [[(0, 0), (1, 0), (1, 0), (2, 0)], [(2, 0), (2, 1)]], 2: [[(0, 1), (1, 1)]]}
    log.cell_visits = {(0, 0): 1, (1, 0): 2, (2, 0): 2, (2, 1): 1, (0, 1): 1, (1, 1): 1}
    return log


def test_summary_by_hand():
    row = summary_row(toy(), chargers=CHARGERS)
    assert (row["tasks_arrived"], row["tasks_completed"], row["tasks_open_at_end"]) == (5, 3, 2)
    assert row["throughput_per_hour"] == pytest.approx(2.0)          # 3 tasks / 1.5 h
    assert row["lead_time_mean_s"] == pytest.approx(340)             # (300 + 430 + 290) / 3
    assert row["lead_time_p50_s"] == pytest.approx(300)
    assert row["lead_time_p95_s"] == pytest.approx(300 + 0.9 * 130)  # between 300 and 430
    assert row["lead_time_max_s"] == pytest.approx(430)
    assert row["queue_wait_mean_s"] == pytest.approx(20)             # 0, 10, 50
    assert row["approach_mean_s"] == pytest.approx(220 / 3)          # 60, 100, 60
    assert row["transport_mean_s"] == pytest.approx(180)             # 160, 280, 100
    # tasks 1 and 5 on time; 2 delivered late; 3 open past due; 4 not judged
    assert (row["tasks_on_time"], row["tasks_late"], row["on_time_pct"]) == (2, 2, 50.0)
    assert row["utilisation_pct"] == pytest.approx((10.0 + 100 * 420 / END) / 2)
    assert row["charging_pct"] == pytest.approx(100 * 4150 / (2 * END))
    assert sum(row[f"{c}_pct"] for c in CATEGORIES) == pytest.approx(100)
    assert row["wh_per_task"] == pytest.approx(25 / 3)
    assert row["distance_loaded_m"] == 230 and row["distance_empty_m"] == 90
    assert row["charger_occupancy_pct"] == pytest.approx(100 * 4150 / (3 * END))
    assert row["charge_queue_wait_mean_s"] == pytest.approx(100)
    assert (row["waits"], row["wait_s"], row["plans_failed"], row["plan_retry_s"]) == (1, 16, 1, 10)
    assert (row["deadlocks"], row["watchdogs"], row["conflicts_other"]) == (1, 0, 0)
    assert row["throughput_peak_per_hour"] == 2                      # hour 1 is only half long
    assert row["version"] == "9.9" and row["scenario_hash"] == "abc"


def test_a_task_kept_for_an_agv_still_busy_counts_its_time_once():
    """Task 5 kept for AGV 1 at 200 s, while it still carries task 1 (delivered at 300 s;
    the dispatcher's look-ahead): AGV 1 has a task from 0 to 3940 s, counted once, not
    0-300 s plus 200-3940 s."""
    log = toy()
    log.tasks[4].assigned_s = 200
    rows = {r["agv"]: r for r in vehicle_rows(log)}
    assert rows[1]["utilisation_pct"] == pytest.approx(100 * 3940 / END)


def test_a_kept_task_waits_for_its_agv_in_the_queue_wait_not_in_the_approach():
    """Task 5 (created 3650 s) kept at 3660 s for an AGV that starts on it at 3700 s, once
    free, and reaches the pickup at 3760 s: queue wait 50 s (10 open, 40 kept), approach
    60 s, the empty drive alone; the parts still add up to the lead time."""
    log = toy()
    log.tasks[4].assigned_s = 3660
    t = {r["id"]: r for r in build_tables(log, chargers=CHARGERS).tasks}[5]
    assert (t["queue_wait_s"], t["kept_s"], t["approach_s"]) == (50, 40, 60)
    parts = ("queue_wait_s", "approach_s", "loading_s", "transport_s", "unloading_s")
    assert sum(t[k] for k in parts) == t["lead_time_s"] == 290
    assert {r["id"]: r for r in build_tables(toy(), chargers=CHARGERS).tasks}[5]["kept_s"] == 0


def test_vehicle_categories_by_hand():
    rows = {r["agv"]: r for r in vehicle_rows(toy())}
    a1, a2 = rows[1], rows[2]
    # the 16 s wait moves from travel loaded (to_drop) to waiting for traffic
    assert (a1["travel_loaded_s"], a1["waiting_traffic_s"], a1["planned_wait_s"]) == (244, 16, 16)
    assert (a1["travel_empty_s"], a1["loading_s"], a1["idle_s"]) == (120, 80, 4860)
    assert a1["utilisation_pct"] == pytest.approx(100 * 540 / END)
    assert (a2["travel_empty_s"], a2["waiting_traffic_s"], a2["plan_retry_s"]) == (90, 10, 10)
    assert (a2["to_charger_s"], a2["waiting_charger_s"], a2["charging_s"]) == (130, 100, 4150)
    assert a2["utilisation_pct"] == pytest.approx(100 * 420 / END)
    for r in rows.values():
        assert sum(r[f"{c}_s"] for c in CATEGORIES) == pytest.approx(END)
        assert sum(r[f"{c}_pct"] for c in CATEGORIES) == pytest.approx(100)
    assert (a1["wh_per_task"], a1["distance_empty_m"], a1["soc_min_pct"]) == (5, 40, 70)
    assert (a2["charge_sessions"], a1["charge_sessions"]) == (1, 0)


def test_a_wait_is_capped_by_what_is_left_of_its_span():
    log = toy()
    log.conflicts = [ConflictRecord(3850, "wait", 1, 500.0)]  # to_drop 3800-3900: 50 s left
    row = {r["agv"]: r for r in vehicle_rows(log)}[1]
    assert row["planned_wait_s"] == 50 and row["travel_loaded_s"] == 160 + 50


def test_tables_by_hand():
    t = build_tables(toy(), chargers=CHARGERS)
    tasks = {r["id"]: r for r in t.tasks}
    assert tasks[2]["on_time"] is False and tasks[2]["lateness_s"] == 20
    assert tasks[3]["on_time"] is False and tasks[4]["on_time"] is None
    assert (tasks[2]["queue_wait_s"], tasks[2]["approach_s"], tasks[2]["transport_s"]) == (10, 100, 280)
    (ev,) = t.charging_events
    assert (ev["queue_wait_s"], ev["charge_s"], ev["cut_by_shift_end"]) == (100, 4150, True)
    c1, c2 = t.chargers
    assert (c1["charger"], c1["points"], c1["sessions"], c1["wh_delivered"]) == ("C1", 2, 1, 55)
    assert c1["occupancy_pct"] == pytest.approx(100 * 4150 / (2 * END))
    assert (c2["charger"], c2["sessions"], c2["occupancy_pct"]) == ("C2", 0, 0)
    assert math.isnan(c2["queue_wait_mean_s"])
    h0, h1 = t.hourly
    assert (h0["tasks_created"], h0["tasks_completed"], h1["tasks_created"], h1["tasks_completed"]) == (3, 2, 2, 1)
    assert h0["lead_time_p50_s"] == pytest.approx(365) and h1["end_s"] == END
    assert h1["throughput_per_hour"] == pytest.approx(2.0)
    assert (h0["energy_consumed_wh"], h0["energy_charged_wh"]) == (20, 30)
    assert (h1["energy_consumed_wh"], h1["energy_charged_wh"]) == (5, 25)  # to the totals
    # the backlog: task 3 (3000 s) is never served; task 5 (3650-3940 s) and task 4 (5000 s)
    assert (h0["open_at_end"], h0["open_max"], h0["waiting_at_end"]) == (1, 1, 1)
    assert (h1["open_at_end"], h1["open_max"], h1["waiting_at_end"]) == (2, 2, 2)
    assert [r["t_s"] for r in t.soc if r["agv"] == 1] == [0, 3600, END]    # closed at the end
    assert t.congestion[0] == {"x_cell": 1, "y_cell": 0, "visits": 2, "wait_steps": 1}
    assert [r["kind"] for r in t.conflicts] == ["wait", "plan_failed", "deadlock"]


def test_unknown_state_is_an_error():
    log = toy()
    log.spans.append(StateSpan(1, "dancing", 0, 1))
    with pytest.raises(ReportError, match="dancing"):
        vehicle_rows(log)


def test_written_files_are_deterministic_and_complete(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    pa = write_report(toy(), a, chargers=CHARGERS, plots=False)
    write_report(toy(), b, chargers=CHARGERS, plots=False)
    for name in CSV_FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes()
    others = [f for f in CSV_FILES if f != "shift_summary.csv"]
    assert [p.rsplit("/", 1)[1] for p in pa] == [*others, "report.html", "shift_summary.csv"]
    with open(a / "tasks.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[2]["delivered_s"] == "" and rows[0]["lead_time_s"] == "300"
    assert rows[0]["on_time"] == "true" and rows[3]["on_time"] == ""
    assert not list(a.glob(".tmp-*"))
    umask = os.umask(0o022)
    os.umask(umask)
    assert (a / "tasks.csv").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_bad_site_arguments_are_errors(tmp_path):
    with pytest.raises(ReportError, match="blocked"):
        write_report(toy(), tmp_path, blocked=[1, 2, 3])
    with pytest.raises(ReportError, match="stations"):
        write_report(toy(), tmp_path, stations={"S1": (1, 2, 3)})


@pytest.mark.filterwarnings("error")
def test_an_empty_shift_still_writes_every_file(tmp_path):
    import numpy as np

    from reports import PLOT_FILES

    log = RunLog(scenario="empty", seed=0, fleet_size=0, shift_hours=0.5)
    paths = write_report(log, tmp_path, blocked=np.zeros((5, 6), bool), stations={"S1": (1, 1)},
                         chargers={"C1": (2, 2)}, depots={})
    others = [f for f in CSV_FILES if f != "shift_summary.csv"]
    assert [p.rsplit("/", 1)[1] for p in paths] == [*others, *PLOT_FILES, "report.html",
                                                    "shift_summary.csv"]
    with open(tmp_path / "chargers.csv", newline="") as fh:
        (row,) = csv.DictReader(fh)
    assert (row["points"], row["sessions"], row["charge_s"]) == ("1", "0", "0")


def test_the_hourly_backlog_peaks_between_the_hour_ends():
    """reports.hourly: three tasks arrive within 200 s and are delivered some 15 minutes
    later, so the first hour's most open (3) is seen between its ends (0 open at each);
    a task given to an AGV but not delivered is open and not waiting; an abandoned one is
    never open."""
    from reports.hourly import hourly_rows

    log = RunLog(scenario="toy", seed=1, fleet_size=2, shift_hours=2.0, version="9.9",
                 scenario_hash="abc")
    log.tasks = [TaskRecord(i, "S1", "S2", created_s=c, assigned_s=c + 50, delivered_s=c + 900)
                 for i, c in enumerate((100.0, 200.0, 300.0), start=1)]
    log.tasks += [TaskRecord(4, "S1", "S2", created_s=500.0, failed="no route"),
                  TaskRecord(5, "S1", "S2", created_s=4000.0, assigned_s=4100.0),
                  TaskRecord(6, "S1", "S2", created_s=7000.0)]
    h0, h1 = hourly_rows(log, {})
    assert (h0["open_at_end"], h0["open_max"], h0["waiting_at_end"]) == (0, 3, 0)
    assert (h1["open_at_end"], h1["open_max"], h1["waiting_at_end"]) == (2, 2, 1)


def test_a_task_on_an_hour_boundary_counts_in_the_next_hour_in_every_column():
    """reports.hourly: a task created, or delivered, exactly at 3600 s belongs to hour 1 in
    ``tasks_created`` / ``tasks_completed`` and so in the backlog too: each hour's open
    tasks at its end = those at the last hour's end + created - completed, and the hour's
    most open is never below its end count (a review found hour 0 with 4 open at its end
    and at most 2 open: two tasks made at 3600 s counted there)."""
    from reports.hourly import hourly_rows

    log = RunLog(scenario="toy", seed=1, fleet_size=1, shift_hours=2.0, version="9.9",
                 scenario_hash="abc")
    log.tasks = [TaskRecord(1, "S1", "S2", created_s=0.0, assigned_s=0.0, delivered_s=3600.0),
                 TaskRecord(2, "S1", "S2", created_s=3598.0, assigned_s=3599.0),
                 TaskRecord(3, "S1", "S2", created_s=3600.0),
                 TaskRecord(4, "S1", "S2", created_s=3600.0),
                 TaskRecord(5, "S1", "S2", created_s=7200.0)]   # at the shift's end
    h0, h1 = hourly_rows(log, {})
    assert (h0["tasks_created"], h0["tasks_completed"]) == (2, 0)
    assert (h0["open_at_end"], h0["open_max"], h0["waiting_at_end"]) == (2, 2, 0)
    assert (h1["tasks_created"], h1["tasks_completed"]) == (3, 1)
    assert (h1["open_at_end"], h1["open_max"], h1["waiting_at_end"]) == (4, 4, 3)
    for before, row in ((0, h0), (h0["open_at_end"], h1)):
        assert row["open_at_end"] == before + row["tasks_created"] - row["tasks_completed"]
        assert row["open_max"] >= row["open_at_end"]
