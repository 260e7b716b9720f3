"""What the colony cache buys pp-iac: repeated dispatches between a floor's sites, planned
with and without :class:`planner.pp_iac.ColonyCache`, side by side (pp-sipp as reference).

Run from the repository root::

    .venv/bin/python benchmarks/pp_iac_cache.py                       # factory_large, 20 AGVs
    .venv/bin/python benchmarks/pp_iac_cache.py --map ../shared/benchmarks/movingai/maps/warehouse-10-20-10-2-1.map \\
        --agvs 100 --sites 120 --batches 150
    .venv/bin/python benchmarks/pp_iac_cache.py --json benchmarks/results/pp_iac_cache.json

The dispatch loop is a shift in miniature, without SimPy or SUMO: AGVs start on the depots
(or on random free cells), every AGV that has arrived by the batch step gets a random free
site as its next goal, and the batch is planned by ``prioritized_plan`` on one reservation
table kept for the whole run (window ``--dt`` steps), as the simulation's traffic does. A
failed AGV is dropped from its batch and tries again in the next one. The sites of
``factory_large`` are its stations, chargers, waiting points and queue cells
(``.sites.toml``); for another map, ``--sites`` random free cells.

Variants: ``pp-iac`` (no cache, today's behaviour), ``pp-iac+cache`` (the default
``ColonyCache``), ``pp-iac+stop`` (the cache with the stop at the optimum only: the same
plans as ``pp-iac``), ``pp-sipp``. Each variant plans its own sequence (its plans change
the later batches), with the same seed and the same dispatch draws. Columns: planning
seconds (min and median over ``--repeats`` runs, interleaved), speed-up against pp-iac,
the routes' mean moves per trip against the shortest route (gap), mean steps per trip with
waits, colony runs and reused routes. The colony options are factory_20's.

Wall times depend on the machine and its load: the output records the load average.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._output import print_table, write_json  # noqa: E402
from planner import Grid, read_map  # noqa: E402
from planner.aco import warm_up  # noqa: E402
from planner.prioritized import Agent, prioritized_plan  # noqa: E402
from planner.pp_iac import ColonyCache  # noqa: E402
from planner.reservations import ReservationTable  # noqa: E402

#: factory_20.toml's planner section.
COLONY = dict(ants=20, iterations=30, alpha=1.0, beta=7.0, rho=0.3, attempts=5)
VARIANTS = ("pp-iac", "pp-iac+cache", "pp-iac+stop", "pp-sipp")


def floor(map_path: pathlib.Path, agvs: int, n_sites: int, seed: int):
    """``(grid, sites, starts)``: the shipped sites for factory_large, else random cells."""
    grid = read_map(map_path)
    sites_file = map_path.with_suffix(".sites.toml")
    if sites_file.exists():
        from agv_des.config.sites import load_sites

        s = load_sites(sites_file, grid)
        sites = list(s.stations.values()) + list(s.waiting.values())
        sites += [q for qs in s.station_queues.values() for q in qs]
        sites += [tuple(c) for ch in s.chargers.values() for c in ch.cells]
        starts = list(s.depots.values())
        if agvs > len(starts):
            raise SystemExit(f"{map_path.name} has {len(starts)} depots, not {agvs}")
        return grid, sites, starts[:agvs]
    free = _largest_region(grid)
    rng = np.random.default_rng(seed)
    pick = [free[i] for i in rng.permutation(len(free))[:n_sites + agvs]]
    return grid, pick[:n_sites], pick[n_sites:]


def _largest_region(grid: Grid) -> list:
    seen: set = set()
    best: list = []
    for c in grid.free_cells():
        if c in seen:
            continue
        part, todo = [], [c]
        seen.add(c)
        while todo:
            u = todo.pop()
            part.append(u)
            for v, _ in grid.neighbors(u, connectivity=4):
                if v not in seen:
                    seen.add(v)
                    todo.append(v)
        if len(part) > len(best):
            best = part
    return sorted(best)


def dispatch(grid, sites, starts, variant: str, *, batches: int, seed: int, dt: int) -> dict:
    """One run of the dispatch loop (module docstring); planning time and route figures."""
    cache = None
    if variant == "pp-iac+cache":
        cache = ColonyCache(grid)
    elif variant == "pp-iac+stop":
        cache = ColonyCache(grid, warm_start=False, reuse=False)
    options = dict(planner="sipp") if variant == "pp-sipp" else \
        dict(planner="iac", colony_cache=cache, **COLONY)
    rng = np.random.default_rng(seed)
    table = ReservationTable(grid, dt_steps=dt)
    where = dict(enumerate(starts))
    free_at = {i: 0 for i in where}
    for i, c in where.items():
        table.park(i, c, from_time=0)
    seconds, trips, moves, steps, optimum, failed = 0.0, 0, 0, 0, 0, 0
    k0 = 0
    for b in range(batches):
        k0 = max(k0, min(free_at.values()))
        table.prune(before=k0 - 2 * dt - 2)               # as the simulation's traffic does
        taken = set(where.values())
        agents = []
        for i in sorted(i for i in where if free_at[i] <= k0):
            choices = [c for c in sites if c not in taken]
            goal = choices[int(rng.integers(len(choices)))]
            taken.add(goal)
            agents.append(Agent(i, where[i], goal, battery=float(rng.integers(20, 90)),
                                start_time=k0))
        while agents:
            for a in agents:
                table.release(a.id, from_time=k0)
            t0 = time.perf_counter()
            res = prioritized_plan(grid, agents, reservations=table, connectivity=4,
                                   seed=seed + b, restarts=2, **options)
            seconds += time.perf_counter() - t0
            if res.solved:
                break
            failed += 1
            for a in agents:
                table.park(a.id, a.start, from_time=k0)
            agents = [a for a in agents if a.id != res.failed_agent]
        for a in agents:
            plan = res.plans[a.id]
            where[a.id], free_at[a.id] = plan.goal, plan.end_time
            trips += 1
            steps += plan.cost
            moves += sum(1 for u, v in zip(plan.cells, plan.cells[1:]) if u != v)
            optimum += int(table.step_distances(a.goal, 4)[grid.index(a.start)])
        k0 += int(rng.integers(2, 8))
    out = {"seconds": seconds, "trips": trips, "failed_agents": failed,
           "moves_per_trip": moves / max(trips, 1), "steps_per_trip": steps / max(trips, 1),
           "gap_pct": 100.0 * (moves - optimum) / max(optimum, 1)}
    if cache is not None:
        out["cache"] = dict(cache.stats)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--map", type=pathlib.Path, default=ROOT / "scenarios/maps/factory_large.map")
    p.add_argument("--agvs", type=int, default=20)
    p.add_argument("--sites", type=int, default=60, help="random sites (maps without a sites file)")
    p.add_argument("--batches", type=int, default=300)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--dt", type=int, default=1, help="safety window in steps (Eq. 2)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--json", metavar="PATH")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        raise SystemExit(f"unknown variant(s) {', '.join(unknown)}; choose from {VARIANTS}")
    grid, sites, starts = floor(args.map, args.agvs, args.sites, args.seed)
    warm_up()
    for v in variants:  # compile (or load) every kernel before timing
        dispatch(grid, sites, starts, v, batches=2, seed=args.seed, dt=args.dt)
    load_before = os.getloadavg()
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    for _ in range(args.repeats):
        for v in variants:
            runs[v].append(dispatch(grid, sites, starts, v, batches=args.batches,
                                    seed=args.seed, dt=args.dt))
    load_after = os.getloadavg()
    base = min(r["seconds"] for r in runs.get("pp-iac", [{"seconds": float("nan")}]))
    rows, results = [], {}
    for v in variants:
        secs = [r["seconds"] for r in runs[v]]
        last = runs[v][-1]
        cache = last.get("cache", {})
        results[v] = {"seconds": secs, **{k: last[k] for k in last if k != "seconds"}}
        rows.append([v, f"{min(secs):.3f}", f"{statistics.median(secs):.3f}",
                     f"{base / min(secs):.1f}x", last["trips"], f"{last['moves_per_trip']:.2f}",
                     f"{last['gap_pct']:.2f}", f"{last['steps_per_trip']:.2f}",
                     last["failed_agents"], cache.get("colonies", "-"), cache.get("reused", "-"),
                     cache.get("iterations", "-")])
    print(f"{args.map.name}: {len(starts)} AGVs, {len(sites)} sites, {args.batches} batches, "
          f"dt {args.dt}, {args.repeats} repeats; colony {COLONY}")
    print_table(["variant", "plan s (min)", "median", "speed-up", "trips", "moves/trip",
                 "gap %", "steps/trip", "failed", "colonies", "reused", "iterations"], rows)
    print(f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after "
          f"({os.cpu_count()} CPUs)")
    write_json(args.json, {"map": args.map.name, "agvs": len(starts), "sites": len(sites),
                           "batches": args.batches, "dt": args.dt, "colony": COLONY,
                           "results": results, "load_before": load_before,
                           "load_after": load_after})
    return 0


if __name__ == "__main__":
    sys.exit(main())
