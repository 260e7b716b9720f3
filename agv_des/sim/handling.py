"""Handling times at the stations: loading at the pickup, unloading at the drop.

A station's time is its own (``[stations.<name>]`` in the scenario) or ``[tasks]``'s
``load_s`` / ``unload_s``: a number, or a triangular ``{low, mode, high}`` drawn afresh for
every visit (:class:`agv_des.config.specs.Triangular`, AnyLogic's ``triangular(min, mode,
max)``). Real hand-overs spread: a worker is at the other end of the line, a machine finishes
its cycle, a label is scanned twice. With the same mean, the spread lengthens the lines at
busy stations (the Pollaczek-Khinchine factor (1 + cv^2) / 2 of an M/G/1 queue), which a
fixed time hides.

Each (station, load or unload) draws from a random stream of its own, taken in the order of
the visits there, at the moment the work starts: the k-th load at a station takes the same
time whatever the fleet size or the policy (common random numbers for sweeps). Fixed times
draw nothing, so a scenario without triangular times keeps every other stream, and its
results, as they were.

The dispatcher's energy estimate (:func:`agv_des.sim.dispatch.affordable`) counts the means.
"""

from __future__ import annotations

import numpy as np

from agv_des.config.specs import Triangular, mean_s

__all__ = ["Handling", "KINDS"]

#: the two kinds of handling, as ``Scenario.handling_s`` names them
KINDS = ("load", "unload")


class Handling:
    """The handling times of one shift: :meth:`draw` for a visit, :meth:`mean` for plans."""

    def __init__(self, scenario, seq: np.random.SeedSequence) -> None:
        names = list(scenario.stations)
        children = seq.spawn(len(KINDS) * len(names))
        self._time: dict[tuple[str, str], float | Triangular] = {}
        self._mean: dict[tuple[str, str], float] = {}
        self._rng: dict[tuple[str, str], np.random.Generator] = {}
        for i, name in enumerate(names):
            for j, kind in enumerate(KINDS):
                key = (name, kind)
                t = scenario.handling_s(name, kind)
                self._time[key] = t
                self._mean[key] = mean_s(t)
                if isinstance(t, Triangular):
                    self._rng[key] = np.random.default_rng(children[len(KINDS) * i + j])

    def draw(self, station: str, kind: str) -> float:
        """The time of the visit that starts its work at ``station`` now (s)."""
        t = self._time[(station, kind)]
        if not isinstance(t, Triangular):
            return float(t)
        if t.high <= t.low:  # (numpy refuses a triangle without width)
            return float(t.low)
        return float(self._rng[(station, kind)].triangular(t.low, t.mode, t.high))

    def mean(self, station: str, kind: str) -> float:
        """The mean time at ``station`` (s): what plans and energy estimates count."""
        return self._mean[(station, kind)]
