"""Shift reports: plain event-log records in, KPI tables, CSV files and plots out.

This package imports nothing else of the project: the simulator fills a :class:`RunLog`
and calls :func:`write_report`. ``reports/README.md`` describes every file and column.
"""

from reports.errors import ReportsError, ReportError
from reports.log import (ChargeRecord, ConflictRecord, RunLog, SocSample, StateSpan,
                         TaskRecord, VehicleRecord, STATES)
from reports.report import PLOT_FILES, prepare_report, write_report
from reports.shift import (CSV_FILES, WALL_COLUMNS, build_tables, summary_row, task_rows,
                           vehicle_rows)
from reports.states import CATEGORIES

__all__ = [
    "CATEGORIES", "CSV_FILES", "ChargeRecord", "ConflictRecord", "ReportsError", "PLOT_FILES",
    "ReportError", "RunLog", "SocSample", "StateSpan", "STATES", "TaskRecord", "VehicleRecord",
    "WALL_COLUMNS", "build_tables", "prepare_report", "summary_row", "task_rows", "vehicle_rows",
    "write_report",
]
