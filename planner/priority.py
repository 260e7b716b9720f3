"""Priority orders for prioritized planning (Section 2.2 of the seed paper).

* ``"battery"``: the paper's rule. The AGV with the least remaining battery plans first, so
  it gets the shortest, undisturbed path; ties are broken by the smaller AGV id. The paper's
  examples: batteries 35/50/28/47 % for AGVs 1-4 give 3 > 1 > 4 > 2, and 41/45/25/30 % give
  3 > 4 > 1 > 2.
* ``"given"``: the order of the input sequence.
* ``"distance"``: the agent with the shortest shortest-path (free-space step distance,
  ignoring the other agents) plans first, ties by id. Short trips end soon and park out of
  the way; planned first, they also cost the long trips the fewest detours. On the MovingAI
  benchmark this order gives 0.3-3 % above the lower bound where longest-first gives 10-30 %.

``urgent`` is the explicit override of Section 4.2 (a material shortage gives AGV 1 the top
priority): the listed ids come first, in the listed order, then everyone else by the rule.
"""

from __future__ import annotations

import math
from typing import Callable, Hashable, Iterable, Mapping, Sequence

from planner.errors import ParameterError

__all__ = ["PRIORITIES", "battery_order", "distance_order", "priority_order"]

#: The priority rules :func:`priority_order` understands.
PRIORITIES: tuple[str, ...] = ("battery", "given", "distance")


def battery_order(batteries: Mapping[int, float]) -> list[int]:
    """Ids sorted by remaining battery, lowest first; ties by id."""
    for agent, level in batteries.items():
        if level is None or not isinstance(level, (int, float)) or not math.isfinite(level):
            raise ParameterError(f"agent {agent}: battery: expected a finite number, got {level!r}")
    return sorted(batteries, key=lambda a: (float(batteries[a]), a))


def distance_order(distances: Mapping[int, float]) -> list[int]:
    """Ids sorted by shortest-path distance, shortest first; ties by id."""
    return sorted(distances, key=lambda a: (float(distances[a]), a))


def priority_order(ids: Sequence[int], rule: str, *, battery: Callable[[int], float | None] | None = None,
                   distance: Callable[[int], float] | None = None,
                   urgent: Iterable[Hashable] = ()) -> list[int]:
    """The planning order of ``ids`` (highest priority first) under ``rule``.

    ``battery(id)`` and ``distance(id)`` supply the keys of the ``"battery"`` and
    ``"distance"`` rules. ``urgent`` ids are moved to the front in their given order.
    """
    if rule not in PRIORITIES:
        raise ParameterError(f"priority: expected one of {', '.join(PRIORITIES)}, got {rule!r}")
    if len(set(ids)) != len(ids):
        raise ParameterError("agent ids must be unique")
    urgent = list(urgent)
    known = set(ids)
    for u in urgent:
        if u not in known:
            raise ParameterError(f"urgent: agent {u!r} is not among the agents being planned")
    if len(set(urgent)) != len(urgent):
        raise ParameterError(f"urgent: an agent is listed twice in {tuple(urgent)!r}")
    rest = [a for a in ids if a not in set(urgent)]
    if rule == "battery":
        if battery is None:
            raise ParameterError("priority 'battery' needs the agents' battery levels")
        rest = battery_order({a: battery(a) for a in rest})
    elif rule == "distance":
        if distance is None:
            raise ParameterError("priority 'distance' needs the agents' distances")
        rest = distance_order({a: distance(a) for a in rest})
    return urgent + rest
