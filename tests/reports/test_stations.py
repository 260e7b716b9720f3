"""stations.csv by hand: three AGVs for one station, one waiting on its queue cell, one at a
parking place and then on the queue cell, and a visit still in line at the shift end."""

import math

import pytest

from reports import RunLog, StateSpan
from reports.log import StationVisit
from reports.states import spans_by_agv
from reports.stations import STATION_COLUMNS, station_rows

END = 3600.0


def toy(warmup_h: float = 0.0) -> RunLog:
    log = RunLog(scenario="toy", seed=1, fleet_size=4, shift_hours=1.0, warmup_hours=warmup_h,
                 stations=("S1", "S2", "S3"))
    s = StateSpan
    log.spans = [
        # AGV 1: S1 free when it asks at 100: drives 60 s on to the slot, works 40 s
        s(1, "to_pickup", 100, 160), s(1, "loading", 160, 200), s(1, "to_drop", 200, 400),
        # AGV 2 asks at 120, drives to the queue cell, stands 150-200, gets the slot at 200
        s(2, "to_pickup", 120, 150), s(2, "waiting_queue", 150, 200),
        s(2, "to_pickup", 200, 210), s(2, "loading", 210, 250), s(2, "to_drop", 250, 400),
        # AGV 3 asks at 130: stands at a parking place 170-205, moves up to the queue cell
        # (205-215), stands there to 250, gets the slot at 250
        s(3, "to_pickup", 130, 170), s(3, "waiting_station", 170, 205),
        s(3, "to_pickup", 205, 215), s(3, "waiting_queue", 215, 250),
        s(3, "to_pickup", 250, 258), s(3, "loading", 258, 300), s(3, "to_drop", 300, 400),
        # AGV 4 waits for S2 on its queue cell until the shift ends (no slot), and earlier
        # waited on a charger's queue cell (a charger visit: not a station's line)
        s(4, "waiting_charger", 1000, 1100), s(4, "to_pickup", 3500, 3550),
        s(4, "waiting_queue", 3550, END),
    ]
    v = StationVisit
    log.station_visits = [
        v("S1", "station", 1, 100, 100, 160, 200), v("S1", "station", 2, 120, 200, 210, 250),
        v("S1", "station", 3, 130, 250, 258, 300), v("C1", "charger", 4, 900, 1100, 1110, 2000),
        v("S2", "station", 4, 3500, None, None, None),
    ]
    return log


def test_station_rows_count_the_time_standing_in_line_not_the_drive_there():
    rows = {r["station"]: r for r in station_rows(toy())}
    assert list(rows) == ["S1", "S2", "S3"]
    s1 = rows["S1"]
    assert s1["visits"] == 3
    assert s1["utilisation_pct"] == pytest.approx(100 * (40 + 40 + 42) / END)
    # standing: AGV 1 0 s, AGV 2 50 s, AGV 3 35 + 35 s (the move up is not standing)
    assert s1["queue_wait_mean_s"] == pytest.approx((0 + 50 + 70) / 3)
    assert s1["queue_mean"] == pytest.approx((50 + 70) / END)
    assert s1["queue_max"] == 2                       # AGVs 2 and 3 both stand 170-200
    # asking to grant, driving included
    assert s1["line_wait_mean_s"] == pytest.approx((0 + 80 + 120) / 3)
    s2 = rows["S2"]
    assert s2["visits"] == 0 and s2["queue_max"] == 1
    assert s2["queue_mean"] == pytest.approx(50 / END)
    assert math.isnan(s2["queue_wait_mean_s"])        # no visit got its slot
    assert rows["S3"]["queue_max"] == 0 and rows["S3"]["queue_mean"] == 0
    assert set(STATION_COLUMNS) == set(s1)
    log = toy()
    assert station_rows(log, spans_by_agv(log)) == station_rows(log)   # as build_tables calls it


def test_station_rows_clip_to_the_measured_period():
    rows = {r["station"]: r for r in station_rows(toy(warmup_h=210 / 3600))}
    s1 = rows["S1"]
    assert s1["visits"] == 2                          # the arrivals at 210 and 258 s
    # only AGV 3's standing after 210 s counts in the line's length: 215-250
    assert s1["queue_mean"] == pytest.approx(35 / (END - 210))
    assert s1["queue_max"] == 1
    assert math.isnan(s1["queue_wait_mean_s"])        # every visit asked before 210 s
