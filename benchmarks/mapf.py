"""Prioritized multi-AGV planning on the MovingAI MAPF benchmark, side by side with pymapf.

Protocol (Stern et al. 2019): an instance with k agents is the first k rows of a scen file,
4-connected moves, vertex and swap conflicts (dt = 0). Every solution is checked by
:func:`planner.validate.violations` (pymapf's as well). The lower bound LB is the sum of the
4-connected BFS distances.

Two parts:

* the reference instances of ``../shared/benchmarks/README.md`` with the C++ figures next to
  ours, and the goals of issue 3 checked on them;
* a sweep over k for every map and scen (``random-1..3``), for the success-rate plot.

Planners: ``pp-sipp``, ``pp-astar``, ``pp-iac`` (this project, as ``agv-des mapf`` runs them:
distance priority, restarts until the time limit), ``lns`` (pp-sipp followed by the anytime
MAPF-LNS of :mod:`planner.lns`, both within ``--lns-time-limit``, 1 s by default, seed 0) and
``pymapf`` (its ``"prioritized"`` solver, pure Python, run in a child process that is stopped
at the time limit).

Usage::

    python benchmarks/mapf.py                       # everything (slow: pymapf and pp-iac)
    python benchmarks/mapf.py --quick               # reference rows only, short limits
    python benchmarks/mapf.py --planners pp-sipp --json benchmarks/results/mapf.json
    python benchmarks/mapf.py --planners pp-sipp,lns --no-sweep --json /tmp/lns.json

Writes ``benchmarks/results/mapf.md`` (tables) and ``mapf_success.png`` (plot).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import pathlib
import platform
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agv_des.commands.mapf_io import read_scen  # noqa: E402
from planner.distance import distance_field  # noqa: E402
from planner.errors import PlanningFailed  # noqa: E402
from planner.grid import Grid, read_map  # noqa: E402
from planner.lns import lns_plan, warm_up as lns_warm_up  # noqa: E402
from planner.prioritized import Agent, prioritized_plan  # noqa: E402
from planner.reservations import Plan  # noqa: E402
from planner.validate import violations  # noqa: E402

DATA = ROOT.parent / "shared" / "benchmarks" / "movingai"
OURS = {"pp-sipp": "sipp", "pp-astar": "astar", "pp-iac": "iac"}
MAPS = ("random-32-32-10", "warehouse-10-20-10-2-1", "room-32-32-4", "maze-32-32-2", "empty-32-32")

#: ../shared/benchmarks/README.md: (map, scen, k) -> LB, revised PP, HCA*, pymapf, LaCAM3
#: as (ms, sum of costs) or None where the planner fails or times out.
REFERENCE = {
    ("random-32-32-10", "random-1", 50): (1113, (2, 1122), (3, 1137), (3878, 1241), (37, 1118)),
    ("random-32-32-10", "random-1", 100): (2324, (12, 2389), (31, 2488), (17514, 2726), (58, 2361)),
    ("random-32-32-10", "random-1", 200): (4388, None, (91, 5673), None, (172, 4909)),
    ("warehouse-10-20-10-2-1", "random-1", 50): (4104, (24, 4117), (200, 4198), None, (66, 4114)),
    ("warehouse-10-20-10-2-1", "random-1", 100): (8991, None, (136, 9513), None, (806, 9089)),
    ("room-32-32-4", "random-1", 50): (1320, None, None, None, (277, 1434)),
    ("maze-32-32-2", "random-1", 25): (1382, None, (9, 1501), None, (469, 1424)),
    ("empty-32-32", "even-1", 100): (2028, (4, 2066), (6, 2099), None, (186, 2046)),
}
SWEEP_KS = (10, 25, 50, 75, 100, 125, 150, 200, 250, 300, 400, 500)
STYLES = {"pp-sipp": ("-", "o"), "pp-astar": ("--", "s"), "pp-iac": (":", "^"), "pymapf": ("-.", "x"),
          "lns": ("-", "D")}


def load(name: str, scen: str, k: int) -> tuple[Grid, list[Agent]]:
    grid = read_map(DATA / "maps" / f"{name}.map")
    entries = read_scen(DATA / "scen" / f"{name}-{scen}.scen", limit=k)
    if len(entries) < k:
        raise SystemExit(f"{name}-{scen}.scen has only {len(entries)} agents")
    return grid, [Agent(i, e.start, e.goal, battery=100.0) for i, e in enumerate(entries)]


def lower_bound(grid: Grid, agents: list[Agent]) -> int:
    return int(sum(distance_field(grid, a.start, connectivity=4)[a.goal[1], a.goal[0]]
                   for a in agents))


def run_ours(planner: str, grid: Grid, agents: list[Agent], time_limit: float,
             options: dict) -> dict:
    res = prioritized_plan(grid, agents, planner=OURS[planner], connectivity=4,
                           priority="distance", restarts=100_000, seed=0,
                           time_limit=time_limit, commit=False, **options)
    out = {"solved": res.solved, "seconds": res.seconds, "restarts": res.restarts,
           "soc": res.sum_of_costs if res.solved else None,
           "makespan": res.makespan if res.solved else None,
           "reason": None if res.solved else f"agent {res.failed_agent}: {res.reason}"}
    out["violations"] = (len(violations(grid, res.plans, agents=agents, connectivity=4))
                         if res.solved else 0)
    return out


def run_lns(grid: Grid, agents: list[Agent], time_limit: float) -> dict:
    """pp-sipp (distance priority, restarts) then LNS, all within ``time_limit``."""
    try:
        res = lns_plan(grid, agents, time_limit=time_limit, connectivity=4, priority="distance",
                       restarts=100_000, seed=0)
    except PlanningFailed as exc:
        return {"solved": False, "seconds": time_limit, "soc": None, "violations": 0,
                "reason": str(exc), "restarts": 0, "makespan": None}
    return {"solved": True, "seconds": res.seconds, "restarts": 0, "soc": res.sum_of_costs,
            "makespan": res.makespan, "reason": None, "pp_soc": res.initial_sum_of_costs,
            "pp_seconds": res.pp_seconds, "iterations": res.iterations,
            "improvements": res.improvements, "uses": res.uses, "gains": res.gains,
            "history": [list(h) for h in res.history],
            "violations": len(violations(grid, res.plans, agents=agents, connectivity=4))}


def _pymapf_child(conn, blocked, agents) -> None:
    import pymapf

    grid = pymapf.GridMap(blocked)
    problem = pymapf.MAPFProblem(grid, [pymapf.Agent(str(i), (s[1], s[0]), (g[1], g[0]))
                                        for i, s, g in agents])
    t0 = time.perf_counter()
    sol = pymapf.solve(problem, "prioritized")
    seconds = time.perf_counter() - t0
    paths = None if sol is None else {int(n): [(c[1], c[0]) for c in p] for n, p in sol.paths.items()}
    conn.send((seconds, paths))
    conn.close()


def run_pymapf(grid: Grid, agents: list[Agent], time_limit: float) -> dict:
    """pymapf's prioritized planner in a child process, stopped at ``time_limit``."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    blocked = [[bool(v) for v in row] for row in grid.blocked.tolist()]
    proc = ctx.Process(target=_pymapf_child,
                       args=(child, blocked, [(a.id, a.start, a.goal) for a in agents]))
    proc.start()
    child.close()
    got = parent.recv() if parent.poll(time_limit) else None
    if proc.is_alive():
        proc.terminate()
    proc.join()
    if got is None:
        return {"solved": False, "seconds": time_limit, "soc": None, "violations": 0,
                "reason": "time-out", "restarts": 0, "makespan": None}
    seconds, paths = got
    if paths is None:
        return {"solved": False, "seconds": seconds, "soc": None, "violations": 0,
                "reason": "failed", "restarts": 0, "makespan": None}
    plans = {}
    for a, cells in paths.items():
        while len(cells) > 1 and cells[-1] == cells[-2]:
            cells = cells[:-1]   # trailing waits on the goal are not a cost
        plans[a] = Plan(a, 0, cells)
    found = violations(grid, plans, agents=agents, connectivity=4)
    return {"solved": True, "seconds": seconds, "soc": sum(p.cost for p in plans.values()),
            "violations": len(found), "reason": found[0].message if found else None,
            "restarts": 0, "makespan": max(p.end_time for p in plans.values())}


