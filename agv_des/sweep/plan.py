"""A sweep's plan: the command-line values and every (fleet size, parameter values, seed) run.

:func:`plan_sweep` builds and validates one scenario per (fleet size, parameter values) with
:meth:`Scenario.with_overrides` before anything runs, so a fleet beyond the depots or an
unknown ``--param`` key fails at once with the scenario's own message. Seeds are common
random numbers: the task stream depends only on the seed and the flows, so every fleet size
of a seed serves the same tasks.

Run ids are ``<fleet>-<params>-<seed>``: ``8-base-0`` without ``--param``,
``8-policy.charge_below_pct=20-0`` with one. Order of ``sweep.csv``: parameter values (the
cartesian product of the ``--param`` values, in command-line order), then fleet size, then
seed.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from agv_des.errors import UsageError
from agv_des.version import package_version

__all__ = ["Params", "RunSpec", "SweepPlan", "default_workers", "parse_fleet",
           "parse_param_values", "plan_sweep"]

#: Keys a ``--param`` may not set: the sweep's own axes.
_AXES = {"fleet.count": "--fleet", "scenario.seed": "--seeds"}

Params = tuple[tuple[str, str], ...]


# ----------------------------------------------------------------------------------------
# command-line values
# ----------------------------------------------------------------------------------------
def parse_fleet(text: str) -> tuple[int, ...]:
    """``"A:B[:STEP]"`` (inclusive) or ``"N"`` -> fleet sizes: ``"4:20:4"`` -> 4, 8, ..., 20."""
    parts = text.strip().split(":")
    try:
        if not 1 <= len(parts) <= 3:
            raise ValueError
        nums = [int(p) for p in parts]
    except ValueError:
        nums = []
    if len(nums) == 1:
        nums = [nums[0], nums[0], 1]
    elif len(nums) == 2:
        nums.append(1)
    if not nums or nums[0] < 1 or nums[1] < nums[0] or nums[2] < 1:
        raise UsageError(f"--fleet: expected A:B or A:B:STEP with integers 1 <= A <= B and "
                         f"STEP >= 1 (e.g. 4:20:4), got {text!r}")
    return tuple(range(nums[0], nums[1] + 1, nums[2]))


def _split_values(text: str) -> list[str]:
    """Split at commas outside brackets, braces and quotes: ``20,[1, 2]`` -> two values."""
    out, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [v.strip() for v in out]


def parse_param_values(text: str) -> tuple[str, tuple[str, ...]]:
    """``"policy.charge_below_pct=20,30"`` -> ``("policy.charge_below_pct", ("20", "30"))``.

    Values are TOML values as for ``agv-des run --param``; commas inside ``[...]``, ``{...}``
    or quotes do not split (``fleet.initial_soc_pct=[40, 50],60`` is two values).
    """
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"--param: expected KEY=V1,V2,... (e.g. policy.charge_below_pct=20,30), "
                         f"got {text!r}")
    values = _split_values(rest)
    if any(not v for v in values):
        raise UsageError(f"--param {key}: expected comma-separated values, got an empty value "
                         f"in {rest!r}")
    if len(set(values)) != len(values):
        raise UsageError(f"--param {key}: expected distinct values, got {rest!r}")
    return key, tuple(values)


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# ----------------------------------------------------------------------------------------
# the plan
# ----------------------------------------------------------------------------------------
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


def _slug(params: Params) -> str:
    if not params:
        return "base"
    text = "+".join(f"{k}={v}" for k, v in params)
    safe = _UNSAFE.sub("_", text)
    if safe != text or len(safe) > 80:  # lossy: keep it unique with a digest of the original
        safe = f"{safe[:71]}~{hashlib.sha256(text.encode()).hexdigest()[:8]}"
    return safe


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a fleet size, the ``--param`` values (key, value) and a seed."""

    fleet: int
    params: Params
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.fleet}-{_slug(self.params)}-{self.seed}"


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """Every run of a sweep, with the validated scenario of each (fleet size, params)."""

    name: str
    fleets: tuple[int, ...]
    seeds: tuple[int, ...]
    param_keys: tuple[str, ...]
    combos: tuple[Params, ...]
    hours: float | None
    version: str
    scenarios: Mapping[tuple[int, Params], object] = field(repr=False)

    @property
    def runs(self) -> tuple[RunSpec, ...]:
        """All runs in ``sweep.csv`` order: params, then fleet size, then seed."""
        return tuple(RunSpec(f, c, s) for c in self.combos for f in self.fleets for s in self.seeds)

    def scenario(self, spec: RunSpec):
        return self.scenarios[(spec.fleet, spec.params)]

    def label(self, params: Params) -> str:
        return ", ".join(f"{k}={v}" for k, v in params) or self.name


def plan_sweep(scenario, *, fleets: Sequence[int], seeds: int,
               params: Sequence[tuple[str, Sequence[str]]] = (),
               hours: float | None = None) -> SweepPlan:
    """Plan a sweep of ``scenario`` (a loaded :class:`~agv_des.config.Scenario`).

    ``seeds`` runs seeds 0..seeds-1; ``params`` is ``[(key, values), ...]`` and the sweep
    runs their cartesian product. Every scenario is built here: a bad fleet size or
    parameter raises the :class:`~agv_des.errors.ScenarioError` of ``with_overrides``.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise UsageError(f"--seeds: expected a positive number of seeds, got {seeds!r}")
    fleets = tuple(fleets)
    if not fleets or any(not isinstance(n, int) or n < 1 for n in fleets) or \
            len(set(fleets)) != len(fleets):
        raise UsageError(f"--fleet: expected distinct positive fleet sizes, got {fleets!r}")
    keys: list[str] = []
    for key, values in params:
        if key in _AXES:
            raise UsageError(f"--param {key}: this is an axis of the sweep; use {_AXES[key]}")
        if key == "shift.hours" and hours is not None:
            raise UsageError("--param shift.hours: given together with --hours; use one")
        if key in keys:
            raise UsageError(f"--param {key}: given twice; list all its values in one --param")
        if not values:
            raise UsageError(f"--param {key}: expected at least one value")
        keys.append(key)
    combos = tuple(tuple(zip(keys, values))
                   for values in itertools.product(*(tuple(v) for _, v in params)))
    built = {}
    for combo in combos:
        for n in fleets:
            built[(n, combo)] = scenario.with_overrides(fleet_count=n, hours=hours,
                                                        params=dict(combo) or None)
    return SweepPlan(name=scenario.name, fleets=fleets, seeds=tuple(range(seeds)),
                     param_keys=tuple(keys), combos=combos, hours=hours,
                     version=package_version(), scenarios=built)
