"""Errors raised by the planner. All derive from :class:`PlannerError`."""

from __future__ import annotations

__all__ = [
    "PlannerError",
    "MapFormatError",
    "GridError",
    "ParameterError",
    "NoPathError",
    "PlanningFailed",
    "PlanningInterrupted",
    "ValidationError",
]


class PlannerError(Exception):
    """Base class of every error the planner raises."""


class MapFormatError(PlannerError):
    """A map text is malformed. ``source`` and ``line`` say where (line is 1-based)."""

    def __init__(self, message: str, *, source: str = "<map>", line: int | None = None) -> None:
        self.source = source
        self.line = line
        self.reason = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")


class GridError(PlannerError):
    """A cell is outside the grid or blocked where a free cell is required."""


class ParameterError(PlannerError, ValueError):
    """A planner parameter is outside its documented range."""


class NoPathError(PlannerError):
    """No path exists between ``start`` and ``goal`` (for ``agent`` when given)."""

    def __init__(self, start: tuple[int, int], goal: tuple[int, int], *, agent: object = None,
                 reason: str = "") -> None:
        self.start = start
        self.goal = goal
        self.agent = agent
        who = f"agent {agent}: " if agent is not None else ""
        why = f" ({reason})" if reason else ""
        super().__init__(f"{who}no path from {start} to {goal}{why}")


class PlanningFailed(PlannerError):
    """Prioritized planning could not plan an agent; ``agent`` and ``reason`` say which and why."""

    def __init__(self, agent: object, reason: str) -> None:
        self.agent = agent
        self.reason = reason
        super().__init__(f"agent {agent}: {reason}")


class PlanningInterrupted(PlannerError):
    """The caller's ``should_stop()`` returned True and the planner gave up.

    ``result`` is the best complete result found so far when the planner has one (the
    anytime search :func:`planner.lns.improve` returns its current
    :class:`~planner.lns.LnsResult`), else ``None``. Tables passed in are left as they were.
    """

    def __init__(self, message: str = "planning interrupted by a stop request", *,
                 result: object = None) -> None:
        self.result = result
        super().__init__(message)


class ValidationError(PlannerError):
    """A plan violates a constraint; ``agent`` and ``t`` name the first violation."""

    def __init__(self, message: str, *, agent: object = None, t: int | None = None) -> None:
        self.agent = agent
        self.t = t
        super().__init__(message)
