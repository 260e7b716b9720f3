"""A stop request: the flag a signal handler sets and every long loop of a run looks at."""

from __future__ import annotations

__all__ = ["StopRequest"]


class StopRequest:
    """A flag a signal handler sets (the CLI installs the handlers); the run then stops at
    the next event and writes its partial report. Usable as the handler itself.

    Examples
    --------
    >>> import signal
    >>> stop = StopRequest()
    >>> previous = signal.signal(signal.SIGTERM, stop)   # then run_shift(..., stop=stop)
    >>> stop(signal.SIGTERM)                              # what the signal does
    >>> stop.signum == signal.SIGTERM
    True
    >>> _ = signal.signal(signal.SIGTERM, previous)
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum: int, frame: object = None) -> None:
        self.signum = signum
