"""``agv-des sweep``: run a scenario over fleet sizes, parameter values and seeds, in parallel.

Exit codes: 0 when every run completed; 1 when a run failed or stopped early (recorded in
``sweep.csv`` with ``complete=false`` and the reason; the summary covers the others); 2 for
bad input; 130 after SIGINT (Ctrl-C) and 143 after SIGTERM, with every finished run kept.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time

from agv_des.commands._args import check_writable_dir, positive_float, positive_int, writable_dir

__all__ = ["add_parser", "run", "default_out_dir"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a scenario over fleet sizes, parameter values and "
                                     "seeds (process pool or Dask) and recommend a fleet size")
    p.add_argument("scenario", help="scenario TOML file (see scenarios/README.md)")
    p.add_argument("--fleet", required=True, metavar="SIZES",
                   help="fleet sizes: N, A:B[:STEP] (inclusive: 4:20:4 is 4, 8, 12, 16, 20) "
                        "or a comma-separated mix (12,16,20 or 2,4:8:2); at most 200 sizes "
                        "of at most 10000 AGVs")
    p.add_argument("--seeds", type=int, default=5, metavar="N",
                   help="replications with seeds 0..N-1, the same for every fleet size "
                        "(common random numbers; default 5, at most 10000; intervals from 3)")
    p.add_argument("--hours", type=positive_float, help="shift length in hours (may be fractional)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2",
                   help="also sweep a scenario value (dotted key, TOML values); repeatable, "
                        "the sweep runs every combination")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="parallel simulations (default: the number of cores; with "
                        "--scheduler local the LocalCluster's workers)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask distributed scheduler (tcp://host:8786), or 'local' "
                        "for a LocalCluster; default: a local process pool")
    p.add_argument("--out", metavar="DIR", type=writable_dir, help="sweep folder (default runs/<scenario>-sweep); "
                                                "rerunning into it skips finished runs")
    p.add_argument("--run-timeout", type=positive_float, metavar="S",
                   help="stop a run still going after S seconds of wall time and record it "
                        "as failed (default 300 s + a tenth of the simulated time)")
    p.add_argument("--within", type=float, default=2.0, metavar="PCT",
                   help="recommendation: within PCT %% of the best mean throughput (default 2)")
    p.add_argument("--max-lead-p95", type=positive_float, metavar="S",
                   help="recommendation: mean lead time p95 at most S seconds")
    p.set_defaults(handler=run)


def default_out_dir(name: str) -> str:
    return os.path.join("runs", f"{name}-sweep")


class _QuietDask(logging.Filter):
    """Drops Dask's INFO chatter (cluster start and stop) unless -v was given."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING or not record.name.startswith("distributed")


class _Terminated(BaseException):
    """SIGTERM arrived: stop like Ctrl-C, exit 143."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated()


def run(args: argparse.Namespace) -> int:
    from agv_des.config import load_scenario
    from agv_des.sweep import Sweep, parse_fleet, parse_param_values, plan_sweep

    fleets = parse_fleet(args.fleet)
    params = [parse_param_values(p) for p in args.param]
    if not 0.0 <= args.within < 100.0:
        from agv_des.errors import UsageError

        raise UsageError(f"--within: expected a percentage from 0 to below 100, got {args.within:g}")
    scenario = load_scenario(args.scenario)
    plan = plan_sweep(scenario, fleets=fleets, seeds=args.seeds, params=params, hours=args.hours)
    out = args.out or default_out_dir(plan.name)
    check_writable_dir(out)
    quiet = _QuietDask()
    if not logging.getLogger().isEnabledFor(logging.INFO):
        for handler in logging.getLogger().handlers:
            handler.addFilter(quiet)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    t0 = time.perf_counter()
    sweep = None
    try:
        with Sweep(plan, out) as sweep:
            total, skipped = len(plan.runs), len(sweep.done)
            with _Progress(total, skipped, plan.name) as bar:
                results = sweep.run(workers=args.workers, scheduler=args.scheduler,
                                    on_result=bar.update, run_timeout_s=args.run_timeout)
            recs = sweep.finish(within_pct=args.within, max_lead_p95_s=args.max_lead_p95)
            summary = sweep.summary
            rows = sweep.sweep_rows()
            paths = sweep.paths()
    except (KeyboardInterrupt, _Terminated) as exc:
        code = 143 if isinstance(exc, _Terminated) else 130
        name = "SIGTERM" if code == 143 else "SIGINT"
        kept = f"{len(sweep.done)} of {len(plan.runs)} runs finished and kept in " \
               f"{os.path.abspath(out)}; " if sweep is not None else ""
        print(f"agv-des: sweep interrupted by {name}: {kept}rerun the same command to continue",
              file=sys.stderr)
        return code
    finally:
        signal.signal(signal.SIGTERM, previous)
        for handler in logging.getLogger().handlers:
            handler.removeFilter(quiet)
    failed = sum(1 for r in results if r.error is not None)
    where = f"Dask {args.scheduler}" if args.scheduler else "a local process pool"
    print(f"{plan.name}: {total} runs ({len(results)} run now, {skipped} already done, "
          f"{failed} failed) in {time.perf_counter() - t0:.1f} s on {where}")
    for line in sweep.report_lines(summary, recs, args.within, args.max_lead_p95):
        print(line)
    print(f"sweep: {os.path.abspath(out)}/ ({', '.join(p.name for p in paths)})")
    bad = [r for r in rows if r.get("complete") is not True]
    if bad:
        print(f"agv-des: {len(bad)} of {total} runs failed or stopped early (complete=false; "
              f"see reason in sweep.csv); rerun the same command to retry failed runs",
              file=sys.stderr)
        return 1
    return 0


def _clock(seconds: float) -> str:
    s = max(int(round(seconds)), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class _Progress:
    """Runs done / total: a tqdm bar with the estimated time left on a terminal; otherwise
    one line per finished run on stderr (run, outcome, count, elapsed, estimate left)."""

    def __init__(self, total: int, done: int, name: str, *, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total, self.done, self.name = total, done, name
        self.start_done = done
        self.failed = 0
        self.t0 = time.monotonic()
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", desc=name, file=self.stream,
                            dynamic_ncols=True, leave=False)

    def update(self, result) -> None:
        self.done += 1
        bad = result.error is not None or not result.complete
        self.failed += bad
        if self.bar is not None:
            if bad:
                self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(1)
            return
        elapsed = time.monotonic() - self.t0
        ran = self.done - self.start_done
        left = (self.total - self.done) * elapsed / ran if ran else 0.0
        what = "complete" if not bad else f"FAILED: {result.error or result.row.get('reason')}"
        print(f"{self.name}: run {result.spec.run_id} {what} ({self.done}/{self.total} runs, "
              f"{_clock(elapsed)} elapsed, about {_clock(left)} left)", file=self.stream,
              flush=True)

    def __enter__(self) -> "_Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
