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

__all__ = ["MAX_FLEET", "MAX_FLEET_SIZES", "MAX_RUNS", "MAX_SEEDS", "Params", "RunSpec",
           "SOC_RULE", "SweepPlan", "default_workers", "parse_fleet", "parse_param_values",
           "plan_sweep", "cycled_soc"]

#: Keys a ``--param`` may not set: the sweep's own axes.
_AXES = {"fleet.count": "--fleet", "scenario.seed": "--seeds"}

Params = tuple[tuple[str, str], ...]


# ----------------------------------------------------------------------------------------
# command-line values
# ----------------------------------------------------------------------------------------
#: Documented limits of a sweep, checked before any work (issue 16, item 10).
MAX_FLEET = 10_000          # AGVs in one fleet size (the depots bound it further)
MAX_FLEET_SIZES = 200       # distinct fleet sizes in one --fleet
MAX_SEEDS = 10_000          # --seeds
MAX_RUNS = 100_000          # fleet sizes x parameter combinations x seeds


def _fleet_error(text: str, why: str) -> UsageError:
    return UsageError(f"--fleet: {why}; expected sizes N, ranges A:B[:STEP] (inclusive) or a "
                      f"comma-separated mix (e.g. 4:20:4 or 12,16,20), got {text!r}")


def parse_fleet(text: str) -> tuple[int, ...]:
    """Fleet sizes from ``--fleet``: ``"N"``, ``"A:B[:STEP]"`` (inclusive) or a comma list
    mixing them: ``"4:20:4"`` -> 4, 8, ..., 20; ``"12,16,20"``; ``"2,4:8:2"`` -> 2, 4, 6, 8.

    Sizes come back sorted; a size given twice is an error. Limits: sizes from 1 to
    :data:`MAX_FLEET`, at most :data:`MAX_FLEET_SIZES` of them (checked before a range is
    expanded, so ``1:1000000000000`` fails at once).
    """
    sizes: list[int] = []
    parts = [p.strip() for p in text.split(",")]
    for part in parts:
        bits = part.split(":")
        try:
            if not part or not 1 <= len(bits) <= 3:
                raise ValueError
            nums = [int(b) for b in bits]
        except ValueError:
            raise _fleet_error(text, f"cannot read {part!r}") from None
        if len(nums) == 1:
            nums = [nums[0], nums[0], 1]
        elif len(nums) == 2:
            nums.append(1)
        a, b, step = nums
        if a < 1 or b < a or step < 1:
            raise _fleet_error(text, f"{part!r} needs 1 <= A <= B and STEP >= 1")
        if b > MAX_FLEET:
            raise _fleet_error(text, f"{part!r} goes beyond the limit of {MAX_FLEET} AGVs")
        count = (b - a) // step + 1
        if len(sizes) + count > MAX_FLEET_SIZES:
            raise _fleet_error(text, f"more than {MAX_FLEET_SIZES} fleet sizes")
        sizes.extend(range(a, b + 1, step))
    dup = sorted({n for n in sizes if sizes.count(n) > 1})
    if dup:
        raise _fleet_error(text, f"fleet size {dup[0]} given twice")
    return tuple(sorted(sizes))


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
    #: fleet size -> the initial SoC list :data:`SOC_RULE` gave it (empty: the rule was not used)
    socs: Mapping[int, tuple[float, ...]] = field(default_factory=dict)
    #: :data:`SOC_RULE` as applied, or '' when every scenario keeps its own initial SoC
    soc_rule: str = ""

    @property
    def runs(self) -> tuple[RunSpec, ...]:
        """All runs in ``sweep.csv`` order: params, then fleet size, then seed."""
        return tuple(RunSpec(f, c, s) for c in self.combos for f in self.fleets for s in self.seeds)

    def scenario(self, spec: RunSpec):
        return self.scenarios[(spec.fleet, spec.params)]

    def label(self, params: Params) -> str:
        return ", ".join(f"{k}={v}" for k, v in params) or self.name


#: How a per-AGV initial SoC list meets another fleet size (``{n}``: the list's length).
SOC_RULE = ("the scenario's {n} initial SoC values in turn: AGV k (from 1) starts at value "
            "((k - 1) mod {n}) + 1 of the list")


def cycled_soc(values: Sequence[float], n: int) -> tuple[float, ...]:
    """:data:`SOC_RULE`: ``n`` initial SoC values taken from ``values`` in turn.

    >>> cycled_soc((41, 45, 25, 30), 6)
    (41, 45, 25, 30, 41, 45)
    >>> cycled_soc((41, 45, 25, 30), 2)
    (41, 45)
    """
    if not values or n < 1:
        raise ValueError("cycled_soc: expected at least one value and n >= 1")
    return tuple(values[i % len(values)] for i in range(n))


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
    if seeds > MAX_SEEDS:
        raise UsageError(f"--seeds: expected at most {MAX_SEEDS} seeds, got {seeds}")
    fleets = tuple(fleets)
    if not fleets or any(not isinstance(n, int) or n < 1 for n in fleets) or \
            len(set(fleets)) != len(fleets):
        raise UsageError(f"--fleet: expected distinct positive fleet sizes, got {fleets!r}")
    if len(fleets) > MAX_FLEET_SIZES or max(fleets) > MAX_FLEET:
        raise UsageError(f"--fleet: expected at most {MAX_FLEET_SIZES} fleet sizes of at most "
                         f"{MAX_FLEET} AGVs each")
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
    n_combos = 1
    for _, values in params:
        n_combos *= len(values)
    total = n_combos * len(fleets) * seeds
    if total > MAX_RUNS:
        raise UsageError(f"sweep: {len(fleets)} fleet sizes x {n_combos} parameter combinations "
                         f"x {seeds} seeds = {total} runs; expected at most {MAX_RUNS}")
    combos = tuple(tuple(zip(keys, values))
                   for values in itertools.product(*(tuple(v) for _, v in params)))
    # a per-AGV SoC list of the scenario meets other fleet sizes by SOC_RULE (an explicit
    # --param fleet.initial_soc_pct is the user's own value and stays as given)
    own = scenario.fleet.initial_soc_pct
    socs = ({n: cycled_soc(own, n) for n in fleets}
            if isinstance(own, tuple) and "fleet.initial_soc_pct" not in keys else {})
    built = {}
    for combo in combos:
        for n in fleets:
            extra = dict(combo)
            if socs:
                extra["fleet.initial_soc_pct"] = list(socs[n])
            built[(n, combo)] = scenario.with_overrides(fleet_count=n, hours=hours,
                                                        params=extra or None)
    return SweepPlan(name=scenario.name, fleets=fleets, seeds=tuple(range(seeds)),
                     param_keys=tuple(keys), combos=combos, hours=hours,
                     version=package_version(), scenarios=built, socs=socs,
                     soc_rule=SOC_RULE.format(n=len(own)) if socs else "")
