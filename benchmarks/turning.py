"""SIPP with turning in place against SIPP without it, on one MovingAI map (issue 13).

Protocol: on ``--map`` (4-connected), the first ``--traffic`` rows of the scen file are
planned one after another by SIPP (each against the plans before it, arrived agents parked;
a row without a plan is skipped) and form the reservation table. The next ``--queries`` rows
are then single-agent SIPP queries against that table, none reserved. Each query runs
``--repeat`` times; its fastest run counts. Configurations:

* ``turn_steps=0``: this tree, the default call (must be as fast as before);
* ``turn_steps=T`` (``--turn-steps``, 2 by default), every agent starting east (heading 0);
* ``baseline``: with ``--baseline DIR``, the same default call of the ``planner`` package of
  another checkout (e.g. ``git archive main planner | tar -x -C /tmp/main``), in a child
  process so that the two packages do not meet.

The plans of ``turn_steps=0`` and the baseline must be identical (checked: a digest of all
cells). Compilation is excluded (one warm-up query first).

Usage::

    python benchmarks/turning.py
    python benchmarks/turning.py --baseline /tmp/main --json /tmp/turning.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "benchmarks" / "movingai"


def _rows(scen: pathlib.Path) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    out = []
    for line in scen.read_text().splitlines()[1:]:
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) >= 8:
            out.append(((int(f[4]), int(f[5])), (int(f[6]), int(f[7]))))
    return out


def measure(map_path: str, scen_path: str, traffic: int, queries: int, repeat: int,
            turn_steps: int | None) -> dict:
    """Time the queries in this process; ``turn_steps=None`` is the default call (no turn
    arguments at all, so that an older ``planner`` without them runs it too)."""
    import planner
    from planner.errors import NoPathError
    from planner.grid import read_map
    from planner.reservations import ReservationTable
    from planner.sipp import sipp

    grid = read_map(map_path)
    rows = _rows(pathlib.Path(scen_path))
    table = ReservationTable(grid)
    kw = {} if turn_steps is None else {"turn_steps": turn_steps, "heading": 0}
    planned = 0
    for i, (s, g) in enumerate(rows[:traffic]):
        try:
            table.reserve(sipp(grid, s, g, reservations=table, agent=i, connectivity=4))
            planned += 1
        except NoPathError:
            pass
    ask = rows[traffic:traffic + queries]
    sipp(grid, ask[0][0], ask[0][1], reservations=table, agent=10 ** 6, **kw)   # warm-up
    digest = hashlib.sha256()
    seconds, costs, failed = 0.0, 0, 0
    for j, (s, g) in enumerate(ask):
        best = float("inf")
        plan = None
        for _ in range(repeat):
            t = time.perf_counter()
            try:
                plan = sipp(grid, s, g, reservations=table, agent=10 ** 6 + j, connectivity=4,
                            **kw)
            except NoPathError:
                plan = None
            best = min(best, time.perf_counter() - t)
        seconds += best
        if plan is None:
            failed += 1
            digest.update(b"none")
        else:
            costs += plan.cost
            digest.update(repr(plan.cells).encode())
    return {"planner": str(pathlib.Path(planner.__file__).parent),
            "map": pathlib.Path(map_path).stem, "traffic_planned": planned,
            "queries": len(ask), "failed": failed, "total_ms": round(1000 * seconds, 2),
            "mean_ms": round(1000 * seconds / len(ask), 3), "sum_of_costs": costs,
            "digest": digest.hexdigest()[:16]}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--map", default="warehouse-10-20-10-2-1")
    p.add_argument("--scen", default="random-1")
    p.add_argument("--traffic", type=int, default=100)
    p.add_argument("--queries", type=int, default=100)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--turn-steps", type=int, default=2)
    p.add_argument("--baseline", help="a checkout whose planner package is the baseline")
    p.add_argument("--json", help="write the rows here")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    map_path = str(DATA / "maps" / f"{args.map}.map")
    scen_path = str(DATA / "scen" / f"{args.map}-{args.scen}.scen")
    common = (map_path, scen_path, args.traffic, args.queries, args.repeat)
    if args.child:
        print(json.dumps(measure(*common, None)))
        return 0
    sys.path.insert(0, str(ROOT))
    rows = {}
    if args.baseline:
        out = subprocess.run(
            [sys.executable, str(pathlib.Path(__file__).resolve()), "--child", "--map", args.map,
             "--scen", args.scen, "--traffic", str(args.traffic), "--queries",
             str(args.queries), "--repeat", str(args.repeat)],
            env={"PYTHONPATH": str(pathlib.Path(args.baseline).resolve()), "PATH": ""},
            capture_output=True, text=True, check=False)
        if out.returncode != 0:
            print(out.stderr, file=sys.stderr)
            return 1
        rows["baseline"] = json.loads(out.stdout)
    rows["turn_steps=0"] = measure(*common, None)
    rows[f"turn_steps={args.turn_steps}"] = measure(*common, args.turn_steps)
    print(f"{'configuration':<16} {'total ms':>9} {'ms/query':>9} {'SoC':>7} {'failed':>6}  digest")
    for name, r in rows.items():
        print(f"{name:<16} {r['total_ms']:>9.1f} {r['mean_ms']:>9.3f} {r['sum_of_costs']:>7} "
              f"{r['failed']:>6}  {r['digest']}")
    if "baseline" in rows and rows["baseline"]["digest"] != rows["turn_steps=0"]["digest"]:
        print("turn_steps=0 plans differ from the baseline's", file=sys.stderr)
        return 1
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
