"""Imperfect execution: what turning, delays and the action dependency graph do to the
answers, and what the graph costs in wall time (issue 13).

Runs ``factory_20.toml`` (or ``--scenario``) for ``--hours`` over ``--seeds`` seeds, in seven
variants measured side by side in one process, one after another (seed by seed, so load on
the machine hits every variant alike):

* ``ideal``: omnidirectional (``fleet.turn_s = 0``), no delays, the graph on;
* ``turning``: turning as the scenario ships it, no delays, the graph on;
* ``turning_by_time``: the same executed by the plans' times only (``execution.robust =
  false``): against ``turning`` it measures the graph's own wall-time cost, since both runs
  plan and drive almost the same routes;
* ``delays``: turning, ``delay_prob`` 0.05 with a 10 s mean, breakdowns that strike while
  driving (``mtbf_h`` 2, ``mttr_min`` 5), the graph on;
* ``delays_no_replan``: the same without re-planning late AGVs (``execution.replan =
  false``): an AGV that needs the cell a broken AGV stands in waits for the repair;
* ``delays_no_overtake``: the same without overtaking and re-planning: AGVs due after a late
  one in some cell wait for it there;
* ``delays_by_time``: the same by the plans' times only (the contrast: collisions and
  separation as they come).

Prints per variant the mean and the 95 % interval half-width over the seeds (Student t) of
throughput and lead times, the lag, the graph's holds, collisions, the smallest separation
and the wall time. Run from the repository root while nothing else runs::

    .venv/bin/python benchmarks/execution.py --seeds 5 --json benchmarks/results/execution.json
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import math
import pathlib
import statistics
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _output import print_table, write_json  # noqa: E402 - beside this script

DELAYS = {"execution.delay_prob": 0.05, "execution.delay_mean_s": 10.0,
          "breakdowns.mtbf_h": 2.0, "breakdowns.mttr_min": 5.0}
BY_TIME = {"execution.robust": False}
VARIANTS = {
    "ideal": {"fleet.turn_s": 0},
    "turning": {},
    "turning_by_time": dict(BY_TIME),
    "delays": dict(DELAYS),
    "delays_no_replan": dict(DELAYS, **{"execution.replan": False}),
    "delays_no_overtake": dict(DELAYS, **{"execution.overtake": False,
                                          "execution.replan": False}),
    "delays_by_time": dict(DELAYS, **BY_TIME),
}


def _run(scenario: str, params: dict, seed: int, hours: float, out: str) -> dict:
    from agv_des.cli import main

    argv = ["run", scenario, "--hours", str(hours), "--seed", str(seed), "--out", out]
    for k, v in params.items():
        argv += ["--param", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    out_dir = pathlib.Path(out)
    if not (out_dir / "shift_summary.csv").is_file():
        raise SystemExit(f"execution benchmark: the run {argv} ended with exit code {code} "
                         f"and no report")
    # an incomplete run (the watchdog ended a jammed fleet) is a result: its report covers
    # the simulated part and says complete=false
    row = next(csv.DictReader(open(out_dir / "shift_summary.csv")))
    vehicles = list(csv.DictReader(open(out_dir / "vehicles.csv")))
    for key in ("turning_s", "delayed_s", "held_s"):
        row[key] = sum(float(v[key]) for v in vehicles)
    return row


def _mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of the Student-t 95 % interval (NaN below two values)."""
    from agv_des.sweep.stats import mean_ci

    m, low, high = mean_ci(values)
    return m, (high - low) / 2.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "factory_20.toml"))
    p.add_argument("--hours", type=float, default=2.0)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help="comma-separated subset of " + ", ".join(VARIANTS))
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        p.error(f"--variants: unknown {', '.join(unknown)} (expected some of "
                f"{', '.join(VARIANTS)})")
    results: dict[str, list[dict]] = {name: [] for name in names}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            for name in names:
                out = str(pathlib.Path(tmp) / f"{name}-{seed}")
                row = _run(args.scenario, VARIANTS[name], seed, args.hours, out)
                results[name].append(row)
                print(f"seed {seed} {name}: {row['throughput_per_hour']} tasks/h, wall "
                      f"{float(row['wall_seconds']):.1f} s", file=sys.stderr)
    doc = {"scenario": args.scenario, "hours": args.hours, "seeds": args.seeds, "variants": {}}
    rows = []
    for name, runs in results.items():
        fleet_s = sum(float(r["fleet_size"]) for r in runs) * args.hours * 3600.0

        def stat(key: str) -> tuple[float, float]:
            return _mean_ci([float(r[key]) for r in runs])

        summary = {
            "throughput_per_hour": stat("throughput_per_hour"),
            "lead_time_mean_s": stat("lead_time_mean_s"),
            "lead_time_p95_s": stat("lead_time_p95_s"),
            "tasks_open_at_end": stat("tasks_open_at_end"),
            "utilisation_pct": stat("utilisation_pct"),
            "lag_p95_s": stat("lag_p95_s"),
            "lag_max_s": max(float(r["lag_max_s"]) for r in runs),
            "turning_pct": 100.0 * sum(r["turning_s"] for r in runs) / fleet_s,
            "delayed_pct": 100.0 * sum(r["delayed_s"] for r in runs) / fleet_s,
            "held_pct": 100.0 * sum(r["held_s"] for r in runs) / fleet_s,
            "reroutes": stat("reroutes"),
            "overtakes": stat("overtakes"),
            "collisions": sum(int(r["collisions"]) for r in runs),
            "min_separation_m": min(float(r["min_separation_m"]) for r in runs),
            "complete": all(r["complete"] == "true" for r in runs),
            "wall_s": statistics.fmean(float(r["wall_seconds"]) for r in runs),
            "per_seed": [{k: r[k] for k in ("seed", "throughput_per_hour", "lead_time_mean_s",
                                            "lead_time_p95_s", "collisions", "min_separation_m",
                                            "wall_seconds")} for r in runs],
        }
        doc["variants"][name] = dict(summary, params=VARIANTS[name])

        def pm(v: tuple[float, float], fmt: str) -> str:
            return f"{v[0]:{fmt}} ± {v[1]:{fmt}}" if math.isfinite(v[1]) else f"{v[0]:{fmt}}"

        rows.append([name, pm(summary["throughput_per_hour"], ".1f"),
                     pm(summary["lead_time_mean_s"], ".0f"), pm(summary["lead_time_p95_s"], ".0f"),
                     pm(summary["utilisation_pct"], ".1f"), f"{summary['lag_p95_s'][0]:.1f}",
                     f"{summary['turning_pct']:.1f}", f"{summary['delayed_pct']:.1f}",
                     f"{summary['held_pct']:.1f}", summary["collisions"],
                     f"{summary['min_separation_m']:.2f}", summary["complete"],
                     f"{summary['wall_s']:.1f}"])
    print_table(["variant", "tasks/h", "lead mean s", "lead p95 s", "util %", "lag p95 s",
                 "turning %", "delayed %", "held %", "collisions", "min sep m", "complete",
                 "wall s"], rows)
    for robust, by_time in (("turning", "turning_by_time"), ("delays", "delays_by_time")):
        if robust in doc["variants"] and by_time in doc["variants"]:
            a, b = doc["variants"][robust]["wall_s"], doc["variants"][by_time]["wall_s"]
            doc[f"wall_ratio_{robust}"] = a / b
            print(f"wall {robust} / {by_time} = {a / b:.2f}")
    write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
