"""Files for spreadsheets: whole numbers as integers, clock-time columns from ``[shift] start``,
the conflicts' ``detail`` spelled out, one name per quantity."""

import csv

from reports import ConflictRecord, RunLog, TaskRecord, build_tables
from reports.files import fmt, write_csv
from reports.shift import CLOCK_COLUMNS, CSV_FILES, clock_time
from reports.traffic import conflict_rows


def test_whole_numbers_are_integers_and_other_floats_keep_4_decimals():
    assert fmt(1980.0) == "1980" and fmt(1980) == "1980" and fmt(-3.0) == "-3"
    assert fmt(0.0) == fmt(-0.0) == "0"
    assert fmt(12.5) == "12.5000" and fmt(-0.00001) == "0.0000" and fmt(0.99999999) == "1.0000"
    assert fmt(2.0 ** 60) == f"{2.0 ** 60:.4f}"  # beyond 2**53 a float is not an exact integer
    assert fmt(float("nan")) == "" and fmt(None) == "" and fmt(True) == "true"
    assert fmt(float("inf")) == "inf"


def _log(start_s=None) -> RunLog:
    log = RunLog(scenario="toy", seed=1, fleet_size=1, shift_hours=20.0, shift_start_s=start_s)
    log.tasks = [TaskRecord(1, "A", "B", created_s=1980.0, assigned_s=2000.5, started_s=2000.5,
                            delivered_s=2100.0,
                            agv=1, due_s=80000.0),
                 TaskRecord(2, "A", "B", created_s=3000.0)]
    log.conflicts = [ConflictRecord(1980.0, "wait", 1, 3.2, "rank 2/3"),
                     ConflictRecord(2000.0, "plan_failed", 1, 5.0, "no route (1, 1) -> (2, 2)")]
    return log


def test_clock_columns_follow_each_time_column_when_the_shift_has_a_start(tmp_path):
    tables = build_tables(_log(start_s=22 * 3600.0))  # 22:00
    cols = tables.columns("tasks.csv")
    assert cols[cols.index("created_s") + 1] == "created_clock"
    assert cols[cols.index("due_s") + 1] == "due_clock"
    t1, t2 = tables.tasks
    assert (t1["created_clock"], t1["assigned_clock"], t1["delivered_clock"]) == \
        ("22:33:00", "22:33:20", "22:35:00")
    assert t1["due_clock"] == "+1d 20:13:20"
    assert t2["delivered_clock"] is None  # not delivered: empty
    assert tables.hourly[3]["start_clock"] == "+1d 01:00:00"
    assert tables.conflicts[0]["t_clock"] == "22:33:00"
    for name in CLOCK_COLUMNS:
        for c in CLOCK_COLUMNS[name]:
            assert c in CSV_FILES[name][1], (name, c)
    path = write_csv(tmp_path / "tasks.csv", tables.tasks, columns=cols)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["created_s"] == "1980" and rows[0]["created_clock"] == "22:33:00"
    assert rows[1]["delivered_clock"] == ""


def test_no_start_no_clock_columns():
    tables = build_tables(_log())
    assert tables.columns("tasks.csv") == CSV_FILES["tasks.csv"][1]
    assert "created_clock" not in tables.tasks[0]


def test_clock_time():
    assert clock_time(0.0, 6 * 3600.0) == "06:00:00"
    assert clock_time(59.9, 0.0) == "00:00:59"
    assert clock_time(49 * 3600.0, 0.0) == "+2d 01:00:00"
    assert clock_time(None, 0.0) is None


def test_the_wait_detail_says_what_the_rank_is():
    rows = conflict_rows(_log())
    assert rows[0]["detail"] == "planned 2nd of 3 in its batch"
    assert rows[1]["detail"] == "no route (1, 1) -> (2, 2)"  # other kinds untouched


def test_the_summary_names_the_warm_up_as_the_scenario_key():
    summary = build_tables(_log()).summary
    assert "warmup_h" in summary and "warmup_hours" not in summary
    assert "wh_per_task" in summary and "energy_per_task_wh" not in summary