def run(planner: str, grid: Grid, agents: list[Agent], args: argparse.Namespace) -> dict:
    if planner == "pymapf":
        return run_pymapf(grid, agents, args.pymapf_limit)
    if planner == "lns":
        return run_lns(grid, agents, args.lns_time_limit)
    options = {"ants": args.iac_ants, "iterations": args.iac_iterations} if planner == "pp-iac" else {}
    best = None
    for _ in range(args.repeat if planner == "pp-sipp" else 1):
        r = run_ours(planner, grid, agents, args.time_limit, options)
        if best is None or r["seconds"] < best["seconds"]:
            best = r
    return best


def warm_up() -> None:
    """Load the compiled kernels (numba cache) before anything is timed."""
    grid, agents = load("random-32-32-10", "random-1", 5)
    prioritized_plan(grid, agents, priority="distance", restarts=1, commit=False)
    lns_warm_up()


def fmt(r: dict | None) -> str:
    if r is None:
        return "-"
    if not r["solved"]:
        return "time-out" if r.get("reason") == "time-out" else "fails"
    more = f" ({r['restarts']} r)" if r.get("restarts") else ""
    return f"{r['seconds'] * 1000:.0f} ms / {r['soc']}{more}"


def ref_cell(x) -> str:
    return "fails / time-out" if x is None else f"{x[0]} ms / {x[1]}"


