"""Sweep statistics: backlog of a run, spreads over seeds, stability, the recommendation.

**Measured period** of a run: from the warm-up (``shift.warmup_h``) to the shift end;
``measured_hours`` = hours - warm-up. Every figure here counts only that period.

**Backlog of a run** (:func:`backlog`, columns of ``sweep.csv``): ``delivered_share_pct`` =
tasks delivered in the measured period / (tasks open at its start + tasks arrived in it),
a true share (every task delivered in the period was one of those), so at most 100 %;
``delivered_per_arrival_pct`` = tasks delivered in the period / tasks arrived in it, the
throughput's keep-up ratio (above 100 % while a backlog drains);
``open_trend_per_hour`` = least-squares slope of the number of open tasks (arrived, not
delivered, not abandoned), sampled every 60 s over the period, and
``open_trend_pct_of_arrivals`` = that slope / the arrival rate of the period: the share of
arriving work that piles up.

**Stability** of a fleet size (:data:`STABILITY_RULE`), over its seeds (all complete):
*stable* when the fleet delivers at least :data:`MIN_DELIVERED_PCT` (95 %) of what arrives in
the period (mean ``delivered_per_arrival_pct``) and the open-task trend is not significantly
above :data:`MAX_TREND_PCT` (5 % of arrivals): with 3 seeds or more, the lower end of the 95 %
interval of the mean trend is at most 5 %; with 1 or 2 seeds (no interval), not every seed's
trend is above 5 %. Otherwise *overloaded*. The ratio, not the delivered share, decides: a
stable floor always has work in progress (Little's law: arrival rate x lead time tasks), which
a short period leaves undelivered at its end, so its delivered share stays below 100 % however
many AGVs there are (factory_20, 16 AGVs, 0.5 h measured: share 90 %, ratio 99 %).

**Spreads over seeds** (:func:`spread`): the mean always; a Student-t 95 % interval only from
:data:`MIN_SEEDS_FOR_CI` (3) seeds up, and only when it stays inside what the quantity can be
(a time or a throughput >= 0, a share in [0, 100]); otherwise the min and max of the seeds,
said so (``<kpi>_band`` = ``min-max``). Min and max are always written.

**Recommendation** (:data:`RULE`): among the *stable* fleet sizes whose every seed completed,
the smallest whose mean throughput is within ``within_pct`` (default 2 %) of the best stable
mean throughput and, with ``max_lead_p95_s``, whose mean lead time p95 is at most that. None
when no size is stable ("overloaded at every size tried" when every size was judged
overloaded); when the pick is the largest size tried, the warning "the best is the largest
tried: try larger fleets".
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agv_des.errors import UsageError
from agv_des.sweep.plan import Params, SweepPlan

__all__ = ["BOUNDS", "MAX_TREND_PCT", "METRICS", "MIN_DELIVERED_PCT", "MIN_SEEDS_FOR_CI",
           "LARGEST_WARNING", "RULE", "STABILITY_RULE", "Recommendation", "backlog", "mean_ci", "recommend",
           "rule_text", "spread", "stability", "summarize", "t_quantile"]

#: KPIs summarised per fleet size (columns of ``sweep.csv``, named as in ``shift_summary.csv``).
METRICS = ("throughput_per_hour", "lead_time_p95_s", "utilisation_pct", "wh_per_task",
           "delivered_share_pct", "delivered_per_arrival_pct", "open_trend_per_hour",
           "open_trend_pct_of_arrivals")
#: what each quantity can be: (lowest, highest); an interval leaving it is not shown
BOUNDS = {"throughput_per_hour": (0.0, math.inf), "lead_time_p95_s": (0.0, math.inf),
          "utilisation_pct": (0.0, 100.0), "wh_per_task": (0.0, math.inf),
          "delivered_share_pct": (0.0, 100.0), "delivered_per_arrival_pct": (0.0, math.inf),
          "open_trend_per_hour": (-math.inf, math.inf),
          "open_trend_pct_of_arrivals": (-math.inf, math.inf),
          "marginal_throughput_per_agv": (-math.inf, math.inf)}
MIN_SEEDS_FOR_CI = 3
MIN_DELIVERED_PCT = 95.0
MAX_TREND_PCT = 5.0
#: the stability rule, as written into the recommendation file
STABILITY_RULE = (f"stable when the tasks delivered in the measured period are at least "
                  f"{MIN_DELIVERED_PCT:g} % of the tasks that arrived in it (mean over seeds) "
                  f"and the "
                  f"open-task trend is not significantly above {MAX_TREND_PCT:g} % of the "
                  f"arrival rate (3+ seeds: the 95 % interval's lower end; 1-2 seeds: not "
                  f"every seed above); else overloaded")
#: The recommendation rule, as printed and written (``{within_pct}``, ``{lead}`` filled in).
RULE = ("the smallest stable fleet size whose mean throughput over the seeds is within "
        "{within_pct:g} % of the best stable mean throughput{lead}, among fleet sizes whose "
        "every seed completed")


def _combo(plan: SweepPlan, row: Mapping) -> Params:
    return tuple((k, str(row[k])) for k in plan.param_keys)


# ----------------------------------------------------------------------------------------
# the backlog of one run
# ----------------------------------------------------------------------------------------
def backlog(tasks: Iterable, *, start_s: float, end_s: float,
            sample_s: float = 60.0) -> dict[str, float | int]:
    """The measured-period columns of one run (see the module docstring).

    ``tasks`` are :class:`reports.log.TaskRecord`-like (``created_s``, ``delivered_s``,
    ``failed``); the period is ``[start_s, end_s]``. Abandoned tasks count as arrived and
    not delivered, and leave the open count (when they were abandoned is not recorded).

    >>> from types import SimpleNamespace as T
    >>> tasks = [T(created_s=60.0 * i, delivered_s=None, failed="") for i in range(60)]
    >>> b = backlog(tasks, start_s=0.0, end_s=3600.0)
    >>> b["delivered_share_pct"], round(b["open_trend_per_hour"])
    (0.0, 60)
    """
    if not end_s > start_s:
        raise ValueError(f"backlog: expected end_s > start_s, got {start_s}, {end_s}")
    tasks = list(tasks)
    created = np.array([float(t.created_s) for t in tasks], dtype=float)
    delivered = np.array([math.inf if t.delivered_s is None else float(t.delivered_s)
                          for t in tasks], dtype=float)
    failed = np.array([bool(t.failed) for t in tasks], dtype=bool)
    arrived = int(np.count_nonzero((created >= start_s) & (created <= end_s)))
    open_start = int(np.count_nonzero((created < start_s) & (delivered >= start_s) & ~failed))
    done = int(np.count_nonzero((delivered >= start_s) & (delivered <= end_s)))
    work = open_start + arrived
    hours = (end_s - start_s) / 3600.0
    n = max(int(math.floor((end_s - start_s) / sample_s)) + 1, 2)
    grid = np.linspace(start_s, end_s, n)
    live = ~failed
    c = np.sort(created[live])
    d = np.sort(delivered[live])
    open_n = (np.searchsorted(c, grid, side="right") - np.searchsorted(d, grid, side="right"))
    x = (grid - grid.mean()) / 3600.0
    slope = float(np.dot(x, open_n - open_n.mean()) / np.dot(x, x))
    rate = arrived / hours
    return {
        "measured_hours": hours,
        "tasks_open_at_measure_start": open_start,
        "tasks_arrived_measured": arrived,
        "tasks_delivered_measured": done,
        "delivered_share_pct": 100.0 * done / work if work else math.nan,
        "delivered_per_arrival_pct": 100.0 * done / arrived if arrived else math.nan,
        "open_tasks_at_measure_end": int(open_n[-1]),
        "open_trend_per_hour": slope,
        "open_trend_pct_of_arrivals": 100.0 * slope / rate if rate > 0 else math.nan,
    }


# ----------------------------------------------------------------------------------------
# statistics
# ----------------------------------------------------------------------------------------
def _t_two_sided(t: float, df: int) -> float:
    """P(|T| <= t) of Student's t with integer ``df`` (closed form, A&S 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    s, c = math.sin(theta), math.cos(theta)
    c2 = c * c
    term = acc = 1.0
    if df % 2:
        if df == 1:
            return 2.0 * theta / math.pi
        for k in range(1, (df - 3) // 2 + 1):
            term *= (2 * k) / (2 * k + 1) * c2
            acc += term
        return 2.0 / math.pi * (theta + s * c * acc)
    for k in range(1, (df - 2) // 2 + 1):
        term *= (2 * k - 1) / (2 * k) * c2
        acc += term
    return s * acc


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (0.5 < p < 1) of Student's t with ``df`` degrees of freedom.

    Exact (bisection on the closed-form CDF) up to 1000 degrees of freedom, the
    Cornish-Fisher expansion beyond (error below 1e-9 there).
    """
    if not 0.5 < p < 1.0 or df < 1:
        raise ValueError(f"t_quantile: expected 0.5 < p < 1 and df >= 1, got p={p}, df={df}")
    if df > 1000:
        z = statistics.NormalDist().inv_cdf(p)
        v = float(df)
        return (z + (z ** 3 + z) / (4 * v) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * v ** 2)
                + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * v ** 3))
    target = 2.0 * p - 1.0
    lo, hi = 0.0, 2.0
    while _t_two_sided(hi, df) < target:
        lo, hi = hi, hi * 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _t_two_sided(mid, df) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def mean_ci(values: Iterable[float], level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the Student-t confidence interval of the mean.

    NaN values are ignored; with fewer than two values the interval is ``(nan, nan)``
    (and the mean NaN without any).
    """
    xs = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    if not xs:
        return math.nan, math.nan, math.nan
    m = statistics.fmean(xs)
    if len(xs) < 2:
        return m, math.nan, math.nan
    half = t_quantile(0.5 + level / 2.0, len(xs) - 1) * statistics.stdev(xs) / math.sqrt(len(xs))
    return m, m - half, m + half


def spread(values: Iterable[float], *, bounds: tuple[float, float] = (-math.inf, math.inf),
           level: float = 0.95) -> dict[str, object]:
    """Mean, interval and range of one KPI over seeds (NaN values ignored).

    Returns ``{"n", "mean", "ci95_low", "ci95_high", "min", "max", "band"}``: the Student-t
    interval only with :data:`MIN_SEEDS_FOR_CI` values or more and when it lies inside
    ``bounds`` (what the quantity can be); else NaN, and ``band`` says ``"min-max"`` (the
    honest spread to show) instead of ``"ci95"``; ``band`` is ``""`` without values.

    >>> spread([10.0, 12.0])["band"], spread([10.0, 11.0, 12.0])["band"]
    ('min-max', 'ci95')
    >>> spread([0.5, 0.5, 60.0], bounds=(0.0, math.inf))["band"]   # t interval goes below 0
    'min-max'
    """
    xs = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    nan = math.nan
    out: dict[str, object] = {"n": len(xs), "mean": nan, "ci95_low": nan, "ci95_high": nan,
                              "min": nan, "max": nan, "band": ""}
    if not xs:
        return out
    m, lo, hi = mean_ci(xs, level)
    out.update(mean=m, min=min(xs), max=max(xs), band="min-max")
    if len(xs) >= MIN_SEEDS_FOR_CI and bounds[0] - 1e-9 <= lo and hi <= bounds[1] + 1e-9:
        out.update(ci95_low=lo, ci95_high=hi, band="ci95")
    return out


def _num(row: Mapping, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None or v == "" else float(v)


def stability(runs: Sequence[Mapping]) -> tuple[bool | None, str]:
    """:data:`STABILITY_RULE` over the complete runs of one fleet size: ``(stable, why)``;
    ``None`` when it cannot be judged (no runs, or no task arrived in the measured period)."""
    if not runs:
        return None, "not judged: no complete run"
    share = [_num(r, "delivered_per_arrival_pct") for r in runs]
    trend = [_num(r, "open_trend_pct_of_arrivals") for r in runs]
    per_h = [_num(r, "open_trend_per_hour") for r in runs]
    if any(math.isnan(v) for v in share + trend):
        return None, "not judged: no task arrived in the measured period"
    share_m = statistics.fmean(share)
    trend_m, per_h_m = statistics.fmean(trend), statistics.fmean(per_h)
    if len(trend) >= MIN_SEEDS_FOR_CI:
        _, low, _ = mean_ci(trend)
        growing = low > MAX_TREND_PCT
    else:
        growing = min(trend) > MAX_TREND_PCT
    facts = (f"delivered {share_m:.1f} % of the arrivals, open tasks {per_h_m:+.1f}/h "
             f"({trend_m:+.1f} % of arrivals)")
    if share_m >= MIN_DELIVERED_PCT and not growing:
        return True, f"stable: {facts}"
    why = []
    if share_m < MIN_DELIVERED_PCT:
        why.append(f"delivered below {MIN_DELIVERED_PCT:g} % of the arrivals")
    if growing:
        why.append(f"open tasks grow by more than {MAX_TREND_PCT:g} % of arrivals")
    return False, f"overloaded ({' and '.join(why)}): {facts}"


def summarize(plan: SweepPlan, rows: Sequence[Mapping]) -> list[dict]:
    """``sweep_summary.csv`` rows: one per (params, fleet size), in plan order.

    Spreads (:func:`spread`) are over the seeds whose run completed; runs that stopped
    early (``complete=false`` with a report) or raised are counted, not averaged.
    ``marginal_throughput_per_agv`` is the throughput gained per AGV added since the
    previous fleet size of the sweep, paired by seed (common random numbers). ``stable`` and
    ``verdict`` are :func:`stability`'s, empty when a seed is missing.
    """
    by_key: dict[tuple[Params, int], list[Mapping]] = {}
    for r in rows:
        by_key.setdefault((_combo(plan, r), int(r["fleet_size"])), []).append(r)
    out = []
    for combo in plan.combos:
        prev: tuple[int, dict[int, float]] | None = None
        for n in plan.fleets:
            group = by_key.get((combo, n), [])
            good = [r for r in group if r.get("complete") is True]
            row: dict = dict(combo)
            row.update({"fleet_size": n, "seeds": len(plan.seeds), "runs_complete": len(good),
                        "runs_incomplete": sum(1 for r in group if r.get("complete") is not True
                                               and "throughput_per_hour" in r),
                        "runs_failed": sum(1 for r in group if "throughput_per_hour" not in r)})
            hours = sorted({round(_num(r, "measured_hours"), 9) for r in good
                            if not math.isnan(_num(r, "measured_hours"))})
            row["measured_hours"] = hours[0] if len(hours) == 1 else math.nan
            if len(good) == len(plan.seeds):
                stable, verdict = stability(good)
            else:
                stable, verdict = None, (f"not judged: {len(plan.seeds) - len(good)} of "
                                         f"{len(plan.seeds)} seeds did not complete")
            row["stable"] = stable
            row["verdict"] = verdict
            for m in METRICS:
                sp = spread((_num(r, m) for r in good), bounds=BOUNDS[m])
                row.update({f"{m}_{k}": sp[k] for k in ("mean", "ci95_low", "ci95_high",
                                                        "min", "max", "band")})
            thr = {int(r["seed"]): _num(r, "throughput_per_hour") for r in good}
            if prev is None:
                sp = spread(())
            else:
                pn, pthr = prev
                sp = spread([(thr[s] - pthr[s]) / (n - pn) for s in sorted(thr) if s in pthr],
                            bounds=BOUNDS["marginal_throughput_per_agv"])
            row.update({f"marginal_throughput_per_agv_{k}": sp[k]
                        for k in ("mean", "ci95_low", "ci95_high", "min", "max", "band")})
            out.append(row)
            prev = (n, thr)
    return out


# ----------------------------------------------------------------------------------------
# recommendation
# ----------------------------------------------------------------------------------------
def rule_text(within_pct: float, max_lead_p95_s: float | None) -> str:
    lead = "" if max_lead_p95_s is None else \
        f" and whose mean lead time p95 is at most {max_lead_p95_s:g} s"
    return RULE.format(within_pct=within_pct, lead=lead)


#: the warning when the pick is the largest fleet size tried
LARGEST_WARNING = "the best is the largest tried: try larger fleets"


@dataclass(frozen=True)
class Recommendation:
    """The fleet size :data:`RULE` picks for one set of parameter values (None: none fits)."""

    params: Params
    fleet_size: int | None
    throughput_per_hour: float
    lead_time_p95_s: float
    best_fleet_size: int | None
    best_throughput_per_hour: float
    reason: str
    warning: str = ""

    def describe(self, plan: SweepPlan | None = None) -> str:
        head = (plan.label(self.params) if plan is not None
                else ", ".join(f"{k}={v}" for k, v in self.params) or "sweep")
        if self.fleet_size is None:
            return f"{head}: no recommendation: {self.reason}"
        lead = "" if math.isnan(self.lead_time_p95_s) else \
            f", lead time p95 {self.lead_time_p95_s:.0f} s"
        warn = f"; warning: {self.warning}" if self.warning else ""
        return (f"{head}: recommended fleet size {self.fleet_size} "
                f"({self.throughput_per_hour:.1f} tasks/h{lead}; best stable "
                f"{self.best_throughput_per_hour:.1f} tasks/h at {self.best_fleet_size} "
                f"AGV{'' if self.best_fleet_size == 1 else 's'}){warn}")


def recommend(summary: Sequence[Mapping], *, within_pct: float = 2.0,
              max_lead_p95_s: float | None = None, seeds: int | None = None,
              params: Params = ()) -> Recommendation:
    """Apply :data:`RULE` to the summary rows of one set of parameter values.

    A row needs ``fleet_size``, ``throughput_per_hour_mean``, ``lead_time_p95_s_mean``,
    ``runs_complete`` and ``stable`` (True, False or None; ``verdict`` is quoted when every
    size is overloaded); with ``seeds`` only rows with ``runs_complete == seeds`` count.
    """
    if not 0.0 <= within_pct < 100.0:
        raise UsageError(f"--within: expected a percentage from 0 to below 100, got {within_pct:g}")
    nan = math.nan
    largest = max((int(r["fleet_size"]) for r in summary), default=None)
    eligible = [r for r in summary
                if (seeds is None or int(r["runs_complete"]) == seeds) and int(r["runs_complete"])
                and math.isfinite(_num(r, "throughput_per_hour_mean"))]
    if not eligible:
        return Recommendation(params, None, nan, nan, None, nan,
                              "no fleet size has all its seeds completed")
    stable = [r for r in eligible if r.get("stable") is True]
    if not stable:
        if len(eligible) == len(summary) and all(r.get("stable") is False for r in eligible):
            top = max(eligible, key=lambda r: int(r["fleet_size"]))
            return Recommendation(params, None, nan, nan, None, nan,
                                  f"overloaded at every size tried (at {top['fleet_size']} "
                                  f"AGVs: {top.get('verdict', '')}); try larger fleets")
        return Recommendation(params, None, nan, nan, None, nan,
                              "no fleet size is stable among those judged (see verdict in "
                              "sweep_summary.csv)")
    best = max(stable, key=lambda r: (_num(r, "throughput_per_hour_mean"), -int(r["fleet_size"])))
    best_thr = _num(best, "throughput_per_hour_mean")
    floor = (1.0 - within_pct / 100.0) * best_thr
    fits = [r for r in stable if _num(r, "throughput_per_hour_mean") >= floor - 1e-9]
    if max_lead_p95_s is not None:
        fits = [r for r in fits if _num(r, "lead_time_p95_s_mean") <= max_lead_p95_s]
    if not fits:
        return Recommendation(params, None, nan, nan, int(best["fleet_size"]), best_thr,
                              f"no stable fleet size within {within_pct:g} % of the best "
                              f"throughput has mean lead time p95 <= {max_lead_p95_s:g} s")
    pick = min(fits, key=lambda r: int(r["fleet_size"]))
    warning = LARGEST_WARNING if int(pick["fleet_size"]) == largest else ""
    return Recommendation(params, int(pick["fleet_size"]), _num(pick, "throughput_per_hour_mean"),
                          _num(pick, "lead_time_p95_s_mean"), int(best["fleet_size"]), best_thr,
                          rule_text(within_pct, max_lead_p95_s), warning)
