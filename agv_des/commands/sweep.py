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

from agv_des.commands._args import positive_float, positive_int

__all__ = ["add_parser", "run", "default_out_dir"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a scenario over fleet sizes, parameter values and "
                                     "seeds (process pool or Dask) and recommend a fleet size")
    p.add_argument("scenario", help="scenario TOML file (see scenarios/README.md)")
    p.add_argument("--fleet", required=True, metavar="A:B[:STEP]",
                   help="fleet sizes, inclusive: 4:20:4 is 4, 8, 12, 16, 20")
    p.add_argument("--seeds", type=int, default=5, metavar="N",
                   help="replications with seeds 0..N-1, the same for every fleet size "
                        "(common random numbers; default 5)")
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
    p.add_argument("--out", metavar="DIR", help="sweep folder (default runs/<scenario>-sweep); "
                                                "rerunning into it skips finished runs")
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
    from agv_des.sweep import Sweep, parse_fleet, parse_param_values, plan_sweep, rule_text

    fleets = parse_fleet(args.fleet)
    params = [parse_param_values(p) for p in args.param]
    if not 0.0 <= args.within < 100.0:
        from agv_des.errors import UsageError

        raise UsageError(f"--within: expected a percentage from 0 to below 100, got {args.within:g}")
    scenario = load_scenario(args.scenario)
    plan = plan_sweep(scenario, fleets=fleets, seeds=args.seeds, params=params, hours=args.hours)
    out = args.out or default_out_dir(plan.name)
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
                                    on_result=bar.update)
            recs = sweep.finish(within_pct=args.within, max_lead_p95_s=args.max_lead_p95)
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
    print(f"rule: {rule_text(args.within, args.max_lead_p95)}")
    for rec in recs:
        print(rec.describe(plan))
    print(f"sweep: {os.path.abspath(out)}/ ({', '.join(p.name for p in paths)})")
    bad = [r for r in rows if r.get("complete") is not True]
    if bad:
        print(f"agv-des: {len(bad)} of {total} runs failed or stopped early (complete=false; "
              f"see reason in sweep.csv); rerun the same command to retry failed runs",
              file=sys.stderr)
        return 1
    return 0


class _Progress:
    """A tqdm bar over runs on a terminal; silent otherwise."""

    def __init__(self, total: int, done: int, name: str) -> None:
        self.bar = None
        self.failed = 0
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", desc=name, file=sys.stderr,
                            dynamic_ncols=True, leave=False)

    def update(self, result) -> None:
        if self.bar is None:
            return
        if result.error is not None or not result.complete:
            self.failed += 1
            self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(1)

    def __enter__(self) -> "_Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
