"""``agv-des run``: simulate one shift of a scenario and write its report."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from agv_des.commands._args import (check_writable_dir, nonneg_float, nonneg_int,
                                    positive_float, writable_dir)
from agv_des.errors import UsageError
from planner.registry import FLEET_PLANNERS

__all__ = ["add_parser", "run", "default_out_dir"]



def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="simulate one shift of a scenario and write its report")
    p.add_argument("scenario", help="scenario TOML file (see scenarios/README.md)")
    p.add_argument("--out", type=writable_dir, metavar="DIR",
                   help="report folder (default runs/<scenario>-<seed>)")
    p.add_argument("--seed", type=nonneg_int, help="override the scenario's seed")
    p.add_argument("--hours", type=positive_float, help="shift length in hours (may be fractional)")
    p.add_argument("--planner", choices=tuple(FLEET_PLANNERS), help="override the scenario's planner")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="set one scenario value, e.g. execution.robust=false or "
                        "fleet.turn_s=0 (repeatable; TOML values)")
    p.add_argument("--gui", action="store_true", help="watch the run in sumo-gui (needs a "
                   "display); it opens paused (press play) and stays open at the end")
    p.add_argument("--gui-delay", type=nonneg_float, metavar="MS",
                   help="with --gui: start at once, waiting MS milliseconds per SUMO step")
    p.set_defaults(handler=run)


def _gui(args: argparse.Namespace):
    """``--gui`` / ``--gui-delay`` as the bridge takes them (False or GuiOptions)."""
    if not args.gui:
        return False
    from agv_des.sumo.gui import GuiOptions

    return GuiOptions(delay_ms=args.gui_delay)


def default_out_dir(name: str, seed: int) -> str:
    return os.path.join("runs", f"{name}-{seed}")


def run(args: argparse.Namespace) -> int:
    """Run the shift; the report is written even when the run stops early.

    Exit codes: 0 complete; 130 after SIGINT (Ctrl-C), 143 after SIGTERM; 2 when SUMO failed
    or the watchdog ended a run that made no progress (the partial report is written and
    ``shift_summary.csv`` says ``complete=false`` and why).
    """
    from agv_des.config import load_scenario
    from reports.workers import PlotWorkers

    if args.gui_delay is not None and not args.gui:
        raise UsageError("--gui-delay: only with --gui")
    if args.gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("--gui: no display found (DISPLAY is not set); run without --gui, "
                         "or open the network later with the sumo-gui command that "
                         "'agv-des net' prints")
    # started first: they import matplotlib on the second core while the shift runs
    with PlotWorkers() as workers:
        return _run(args, scenario=load_scenario(args.scenario), workers=workers)


def _run(args: argparse.Namespace, *, scenario, workers) -> int:
    from agv_des.config import check_simulable
    from agv_des.sim import StopRequest, run_shift
    from reports import prepare_report, write_report

    overrides = {k: v for k, v in (("seed", args.seed), ("hours", args.hours),
                                   ("planner", args.planner)) if v is not None}
    if args.param:
        overrides["params"] = list(args.param)
    if overrides:
        scenario = scenario.with_overrides(**overrides)
    check_simulable(scenario)  # here, not in the simulation: the error names the line
    out = args.out if args.out is not None else check_writable_dir(
        default_out_dir(scenario.name, scenario.seed))
    prepare_report(workers, scenario=scenario.name, seed=scenario.seed,
                   agvs=range(1, scenario.fleet.count + 1), hours=scenario.shift.hours,
                   **scenario.report_inputs())
    stop = StopRequest()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with _Progress(scenario.shift.hours * 3600.0) as bar:
            log = run_shift(scenario, out_dir=out, gui=_gui(args), progress=bar.update, stop=stop)
        paths = write_report(log, out, workers=workers, **scenario.report_inputs())
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    done = sum(1 for t in log.tasks if t.delivered_s is not None)
    print(f"{scenario.name} seed {scenario.seed}: {len(log.tasks)} tasks arrived, {done} "
          f"delivered in {log.shift_hours:g} h; collisions {log.collisions}, teleports "
          f"{log.teleports}, min separation {log.min_separation_m:.2f} m; wall "
          f"{log.wall_seconds:.1f} s")
    print(f"reports: {os.path.abspath(out)}/ ({', '.join(os.path.basename(p) for p in paths)})")
    if log.complete:
        return 0
    print(f"agv-des: run incomplete: {log.reason}", file=sys.stderr)
    if stop.signum is not None:
        return 128 + stop.signum
    return 2


def _clock(seconds: float) -> str:
    s = max(int(seconds), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class _Progress:
    """Simulated time and tasks done: a tqdm bar on a terminal (stderr), with the wall time
    left. Not on a terminal it stays silent: the command's own summary line (stdout, with
    the final figures) is the one line then (the simulation reports progress only every
    60 simulated seconds, so this class never knows the final figures)."""

    def __init__(self, total_s: float, *, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total = float(total_s)
        self.t_s, self.done = 0.0, 0
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=max(round(self.total), 1), file=self.stream, leave=False,
                            dynamic_ncols=True,
                            bar_format="{percentage:3.0f}%|{bar}| {postfix} "
                                       "[{elapsed}<{remaining}]")
            self._postfix()
        self.last = 0

    def _postfix(self) -> None:
        self.bar.set_postfix_str(f"sim {_clock(self.t_s)} / {_clock(self.total)}, "
                                 f"{self.done} tasks done", refresh=False)

    def update(self, t_s: float, done: int) -> None:
        self.t_s, self.done = float(t_s), int(done)
        if self.bar is None:
            return
        now = min(round(self.t_s), self.bar.total)
        self._postfix()
        self.bar.update(now - self.last)
        self.last = now

    def __enter__(self) -> "_Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