def reference_part(args: argparse.Namespace) -> tuple[list[dict], list[str]]:
    rows = []
    for (name, scen, k), ref in REFERENCE.items():
        if args.maps and name not in args.maps:
            continue
        grid, agents = load(name, scen, k)
        lb = lower_bound(grid, agents)
        row = {"map": name, "scen": scen, "k": k, "lb": lb, "ref_lb": ref[0],
               "ref": {"revised_pp": ref[1], "hca": ref[2], "pymapf": ref[3], "lacam3": ref[4]},
               "results": {}}
        for planner in args.planners:
            if planner == "pp-iac" and k > args.iac_max_agents:
                continue
            row["results"][planner] = run(planner, grid, agents, args)
            r = row["results"][planner]
            print(f"  {name} {scen} k={k} {planner}: {fmt(r)}"
                  f"{' (' + str(r['restarts']) + ' restarts)' if r['restarts'] else ''}"
                  f"{' VIOLATIONS ' + str(r['violations']) if r['violations'] else ''}",
                  file=sys.stderr)
        rows.append(row)
    head = ("| map | k | LB | " + " | ".join(args.planners) +
            " | C++ revised PP | C++ HCA* | pymapf (README) | LaCAM3 |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for row in rows:
        name = row["map"] + (" (even-1)" if row["scen"] == "even-1" else "")
        cells = [fmt(row["results"].get(p)) for p in args.planners]
        refs = [ref_cell(row["ref"][key]) for key in ("revised_pp", "hca", "pymapf", "lacam3")]
        lines.append(f"| {name} | {row['k']} | {row['lb']} | " + " | ".join(cells) + " | "
                     + " | ".join(refs) + " |")
    return rows, lines


def goals(rows: list[dict], sweep: list[dict]) -> list[tuple[str, bool | None, str]]:
    """The goals of issue 3 on the measured rows: (goal, passed or None if not run, detail)."""
    out = []
    viol = sum(r["violations"] for row in rows for p, r in row["results"].items() if p != "pymapf")
    viol += sum(s["violations"] for s in sweep if s["planner"] != "pymapf")
    out.append(("zero validator violations (our planners)", viol == 0, f"{viol} violations"))
    by = {(row["map"], row["k"]): row for row in rows}
    r100 = by.get(("random-32-32-10", 100), {}).get("results", {})
    if "pp-sipp" in r100:
        s = r100["pp-sipp"]
        out.append(("pp-sipp random-32-32-10 k=100 <= 0.5 s", s["solved"] and s["seconds"] <= 0.5,
                    f"{s['seconds'] * 1000:.1f} ms"))
    for k in (50, 100):
        res = by.get(("random-32-32-10", k), {}).get("results", {})
        if "pp-sipp" in res and "pymapf" in res:
            ours, theirs = res["pp-sipp"], res["pymapf"]
            speedup = theirs["seconds"] / max(ours["seconds"], 1e-9)
            bound = "" if theirs["solved"] else " (pymapf stopped at the limit: a lower bound)"
            out.append((f"pp-sipp >= 50x faster than pymapf, random-32-32-10 k={k}",
                        ours["solved"] and speedup >= 50, f"{speedup:.0f}x{bound}"))
    for row in rows:
        r = row["results"].get("pp-sipp")
        if r is None:
            continue
        hca, rpp = row["ref"]["hca"], row["ref"]["revised_pp"]
        label = f"{row['map']} k={row['k']}"
        if hca is not None:
            ok = r["solved"] and r["soc"] <= 1.02 * hca[1]
            out.append((f"pp-sipp solves {label} (C++ HCA* does), SoC <= 1.02 x HCA* {hca[1]}",
                        ok, f"{r['soc']}" if r["solved"] else "not solved"))
        if rpp is not None:
            ok = r["solved"] and r["soc"] <= 1.05 * row["lb"]
            gap = (r["soc"] / row["lb"] - 1) * 100 if r["solved"] else math.nan
            out.append((f"pp-sipp {label} within 5 % of LB {row['lb']} (C++ revised PP solves)",
                        ok, f"+{gap:.1f} %"))
        if hca is None and rpp is None:
            out.append((f"pp-sipp solves {label} (both C++ PP variants fail)", r["solved"],
                        f"{r['soc']}" if r["solved"] else "not solved"))
    for row in rows:
        r = row["results"].get("lns")
        lacam = row["ref"]["lacam3"]
        if r is None or lacam is None:
            continue
        ok = r["solved"] and r["soc"] <= 1.05 * lacam[1]
        gap = (r["soc"] / lacam[1] - 1) * 100 if r["solved"] else math.nan
        out.append((f"lns {row['map']} k={row['k']} SoC within 5 % of LaCAM3 {lacam[1]} "
                    f"in {r['seconds']:.2f} s", ok,
                    f"{r['soc']} ({gap:+.1f} %; pp-sipp {r['pp_soc']}, {r['iterations']} "
                    f"iterations)" if r["solved"] else "not solved"))
    for row in rows:
        r = row["results"].get("pp-iac")
        if r is not None:
            out.append((f"pp-iac correct on {row['map']} k={row['k']}",
                        r["solved"] and r["violations"] == 0,
                        fmt(r) + (f", +{(r['soc'] / row['lb'] - 1) * 100:.1f} % LB" if r["solved"] else "")))
    return out


def sweep_part(args: argparse.Namespace) -> list[dict]:
    args = argparse.Namespace(**{**vars(args), "time_limit": args.sweep_time_limit,
                                 "repeat": 1})
    out = []
    for name in args.maps or MAPS:
        scens = args.scens
        for planner in args.planners:
            for k in args.ks:
                if planner == "pp-iac" and k > args.iac_max_agents:
                    break
                if planner == "pymapf" and k > args.pymapf_max_agents:
                    break
                solved = 0
                runs = []
                for scen in scens:
                    path = DATA / "scen" / f"{name}-{scen}.scen"
                    if not path.exists():
                        continue
                    grid, agents = load(name, scen, k)
                    r = run(planner, grid, agents, args)
                    r.update(map=name, scen=scen, k=k, planner=planner, lb=lower_bound(grid, agents))
                    runs.append(r)
                    solved += r["solved"]
                out += runs
                print(f"  sweep {name} {planner} k={k}: {solved}/{len(runs)} solved", file=sys.stderr)
                if solved == 0:
                    break        # up to the point where the planner fails
    return out


def sweep_table(sweep: list[dict], planners: list[str]) -> list[str]:
    lines = ["| map | planner | k | solved | median time | mean SoC / LB |", "|---|---|---|---|---|---|"]
    keys = sorted({(s["map"], s["planner"], s["k"]) for s in sweep},
                  key=lambda t: (MAPS.index(t[0]) if t[0] in MAPS else 99, planners.index(t[1]), t[2]))
    for name, planner, k in keys:
        runs = [s for s in sweep if (s["map"], s["planner"], s["k"]) == (name, planner, k)]
        ok = [s for s in runs if s["solved"]]
        med = statistics.median(s["seconds"] for s in ok) * 1000 if ok else math.nan
        gap = statistics.mean(s["soc"] / s["lb"] for s in ok) if ok else math.nan
        lines.append(f"| {name} | {planner} | {k} | {len(ok)}/{len(runs)} | "
                     f"{med:.0f} ms | {gap:.3f} |")
    return lines


def plot(sweep: list[dict], planners: list[str], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [m for m in MAPS if any(s["map"] == m for s in sweep)]
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.0), squeeze=False)
    for ax, name in zip(axes[0], names):
        for planner in planners:
            ks = sorted({s["k"] for s in sweep if s["map"] == name and s["planner"] == planner})
            rates = []
            for k in ks:
                runs = [s for s in sweep if (s["map"], s["planner"], s["k"]) == (name, planner, k)]
                rates.append(sum(s["solved"] for s in runs) / len(runs))
            if ks:
                style = STYLES.get(planner, ("-", "o"))
                ax.plot(ks, rates, linestyle=style[0], marker=style[1], ms=4, alpha=0.85,
                        label=planner)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("agents")
        ax.set_ylim(-0.05, 1.05)
    axes[0][0].set_ylabel("success rate")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--planners", default="pp-sipp,pp-astar,pp-iac,lns,pymapf")
    p.add_argument("--maps", default="", help="comma-separated map names (default: all)")
    p.add_argument("--scens", default="random-1,random-2,random-3")
    p.add_argument("--ks", default=",".join(map(str, SWEEP_KS)))
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="per reference instance, our planners (s)")
    p.add_argument("--sweep-time-limit", type=float, default=10.0,
                   help="per sweep instance, our planners (s)")
    p.add_argument("--pymapf-limit", type=float, default=60.0, help="per instance, pymapf")
    p.add_argument("--lns-time-limit", type=float, default=1.0,
                   help="per instance, lns: pp-sipp and LNS together (s)")
    p.add_argument("--pymapf-max-agents", type=int, default=50, help="in the sweep")
    p.add_argument("--iac-max-agents", type=int, default=50)
    p.add_argument("--iac-ants", type=int, default=20)
    p.add_argument("--iac-iterations", type=int, default=30)
    p.add_argument("--repeat", type=int, default=3, help="pp-sipp runs per instance (best kept)")
    p.add_argument("--no-sweep", action="store_true", help="reference instances only")
    p.add_argument("--quick", action="store_true",
                   help="reference instances only, 10 s limits (a smoke test)")
    p.add_argument("--out-dir", default=str(ROOT / "benchmarks" / "results"))
    p.add_argument("--json", metavar="PATH", help="also write every measurement as JSON")
    p.add_argument("--note", default="", help="a line for the report (e.g. the machine's load)")
    args = p.parse_args(argv)
    args.planners = [x for x in args.planners.split(",") if x]
    for name in args.planners:
        if name not in (*OURS, "lns", "pymapf"):
            p.error(f"--planners: unknown planner {name!r}")
    args.maps = [m for m in args.maps.split(",") if m]
    args.scens = [s for s in args.scens.split(",") if s]
    args.ks = [int(k) for k in args.ks.split(",") if k]
    if args.quick:
        args.no_sweep = True
        args.time_limit = min(args.time_limit, 10.0)
        args.pymapf_limit = min(args.pymapf_limit, 10.0)
    if "pymapf" in args.planners:
        try:
            import pymapf  # noqa: F401
        except ImportError:
            p.error("pymapf is not installed: pip install -e '.[bench]'")
    out_dir = pathlib.Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    warm_up()
    print("reference instances", file=sys.stderr)
    rows, table = reference_part(args)
    sweep = [] if args.no_sweep else sweep_part(args)
    checks = goals(rows, sweep)
    cpu = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    text = [f"# MAPF benchmark ({time.strftime('%Y-%m-%d %H:%M')}, {cpu})", "",
            "Cells: time / sum of costs (n r = solved after n restarts with other priority "
            "orders). Times: wall clock of the planner call (pp-sipp: best of "
            f"{args.repeat}); sum of costs in steps; LB = sum of 4-connected BFS distances; the "
            "C++ and README pymapf columns are copied from ../shared/benchmarks/README.md, the "
            "pymapf column next to ours was measured in this run. lns: pp-sipp then LNS "
            f"(seed 0) within {args.lns_time_limit:g} s in all, its time is the whole call.",
            *(["", args.note] if args.note else []), "", *table, "",
            "## Goals (issues 3 and 14)", ""]
    text += [f"- [{'x' if ok else ' '}] {goal}: {detail}" for goal, ok, detail in checks]
    if sweep:
        text += ["", "## Sweep (first k rows of each scen file)", "",
                 f"Scen files {', '.join(args.scens)}; {args.sweep_time_limit:g} s per instance; "
                 f"pp-iac up to {args.iac_max_agents} agents and pymapf up to "
                 f"{args.pymapf_max_agents}; a planner stops at the first k it solves nowhere.",
                 "", *sweep_table(sweep, args.planners)]
        plot(sweep, args.planners, out_dir / "mapf_success.png")
        text += ["", "![success rate](mapf_success.png)"]
    (out_dir / "mapf.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))
    if args.json:
        pathlib.Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(args.json).write_text(json.dumps(
            {"reference": rows, "sweep": sweep,
             "goals": [{"goal": g, "passed": ok, "detail": d} for g, ok, d in checks]},
            indent=1))
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
