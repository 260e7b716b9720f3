"""``agv-des plan``: one AGV's path on a map with an ant colony (default IAC) or A*."""

from __future__ import annotations

import argparse
import json
import math
import time

from agv_des.commands._args import cell_arg, nonneg_int, positive_int
from agv_des.errors import UsageError
from planner import read_map
from planner.aco import ALGORITHMS as COLONIES
from planner.aco import warm_up
from planner.astar import astar

__all__ = ["add_parser", "run", "check_limits", "ALGORITHMS", "MAX_ANTS", "MAX_ITERATIONS",
           "MAX_WALKS", "MAX_ANT_CELLS"]

ALGORITHMS = ("iac", "iac-paper", "mmas", "acs", "astar")
#: Limits of the colonies' options, checked before any work: ants and iterations each, the
#: walks in all (time) and ants x map cells (each ant keeps per-cell arrays: memory).
MAX_ANTS = 10_000
MAX_ITERATIONS = 100_000
MAX_WALKS = 10_000_000
MAX_ANT_CELLS = 200_000_000


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan one AGV's path on a MovingAI map",
                       description="Plan one AGV's path. Prints the length in cells (diagonal "
                                   "= sqrt 2), the planning wall time (compilation excluded) "
                                   "and the path.")
    p.add_argument("map", help="MovingAI .map file")
    p.add_argument("--start", type=cell_arg, required=True, metavar="X,Y")
    p.add_argument("--goal", type=cell_arg, required=True, metavar="X,Y")
    p.add_argument("--algo", choices=ALGORITHMS, default="iac",
                   help="planner (default: iac)")
    p.add_argument("--ants", type=positive_int, default=40, metavar="N",
                   help=f"ants per iteration (colonies; default 40, at most {MAX_ANTS})")
    p.add_argument("--iterations", type=positive_int, default=200, metavar="N",
                   help=f"iterations (colonies; default 200, at most {MAX_ITERATIONS}; "
                        f"ants x iterations at most {MAX_WALKS})")
    p.add_argument("--seed", type=nonneg_int, default=None, metavar="N",
                   help="random seed (colonies; default: fresh entropy)")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=8)
    p.add_argument("--corner-cutting", action="store_true",
                   help="let diagonal moves pass blocked corners (off by default)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: algo, length, seconds, path, history, ...")
    p.set_defaults(handler=run)


def check_limits(ants: int, iterations: int, cells: int | None = None) -> None:
    """Raise :class:`UsageError` if a colony of ``ants`` x ``iterations`` (on a map of
    ``cells``) is beyond the limits (:data:`MAX_ANTS`, :data:`MAX_ITERATIONS`,
    :data:`MAX_WALKS`, :data:`MAX_ANT_CELLS`)."""
    if ants > MAX_ANTS:
        raise UsageError(f"--ants: expected at most {MAX_ANTS}, got {ants}")
    if iterations > MAX_ITERATIONS:
        raise UsageError(f"--iterations: expected at most {MAX_ITERATIONS}, got {iterations}")
    if ants * iterations > MAX_WALKS:
        raise UsageError(f"--ants x --iterations: expected at most {MAX_WALKS} walks, got "
                         f"{ants} x {iterations} = {ants * iterations}")
    if cells is not None and ants * cells > MAX_ANT_CELLS:
        raise UsageError(f"--ants: {ants} ants on a map of {cells} cells: expected ants x cells "
                         f"at most {MAX_ANT_CELLS} (memory), so at most "
                         f"{MAX_ANT_CELLS // cells} ants on this map")


def run(args: argparse.Namespace) -> int:
    if args.algo != "astar":
        check_limits(args.ants, args.iterations)  # before the map is even read
    grid = read_map(args.map)
    if args.algo != "astar":
        check_limits(args.ants, args.iterations, grid.width * grid.height)
    rule = dict(connectivity=args.connectivity, corner_cutting=args.corner_cutting)
    if args.algo == "astar":
        t0 = time.perf_counter()
        result = astar(grid, args.start, args.goal, **rule)
    else:
        warm_up()  # load the compiled kernel before the clock starts
        t0 = time.perf_counter()
        result = COLONIES[args.algo](grid, args.start, args.goal, seed=args.seed,
                                     ants=args.ants, iterations=args.iterations, **rule)
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({
            "algo": args.algo, "length": result.length, "seconds": seconds,
            "path": [list(c) for c in result.cells],
            "history": [_finite(x) for x in result.history_best],
            "history_mean": [_finite(x) for x in result.history_mean],
            "converged_at": result.converged_at, "seed": args.seed,
            "connectivity": args.connectivity, "corner_cutting": args.corner_cutting,
        }))
    else:
        extra = f", best found in iteration {result.converged_at}" if result.history_best else ""
        print(f"{args.algo}: length {result.length:.4f} cells, {seconds * 1000:.2f} ms{extra}")
        print("path: " + " ".join(f"{x},{y}" for x, y in result.cells))
    return 0


def _finite(x: float) -> float | None:
    # JSON has no infinity; an iteration in which no ant arrived is null
    return x if math.isfinite(x) else None
