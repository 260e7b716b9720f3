"""Reproduce Table 1 and Figure 5 of the seed paper, and measure IAC against A* more widely.

Run from the repository root::

    .venv/bin/python benchmarks/table1.py                      # everything, both maps
    .venv/bin/python benchmarks/table1.py --maps factory1 --sections table1
    .venv/bin/python benchmarks/table1.py --json benchmarks/results/table1.json

Sections (``--sections``, default all):

* ``table1``: the paper's route (Section 4.3): AGV 3 from its depot D3 to a workstation and on
  to the charging area C1 (its first cell): factory1 D3 -> S5 -> C1, factory2 D3 -> S2 -> C1,
  sites from ``scenarios/maps/<map>.sites.toml``. A run plans both legs with the paper's
  parameters (40 ants, 200 iterations, alpha 1, beta 6, rho 0.1, Q 15); its length is the sum.
  ``--runs`` runs (20) per algorithm, seeds ``SeedSequence([seed, run, leg])``. Columns: mean /
  best / worst length (m, ``--pitch`` m per cell), mean energy in % of the battery (length x
  ``--wh-per-m`` / ``--battery-wh``), gap of the mean to the A* optimum, mean iterations to
  converge (the later of the two legs' ``converged_at``), mean wall time per run.
* ``crops``: 30x30 crops (top-left corner) of the MovingAI maps in ``--movingai``; on each,
  two routes between the free cells nearest to opposite corners (in the largest connected
  region). Mean gap to A* over ``--runs`` runs per algorithm, and IAC's worst run.
* ``ablation``: IAC with one of its deviations from the paper undone at a time
  (``planner.aco.iac`` docstring), ``--ablation-runs`` runs each on the Table 1 legs and the
  crops: what each deviation is worth. Twice: with the default engine, and with the classic
  engine (eta = 1/d, no route shortening), where the pheromone rules carry the whole search.
* ``figure``: Figure 5, best-so-far route length per iteration, MMAS vs IAC, N = 100
  iterations, mean and range over ``--runs`` runs, one panel per map, written as PNG.

Energy model (documented assumption; the paper gives none): a small AGV drawing about 360 W
at 1 m/s, i.e. 0.1 Wh per metre, on a 24 V x 50 Ah = 1200 Wh battery. The paper's absolute
percentages (14.2-14.6 %) are not reproducible without its model; compare ratios.

Wall times depend on the machine and on its load: the JSON records the load average.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import pathlib
import platform
import sys
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from planner import Grid, read_map
from planner.aco import ALGORITHMS, iac, warm_up
from planner.aco.iac import PAPER
from planner.astar import astar
from planner.distance import distance_field
from planner.grid import Cell

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAPS = ROOT / "scenarios" / "maps"
MOVINGAI = ROOT.parent / "shared" / "benchmarks" / "movingai" / "maps"
RESULTS = ROOT / "benchmarks" / "results"

#: AGV 3's trip per map: depot, workstation, charger (Section 4.3).
ROUTES = {"factory1": ("D3", "S5", "C1"), "factory2": ("D3", "S2", "C1")}
WH_PER_M = 0.1
BATTERY_WH = 1200.0
COLONIES = ("acs", "mmas", "iac", "iac-paper")
#: The engine of the paper's setting for ACS, MMAS and IAC: classic eta, no route shortening.
CLASSIC = dict(heuristic="octile", shorten=0)
LABELS = {"acs": "ACS", "mmas": "MMAS", "iac": "IAC", "iac-paper": "IAC-paper", "astar": "A*"}
SECTIONS = ("table1", "crops", "ablation", "figure")

#: IAC with one deviation from the paper undone (planner/aco/iac.py lists them).
ABLATIONS: dict[str, dict] = {
    "iac": {},
    "pheromone on cells": dict(placement="cells"),
    "every ant deposits": dict(deposit="all"),
    "no L_max floor": dict(lmax_floor=0.0),
    "no re-clamp after mutation": dict(reclamp=False),
    "no restart": dict(restart=0),
    "ants in dead ends die": dict(dead_end="discard"),
    "classic eta = 1/d": dict(heuristic="octile"),
    "no route shortening": dict(shorten=0),
    "no mutation (paper idea off)": dict(mutation=0.0),
    "all undone (= iac-paper)": dict(PAPER),
}


@dataclass(frozen=True)
class Leg:
    grid: Grid
    start: Cell
    goal: Cell
    optimum: float


def sites_route(name: str) -> list[Cell]:
    """The cells of AGV 3's trip on map ``name`` (read by the one sites loader)."""
    from agv_des.config.sites import load_sites

    sites = load_sites(MAPS / f"{name}.sites.toml", read_map(MAPS / f"{name}.map"))
    depot, station, charger = ROUTES[name]
    return [sites.depots[depot], sites.stations[station],
            tuple(sites.chargers[charger].cells[0])]


