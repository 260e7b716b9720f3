"""Errors of the simulator package. All derive from :class:`AgvDesError`."""

from __future__ import annotations

import os

__all__ = ["AgvDesError", "RunStopped", "ScenarioError", "SimulationError", "UsageError"]


class AgvDesError(Exception):
    """Base class of every error this package raises on purpose."""


class UsageError(AgvDesError):
    """A command-line value is malformed (the message names the option)."""


class ScenarioError(AgvDesError):
    """A scenario file is invalid.

    Prints as ``path:line: key: message`` (line and key omitted when unknown), e.g.
    ``scenarios/x.toml:12: fleet.count: expected a positive integer, got -3``.
    """

    def __init__(self, path: str | os.PathLike[str], message: str, *, key: str | None = None,
                 line: int | None = None) -> None:
        self.path = os.fspath(path)
        self.key = key
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        what = f"{key}: " if key else ""
        super().__init__(f"{where}: {what}{message}")


class SimulationError(AgvDesError):
    """The simulation could not continue (SUMO failed, a process raised)."""


class RunStopped(AgvDesError):
    """A stop request (a signal) ended a long step of the run, e.g. SUMO catching up a long
    idle stretch; the run ends with its partial report."""
