"""A sweep in its output folder: stored runs, resume, running the rest, the summary.

* Each finished run is stored at once: its report and its ``sweep.csv`` row
  (``sweep_row.json``) go to ``DIR/runs/<run id>/`` (written beside it, then renamed into
  place), then ``DIR/sweep.csv`` is rewritten from all stored rows in plan order. The file
  therefore never depends on completion order or on the number of workers.
* **Resume**: a run is done when ``DIR/runs/<run id>/shift_summary.csv`` exists and its
  ``scenario_hash``, ``version`` and ``seed`` match what the plan would run now. A rerun of
  the same command skips done runs and retries runs that raised (they have no summary).
  Stored rows of other code or of another scenario are not loaded, and ``sweep.csv`` is
  rewritten without them as the sweep opens, so it never lists them, even when the resume is
  itself interrupted before they are run again. (``sweep_summary.csv`` and the pages of an
  earlier finished sweep stay until :meth:`Sweep.finish` writes them anew.)
* :meth:`Sweep.finish` writes ``DIR/sweep_summary.csv`` (per parameter values and fleet
  size: stability, means, intervals or min-max over seeds, see :mod:`agv_des.sweep.stats`),
  ``DIR/sweep_plot.png``, ``DIR/sweep_recommendation.txt`` and ``DIR/sweep_report.html``,
  and returns the recommendations (:func:`agv_des.sweep.stats.recommend`).
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from agv_des.errors import AgvDesError, UsageError
from agv_des.sweep.plan import RunSpec, SweepPlan, default_workers
from agv_des.sweep.runners import (RunResult, RunTask, _DaskRunner, _plain_row, _PoolRunner,
                                   default_run_timeout_s)
from agv_des.sweep.stats import (MIN_SEEDS_FOR_CI, STABILITY_RULE, Recommendation, _combo, _num,
                                 recommend, rule_text, summarize)
from reports.shift import WALL_COLUMNS, write_csv, write_text_atomic
from reports.sweep_page import write_sweep_page
from reports.sweep_plot import plot_sweep

__all__ = ["Sweep", "SWEEP_WALL_COLUMNS", "ROW_FILE", "SWEEP_CSV", "SUMMARY_CSV", "PLOT_PNG",
           "RECOMMENDATION_TXT", "REPORT_HTML"]

log = logging.getLogger(__name__)

#: Machine-dependent columns of ``sweep.csv``: excluded when comparing sweeps.
SWEEP_WALL_COLUMNS = tuple(WALL_COLUMNS) + ("run_wall_seconds",)
ROW_FILE = "sweep_row.json"
SUMMARY_FILE = "shift_summary.csv"
SWEEP_CSV = "sweep.csv"
SUMMARY_CSV = "sweep_summary.csv"
PLOT_PNG = "sweep_plot.png"
RECOMMENDATION_TXT = "sweep_recommendation.txt"
REPORT_HTML = "sweep_report.html"


class Sweep:
    """A planned sweep in its output folder ``out_dir``: what is done, run the rest, summarise.

    Holds an exclusive lock on ``out_dir/.sweep.lock`` (POSIX) while it exists, so two
    sweeps never write one folder; :meth:`close` releases it.
    """

    def __init__(self, plan: SweepPlan, out_dir: str | os.PathLike[str]) -> None:
        self.plan = plan
        self.out = Path(out_dir)
        self.runs_dir = self.out / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self._lock = self._acquire_lock()
        for stale in self.runs_dir.glob(".tmp-*"):  # left by a sweep that was killed
            shutil.rmtree(stale, ignore_errors=True)
        self.rows: dict[str, dict] = {}
        self.done: set[str] = set()
        dropped = False
        for spec in plan.runs:
            row = self._stored_row(spec)
            if row is None:
                continue
            if not self._is_current(spec, row):
                dropped = True   # a run of other code or another scenario: no row until it reruns
                continue
            self.rows[spec.run_id] = row
            if self._is_done(spec, row):
                self.done.add(spec.run_id)
        if dropped and (self.out / SWEEP_CSV).exists():
            self.write_sweep_csv()   # at once: a stop before the first run leaves no old row
        self.failed: list[RunResult] = []
        self.summary: list[dict] = []  # set by finish()

    def _acquire_lock(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return None
        fh = open(self.out / ".sweep.lock", "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise UsageError(f"--out {self.out}: another sweep is writing this folder") from None
        return fh

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> "Sweep":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the store ------------------------------------------------------------------------
    def _stored_row(self, spec: RunSpec) -> dict | None:
        try:
            row = json.loads((self.runs_dir / spec.run_id / ROW_FILE).read_text("utf-8"))
        except (OSError, ValueError):
            return None
        return row if isinstance(row, dict) and row.get("run") == spec.run_id else None

    def _is_current(self, spec: RunSpec, row: dict) -> bool:
        """The stored row was made by this code from this run's scenario (a failed run's row
        too). Rows of other code or another scenario are not loaded: ``sweep.csv`` is written
        from the loaded rows after every run, and a resume interrupted after a code change
        would otherwise list old results beside new ones until each is run again."""
        return (row.get("version") == self.plan.version
                and row.get("scenario_hash") == self.plan.scenario(spec).hash)

    def _is_done(self, spec: RunSpec, row: dict) -> bool:
        """The resume key: the run's summary exists with the planned hash, version and seed."""
        try:
            with open(self.runs_dir / spec.run_id / SUMMARY_FILE, newline="",
                      encoding="utf-8") as fh:
                summary = next(csv.DictReader(fh))
        except (OSError, StopIteration, csv.Error):
            return False
        return (summary.get("scenario_hash") == self.plan.scenario(spec).hash
                and summary.get("version") == self.plan.version
                and summary.get("seed") == str(spec.seed)
                and row.get("scenario_hash") == summary.get("scenario_hash"))

    def _store(self, result: RunResult) -> None:
        spec = result.spec
        final = self.runs_dir / spec.run_id
        tmp = self.runs_dir / f".tmp-{spec.run_id}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for rel, data in result.files.items():
            path = (tmp / rel).resolve()
            if tmp.resolve() not in path.parents:
                raise AgvDesError(f"run {spec.run_id}: report file outside its folder: {rel}")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if result.detail:
            (tmp / "error.txt").write_text(result.detail, encoding="utf-8")
        row = _plain_row({**result.row, **self._extras(spec)})
        (tmp / ROW_FILE).write_text(json.dumps(row, indent=1) + "\n", encoding="utf-8")
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        self.rows[spec.run_id] = json.loads(json.dumps(row))
        if result.error is None:
            self.done.add(spec.run_id)
        self.write_sweep_csv()

    def _extras(self, spec: RunSpec) -> dict:
        """Columns the plan adds to a run's row: the initial SoC list the sweep gave it and
        the rule (:data:`agv_des.sweep.plan.SOC_RULE`), when the scenario's list met other
        fleet sizes."""
        if not self.plan.socs:
            return {}
        values = ";".join(f"{v:g}" for v in self.plan.socs[spec.fleet])
        return {"initial_soc_pct": values, "initial_soc_rule": self.plan.soc_rule}

    def measured(self) -> list[tuple[float, float]]:
        """The distinct (shift hours, warm-up hours) of the plan's scenarios."""
        return sorted({(float(sc.shift.hours), float(sc.shift.warmup_h))
                       for sc in self.plan.scenarios.values()})

    def measured_text(self) -> str:
        parts = [f"{h - w:g} h per run ({h:g} h shift - {w:g} h warm-up)"
                 for h, w in self.measured()]
        return "measured period: " + "; ".join(parts)

    def columns(self) -> list[str]:
        """``sweep.csv`` columns: run, params, fleet_size, seed, then the rows' own keys."""
        lead = ["run", *self.plan.param_keys, "fleet_size", "seed"]
        ordered = [r for r in (self.rows.get(s.run_id) for s in self.plan.runs) if r]
        keys: dict[str, None] = dict.fromkeys(lead)
        for r in ordered:  # rows with a report first: their order is the summary's
            if "throughput_per_hour" in r:
                keys.update(dict.fromkeys(r))
        for r in ordered:
            keys.update(dict.fromkeys(r))
        return list(keys)

    def sweep_rows(self) -> list[dict]:
        """The stored rows in plan order (runs not run yet are absent)."""
        return [self.rows[s.run_id] for s in self.plan.runs if s.run_id in self.rows]

    def write_sweep_csv(self) -> str:
        return write_csv(self.out / SWEEP_CSV, self.sweep_rows(), columns=self.columns())

    # -- running --------------------------------------------------------------------------
    @property
    def todo(self) -> list[RunSpec]:
        return [s for s in self.plan.runs if s.run_id not in self.done]

    def default_run_timeout_s(self) -> float:
        """:func:`agv_des.sweep.runners.default_run_timeout_s` of the longest shift planned."""
        return default_run_timeout_s(max(h for h, _ in self.measured()))

    def run(self, *, workers: int | None = None, scheduler: str | None = None,
            on_result: Callable[[RunResult], None] | None = None,
            run_timeout_s: float | None = None) -> list[RunResult]:
        """Run every run not done yet; returns their results in completion order.

        A run still going after ``run_timeout_s`` seconds (default
        :meth:`default_run_timeout_s`) is stopped and recorded as failed with the reason.
        Each result is stored before ``on_result`` sees it. On an exception (Ctrl-C, or the
        CLI's SIGTERM handler) the workers are stopped and the exception propagates: what
        finished is kept.
        """
        if workers is not None and workers < 1:
            raise UsageError(f"--workers: expected a positive integer, got {workers}")
        self.write_sweep_csv()
        todo = self.todo
        if not todo:
            return []
        index = {s.run_id: i for i, s in enumerate(self.plan.runs)}
        # longest first: the run time grows with the fleet size
        todo.sort(key=lambda s: (-s.fleet, index[s.run_id]))
        tasks = [RunTask(s, self.plan.scenario(s)) for s in todo]
        n = workers or default_workers()
        if run_timeout_s is None:
            run_timeout_s = self.default_run_timeout_s()
        if not run_timeout_s > 0:
            raise UsageError(f"--run-timeout: expected a positive number of seconds, got "
                             f"{run_timeout_s:g}")
        runner = _DaskRunner(scheduler, min(n, len(tasks)), timeout_s=run_timeout_s) \
            if scheduler else _PoolRunner(min(n, len(tasks)), timeout_s=run_timeout_s)
        out: list[RunResult] = []
        try:
            for result in runner.results(tasks):
                self._store(result)
                out.append(result)
                if result.error is not None:
                    self.failed.append(result)
                    log.warning("run %s failed: %s", result.spec.run_id, result.error)
                else:
                    log.info("run %s finished", result.spec.run_id)
                if on_result is not None:
                    on_result(result)
        except BaseException:
            runner.close(abort=True)
            raise
        runner.close()
        return out

    # -- results --------------------------------------------------------------------------
    def finish(self, *, within_pct: float = 2.0,
               max_lead_p95_s: float | None = None) -> list["Recommendation"]:
        """Write the summary, the plot, the recommendation and the page; returns the
        recommendations."""
        rows = self.sweep_rows()
        summary = summarize(self.plan, rows)
        self.summary = summary
        recs = [recommend([r for r in summary if _combo(self.plan, r) == combo],
                          within_pct=within_pct, max_lead_p95_s=max_lead_p95_s,
                          seeds=len(self.plan.seeds), params=combo)
                for combo in self.plan.combos]
        chosen = {(r.params, r.fleet_size) for r in recs if r.fleet_size is not None}
        for r in summary:
            r["recommended"] = (_combo(self.plan, r), r["fleet_size"]) in chosen
        cols = list(summary[0]) if summary else []
        write_csv(self.out / SUMMARY_CSV, summary, columns=cols)
        lines = self.report_lines(summary, recs, within_pct, max_lead_p95_s)
        write_text_atomic(self.out / RECOMMENDATION_TXT, "\n".join(lines) + "\n")
        plotted = any(r["runs_complete"] for r in summary)
        if plotted:
            plot_sweep(self._plot_series(summary, recs), self.out / PLOT_PNG,
                       title=self._plot_title(), fleets=self.plan.fleets)
        write_sweep_page(self.out / REPORT_HTML, title=f"{self.plan.name}: fleet-size sweep",
                         lines=lines, plot=(self.out / PLOT_PNG) if plotted else None,
                         table=self._page_table(summary), runs=self._page_runs())
        return recs

    def spread_text(self) -> str:
        n = len(self.plan.seeds)
        if n >= MIN_SEEDS_FOR_CI:
            return (f"spread: means over {n} seeds with 95 % Student-t intervals (min-max "
                    f"instead where the interval would leave what the quantity can be)")
        return (f"spread: means over {n} seed{'s' if n > 1 else ''}; no confidence interval "
                f"below {MIN_SEEDS_FOR_CI} seeds: min-max of the seeds instead (n = {n})")

    def report_lines(self, summary, recs, within_pct, max_lead_p95_s) -> list[str]:
        """The text of ``sweep_recommendation.txt`` (and of the command's output)."""
        lines = [self.measured_text(), f"stability: {STABILITY_RULE}",
                 f"rule: {rule_text(within_pct, max_lead_p95_s)}", self.spread_text()]
        if self.plan.soc_rule:
            lines.append(f"initial SoC: {self.plan.soc_rule}")
        for r in summary:
            n = int(r["fleet_size"])
            head = f"{self.plan.label(_combo(self.plan, r))}, {n} AGV{'' if n == 1 else 's'}"
            thr = _value_text(r, "throughput_per_hour", "tasks/h", 1)
            lead = _value_text(r, "lead_time_p95_s", "s", 0)
            lines.append(f"  {head}: {r['verdict']}; throughput {thr}; lead time p95 {lead}")
        lines += [r.describe(self.plan) for r in recs]
        return lines

    def _page_table(self, summary) -> list[dict]:
        out = []
        for r in summary:
            row = {"fleet size": r["fleet_size"]}
            for k in self.plan.param_keys:
                row[k] = r[k]
            row.update({
                "verdict": r["verdict"],
                "delivered / arrived": _value_text(r, "delivered_per_arrival_pct", "%", 1),
                "open-task trend": _value_text(r, "open_trend_per_hour", "/h", 1),
                "throughput": _value_text(r, "throughput_per_hour", "tasks/h", 1),
                "lead time p95": _value_text(r, "lead_time_p95_s", "s", 0),
                "utilisation": _value_text(r, "utilisation_pct", "%", 1),
                "energy per task": _value_text(r, "wh_per_task", "Wh", 1),
                "runs complete": f"{r['runs_complete']} of {r['seeds']}",
                "recommended": "yes" if r.get("recommended") else "",
                "_stable": r["stable"]})
            out.append(row)
        return out

    def _page_runs(self) -> list[dict]:
        out = []
        for spec in self.plan.runs:
            row = self.rows.get(spec.run_id)
            if row is None:
                continue
            page = self.runs_dir / spec.run_id / "report.html"
            out.append({"run": spec.run_id, "fleet": spec.fleet, "seed": spec.seed,
                        "complete": row.get("complete") is True, "reason": row.get("reason") or "",
                        "href": f"runs/{spec.run_id}/report.html" if page.exists() else None})
        return out

    def _plot_series(self, summary, recs) -> list[dict]:
        """Plain data for :func:`reports.sweep_plot.plot_sweep`: one series per parameter set.

        ``band`` per point: ``"ci95"`` (low/high the interval) or ``"min-max"`` (low/high
        the seeds' range)."""
        chosen = {r.params: r.fleet_size for r in recs}
        series = []
        for combo in self.plan.combos:
            rows = [r for r in summary if _combo(self.plan, r) == combo and r["runs_complete"]]
            if not rows:
                continue
            metrics = {}
            for m in ("throughput_per_hour", "lead_time_p95_s"):
                ci = [r[f"{m}_band"] == "ci95" for r in rows]
                metrics[m] = {
                    "mean": [_num(r, f"{m}_mean") for r in rows],
                    "low": [_num(r, f"{m}_ci95_low" if c else f"{m}_min") for r, c in zip(rows, ci)],
                    "high": [_num(r, f"{m}_ci95_high" if c else f"{m}_max")
                             for r, c in zip(rows, ci)],
                    "band": [r[f"{m}_band"] for r in rows]}
            series.append({
                "label": self.plan.label(combo),
                "fleet": [int(r["fleet_size"]) for r in rows],
                "stable": [r["stable"] for r in rows],
                "seeds": [int(r["runs_complete"]) for r in rows],
                "chosen": chosen.get(combo),
                **metrics,
            })
        return series

    def _plot_title(self) -> str:
        plan = self.plan
        hours = ", ".join(f"{h - w:g} h measured of {h:g} h" for h, w in self.measured())
        n = len(plan.seeds)
        band = "95 % CI" if n >= MIN_SEEDS_FOR_CI else f"min-max, no CI below {MIN_SEEDS_FOR_CI} seeds"
        return f"{plan.name}: {n} seed{'s' if n > 1 else ''} x {hours} (mean; {band})"

    def paths(self) -> list[Path]:
        return [p for p in (self.out / n for n in (SWEEP_CSV, SUMMARY_CSV, PLOT_PNG,
                                                   RECOMMENDATION_TXT, REPORT_HTML))
                if p.exists()]


def _value_text(row: dict, metric: str, unit: str, digits: int) -> str:
    """``mean unit (95 % CI low-high)`` or ``mean unit (min-max low-high, n = k)``."""
    mean = _num(row, f"{metric}_mean")
    if mean != mean:
        return "-"
    f = f"{{:.{digits}f}}"
    text = f"{f.format(mean)} {unit}"
    if row.get(f"{metric}_band") == "ci95":
        return (f"{text} (95 % CI {f.format(_num(row, f'{metric}_ci95_low'))} to "
                f"{f.format(_num(row, f'{metric}_ci95_high'))})")
    n = int(row.get("runs_complete") or 0)
    if n > 1:
        return (f"{text} (min-max {f.format(_num(row, f'{metric}_min'))} to "
                f"{f.format(_num(row, f'{metric}_max'))}, n = {n})")
    return f"{text} (n = {n})"
