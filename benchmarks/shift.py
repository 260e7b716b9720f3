"""Shift simulation benchmark: wall time of whole shifts, the cost of SimPy + planning over
SUMO alone, and memory over long runs (the goals of the simulation issue).

Run from the repository root while nothing else runs on the machine::

    .venv/bin/python benchmarks/shift.py                 # all cases
    .venv/bin/python benchmarks/shift.py --cases paper_map1 --json benchmarks/results/shift.json

Cases (each in a fresh process, because libsumo holds one simulation per process and so that
peak RSS is the run's own):

* ``paper_map1``: ``scenarios/paper_map1.toml``, 8 h, its planner (pp-iac). Goal <= 15 s.
  Every run is timed as ``agv-des run`` runs: the warm plot workers
  (:mod:`reports.workers`) start with the simulation, inside its wall time, and the
  report's time (CSV files, pictures, page) is reported beside it. Goal: report <= 5 %.
* ``report``: what the report adds to a whole ``paper_map1`` run, side by side: ``--rounds``
  rounds (default 5) of three runs each, with no report, with the report drawn in the
  simulating process, and as ``agv-des run`` draws it; medians of the total wall time.
* ``factory_20-sipp`` / ``factory_20-iac``: ``scenarios/factory_20.toml``, 8 h, pp-sipp
  (goal <= 60 s) and pp-iac (goal <= 300 s).
* ``replay``: the SUMO-alone reference. The full simulation records every route it hands to
  SUMO (time, AGV, cells, times); a second process replays exactly those routes through the
  same bridge with no SimPy, no dispatching and no planning, once with the per-step safety
  measurement (separation, collisions) and once without. Ratio = full wall / replay wall;
  goal <= 2 against the bare replay.
* ``memory``: peak RSS (``ru_maxrss``) of the same scenario over 8 h and 24 h; flat memory
  means the 24 h peak is close to the 8 h peak.

Any scenario: ``--scenario PATH --hours H`` runs the ``replay`` case on it (full run, SUMO
alone with and without the measurement, the ratio) instead of the named cases (``--cases
memory``: the memory case on it instead, ``--cases replay memory``: both); with ``--json -``
the results go to stdout as JSON (the table to stderr)::

    .venv/bin/python benchmarks/shift.py --scenario scenarios/warehouse_100.toml --hours 1 --json -

On a shared, noisy machine ``--repeat N`` runs the three N times and reports the median of
the rounds' ratios (each round's full run and replays run back to back).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import pickle
import resource
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _output import print_table, write_json  # noqa: E402 - beside this script

CASES = ("paper_map1", "report", "factory_20-sipp", "factory_20-iac", "replay", "memory")


def _child(argv: list[str]) -> dict:
    """Run this script in child mode; returns its JSON answer plus the child's peak RSS."""
    proc = subprocess.run([sys.executable, __file__, "--child", *argv], cwd=ROOT,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"child {argv} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def child_run(scenario: str, hours: float, planner: str | None, trace_file: str | None,
              report: str = "workers") -> dict:
    """One run in this process; ``report``: ``workers`` (as ``agv-des run``), ``here`` (drawn
    in this process) or ``none`` (no report at all: the reference of the report's cost)."""
    from agv_des.config import load_scenario
    from agv_des.sim import World
    from reports import prepare_report, write_report
    from reports.workers import PlotWorkers

    sc = load_scenario(_scenario_path(scenario))
    trace = [] if trace_file else None
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        # as `agv-des run`: the plot workers start with the run (their start-up is timed in
        # the simulation's wall time) and draw the pictures at its end
        plot_workers = report == "workers"
        with PlotWorkers(None if plot_workers else 0) as workers:
            prepare_report(workers, scenario=sc.name, seed=sc.seed,
                           agvs=range(1, sc.fleet.count + 1), hours=hours, **sc.report_inputs())
            # resident memory after each simulated hour, read by the progress callback (it
            # adds no event to the simulation): a peak reached early can hide a slope
            hourly: list[float] = []

            def sample(now: float, delivered: int) -> None:
                if now >= 3600.0 * (len(hourly) + 1):
                    hourly.append(_current_rss_mb())

            world = World(sc, seed=sc.seed, hours=hours, out_dir=out, planner=planner,
                          trace=trace, progress=sample)
            try:
                log = world.run()
                if len(hourly) < int(hours + 1e-9):   # the last hour ends with the shift
                    hourly.append(_current_rss_mb())
            finally:
                world.close()
            t_sim = time.perf_counter() - t0
            rss_sim = _rss_mb()  # peak of the simulation itself, before the report is drawn
            t1 = time.perf_counter()
            if report != "none":
                write_report(log, out, workers=workers, **sc.report_inputs())
            t_report = time.perf_counter() - t1
    if trace_file:
        with open(trace_file, "wb") as fh:
            pickle.dump({"trace": trace, "hours": hours}, fh)
    done = sum(1 for t in log.tasks if t.delivered_s is not None)
    return {"wall_s": t_sim, "run_s": log.wall_seconds, "setup_s": t_sim - log.wall_seconds,
            "report_s": t_report, "tasks_arrived": len(log.tasks),
            "tasks_delivered": done, "collisions": log.collisions, "teleports": log.teleports,
            "min_separation_m": log.min_separation_m, "planner_s": log.planner_seconds,
            "planner_calls": log.planner_calls, "rss_sim_mb": rss_sim, "rss_mb": _rss_mb(),
            "plot_workers": len(workers) if plot_workers else 0,
            "report_wait_s": workers.stats.get("wait_s"), "plot_stats": workers.stats,
            "rss_plot_worker_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0,
            "rss_hourly_mb": hourly}


