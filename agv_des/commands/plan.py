"""``agv-des plan``: one AGV's path on a map with A* or an ant colony."""

from __future__ import annotations

import argparse
import json
import time

from agv_des.commands._args import cell_arg, positive_int
from planner import read_map
from planner.astar import astar

__all__ = ["add_parser", "run", "ALGORITHMS"]

ALGORITHMS = ("astar",)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan one AGV's path on a MovingAI map")
    p.add_argument("map", help="MovingAI .map file")
    p.add_argument("--start", type=cell_arg, required=True, metavar="X,Y")
    p.add_argument("--goal", type=cell_arg, required=True, metavar="X,Y")
    p.add_argument("--algo", choices=ALGORITHMS, default="astar")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=8)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    grid = read_map(args.map)
    t0 = time.perf_counter()
    result = astar(grid, args.start, args.goal, connectivity=args.connectivity)
    seconds = time.perf_counter() - t0
    path = [list(c) for c in result.cells]
    if args.json:
        print(json.dumps({"algo": args.algo, "length": result.length, "seconds": seconds,
                          "path": path, "history": list(result.history_best)}))
    else:
        print(f"{args.algo}: length {result.length:.4f} cells, {seconds * 1000:.2f} ms")
        print("path: " + " ".join(f"{x},{y}" for x, y in result.cells))
    return 0
