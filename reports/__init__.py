"""Shift reports: plain event-log records in, KPI tables, CSV files and plots out.

This package imports nothing else of the project: the simulator fills a :class:`RunLog`
and calls :func:`write_report`.
"""

from reports.log import (ChargeRecord, ConflictRecord, RunLog, SocSample, StateSpan,
                         TaskRecord, VehicleRecord, STATES)
from reports.shift import summary_row, task_rows, vehicle_rows, write_report

__all__ = [
    "ChargeRecord", "ConflictRecord", "RunLog", "SocSample", "StateSpan", "STATES",
    "TaskRecord", "VehicleRecord", "summary_row", "task_rows", "vehicle_rows", "write_report",
]
