"""Errors of the reports package; :class:`Error` is the base."""

__all__ = ["Error", "ReportError"]


class Error(Exception):
    """Base class of the errors this package raises."""


class ReportError(Error):
    """A report could not be computed or written."""