def report_cost(rows: list, rounds: int) -> dict:
    """What the report adds to a whole ``paper_map1`` 8 h run: ``rounds`` rounds of three
    runs (no report; report drawn in the simulating process; report drawn by the plot
    workers, as ``agv-des run``), the order rotated each round; see :func:`summarise_report`."""
    variants = ("none", "here", "workers")
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    for k in range(rounds):
        for v in variants[k % 3:] + variants[:k % 3]:
            runs[v].append(_child(["run", "paper_map1", "8", "-", "-", v]))
    out = summarise_report(runs)
    for v, label in (("here", "drawn in the simulating process"),
                     ("workers", "plot workers (agv-des run)")):
        r = out[v]
        rows.append((f"paper_map1 report, {label}", "8 h",
                     f"{r['added_s']:+.2f} s = {r['added_pct']:+.1f} % of the run (paired "
                     f"{r['paired_added_pct']:+.1f} %; report itself {r['report_s_median']:.2f} s)",
                     "<= 5 %", "", "", "", "", ""))
    rows.append(("  median run without a report", "8 h", f"{out['reference_s']:.2f} s "
                 f"({2 * rounds} runs)", "", "", "", "", "", ""))
    return out


def summarise_report(runs: dict[str, list[dict]]) -> dict:
    """The report's cost from the runs of :func:`report_cost`.

    Reference: the median simulation time of the runs without plot workers (``none`` and
    ``here`` simulate identically; both count, twice the samples on a noisy machine). Cost of
    a variant = median total wall (simulation + report) minus the reference; it includes
    what the workers' work on the second core costs the simulation, not only the time spent
    after the shift. ``paired``: the same difference within each round (a round's runs share
    the machine's state), median over rounds.
    """
    import statistics

    alone = [r["wall_s"] for v in ("none", "here") for r in runs[v]]
    ref = statistics.median(alone)
    out: dict[str, object] = {"rounds": len(runs["none"]), "reference_s": ref, "runs": runs}
    for v in ("here", "workers"):
        total = [r["wall_s"] + r["report_s"] for r in runs[v]]
        added = statistics.median(total) - ref
        paired = statistics.median(
            t - (a["wall_s"] + b["wall_s"]) / 2
            for t, a, b in zip(total, runs["none"], runs["here"]))
        out[v] = {"added_s": added, "added_pct": 100 * added / ref,
                  "paired_added_s": paired, "paired_added_pct": 100 * paired / ref,
                  "report_s_median": statistics.median(r["report_s"] for r in runs[v]),
                  "sim_s_median": statistics.median(r["wall_s"] for r in runs[v])}
    return out