def legs_of(name: str, pitch: float) -> list[Leg]:
    grid = read_map(MAPS / f"{name}.map", pitch=pitch)
    cells = sites_route(name)
    return [Leg(grid, a, b, astar(grid, a, b).length) for a, b in zip(cells, cells[1:])]


def crops(directory: pathlib.Path) -> list[tuple[str, Leg]]:
    out = []
    for path in sorted(directory.glob("*.map")):
        grid = Grid.from_array(read_map(path).blocked[:30, :30], name=path.stem)
        region = _largest_region(grid)
        corners = (((0, 0), (29, 29)), ((29, 0), (0, 29)))
        for k, (a, b) in enumerate(corners, 1):
            s, t = _nearest(region, a), _nearest(region, b)
            out.append((f"{path.stem} #{k}", Leg(grid, s, t, astar(grid, s, t).length)))
    return out


def _largest_region(grid: Grid) -> np.ndarray:
    seen = np.zeros(grid.blocked.shape, dtype=bool)
    best = np.zeros(grid.blocked.shape, dtype=bool)
    for cell in grid.free_cells():
        if not seen[cell[1], cell[0]]:
            region = np.isfinite(distance_field(grid, cell))
            seen |= region
            if region.sum() > best.sum():
                best = region
    return best


def _nearest(region: np.ndarray, corner: Cell) -> Cell:
    ys, xs = np.nonzero(region)
    d = np.abs(xs - corner[0]) + np.abs(ys - corner[1])
    i = int(np.argmin(d))  # ties: row-major order
    return (int(xs[i]), int(ys[i]))


def plan_run(fn: Callable, legs: Sequence[Leg], seed: int, run: int, **opts) -> dict:
    """One run: every leg planned once. Length (cells), per-leg results and wall time."""
    results = []
    iterations = opts.get("iterations", 200)
    t0 = time.perf_counter()
    for j, leg in enumerate(legs):
        tl = time.perf_counter()
        r = fn(leg.grid, leg.start, leg.goal, seed=np.random.SeedSequence([seed, run, j]), **opts)
        results.append((r, time.perf_counter() - tl))
    seconds = time.perf_counter() - t0
    return {"length": sum(r.length for r, _ in results), "seconds": seconds,
            "leg_seconds": [s for _, s in results],
            "converged_at": max(r.converged_at for r, _ in results),
            "rescued": sum(len(r.history_best) > iterations for r, _ in results),
            "history": [r.history_best for r, _ in results]}


