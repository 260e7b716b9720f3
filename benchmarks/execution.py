"""Imperfect execution: what turning, delays and the action dependency graph do to the
answers, and what the graph costs in wall time (issue 13).

Runs ``factory_20.toml`` (or ``--scenario``) for ``--hours`` over ``--seeds``, in four
variants measured side by side in one process, one after another:

* ``ideal``: no turning (``fleet.turn_s = 0``), no delays, the graph on;
* ``turning``: turning as the scenario ships it;
* ``delays``: turning, ``delay_prob`` 0.05 with a 10 s mean, breakdowns that strike while
  driving (``mtbf_h`` 2, ``mttr_min`` 5), the graph on;
* ``by_time``: the same, plans executed by their times only (``execution.robust = false``).

Prints mean throughput, lead time p95, the graph's waits, collisions and the smallest
separation per variant, and the wall time of each: the graph's cost is ``delays`` against
``by_time``. Run from the repository root while nothing else runs::

    .venv/bin/python benchmarks/execution.py --json benchmarks/results/execution.json
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import statistics
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _output import print_table, write_json  # noqa: E402 - beside this script

DELAYS = {"execution.delay_prob": 0.05, "execution.delay_mean_s": 10.0,
          "breakdowns.mtbf_h": 2.0, "breakdowns.mttr_min": 5.0}
VARIANTS = {
    "ideal": {"fleet.turn_s": 0},
    "turning": {},
    "delays": dict(DELAYS),
    "by_time": dict(DELAYS, **{"execution.robust": False}),
}


def _run(scenario: str, params: dict, seed: int, hours: float, out: str) -> dict:
    from agv_des.__main__ import main

    argv = ["run", scenario, "--hours", str(hours), "--seed", str(seed), "--out", out]
    for k, v in params.items():
        argv += ["--param", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    code = main(argv)
    row = next(csv.DictReader(open(pathlib.Path(out) / "shift_summary.csv")))
    row["exit_code"] = code
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "factory_20.toml"))
    p.add_argument("--hours", type=float, default=2.0)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    results: dict[str, list[dict]] = {name: [] for name in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            for name, params in VARIANTS.items():
                out = str(pathlib.Path(tmp) / f"{name}-{seed}")
                results[name].append(_run(args.scenario, params, seed, args.hours, out))
    rows, doc = [], {"scenario": args.scenario, "hours": args.hours, "seeds": args.seeds,
                     "variants": {}}
    for name, runs in results.items():
        def mean(key: str) -> float:
            return statistics.fmean(float(r[key]) for r in runs)

        summary = {
            "throughput_per_hour": mean("throughput_per_hour"),
            "lead_time_p95_s": mean("lead_time_p95_s"),
            "execution_wait_s": mean("execution_wait_s"),
            "lag_p95_s": mean("lag_p95_s"),
            "collisions": sum(int(r["collisions"]) for r in runs),
            "min_separation_m": min(float(r["min_separation_m"]) for r in runs),
            "complete": all(r["complete"] == "true" for r in runs),
            "wall_s": mean("wall_seconds"),
        }
        doc["variants"][name] = dict(summary, params=VARIANTS[name])
        rows.append([name, f"{summary['throughput_per_hour']:.1f}",
                     f"{summary['lead_time_p95_s']:.0f}", f"{summary['lag_p95_s']:.1f}",
                     f"{summary['execution_wait_s']:.0f}", summary["collisions"],
                     f"{summary['min_separation_m']:.2f}", summary["complete"],
                     f"{summary['wall_s']:.1f}"])
    print_table(["variant", "tasks/h", "lead p95 s", "lag p95 s", "graph wait s",
                 "collisions", "min sep m", "complete", "wall s"], rows)
    d, b = doc["variants"]["delays"]["wall_s"], doc["variants"]["by_time"]["wall_s"]
    doc["graph_wall_ratio"] = d / b if b else None
    print(f"graph cost: wall with the graph / by time only = {doc['graph_wall_ratio']:.2f}")
    write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