def child_replay(scenario: str, trace_file: str, measure: bool) -> dict:
    from agv_des.config import load_scenario
    from agv_des.sumo.start import start_sumo
    from agv_des.errors import SimulationError

    sc = load_scenario(_scenario_path(scenario))
    with open(trace_file, "rb") as fh:
        data = pickle.load(fh)
    with tempfile.TemporaryDirectory() as out:
        # the network is built before the clock starts, as in the full run's cache hit
        bridge = start_sumo(sc, out, seed=sc.seed, measure=measure)
        try:
            t0 = time.perf_counter()
            skipped = 0
            for i, name in enumerate(sc.start_depots):
                bridge.add_agv(i + 1, sc.depots[name])
            for t, agv, cells, times, *kind in data["trace"]:
                bridge.advance(t)
                if kind:   # ("redirect", node): a branch off the plan under way
                    try:
                        bridge.redirect(agv, kind[1], cells, times)
                    except SimulationError:   # its plan was a late AGV's re-planned one,
                        skipped += 1          # which the trace does not hold
                else:
                    bridge.drive(agv, cells, times)
            bridge.advance(data["hours"] * 3600.0)
            wall = time.perf_counter() - t0
        finally:
            bridge.close()
    return {"wall_s": wall, "rss_mb": _rss_mb(), "redirects_skipped": skipped}


def _scenario_path(scenario: str) -> pathlib.Path:
    """A shipped scenario's name (``factory_20``) or a path to any scenario file."""
    if scenario.endswith(".toml") or os.sep in scenario:
        return pathlib.Path(scenario).resolve()
    return ROOT / "scenarios" / f"{scenario}.toml"


def memory_case(rows: list, scenario: str, planner: str | None) -> dict:
    """Peak RSS of ``scenario`` over 8 h and over 24 h, each in a process of its own, and
    the 24 h run's resident memory after each simulated hour: its slope from 8 h on (MB per
    hour) tells growth from a peak reached early, which two peaks alone cannot."""
    label = pathlib.Path(scenario).stem
    m8 = _child(["run", scenario, "8", planner or "-", "-", "workers"])
    m24 = _child(["run", scenario, "24", planner or "-", "-", "workers"])
    rows.append((f"{label} peak RSS 8 h / 24 h, simulation", "",
                 f"{m8['rss_sim_mb']:.0f} / {m24['rss_sim_mb']:.0f} MB", "flat",
                 f"{m24['tasks_delivered']} (24 h)", m24["collisions"],
                 f"{m24['min_separation_m']:.2f}", "", ""))
    slope = rss_slope(m24["rss_hourly_mb"])
    hourly = m24["rss_hourly_mb"]
    if slope is not None:
        rows.append((f"{label} RSS sampled hourly, 24 h run", "",
                     f"{hourly[7]:.1f} MB at 8 h, {hourly[-1]:.1f} MB at {len(hourly)} h: "
                     f"{slope:+.2f} MB/h", "flat", "", "", "", "", ""))
    rows.append((f"{label} peak RSS 8 h / 24 h, with report", "",
                 f"{m8['rss_mb']:.0f} / {m24['rss_mb']:.0f} MB", "", "", "", "", "", ""))
    rows.append(("  each plot worker, peak RSS 8 h / 24 h", "",
                 f"{m8['rss_plot_worker_mb']:.0f} / {m24['rss_plot_worker_mb']:.0f} MB",
                 "", "", "", "", "", ""))
    return {"8h_rss_mb": m8["rss_mb"], "24h_rss_mb": m24["rss_mb"],
            "8h_rss_sim_mb": m8["rss_sim_mb"], "24h_rss_sim_mb": m24["rss_sim_mb"],
            "rss_slope_mb_per_h_after_8h": slope, "8h": m8, "24h": m24}