def table1(names: Sequence[str], runs: int, seed: int, pitch: float, wh_per_m: float,
           battery_wh: float, engine: dict, reuse: dict | None = None) -> dict:
    """Table 1 per map. ``engine``: options for ACS, MMAS and IAC (iac-paper has its own
    fixed engine, so with ``reuse`` its row and A*'s are taken from an earlier table)."""
    out = {}
    for name in names:
        legs = legs_of(name, pitch)
        optimum = sum(leg.optimum for leg in legs)
        rows = {}
        for algo in COLONIES:
            if algo == "iac-paper" and reuse:
                rows[algo] = reuse[name]["rows"][algo]
                continue
            opts = engine if algo != "iac-paper" else {}
            res = [plan_run(ALGORITHMS[algo], legs, seed, r, **opts) for r in range(runs)]
            rows[algo] = _row([x["length"] for x in res], optimum, pitch, wh_per_m, battery_wh,
                              [x["converged_at"] for x in res], [x["seconds"] for x in res])
            rows[algo]["rescued"] = sum(x["rescued"] for x in res)
            rows[algo]["leg_seconds"] = [s for x in res for s in x["leg_seconds"]]
        if reuse:
            rows["astar"] = reuse[name]["rows"]["astar"]
        else:
            t0 = time.perf_counter()
            for _ in range(runs):
                for leg in legs:
                    astar(leg.grid, leg.start, leg.goal)
            a_sec = (time.perf_counter() - t0) / runs
            rows["astar"] = _row([optimum], optimum, pitch, wh_per_m, battery_wh, [0], [a_sec])
        out[name] = {"route": [list(c) for c in sites_route(name)], "optimum_cells": optimum,
                     "engine": engine, "rows": rows}
    return out


def _row(lengths, optimum, pitch, wh_per_m, battery_wh, conv, seconds) -> dict:
    L = np.asarray(lengths) * pitch
    return {"mean_m": float(L.mean()), "best_m": float(L.min()), "worst_m": float(L.max()),
            "energy_pct": float(L.mean() * wh_per_m / battery_wh * 100.0),
            "gap_pct": float((L.mean() / (optimum * pitch) - 1.0) * 100.0),
            "iterations": float(np.mean(conv)), "seconds": float(np.mean(seconds)),
            "median_seconds": float(np.median(seconds)), "runs": len(lengths)}


def crops_table(problems, runs: int, seed: int) -> dict:
    out = {}
    for label, leg in problems:
        row = {"start": list(leg.start), "goal": list(leg.goal), "optimum": leg.optimum}
        for algo in COLONIES:
            res = [plan_run(ALGORITHMS[algo], [leg], seed, r) for r in range(runs)]
            L = np.array([x["length"] for x in res])
            row[algo] = {"gap_pct": float((L.mean() / leg.optimum - 1) * 100),
                         "worst_gap_pct": float((L.max() / leg.optimum - 1) * 100),
                         "seconds": float(np.mean([x["seconds"] for x in res])),
                         "rescued": sum(x["rescued"] for x in res)}
        out[label] = row
    return out


def ablation(names: Sequence[str], problems, runs: int, seed: int, pitch: float,
             engine: dict) -> dict:
    sets = {name: legs_of(name, pitch) for name in names}
    out = {}
    for label, undo in ABLATIONS.items():
        if engine and set(undo) & set(engine) and undo != PAPER:
            continue  # an engine option the classic engine has undone already
        opts = dict(engine, **undo)
        row = {"options": opts}
        times = []
        for name, legs in sets.items():
            optimum = sum(leg.optimum for leg in legs)
            res = [plan_run(iac, legs, seed, r, **opts) for r in range(runs)]
            row[name] = float((np.mean([x["length"] for x in res]) / optimum - 1) * 100)
            times += [s for x in res for s in x["leg_seconds"]]
        if problems:
            gaps, worst = [], 0.0
            for _, leg in problems:
                res = [plan_run(iac, [leg], seed, r, **opts) for r in range(runs)]
                L = np.array([x["length"] for x in res])
                gaps.append((L.mean() / leg.optimum - 1) * 100)
                worst = max(worst, float((L.max() / leg.optimum - 1) * 100))
                times += [x["seconds"] for x in res]
            row["crops"] = float(np.mean(gaps))
            row["crops_worst"] = worst
        row["ms_per_leg"] = float(np.median(times) * 1000)
        out[label] = row
    return out


