"""Errors of the reports package; :class:`ReportsError` is the base."""

__all__ = ["ReportsError", "ReportError"]


class ReportsError(Exception):
    """Base class of the errors this package raises."""


class ReportError(ReportsError):
    """A report could not be computed or written."""
