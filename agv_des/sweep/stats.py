"""Sweep statistics: Student-t intervals over seeds, the per-size summary, the recommendation.

Recommendation rule (:data:`RULE`): among the fleet sizes whose every seed ran to the end
(``complete``), the smallest whose mean throughput is within ``within_pct`` (default 2 %)
of the best mean throughput of the sweep and, when ``max_lead_p95_s`` is given, whose mean
lead time p95 is at most that. Throughput stops growing once the fleet can serve the demand;
the rule picks the first fleet size on that plateau.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from agv_des.errors import UsageError
from agv_des.sweep.plan import Params, SweepPlan

__all__ = ["METRICS", "RULE", "Recommendation", "mean_ci", "recommend", "rule_text",
           "summarize", "t_quantile"]

#: KPIs summarised per fleet size (columns of ``sweep.csv``).
METRICS = ("throughput_per_hour", "lead_time_p95_s", "utilisation_pct", "energy_per_task_wh")
#: The recommendation rule, as printed and written (``{within_pct}``, ``{lead}`` filled in).
RULE = ("the smallest fleet size whose mean throughput over the seeds is within {within_pct:g} % "
        "of the best mean throughput{lead}, among fleet sizes whose every seed completed")


def _combo(plan: SweepPlan, row: Mapping) -> Params:
    return tuple((k, str(row[k])) for k in plan.param_keys)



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


def _num(row: Mapping, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None or v == "" else float(v)


def summarize(plan: SweepPlan, rows: Sequence[Mapping]) -> list[dict]:
    """``sweep_summary.csv`` rows: one per (params, fleet size), in plan order.

    Means and 95 % intervals are over the seeds whose run completed; runs that stopped
    early (``complete=false`` with a report) or raised are counted, not averaged.
    ``marginal_throughput_per_agv`` is the throughput gained per AGV added since the
    previous fleet size of the sweep, paired by seed (common random numbers).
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
            for m in METRICS:
                mean, lo, hi = mean_ci(_num(r, m) for r in good)
                row.update({f"{m}_mean": mean, f"{m}_ci95_low": lo, f"{m}_ci95_high": hi})
            thr = {int(r["seed"]): _num(r, "throughput_per_hour") for r in good}
            if prev is None:
                mean = lo = hi = math.nan
            else:
                pn, pthr = prev
                diffs = [(thr[s] - pthr[s]) / (n - pn) for s in sorted(thr) if s in pthr]
                mean, lo, hi = mean_ci(diffs)
            row.update({"marginal_throughput_per_agv_mean": mean,
                        "marginal_throughput_per_agv_ci95_low": lo,
                        "marginal_throughput_per_agv_ci95_high": hi})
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

    def describe(self, plan: SweepPlan | None = None) -> str:
        head = (plan.label(self.params) if plan is not None
                else ", ".join(f"{k}={v}" for k, v in self.params) or "sweep")
        if self.fleet_size is None:
            return f"{head}: no recommendation: {self.reason}"
        lead = "" if math.isnan(self.lead_time_p95_s) else \
            f", lead time p95 {self.lead_time_p95_s:.0f} s"
        return (f"{head}: recommended fleet size {self.fleet_size} "
                f"({self.throughput_per_hour:.1f} tasks/h{lead}; best "
                f"{self.best_throughput_per_hour:.1f} tasks/h at {self.best_fleet_size} "
                f"AGV{'' if self.best_fleet_size == 1 else 's'})")


def recommend(summary: Sequence[Mapping], *, within_pct: float = 2.0,
              max_lead_p95_s: float | None = None, seeds: int | None = None,
              params: Params = ()) -> Recommendation:
    """Apply :data:`RULE` to the summary rows of one set of parameter values.

    A row needs ``fleet_size``, ``throughput_per_hour_mean``, ``lead_time_p95_s_mean`` and
    ``runs_complete``; with ``seeds`` only rows with ``runs_complete == seeds`` count.
    """
    if not 0.0 <= within_pct < 100.0:
        raise UsageError(f"--within: expected a percentage from 0 to below 100, got {within_pct:g}")
    eligible = [r for r in summary
                if (seeds is None or int(r["runs_complete"]) == seeds) and int(r["runs_complete"])
                and math.isfinite(_num(r, "throughput_per_hour_mean"))]
    nan = math.nan
    if not eligible:
        return Recommendation(params, None, nan, nan, None, nan,
                              "no fleet size has all its seeds completed")
    best = max(eligible, key=lambda r: (_num(r, "throughput_per_hour_mean"), -int(r["fleet_size"])))
    best_thr = _num(best, "throughput_per_hour_mean")
    floor = (1.0 - within_pct / 100.0) * best_thr
    fits = [r for r in eligible if _num(r, "throughput_per_hour_mean") >= floor - 1e-9]
    if max_lead_p95_s is not None:
        fits = [r for r in fits if _num(r, "lead_time_p95_s_mean") <= max_lead_p95_s]
    if not fits:
        return Recommendation(params, None, nan, nan, int(best["fleet_size"]), best_thr,
                              f"no fleet size within {within_pct:g} % of the best throughput "
                              f"has mean lead time p95 <= {max_lead_p95_s:g} s")
    pick = min(fits, key=lambda r: int(r["fleet_size"]))
    return Recommendation(params, int(pick["fleet_size"]), _num(pick, "throughput_per_hour_mean"),
                          _num(pick, "lead_time_p95_s_mean"), int(best["fleet_size"]), best_thr,
                          rule_text(within_pct, max_lead_p95_s))
