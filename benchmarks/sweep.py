"""Sweep benchmark: a fleet-size sweep on every core against the same runs one at a time.

Goal (issue 6): ``factory_20.toml`` over fleet 4:20:4 with 3 seeds (15 runs of 8 h) finishes
in <= 2 x (total single-run time / cores). Run from the repository root while nothing else
runs on the machine (the goal case takes about three times the sweep: the serial reference
first, then the sweep)::

    .venv/bin/python benchmarks/sweep.py --json benchmarks/results/sweep.json
    .venv/bin/python benchmarks/sweep.py --hours 0.5            # a quick check that it works

Measures:

* the sweep: ``agv_des.sweep`` on a local process pool with ``--workers`` (default: the
  cores), or ``--scheduler local`` / an address; wall time from plan to summary;
* the single-run times, by ``--reference``:
  ``serial`` (default) runs the same runs one after another (one worker, each still in a
  fresh process) and sums their ``run_wall_seconds`` (scenario in, report out, measured in
  the worker: process start-up is not counted, which makes the ratio stricter);
  ``sweep`` sums the sweep's own per-run times (no extra runs, but runs sharing the cores
  are slower, so the ratio looks better than it is).

ratio = sweep wall / (total single-run time / cores); goal <= 2.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _output import print_table, write_json  # noqa: E402 - beside this script


def _sweep(scenario, fleets, seeds, hours, out, *, workers, scheduler=None) -> dict:
    from agv_des.sweep import Sweep, plan_sweep

    t0 = time.perf_counter()
    plan = plan_sweep(scenario, fleets=fleets, seeds=seeds, hours=hours)
    with Sweep(plan, out) as sweep:
        if sweep.done:
            raise SystemExit(f"{out}: holds finished runs; the benchmark needs an empty folder")
        t1 = time.perf_counter()
        results = sweep.run(workers=workers, scheduler=scheduler)
        t2 = time.perf_counter()
        recs = sweep.finish()
        t3 = time.perf_counter()
    per_run = {r.spec.run_id: float(r.row.get("run_wall_seconds") or 0.0) for r in results}
    by_fleet = {}
    for r in results:
        by_fleet.setdefault(r.spec.fleet, []).append(float(r.row.get("run_wall_seconds") or 0.0))
    failed = [r.spec.run_id for r in results if r.error is not None or not r.complete]
    return {"wall_s": t3 - t0, "plan_s": t1 - t0, "run_s": t2 - t1, "finish_s": t3 - t2,
            "runs": len(results), "failed": failed, "workers": workers,
            "scheduler": scheduler, "sum_run_s": sum(per_run.values()), "per_run_s": per_run,
            "mean_run_s_by_fleet": {n: statistics.fmean(v) for n, v in sorted(by_fleet.items())},
            "recommended": [r.fleet_size for r in recs]}


def main(argv: list[str] | None = None) -> int:
    from agv_des.config import load_scenario
    from agv_des.sweep import default_workers, parse_fleet

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "factory_20.toml"))
    p.add_argument("--fleet", default="4:20:4", metavar="A:B[:STEP]")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--hours", type=float, default=8.0)
    p.add_argument("--workers", type=int, help="sweep workers (default: the cores)")
    p.add_argument("--scheduler", help="Dask scheduler address or 'local' (default: process pool)")
    p.add_argument("--reference", choices=("serial", "sweep"), default="serial")
    p.add_argument("--keep", metavar="DIR", help="keep the sweep folders under DIR")
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)

    cores = default_workers()
    workers = args.workers or cores
    scenario = load_scenario(args.scenario)
    fleets = parse_fleet(args.fleet)
    results: dict[str, object] = {
        "scenario": scenario.name, "fleet": list(fleets), "seeds": args.seeds,
        "hours": args.hours, "cores": cores, "load_avg_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="agv-bench-sweep-") as tmp:
        base = pathlib.Path(args.keep) if args.keep else pathlib.Path(tmp)
        serial = None
        if args.reference == "serial":
            serial = _sweep(scenario, fleets, args.seeds, args.hours, base / "serial", workers=1)
            results["serial"] = serial
        par = _sweep(scenario, fleets, args.seeds, args.hours, base / "sweep", workers=workers,
                     scheduler=args.scheduler)
        results["sweep"] = par
    results["load_avg_end"] = os.getloadavg()
    single = serial["sum_run_s"] if serial is not None else par["sum_run_s"]
    ratio = par["wall_s"] / (single / cores) if single > 0 else float("nan")
    results.update({"total_single_run_s": single, "reference": args.reference, "ratio": ratio,
                    "goal": 2.0, "ok": ratio <= 2.0})

    n = len(fleets) * args.seeds
    rows = []
    if serial is not None:
        rows.append(("serial reference (1 worker)", n, 1, f"{serial['wall_s']:.1f} s",
                     f"{serial['sum_run_s']:.1f} s", ""))
    where = f"Dask {args.scheduler}" if args.scheduler else "process pool"
    rows.append((f"sweep ({where}, {workers} workers)", n, workers, f"{par['wall_s']:.1f} s",
                 f"{par['sum_run_s']:.1f} s", ""))
    rows.append((f"ratio sweep / (single total / {cores} cores)", "", "", f"{ratio:.2f}", "",
                 "<= 2"))
    head = ("case", "runs", "workers", "wall", "sum of run times", "goal")
    print(f"{scenario.name}: fleet {args.fleet} x {args.seeds} seeds x {args.hours:g} h; "
          f"single-run times from the {args.reference} runs")
    print_table(head, rows)
    print("mean run time by fleet size: " + ", ".join(
        f"{k}: {v:.1f} s" for k, v in (serial or par)["mean_run_s_by_fleet"].items()))
    failed = (serial["failed"] if serial else []) + par["failed"]
    if failed:
        print(f"runs not complete: {', '.join(failed)}")
    print(f"recommended fleet size: {par['recommended']}")
    print(f"load average at start: {results['load_avg_start']}, at end: {results['load_avg_end']}")
    write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