def figure5(names: Sequence[str], runs: int, seed: int, pitch: float, path: pathlib.Path,
            iterations: int = 100) -> dict:
    curves: dict = {}
    for engine_name, engine in (("product engine", {}), ("classic engine", CLASSIC)):
        for name in names:
            legs = legs_of(name, pitch)
            c = curves.setdefault((engine_name, name),
                                  {"optimum": sum(leg.optimum for leg in legs) * pitch})
            if engine:  # iac-paper has one engine of its own: the same curves in both rows
                c["iac-paper"] = curves[("product engine", name)]["iac-paper"]
            for algo in ("mmas", "iac", "iac-paper"):
                if algo == "iac-paper" and "iac-paper" in c:
                    continue
                runs_curves = []
                for r in range(runs):
                    opts = engine if algo != "iac-paper" else {}
                    res = plan_run(ALGORITHMS[algo], legs, seed, r, iterations=iterations,
                                   **opts)
                    total = sum(np.minimum.accumulate(np.asarray(h[:iterations]))
                                for h in res["history"])
                    runs_curves.append(total * pitch)
                c[algo] = np.array(runs_curves)
    _plot(curves, names, path, iterations)
    return {f"{e}, {n}": {k: (v.mean(axis=0).tolist() if isinstance(v, np.ndarray) else v)
                          for k, v in c.items()} for (e, n), c in curves.items()}


