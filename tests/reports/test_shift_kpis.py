"""KPI arithmetic on a hand-made two-AGV log with answers worked out by hand."""

import csv

import pytest

from reports import RunLog, StateSpan, TaskRecord, VehicleRecord, summary_row, vehicle_rows, write_report
from reports.log import SocSample


def _log():
    log = RunLog(scenario="toy", seed=1, fleet_size=2, shift_hours=1.0)
    log.tasks = [
        TaskRecord(1, "S1", "S2", created_s=0, assigned_s=0, picked_s=100, delivered_s=300, agv=1),
        TaskRecord(2, "S2", "S1", created_s=600, assigned_s=610, picked_s=700, delivered_s=1000, agv=2),
        TaskRecord(3, "S1", "S2", created_s=3000, agv=None),
    ]
    log.spans = [StateSpan(1, "to_pickup", 0, 60), StateSpan(1, "loading", 60, 100),
                 StateSpan(1, "to_drop", 100, 260), StateSpan(1, "unloading", 260, 300),
                 StateSpan(1, "idle", 300, 3600),
                 StateSpan(2, "idle", 0, 610), StateSpan(2, "to_pickup", 610, 700),
                 StateSpan(2, "to_drop", 700, 1000), StateSpan(2, "charging", 1000, 3600)]
    log.vehicles = [VehicleRecord(1, "D1", 80, 70, 10, 0, 120, 80, 1),
                    VehicleRecord(2, "D2", 50, 90, 15, 55, 200, 150, 1)]
    log.soc_samples = [SocSample(0, 1, 80), SocSample(0, 2, 50), SocSample(1000, 2, 31.5)]
    return log


def test_summary_by_hand():
    row = summary_row(_log())
    assert row["tasks_arrived"] == 3 and row["tasks_completed"] == 2 and row["tasks_open_at_end"] == 1
    assert row["throughput_per_hour"] == 2
    assert row["lead_time_mean_s"] == pytest.approx(350)   # (300 + 400) / 2
    assert row["lead_time_p95_s"] == pytest.approx(395)    # 300 + 0.95 * 100
    assert row["distance_m"] == 320 and row["energy_consumed_wh"] == 25
    assert row["min_soc_pct"] == 31.5


def test_vehicle_state_seconds_and_utilisation():
    rows = {r["agv"]: r for r in vehicle_rows(_log())}
    assert rows[1]["to_pickup_s"] == 60 and rows[1]["idle_s"] == 3300
    assert rows[1]["utilisation_pct"] == pytest.approx(100 * 300 / 3600)
    assert rows[2]["utilisation_pct"] == pytest.approx(100 * 390 / 3600)
    for r in rows.values():
        assert sum(v for k, v in r.items() if k.endswith("_s")) == pytest.approx(3600)


def test_written_files_are_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_report(_log(), a)
    write_report(_log(), b)
    for name in ("shift_summary.csv", "tasks.csv", "vehicles.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    rows = list(csv.DictReader(open(a / "tasks.csv")))
    assert rows[2]["delivered_s"] == "" and rows[0]["lead_time_s"] == "300.0000"
    assert not list(a.glob(".tmp-*"))