def replay_case(rows: list, scenario: str, hours: float, planner: str | None,
                repeat: int = 1) -> dict:
    """Full run of ``scenario`` recording its routes, then SUMO alone replaying them (bare,
    and with the per-step measurement); ratios of the wall times.

    With ``repeat`` > 1 the three runs are repeated that many times one after another (the
    full runs are deterministic: the first one's routes are replayed), each round's ratio is
    full / bare of that round (neighbours in time share the machine's mood), and the ratio
    reported is the median of the rounds' (the upper middle one for an even count: the
    less flattering); the runs shown are the round with that ratio. Beside it, the fastest
    full run over the fastest bare replay (noise only ever adds time).
    """
    label = pathlib.Path(scenario).stem
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        trace = os.path.join(tmp, "trace.pkl")
        for k in range(repeat):
            full = _child(["run", scenario, str(hours), planner or "-",
                           trace if k == 0 else "-", "workers"])
            bare = _child(["replay", scenario, trace, "0"])
            meas = _child(["replay", scenario, trace, "1"])
            rounds.append((full["wall_s"] / bare["wall_s"], full, bare, meas))
    ranked = sorted(rounds, key=lambda r: r[0])
    ratios = [r[0] for r in ranked]
    ratio, full, bare, meas = ranked[len(ranked) // 2]
    out = {"scenario": scenario, "hours": hours, "full": full, "sumo_alone": bare,
           "sumo_alone_measured": meas, "ratio": ratio,
           "rounds": [{"full_s": f["wall_s"], "run_s": f["run_s"], "planner_s": f["planner_s"],
                       "bare_s": b["wall_s"], "measured_s": m["wall_s"], "ratio": r}
                      for r, f, b, m in rounds],
           # noise only ever adds time: the fastest full run over the fastest bare replay
           "ratio_of_fastest": (min(r[1]["wall_s"] for r in rounds)
                                / min(r[2]["wall_s"] for r in rounds)),
           "ratio_vs_measured": full["wall_s"] / meas["wall_s"],
           "measured_over_bare": meas["wall_s"] / bare["wall_s"],
           # the simulation alone (World.run), without the start-up (network build in a
           # fresh folder, SUMO start, plot workers) that the replay does before its clock
           "ratio_run": full["run_s"] / bare["wall_s"], "setup_s": full["setup_s"],
           "report_share": full["report_s"] / full["wall_s"]}
    rows.append((f"{label} full run", f"{hours:g} h", f"{full['wall_s']:.1f} s (+"
                 f"{full['report_s']:.2f} s report)", "",
                 f"{full['tasks_delivered']}/{full['tasks_arrived']}", full["collisions"],
                 f"{full['min_separation_m']:.3f}", f"{full['planner_s']:.1f} s",
                 f"{full['rss_sim_mb']:.0f} MB"))
    rows.append((f"{label} SUMO alone (bare replay)", f"{hours:g} h", f"{bare['wall_s']:.1f} s",
                 "", "", "", "", "", f"{bare['rss_mb']:.0f} MB"))
    rows.append((f"{label} SUMO alone (+ measurement)", f"{hours:g} h",
                 f"{meas['wall_s']:.1f} s", "", "", "", "", "", f"{meas['rss_mb']:.0f} MB"))
    rows.append(("  ratio full / SUMO alone", "", f"{ratio:.2f} (simulation only "
                 f"{out['ratio_run']:.2f}; start-up {full['setup_s']:.1f} s)", "<= 1.3", "", "",
                 "", "", ""))
    if repeat > 1:
        rows.append((f"  ratios of the {repeat} rounds", "", " ".join(f"{r:.2f}" for r in ratios)
                     + f" (median shown); fastest / fastest {out['ratio_of_fastest']:.2f}",
                     "", "", "", "", "", ""))
    return out


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _current_rss_mb() -> float:
    """Resident memory now (Linux ``/proc``; elsewhere the peak so far)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return _rss_mb()


def rss_slope(hourly: list[float], from_h: int = 8) -> float | None:
    """MB per simulated hour from hour ``from_h`` to the last sample (``hourly[k]``: after
    hour k + 1); None with too few samples.

    >>> rss_slope([500.0] * 8 + [501.0, 502.0, 503.0])
    1.0
    """
    if len(hourly) <= from_h:
        return None
    return (hourly[-1] - hourly[from_h - 1]) / (len(hourly) - from_h)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", choices=CASES,
                   help="default: all; with --scenario only replay (memory may be added)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON ('-': stdout)")
    p.add_argument("--scenario", metavar="PATH",
                   help="run the replay case on this scenario instead of the named cases")
    p.add_argument("--hours", type=float, default=1.0,
                   help="shift length of --scenario (default 1)")
    p.add_argument("--planner", help="planner of --scenario (default: the scenario's)")
    p.add_argument("--repeat", type=int, default=1,
                   help="rounds of full run + replays for --scenario; the median ratio is "
                        "reported (default 1)")
    p.add_argument("--rounds", type=int, default=5,
                   help="rounds of the report case (default 5)")
    p.add_argument("--child", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child is not None:
        kind, *rest = args.child
        if kind == "run":
            scenario, hours, planner, trace, report = rest
            out = child_run(scenario, float(hours), None if planner == "-" else planner,
                            None if trace == "-" else trace, report)
        else:
            scenario, trace, measure = rest
            out = child_replay(scenario, trace, measure == "1")
        print(json.dumps(out))
        return 0

    rows = []
    results: dict[str, object] = {"load_avg": os.getloadavg()}
    head = ("case", "shift", "wall", "goal", "delivered", "collisions", "min sep m",
            "planner", "peak RSS")
    if args.scenario:
        if "memory" in (args.cases or ()):
            results["memory"] = memory_case(rows, args.scenario, args.planner)
        if "replay" in (args.cases or ("replay",)):
            if args.repeat < 1:
                p.error(f"--repeat: expected a positive integer, got {args.repeat}")
            results["replay"] = replay_case(rows, args.scenario, args.hours, args.planner,
                                            args.repeat)
        results["load_avg_end"] = os.getloadavg()
        print_table(head, rows, file=sys.stderr if args.json == "-" else None)
        print(f"load average at start / end: {results['load_avg']} / {results['load_avg_end']}",
              file=sys.stderr if args.json == "-" else None)
        write_json(args.json, results)
        return 0

    args.cases = args.cases or list(CASES)

    def run(name, scenario, hours, planner, goal):
        r = _child(["run", scenario, str(hours), planner or "-", "-", "workers"])
        rows.append((name, f"{hours:g} h", f"{r['wall_s']:.1f} s (+{r['report_s']:.2f} s report, "
                     f"{100 * r['report_s'] / r['wall_s']:.1f} %)", goal,
                     f"{r['tasks_delivered']}/{r['tasks_arrived']}", r["collisions"],
                     f"{r['min_separation_m']:.2f}", f"{r['planner_s']:.1f} s",
                     f"{r['rss_mb']:.0f} MB"))
        results[name] = r
        return r

    if "paper_map1" in args.cases:
        run("paper_map1 (pp-iac)", "paper_map1", 8, None, "<= 15 s")
    if "report" in args.cases:
        results["report"] = report_cost(rows, args.rounds)
    if "factory_20-sipp" in args.cases:
        run("factory_20 (pp-sipp)", "factory_20", 8, "pp-sipp", "<= 60 s")
    if "factory_20-iac" in args.cases:
        run("factory_20 (pp-iac)", "factory_20", 8, "pp-iac", "<= 300 s")
    if "replay" in args.cases:
        with tempfile.TemporaryDirectory() as tmp:
            trace = os.path.join(tmp, "trace.pkl")
            full = _child(["run", "factory_20", "8", "pp-sipp", trace, "workers"])
            bare = _child(["replay", "factory_20", trace, "0"])
            meas = _child(["replay", "factory_20", trace, "1"])
        ratio = full["wall_s"] / bare["wall_s"]
        results["replay"] = {"full": full, "sumo_alone": bare, "sumo_alone_measured": meas,
                             "ratio": ratio, "ratio_vs_measured": full["wall_s"] / meas["wall_s"],
                             "report_share": full["report_s"] / full["wall_s"]}
        rows.append(("factory_20 SUMO alone (bare replay)", "8 h", f"{bare['wall_s']:.1f} s",
                     "", "", "", "", "", f"{bare['rss_mb']:.0f} MB"))
        rows.append(("factory_20 SUMO alone (+ measurement)", "8 h", f"{meas['wall_s']:.1f} s",
                     "", "", "", "", "", f"{meas['rss_mb']:.0f} MB"))
        rows.append(("  ratio full / SUMO alone", "", f"{ratio:.2f}", "<= 2", "", "", "", "", ""))
    if "memory" in args.cases:
        results["memory"] = memory_case(rows, "factory_20", "pp-sipp")

    print_table(head, rows, file=sys.stderr if args.json == "-" else None)
    print(f"load average at start: {results['load_avg']}",
          file=sys.stderr if args.json == "-" else None)
    write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
