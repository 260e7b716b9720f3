"""``agv-des mapf``: prioritized planning of the first K agents of a MovingAI scen file.

Agent i is the i-th row (MovingAI protocol), 4-connected by default, and dt = 0 (plain vertex
and swap conflicts, the benchmark's model) unless ``--dt-steps N``. The plan is checked by the
validator before anything is reported. Priority ``distance`` (the default: shortest trip
first) and ``given`` (row order) retry failed batches with other orders until the time limit;
``battery`` keeps its order and never retries (scen files carry no battery levels, so all
agents are equal and the order falls back to the tie-break, the row order).

Anytime improvement: once a solution is found, large neighbourhood search
(:mod:`planner.lns`, MAPF-LNS) keeps lowering its sum of costs until ``--time-limit`` (the
whole call's budget, default 10 s); ``--no-improve`` stops at the first solution.

Limits (checked before any work): ``--dt-steps`` at most :data:`MAX_DT_STEPS`,
``--time-limit`` at most :data:`MAX_TIME_LIMIT_S`.

Exit codes: 0 solved; 1 the planner gave up (failure or time limit), with ``solved: false``;
2 malformed or unsolvable input (a goal walled off from its start, shared cells).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from agv_des.commands._args import nonneg_int, positive_float, positive_int
from agv_des.commands.mapf_io import check_scen, read_scen, write_solution
from agv_des.errors import UsageError
from planner import read_map
from planner.lns import improve
from planner.prioritized import Agent, prioritized_plan
from planner.reservations import ReservationTable
from planner.registry import FLEET_PLANNERS, single_agent
from planner.validate import validate

__all__ = ["add_parser", "run"]

_RETRIES = 100_000   # bounded in practice by --time-limit
#: Largest safety window (steps): the reservation table grows with it.
MAX_DT_STEPS = 100
#: Longest time limit (s).
MAX_TIME_LIMIT_S = 86_400.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mapf", help="plan the first K agents of a MovingAI scen file")
    p.add_argument("map", help="MovingAI .map file")
    p.add_argument("scen", help="MovingAI .scen file (agent i = row i)")
    p.add_argument("--agents", type=positive_int, required=True, metavar="K",
                   help="plan the first K rows")
    p.add_argument("--planner", choices=tuple(FLEET_PLANNERS), default="pp-sipp",
                   help="single-AGV planner inside prioritized planning (default pp-sipp)")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=4,
                   help="moves per step (default 4, the benchmark's)")
    p.add_argument("--priority", choices=("battery", "given", "distance"), default="distance",
                   help="planning order (default distance: shortest trip first; given and "
                        "distance retry other orders until the time limit)")
    p.add_argument("--time-limit", type=positive_float, default=10.0, metavar="S",
                   help="the whole budget in seconds: give up, or stop improving, after S "
                        f"(default 10, at most {MAX_TIME_LIMIT_S:g})")
    p.add_argument("--no-improve", dest="improve", action="store_false",
                   help="stop at the first solution (no large neighbourhood search)")
    p.add_argument("--dt-steps", type=nonneg_int, default=0, metavar="N",
                   help=f"safety window dt in steps (default 0, at most {MAX_DT_STEPS})")
    p.add_argument("--out", metavar="CSV", help="write the solution (agent,t,x,y)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.dt_steps > MAX_DT_STEPS:
        raise UsageError(f"--dt-steps: expected at most {MAX_DT_STEPS}, got {args.dt_steps}")
    if args.time_limit > MAX_TIME_LIMIT_S:
        raise UsageError(f"--time-limit: expected at most {MAX_TIME_LIMIT_S:g} s, "
                         f"got {args.time_limit:g}")
    t_begin = time.perf_counter()
    grid = read_map(args.map)
    entries = read_scen(args.scen, limit=args.agents)
    if len(entries) < args.agents:
        raise UsageError(f"--agents {args.agents}: {args.scen} has only {len(entries)} agents")
    check_scen(entries, grid, source=args.scen)
    agents = [Agent(i, e.start, e.goal, battery=100.0) for i, e in enumerate(entries)]
    table = ReservationTable(grid, dt_steps=args.dt_steps)
    lower_bound = sum(int(table.step_distances(a.goal, args.connectivity)[grid.index(a.start)])
                      for a in agents if a.start != a.goal)
    res = prioritized_plan(grid, agents, reservations=table, planner=single_agent(args.planner),
                           connectivity=args.connectivity, priority=args.priority,
                           restarts=0 if args.priority == "battery" else _RETRIES, seed=0,
                           time_limit=args.time_limit, commit=False)
    plans, cost, initial, lns = res.plans, res.sum_of_costs, res.sum_of_costs, None
    left = args.time_limit - (time.perf_counter() - t_begin)
    if res.solved and args.improve and left > 0.01:
        lns = improve(grid, agents, res.plans, time_limit=left, seed=0, dt_steps=args.dt_steps,
                      connectivity=args.connectivity)
        plans, cost = lns.plans, lns.sum_of_costs
    seconds = time.perf_counter() - t_begin
    if res.solved:
        validate(grid, plans, agents=agents, connectivity=args.connectivity,
                 dt_steps=args.dt_steps)
        if args.out:
            write_solution(args.out, plans)
    makespan = max((p.end_time for p in plans.values()), default=0) if res.solved else None
    if args.json:
        print(json.dumps({
            "solved": res.solved, "planner": args.planner, "agents": len(agents),
            "sum_of_costs": cost if res.solved else None,
            "initial_sum_of_costs": initial if res.solved else None,
            "makespan": makespan,
            "lower_bound": lower_bound, "seconds": seconds, "plan_seconds": res.seconds,
            "restarts": res.restarts,
            "lns_iterations": lns.iterations if lns else 0,
            "lns_improvements": lns.improvements if lns else 0,
            "failed_agent": res.failed_agent, "reason": res.reason or None,
        }))
    elif res.solved:
        gap = (cost / lower_bound - 1) * 100 if lower_bound else 0.0
        better = (f"; improved from {initial} by {lns.iterations} LNS rounds"
                  if lns is not None else "")
        print(f"{args.planner}: {len(agents)} agents solved in {res.seconds * 1000:.1f} ms "
              f"({res.restarts} restarts); sum of costs {cost} "
              f"(lower bound {lower_bound}, +{gap:.1f} %){better}, makespan {makespan}; "
              f"{seconds:.2f} s in all")
        if args.out:
            print(f"solution: {args.out}")
    else:
        print(f"{args.planner}: not solved after {res.seconds:.2f} s ({res.restarts} restarts): "
              f"agent {res.failed_agent}: {res.reason}", file=sys.stdout)
    return 0 if res.solved else 1
