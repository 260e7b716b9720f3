"""Errors raised by :mod:`networks`. All derive from :class:`NetworksError`.

``agv_des.cli`` catches :class:`NetworksError` and prints it as one line with exit code 2.
"""

from __future__ import annotations

import os

__all__ = [
    "NetworksError",
    "SumoNotFoundError",
    "NetconvertError",
    "NetconvertInterrupted",
    "NetworkMismatchError",
    "EmptyNetworkError",
    "SitesError",
    "VehicleTypeError",
    "IdError",
]


class NetworksError(Exception):
    """Base class of every error this package raises on purpose."""


class SumoNotFoundError(NetworksError):
    """A SUMO binary is missing; the message names the ``eclipse-sumo`` package."""


class NetconvertError(NetworksError):
    """netconvert exited with a non-zero code.

    ``returncode`` is its exit code, ``stderr_tail`` the last lines of its stderr (also in the
    message, joined into one line with `` | ``) and ``command`` the argument list that ran.
    """

    def __init__(self, returncode: int, stderr_tail: str, command: list[str]) -> None:
        self.returncode = returncode
        self.stderr_tail = stderr_tail
        self.command = command
        lines = [ln.strip() for ln in stderr_tail.strip().splitlines() if ln.strip()]
        tail = " | ".join(lines) or "(no output on stderr)"  # one line, for the CLI
        super().__init__(f"netconvert failed with exit code {returncode}: {tail}")


class NetconvertInterrupted(NetconvertError):
    """netconvert was stopped by a termination signal (SIGTERM, SIGHUP) sent to it, as to the
    whole process group: the program should end as that signal says (exit ``128 + signum``),
    not report a failed build. A SIGINT (Ctrl-C) raises :class:`KeyboardInterrupt` instead."""

    def __init__(self, signum: int, command: list[str]) -> None:
        import signal

        self.signum = signum
        self.returncode = -signum
        self.stderr_tail = ""
        self.command = command
        NetworksError.__init__(self, f"netconvert stopped by {signal.Signals(signum).name}")


class NetworkMismatchError(NetworksError):
    """The network netconvert wrote is not the grid's (counts or lengths differ)."""


class EmptyNetworkError(NetworksError):
    """A grid has no free cell, or no two adjacent free cells, so there is nothing to drive on."""


class SitesError(NetworksError):
    """A site (station, charger, depot) is malformed or not on a free cell.

    Prints as ``source: key: message`` when ``source`` is given, e.g.
    ``maps/f.sites.toml: stations.S1: cell (0, 0) is on an obstacle of map f``.
    """

    def __init__(self, message: str, *, key: str | None = None,
                 source: str | os.PathLike[str] | None = None) -> None:
        self.reason = message
        self.key = key
        self.source = os.fspath(source) if source is not None else None
        where = f"{self.source}: " if self.source else ""
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{message}")


class VehicleTypeError(NetworksError, ValueError):
    """An AGV type parameter is out of range; the message names the field."""


class IdError(NetworksError, ValueError):
    """A string is not a node or edge id of this package, or a path is not a chain of moves."""