def _plot(curves: dict, names: Sequence[str], path: pathlib.Path, iterations: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    engines = ("product engine", "classic engine")
    fig, axes = plt.subplots(2, len(names), figsize=(5.2 * len(names), 7.2), squeeze=False)
    x = np.arange(1, iterations + 1)
    for row, engine in enumerate(engines):
        for ax, name in zip(axes[row], names):
            c = curves[(engine, name)]
            for algo, colour in (("iac-paper", "tab:gray"), ("mmas", "tab:blue"),
                                 ("iac", "tab:red")):
                runs = c[algo]
                ax.plot(x, runs.mean(axis=0), color=colour, label=f"{LABELS[algo]} (mean)",
                        linestyle=":" if algo == "iac-paper" else "-")
                ax.fill_between(x, runs.min(axis=0), runs.max(axis=0), color=colour,
                                alpha=0.15, linewidth=0)
            ax.axhline(c["optimum"], color="k", linestyle="--", linewidth=0.8,
                       label="A* optimum")
            what = "eta = 1/d, no shortening" if engine == "classic engine" else "defaults"
            ax.set_title(f"{name}, {engine} ({what})", fontsize=9)
            ax.set_xlabel("iteration")
            ax.set_ylabel("best-so-far length D3 -> station -> C1 (m)")
            ax.set_xlim(1, iterations)
            ax.set_ylim(0.97 * c["optimum"], 1.6 * c["optimum"])
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("Figure 5: convergence of MMAS and IAC, IAC-paper dotted (N = 100; range over "
                 "runs shaded)",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- printing ------------------------------------------------------------------------------
def _f(v: float, digits: int = 2) -> str:
    # gaps are >= 0; rounding noise of the sums must not print as -0.00
    return f"{(0.0 if abs(v) < 0.5 * 10 ** -digits else v):.{digits}f}"


def print_table1(t1: dict, runs: int, pitch: float, title: str) -> None:
    for name, block in t1.items():
        route = " -> ".join(f"({x},{y})" for x, y in block["route"])
        print(f"\n### Table 1, {name}, {title}: {route}, {runs} runs, A* optimum "
              f"{block['optimum_cells'] * pitch:.3f} m\n")
        print("| algorithm | mean (m) | best (m) | worst (m) | energy (% battery) | gap (%) "
              "| iterations to converge | wall time per run (s) |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for algo, r in block["rows"].items():
            its = "-" if algo == "astar" else f"{r['iterations']:.1f}"
            print(f"| {LABELS[algo]} | {r['mean_m']:.3f} | {r['best_m']:.3f} | "
                  f"{r['worst_m']:.3f} | {r['energy_pct']:.3f} | {_f(r['gap_pct'])} | {its} | "
                  f"{r['seconds']:.4f} |")
        rescued = block["rows"]["iac-paper"].get("rescued", 0)
        if rescued:
            print(f"\nIAC-paper: in {rescued} legs no ant reached the goal in 200 iterations; "
                  "the engine's rescue iteration (backtracking ants) gave the route.")


def print_crops(ct: dict, runs: int) -> None:
    print(f"\n### MovingAI 30x30 crops, {runs} runs: gap of the mean to A* (%)\n")
    print("| crop, route | start -> goal | A* (cells) | ACS | MMAS | IAC | IAC worst run "
          "| IAC-paper | IAC-paper rescued |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, r in ct.items():
        print(f"| {label} | {tuple(r['start'])} -> {tuple(r['goal'])} | {r['optimum']:.3f} | "
              f"{_f(r['acs']['gap_pct'])} | {_f(r['mmas']['gap_pct'])} | "
              f"{_f(r['iac']['gap_pct'])} | {_f(r['iac']['worst_gap_pct'])} | "
              f"{_f(r['iac-paper']['gap_pct'])} | {r['iac-paper']['rescued']}/{runs} |")
    means = {a: np.mean([r[a]["gap_pct"] for r in ct.values()]) for a in COLONIES}
    print(f"| mean | | | {_f(means['acs'])} | {_f(means['mmas'])} | {_f(means['iac'])} | | "
          f"{_f(means['iac-paper'])} | |")


def print_ablation(ab: dict, names: Sequence[str], runs: int, title: str) -> None:
    print(f"\n### IAC deviations from the paper, one undone at a time, {title}, {runs} runs: "
          "gap of the mean to A* (%)\n")
    cols = list(names) + (["crops (mean)", "crops (worst run)"] if "crops" in
                          next(iter(ab.values())) else [])
    print("| variant | " + " | ".join(cols) + " | median ms per leg |")
    print("|---|" + "---:|" * (len(cols) + 1))
    for label, r in ab.items():
        vals = [r[n] for n in names] + ([r["crops"], r["crops_worst"]] if "crops" in r else [])
        print(f"| {label} | " + " | ".join(_f(v) for v in vals) +
              f" | {r['ms_per_leg']:.1f} |")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="factory1,factory2",
                   help="comma-separated factory maps (default: factory1,factory2)")
    p.add_argument("--runs", type=int, default=20, help="runs per algorithm (default 20)")
    p.add_argument("--ablation-runs", type=int, default=10,
                   help="runs per ablation row (default 10)")
    p.add_argument("--sections", default=",".join(SECTIONS),
                   help=f"comma-separated, of {','.join(SECTIONS)} (default: all)")
    p.add_argument("--pitch", type=float, default=1.0, help="metres per cell (default 1.0)")
    p.add_argument("--wh-per-m", type=float, default=WH_PER_M)
    p.add_argument("--battery-wh", type=float, default=BATTERY_WH)
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--movingai", type=pathlib.Path, default=MOVINGAI,
                   help="directory of MovingAI .map files for the crops")
    p.add_argument("--figure", type=pathlib.Path, default=RESULTS / "figure5.png")
    p.add_argument("--json", type=pathlib.Path, default=None, metavar="PATH",
                   help="also write all results as JSON")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    names = [n for n in args.maps.split(",") if n]
    sections = [s for s in args.sections.split(",") if s]
    bad = [n for n in names if n not in ROUTES] + [s for s in sections if s not in SECTIONS]
    if bad or args.runs < 1 or args.ablation_runs < 1 or not args.pitch > 0:
        print(f"table1: error: unknown map/section {bad} or bad --runs/--pitch "
              f"(maps: {sorted(ROUTES)}, sections: {SECTIONS})", file=sys.stderr)
        return 2
    logging.getLogger("planner").setLevel(logging.ERROR)  # rescues are counted instead
    t0 = time.perf_counter()
    warm_up()
    report: dict = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                                "python": platform.python_version(),
                                "load_before": os.getloadavg()},
                    "params": {k: (str(v) if isinstance(v, pathlib.Path) else v)
                               for k, v in vars(args).items()},
                    "warm_up_s": time.perf_counter() - t0, "seconds": {}}
    print(f"# agv-des planner benchmark (warm-up {report['warm_up_s']:.2f} s)")
    if "table1" in sections:
        t = time.perf_counter()
        report["table1"] = table1(names, args.runs, args.seed, args.pitch, args.wh_per_m,
                                  args.battery_wh, engine={})
        report["seconds"]["table1"] = time.perf_counter() - t
        print_table1(report["table1"], args.runs, args.pitch, "defaults")
        legs = [s for b in report["table1"].values() for s in b["rows"]["iac"]["leg_seconds"]]
        report["iac_single_run_median_s"] = float(np.median(legs))
        print(f"\nTable 1 reproduction: {report['seconds']['table1']:.1f} s. One `iac` run "
              f"(one leg, 40 ants x 200 iterations, 30x30): median "
              f"{np.median(legs) * 1000:.1f} ms over {len(legs)} runs.")
        report["fresh_grid_call_ms"] = _fresh_grid_overhead(names[0] if names else "factory1")
        print(f"Fixed cost of a call on a fresh Grid (Grid.from_array + iac, 1 ant x 1 "
              f"iteration): median {report['fresh_grid_call_ms']:.2f} ms.")
        t = time.perf_counter()
        report["table1_classic"] = table1(names, args.runs, args.seed, args.pitch,
                                          args.wh_per_m, args.battery_wh, engine=CLASSIC,
                                          reuse=report["table1"])
        report["seconds"]["table1_classic"] = time.perf_counter() - t
        print_table1(report["table1_classic"], args.runs, args.pitch,
                     "classic engine (eta = 1/d, no route shortening)")
    problems = crops(args.movingai) if {"crops", "ablation"} & set(sections) else []
    if "crops" in sections and problems:
        t = time.perf_counter()
        report["crops"] = crops_table(problems, args.runs, args.seed)
        report["seconds"]["crops"] = time.perf_counter() - t
        print_crops(report["crops"], args.runs)
    if "ablation" in sections:
        t = time.perf_counter()
        report["ablation"] = ablation(names, problems, args.ablation_runs, args.seed,
                                      args.pitch, engine={})
        print_ablation(report["ablation"], names, args.ablation_runs, "defaults")
        report["ablation_classic"] = ablation(names, problems, args.ablation_runs, args.seed,
                                              args.pitch, engine=CLASSIC)
        print_ablation(report["ablation_classic"], names, args.ablation_runs,
                       "classic engine (eta = 1/d, no route shortening)")
        report["seconds"]["ablation"] = time.perf_counter() - t
    if "figure" in sections and names:
        t = time.perf_counter()
        report["figure5"] = figure5(names, args.runs, args.seed, args.pitch, args.figure)
        report["seconds"]["figure"] = time.perf_counter() - t
        print(f"\nFigure 5 written to {_rel(args.figure)}.")
    report["machine"]["load_after"] = os.getloadavg()
    report["seconds"]["total"] = time.perf_counter() - t0
    spent = ", ".join(f"{k} {v:.1f} s" for k, v in report["seconds"].items())
    print(f"\nTime: {spent}. Load average {report['machine']['load_before'][0]:.2f} before, "
          f"{report['machine']['load_after'][0]:.2f} after ({os.cpu_count()} CPUs).")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1, default=_jsonable) + "\n")
        print(f"JSON written to {_rel(args.json)}.")
    return 0


def _fresh_grid_overhead(name: str) -> float:
    base = read_map(MAPS / f"{name}.map")
    a, b = sites_route(name)[:2]
    extra = np.zeros_like(base.blocked)
    times = []
    for k in range(50):
        t = time.perf_counter()
        g = Grid.from_array(base.blocked | extra)
        iac(g, a, b, seed=k, ants=1, iterations=1)
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1000)


def _rel(path: pathlib.Path) -> str:
    try:
        return str(path.resolve().relative_to(pathlib.Path.cwd()))
    except ValueError:
        return str(path)


def _jsonable(x: object) -> object:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


if __name__ == "__main__":
    sys.exit(main())
