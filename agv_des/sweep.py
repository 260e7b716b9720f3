"""Fleet-size sweeps: every (fleet size, parameter values, seed) run of a scenario, in parallel.

A sweep is planned, executed, stored and summarised:

* :func:`plan_sweep` builds and validates one scenario per (fleet size, parameter values)
  with :meth:`Scenario.with_overrides` before anything runs, so a fleet beyond the depots or
  an unknown ``--param`` key fails at once with the scenario's own message. Seeds are common
  random numbers: the task stream depends only on the seed and the flows, so every fleet
  size of a seed serves the same tasks.
* :meth:`Sweep.run` executes the runs that are not done yet, one simulation per process
  (libsumo holds one simulation per process): locally in a fresh process per run, at most
  ``workers`` at once (forkserver or spawn; :class:`_PoolRunner` says why not
  ``ProcessPoolExecutor``), or on a Dask distributed cluster (``scheduler``: an address, or ``"local"`` for a ``LocalCluster``).
  The largest fleets are submitted first (they take longest), which shortens the sweep.
* Each finished run is stored at once: its report and its ``sweep.csv`` row
  (``sweep_row.json``) go to ``DIR/runs/<run id>/`` (written beside it, then renamed into
  place), then ``DIR/sweep.csv`` is rewritten from all stored rows in plan order. The file
  therefore never depends on completion order or on the number of workers.
* **Resume**: a run is done when ``DIR/runs/<run id>/shift_summary.csv`` exists and its
  ``scenario_hash``, ``version`` and ``seed`` match what the plan would run now. A rerun of
  the same command skips done runs and retries runs that raised (they have no summary).
* :meth:`Sweep.finish` writes ``DIR/sweep_summary.csv`` (per parameter values and fleet
  size: mean and Student-t 95 % confidence interval over seeds), ``DIR/sweep_plot.png`` and
  ``DIR/sweep_recommendation.txt``, and returns the recommendations (:func:`recommend`).

Run ids are ``<fleet>-<params>-<seed>``: ``8-base-0`` without ``--param``,
``8-policy.charge_below_pct=20-0`` with one. Order of ``sweep.csv``: parameter values (the
cartesian product of the ``--param`` values, in command-line order), then fleet size, then
seed.

Recommendation rule (:data:`RULE`): among the fleet sizes whose every seed ran to the end
(``complete``), the smallest whose mean throughput is within ``within_pct`` (default 2 %)
of the best mean throughput of the sweep and, when ``max_lead_p95_s`` is given, whose mean
lead time p95 is at most that. Throughput stops growing once the fleet can serve the demand;
the rule picks the first fleet size on that plateau.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib.metadata
import itertools
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import re
import shutil
import signal
import statistics
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from agv_des.errors import AgvDesError, UsageError
from reports.shift import WALL_COLUMNS, summary_row, vehicle_rows, write_csv, write_text_atomic

__all__ = [
    "METRICS",
    "RULE",
    "SWEEP_WALL_COLUMNS",
    "Recommendation",
    "RunResult",
    "RunSpec",
    "RunTask",
    "Sweep",
    "SweepPlan",
    "default_workers",
    "execute_run",
    "mean_ci",
    "package_version",
    "parse_fleet",
    "parse_param_values",
    "plan_sweep",
    "plot_sweep",
    "recommend",
    "rule_text",
    "summarize",
    "t_quantile",
    "write_run_report",
]

log = logging.getLogger(__name__)

#: KPIs summarised per fleet size (columns of ``sweep.csv``).
METRICS = ("throughput_per_hour", "lead_time_p95_s", "utilisation_pct", "energy_per_task_wh")
#: Machine-dependent columns of ``sweep.csv``: excluded when comparing sweeps.
SWEEP_WALL_COLUMNS = tuple(WALL_COLUMNS) + ("run_wall_seconds",)
#: The recommendation rule, as printed and written (``{within_pct}``, ``{lead}`` filled in).
RULE = ("the smallest fleet size whose mean throughput over the seeds is within {within_pct:g} % "
        "of the best mean throughput{lead}, among fleet sizes whose every seed completed")

ROW_FILE = "sweep_row.json"
SUMMARY_FILE = "shift_summary.csv"
SWEEP_CSV = "sweep.csv"
SUMMARY_CSV = "sweep_summary.csv"
PLOT_PNG = "sweep_plot.png"
RECOMMENDATION_TXT = "sweep_recommendation.txt"
#: Seconds to wait for a Dask scheduler (``--scheduler ADDRESS``).
CONNECT_TIMEOUT_S = 10.0
#: Keys a ``--param`` may not set: the sweep's own axes.
_AXES = {"fleet.count": "--fleet", "scenario.seed": "--seeds"}

Params = tuple[tuple[str, str], ...]


# ----------------------------------------------------------------------------------------
# command-line values
# ----------------------------------------------------------------------------------------
def parse_fleet(text: str) -> tuple[int, ...]:
    """``"A:B[:STEP]"`` (inclusive) or ``"N"`` -> fleet sizes: ``"4:20:4"`` -> 4, 8, ..., 20."""
    parts = text.strip().split(":")
    try:
        if not 1 <= len(parts) <= 3:
            raise ValueError
        nums = [int(p) for p in parts]
    except ValueError:
        nums = []
    if len(nums) == 1:
        nums = [nums[0], nums[0], 1]
    elif len(nums) == 2:
        nums.append(1)
    if not nums or nums[0] < 1 or nums[1] < nums[0] or nums[2] < 1:
        raise UsageError(f"--fleet: expected A:B or A:B:STEP with integers 1 <= A <= B and "
                         f"STEP >= 1 (e.g. 4:20:4), got {text!r}")
    return tuple(range(nums[0], nums[1] + 1, nums[2]))


def _split_values(text: str) -> list[str]:
    """Split at commas outside brackets, braces and quotes: ``20,[1, 2]`` -> two values."""
    out, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [v.strip() for v in out]


def parse_param_values(text: str) -> tuple[str, tuple[str, ...]]:
    """``"policy.charge_below_pct=20,30"`` -> ``("policy.charge_below_pct", ("20", "30"))``.

    Values are TOML values as for ``agv-des run --param``; commas inside ``[...]``, ``{...}``
    or quotes do not split (``fleet.initial_soc_pct=[40, 50],60`` is two values).
    """
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"--param: expected KEY=V1,V2,... (e.g. policy.charge_below_pct=20,30), "
                         f"got {text!r}")
    values = _split_values(rest)
    if any(not v for v in values):
        raise UsageError(f"--param {key}: expected comma-separated values, got an empty value "
                         f"in {rest!r}")
    if len(set(values)) != len(values):
        raise UsageError(f"--param {key}: expected distinct values, got {rest!r}")
    return key, tuple(values)


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def package_version() -> str:
    """The installed version of agv-des, as the run logs record it."""
    try:
        return importlib.metadata.version("agv-des")
    except Exception:  # running from a source tree
        return "0+unknown"


# ----------------------------------------------------------------------------------------
# the plan
# ----------------------------------------------------------------------------------------
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


def _slug(params: Params) -> str:
    if not params:
        return "base"
    text = "+".join(f"{k}={v}" for k, v in params)
    safe = _UNSAFE.sub("_", text)
    if safe != text or len(safe) > 80:  # lossy: keep it unique with a digest of the original
        safe = f"{safe[:71]}~{hashlib.sha256(text.encode()).hexdigest()[:8]}"
    return safe


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a fleet size, the ``--param`` values (key, value) and a seed."""

    fleet: int
    params: Params
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.fleet}-{_slug(self.params)}-{self.seed}"


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """Every run of a sweep, with the validated scenario of each (fleet size, params)."""

    name: str
    fleets: tuple[int, ...]
    seeds: tuple[int, ...]
    param_keys: tuple[str, ...]
    combos: tuple[Params, ...]
    hours: float | None
    version: str
    scenarios: Mapping[tuple[int, Params], object] = field(repr=False)

    @property
    def runs(self) -> tuple[RunSpec, ...]:
        """All runs in ``sweep.csv`` order: params, then fleet size, then seed."""
        return tuple(RunSpec(f, c, s) for c in self.combos for f in self.fleets for s in self.seeds)

    def scenario(self, spec: RunSpec):
        return self.scenarios[(spec.fleet, spec.params)]

    def label(self, params: Params) -> str:
        return ", ".join(f"{k}={v}" for k, v in params) or self.name


def plan_sweep(scenario, *, fleets: Sequence[int], seeds: int,
               params: Sequence[tuple[str, Sequence[str]]] = (),
               hours: float | None = None) -> SweepPlan:
    """Plan a sweep of ``scenario`` (a loaded :class:`~agv_des.scenario.Scenario`).

    ``seeds`` runs seeds 0..seeds-1; ``params`` is ``[(key, values), ...]`` and the sweep
    runs their cartesian product. Every scenario is built here: a bad fleet size or
    parameter raises the :class:`~agv_des.errors.ScenarioError` of ``with_overrides``.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise UsageError(f"--seeds: expected a positive number of seeds, got {seeds!r}")
    fleets = tuple(fleets)
    if not fleets or any(not isinstance(n, int) or n < 1 for n in fleets) or \
            len(set(fleets)) != len(fleets):
        raise UsageError(f"--fleet: expected distinct positive fleet sizes, got {fleets!r}")
    keys: list[str] = []
    for key, values in params:
        if key in _AXES:
            raise UsageError(f"--param {key}: this is an axis of the sweep; use {_AXES[key]}")
        if key == "shift.hours" and hours is not None:
            raise UsageError("--param shift.hours: given together with --hours; use one")
        if key in keys:
            raise UsageError(f"--param {key}: given twice; list all its values in one --param")
        if not values:
            raise UsageError(f"--param {key}: expected at least one value")
        keys.append(key)
    combos = tuple(tuple(zip(keys, values))
                   for values in itertools.product(*(tuple(v) for _, v in params)))
    built = {}
    for combo in combos:
        for n in fleets:
            built[(n, combo)] = scenario.with_overrides(fleet_count=n, hours=hours,
                                                        params=dict(combo) or None)
    return SweepPlan(name=scenario.name, fleets=fleets, seeds=tuple(range(seeds)),
                     param_keys=tuple(keys), combos=combos, hours=hours,
                     version=package_version(), scenarios=built)


# ----------------------------------------------------------------------------------------
# one run, in a worker process
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """What a worker needs: the run and its scenario (pickled whole, files included)."""

    spec: RunSpec
    scenario: object


@dataclass(frozen=True)
class RunResult:
    """What a worker returns: plain data, picklable across processes and Dask.

    ``row`` is the run's ``sweep.csv`` row; ``files`` its report (relative path -> bytes);
    ``error`` the one-line reason when the run raised (then ``files`` is empty) and
    ``detail`` the traceback text.
    """

    spec: RunSpec
    row: dict
    files: dict = field(default_factory=dict, repr=False)
    error: str | None = None
    detail: str | None = field(default=None, repr=False)

    @property
    def complete(self) -> bool:
        return self.row.get("complete") is True


# libsumo holds one simulation per process: a Dask worker with several threads runs its
# simulations one after another.
_ONE_SIMULATION = threading.Lock()


def write_run_report(run_log, out_dir: str, scenario) -> list[str]:
    """Write one run's report (``scenario`` is the run's): the one place the sweep calls
    :func:`reports.write_report`, so its options are set here."""
    from reports import write_report

    return write_report(run_log, out_dir)


def _leading(spec: RunSpec) -> dict:
    row: dict = {"run": spec.run_id}
    row.update(dict(spec.params))
    row["fleet_size"] = spec.fleet
    row["seed"] = spec.seed
    return row


def _kpi_row(spec: RunSpec, run_log) -> dict:
    """The ``sweep.csv`` row of a finished run: the shift summary plus sweep KPIs."""
    row = _leading(spec)
    row.update(summary_row(run_log))
    if "utilisation_pct" not in row:  # the fleet mean, if the summary does not hold it
        util = [float(v["utilisation_pct"]) for v in vehicle_rows(run_log)]
        row["utilisation_pct"] = statistics.fmean(util) if util else math.nan
    if "wh_per_task" in row:
        row["energy_per_task_wh"] = row["wh_per_task"]
    else:  # consumed Wh per completed task, over the whole shift
        done = row.get("tasks_completed") or 0
        row["energy_per_task_wh"] = float(row["energy_consumed_wh"]) / done if done else math.nan
    return row


def _failure(task: RunTask, exc: BaseException) -> RunResult:
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    reason = msg if isinstance(exc, AgvDesError) and msg else \
        f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    row = _leading(task.spec)
    row.update({"scenario": getattr(task.scenario, "name", ""), "version": package_version(),
                "scenario_hash": getattr(task.scenario, "hash", ""), "complete": False,
                "reason": reason})
    return RunResult(task.spec, row, {}, reason,
                     "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))


def execute_run(task: RunTask) -> RunResult:
    """Simulate one run and return its row and report files; never raises an Exception.

    Every error becomes a failed :class:`RunResult` with the message text only (libsumo
    errors and project exceptions do not always survive pickling).
    """
    t0 = time.perf_counter()
    with _ONE_SIMULATION:
        try:
            from agv_des.simulation import run_shift

            with tempfile.TemporaryDirectory(prefix="agv-des-sweep-") as tmp:
                run_log = run_shift(task.scenario, seed=task.spec.seed,
                                    out_dir=os.path.join(tmp, "sim"))
                report = os.path.join(tmp, "report")
                write_run_report(run_log, report, task.scenario)
                files = {}
                for path in sorted(Path(report).rglob("*")):
                    if path.is_file():
                        files[path.relative_to(report).as_posix()] = path.read_bytes()
            row = _kpi_row(task.spec, run_log)
        except Exception as exc:
            result = _failure(task, exc)
            result.row["run_wall_seconds"] = time.perf_counter() - t0
            return result
    row["run_wall_seconds"] = time.perf_counter() - t0
    return RunResult(task.spec, _plain_row(row), files)


def _plain_row(row: Mapping) -> dict:
    """JSON-safe plain values (NaN -> None); the stored and the fresh row are the same."""
    def plain(v: object) -> object:
        if hasattr(v, "item") and not isinstance(v, (bool, int, float, str)):
            v = v.item()  # a numpy scalar
        if isinstance(v, bool) or v is None or isinstance(v, (int, str)):
            return v
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return str(v)
        return None if math.isnan(f) else f
    return {str(k): plain(v) for k, v in row.items()}


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while child processes start (they inherit it); main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group; the parent stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ----------------------------------------------------------------------------------------
# executors
# ----------------------------------------------------------------------------------------
#: modules the fork server of the local runs imports ahead (pure Python and numpy; no threads)
PRELOAD = ("numpy", "reports", "reports.plots", "matplotlib.backends.backend_agg",
           "matplotlib.figure", "matplotlib.collections", "matplotlib.colors",
           "matplotlib.image", "matplotlib.ticker")


def _pool_child(conn, fn: Callable[[RunTask], RunResult], task: RunTask) -> None:
    """A local worker: one run, its result sent back, then the process ends."""
    _ignore_sigint()
    result = fn(task)
    try:
        conn.send(result)
    except (BrokenPipeError, ConnectionResetError):
        pass  # the sweep was stopped: nobody waits for this run any more
    finally:
        conn.close()


class _PoolRunner:
    """Local runs, each in a fresh process (forkserver, else spawn), at most ``workers`` at once.

    Plain processes with one pipe each rather than ``ProcessPoolExecutor``: a fresh process
    per run needs its ``max_tasks_per_child=1``, which in CPython 3.11 can strand queued work
    or hang (python/cpython#115634 and #119592, fixed in 3.13 and later only), and stopping
    such a pool mid-sweep (SIGTERM) printed a traceback at interpreter exit in 1 of 50 tries
    here and took 30 s in 5 of 50. Here a run whose process dies without a result (killed,
    out of memory) becomes a failed run; stopping kills the running processes at once.
    """

    def __init__(self, workers: int, fn: Callable[[RunTask], RunResult] | None = None) -> None:
        methods = multiprocessing.get_all_start_methods()
        self.ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        if "forkserver" in methods:
            # imported once by the fork server, inherited by every run's process: a run's
            # report then skips matplotlib's import (factory_20, 8 h: 0.33-0.40 s instead of
            # 0.75-0.91 s). No simulation module: libsumo stays out of the server.
            self.ctx.set_forkserver_preload(list(PRELOAD))
        self.workers = max(1, workers)
        self.fn = fn or execute_run
        self.running: dict[object, tuple[multiprocessing.process.BaseProcess, RunTask]] = {}

    def _start(self, task: RunTask) -> None:
        parent, child = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_pool_child, args=(child, self.fn, task),
                                name=f"agv-des-run-{task.spec.run_id}", daemon=True)
        # registered before it starts: a SIGTERM during the start still finds it in close()
        self.running[parent] = (proc, task)
        with _sigint_ignored():
            proc.start()
        child.close()  # the parent's copy: the pipe reports EOF once the child is gone

    def results(self, tasks: Sequence[RunTask]) -> Iterator[RunResult]:
        todo = list(tasks)
        while todo or self.running:
            while todo and len(self.running) < self.workers:
                self._start(todo.pop(0))
            by_sentinel = {proc.sentinel: conn for conn, (proc, _) in self.running.items()}
            ready = multiprocessing.connection.wait([*self.running, *by_sentinel])
            for conn in dict.fromkeys(by_sentinel.get(r, r) for r in ready):
                if conn not in self.running:
                    continue
                proc, task = self.running[conn]
                try:
                    result = conn.recv()  # a dead child's pipe: its result, else EOF
                except (EOFError, OSError):
                    proc.join(5)
                    result = _failure(task, AgvDesError(
                        f"a worker process died (exit code {proc.exitcode}); rerun the sweep "
                        "to retry"))
                del self.running[conn]
                conn.close()
                proc.join(30)
                yield result

    def close(self, *, abort: bool = False) -> None:
        for conn, (proc, _) in self.running.items():
            if proc.pid is not None:  # started
                if abort and proc.is_alive():
                    proc.kill()
                proc.join(30)
            conn.close()
        self.running.clear()


class _DaskRunner:
    """An existing Dask cluster (``address``) or a LocalCluster (``"local"``)."""

    def __init__(self, address: str, workers: int) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise UsageError("--scheduler needs dask.distributed: pip install "
                             "'agv-des[cluster]'") from None
        self.cluster = None
        self.futures: list = []
        if address == "local":
            # its HTTP server on a free port: never clash with another cluster on the machine;
            # its worker processes start with SIGINT ignored (inherited), the parent stops them
            with _sigint_ignored():
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                            processes=True, dashboard_address=":0")
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise UsageError(f"--scheduler {address}: cannot reach the Dask scheduler "
                                 f"({first})") from None
            threads = {w.get("name", a): w.get("nthreads", 1)
                       for a, w in self.client.scheduler_info().get("workers", {}).items()}
            many = [str(n) for n, t in threads.items() if t > 1]
            if many:
                log.warning("Dask workers %s have several threads: libsumo runs one simulation "
                            "per process, so they run one at a time (start workers with "
                            "--nthreads 1 and more processes)", ", ".join(many))

    def results(self, tasks: Sequence[RunTask]) -> Iterator[RunResult]:
        from dask.distributed import as_completed as dask_completed

        by_future = {}
        for t in tasks:
            fut = self.client.submit(execute_run, t, pure=False, priority=t.spec.fleet)
            by_future[fut] = t
        self.futures = list(by_future)
        for fut in dask_completed(self.futures):
            try:
                yield fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                yield _failure(by_future[fut], AgvDesError(
                    f"Dask: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                    "; rerun the sweep to retry"))

    def close(self, *, abort: bool = False) -> None:
        try:
            if abort and self.futures:
                self.client.cancel(self.futures, force=True)
            self.client.close(timeout=10)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10)


# ----------------------------------------------------------------------------------------
# the sweep: store, resume, run, finish
# ----------------------------------------------------------------------------------------
class Sweep:
    """A planned sweep in its output folder ``out_dir``: what is done, run the rest, summarise.

    Holds an exclusive lock on ``out_dir/.sweep.lock`` (POSIX) while it exists, so two
    sweeps never write one folder; :meth:`close` releases it.
    """

    def __init__(self, plan: SweepPlan, out_dir: str | os.PathLike[str]) -> None:
        self.plan = plan
        self.out = Path(out_dir)
        self.runs_dir = self.out / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self._lock = self._acquire_lock()
        for stale in self.runs_dir.glob(".tmp-*"):  # left by a sweep that was killed
            shutil.rmtree(stale, ignore_errors=True)
        self.rows: dict[str, dict] = {}
        self.done: set[str] = set()
        for spec in plan.runs:
            row = self._stored_row(spec)
            if row is not None:
                self.rows[spec.run_id] = row
                if self._is_done(spec, row):
                    self.done.add(spec.run_id)
        self.failed: list[RunResult] = []

    def _acquire_lock(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return None
        fh = open(self.out / ".sweep.lock", "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise UsageError(f"--out {self.out}: another sweep is writing this folder") from None
        return fh

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> "Sweep":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the store ------------------------------------------------------------------------
    def _stored_row(self, spec: RunSpec) -> dict | None:
        try:
            row = json.loads((self.runs_dir / spec.run_id / ROW_FILE).read_text("utf-8"))
        except (OSError, ValueError):
            return None
        return row if isinstance(row, dict) and row.get("run") == spec.run_id else None

    def _is_done(self, spec: RunSpec, row: dict) -> bool:
        """The resume key: the run's summary exists with the planned hash, version and seed."""
        try:
            with open(self.runs_dir / spec.run_id / SUMMARY_FILE, newline="",
                      encoding="utf-8") as fh:
                summary = next(csv.DictReader(fh))
        except (OSError, StopIteration, csv.Error):
            return False
        return (summary.get("scenario_hash") == self.plan.scenario(spec).hash
                and summary.get("version") == self.plan.version
                and summary.get("seed") == str(spec.seed)
                and row.get("scenario_hash") == summary.get("scenario_hash"))

    def _store(self, result: RunResult) -> None:
        spec = result.spec
        final = self.runs_dir / spec.run_id
        tmp = self.runs_dir / f".tmp-{spec.run_id}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for rel, data in result.files.items():
            path = (tmp / rel).resolve()
            if tmp.resolve() not in path.parents:
                raise AgvDesError(f"run {spec.run_id}: report file outside its folder: {rel}")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if result.detail:
            (tmp / "error.txt").write_text(result.detail, encoding="utf-8")
        row = _plain_row(result.row)
        (tmp / ROW_FILE).write_text(json.dumps(row, indent=1) + "\n", encoding="utf-8")
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        self.rows[spec.run_id] = json.loads(json.dumps(row))
        if result.error is None:
            self.done.add(spec.run_id)
        self.write_sweep_csv()

    def columns(self) -> list[str]:
        """``sweep.csv`` columns: run, params, fleet_size, seed, then the rows' own keys."""
        lead = ["run", *self.plan.param_keys, "fleet_size", "seed"]
        ordered = [r for r in (self.rows.get(s.run_id) for s in self.plan.runs) if r]
        keys: dict[str, None] = dict.fromkeys(lead)
        for r in ordered:  # rows with a report first: their order is the summary's
            if "throughput_per_hour" in r:
                keys.update(dict.fromkeys(r))
        for r in ordered:
            keys.update(dict.fromkeys(r))
        return list(keys)

    def sweep_rows(self) -> list[dict]:
        """The stored rows in plan order (runs not run yet are absent)."""
        return [self.rows[s.run_id] for s in self.plan.runs if s.run_id in self.rows]

    def write_sweep_csv(self) -> str:
        return write_csv(self.out / SWEEP_CSV, self.sweep_rows(), columns=self.columns())

    # -- running --------------------------------------------------------------------------
    @property
    def todo(self) -> list[RunSpec]:
        return [s for s in self.plan.runs if s.run_id not in self.done]

    def run(self, *, workers: int | None = None, scheduler: str | None = None,
            on_result: Callable[[RunResult], None] | None = None) -> list[RunResult]:
        """Run every run not done yet; returns their results in completion order.

        Each result is stored before ``on_result`` sees it. On an exception (Ctrl-C, or the
        CLI's SIGTERM handler) the workers are stopped and the exception propagates: what
        finished is kept.
        """
        if workers is not None and workers < 1:
            raise UsageError(f"--workers: expected a positive integer, got {workers}")
        self.write_sweep_csv()
        todo = self.todo
        if not todo:
            return []
        index = {s.run_id: i for i, s in enumerate(self.plan.runs)}
        # longest first: the run time grows with the fleet size
        todo.sort(key=lambda s: (-s.fleet, index[s.run_id]))
        tasks = [RunTask(s, self.plan.scenario(s)) for s in todo]
        n = workers or default_workers()
        runner = _DaskRunner(scheduler, min(n, len(tasks))) if scheduler else \
            _PoolRunner(min(n, len(tasks)))
        out: list[RunResult] = []
        try:
            for result in runner.results(tasks):
                self._store(result)
                out.append(result)
                if result.error is not None:
                    self.failed.append(result)
                    log.warning("run %s failed: %s", result.spec.run_id, result.error)
                else:
                    log.info("run %s finished", result.spec.run_id)
                if on_result is not None:
                    on_result(result)
        except BaseException:
            runner.close(abort=True)
            raise
        runner.close()
        return out

    # -- results --------------------------------------------------------------------------
    def finish(self, *, within_pct: float = 2.0,
               max_lead_p95_s: float | None = None) -> list["Recommendation"]:
        """Write the summary, the plot and the recommendation; returns the recommendations."""
        rows = self.sweep_rows()
        summary = summarize(self.plan, rows)
        recs = [recommend([r for r in summary if _combo(self.plan, r) == combo],
                          within_pct=within_pct, max_lead_p95_s=max_lead_p95_s,
                          seeds=len(self.plan.seeds), params=combo)
                for combo in self.plan.combos]
        chosen = {(r.params, r.fleet_size) for r in recs if r.fleet_size is not None}
        for r in summary:
            r["recommended"] = (_combo(self.plan, r), r["fleet_size"]) in chosen
        cols = list(summary[0]) if summary else []
        write_csv(self.out / SUMMARY_CSV, summary, columns=cols)
        lines = [f"rule: {rule_text(within_pct, max_lead_p95_s)}"]
        lines += [r.describe(self.plan) for r in recs]
        write_text_atomic(self.out / RECOMMENDATION_TXT, "\n".join(lines) + "\n")
        if any(r["runs_complete"] for r in summary):
            plot_sweep(self.plan, summary, recs, self.out / PLOT_PNG)
        return recs

    def paths(self) -> list[Path]:
        return [p for p in (self.out / n for n in (SWEEP_CSV, SUMMARY_CSV, PLOT_PNG,
                                                   RECOMMENDATION_TXT)) if p.exists()]


def _combo(plan: SweepPlan, row: Mapping) -> Params:
    return tuple((k, str(row[k])) for k in plan.param_keys)


# ----------------------------------------------------------------------------------------
# statistics
# ----------------------------------------------------------------------------------------
def _t_two_sided(t: float, df: int) -> float:
    """P(|T| <= t) of Student's t with integer ``df`` (closed form, A&S 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    s, c = math.sin(theta), math.cos(theta)
    c2 = c * c
    term = acc = 1.0
    if df % 2:
        if df == 1:
            return 2.0 * theta / math.pi
        for k in range(1, (df - 3) // 2 + 1):
            term *= (2 * k) / (2 * k + 1) * c2
            acc += term
        return 2.0 / math.pi * (theta + s * c * acc)
    for k in range(1, (df - 2) // 2 + 1):
        term *= (2 * k - 1) / (2 * k) * c2
        acc += term
    return s * acc


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (0.5 < p < 1) of Student's t with ``df`` degrees of freedom.

    Exact (bisection on the closed-form CDF) up to 1000 degrees of freedom, the
    Cornish-Fisher expansion beyond (error below 1e-9 there).
    """
    if not 0.5 < p < 1.0 or df < 1:
        raise ValueError(f"t_quantile: expected 0.5 < p < 1 and df >= 1, got p={p}, df={df}")
    if df > 1000:
        z = statistics.NormalDist().inv_cdf(p)
        v = float(df)
        return (z + (z ** 3 + z) / (4 * v) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * v ** 2)
                + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * v ** 3))
    target = 2.0 * p - 1.0
    lo, hi = 0.0, 2.0
    while _t_two_sided(hi, df) < target:
        lo, hi = hi, hi * 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _t_two_sided(mid, df) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def mean_ci(values: Iterable[float], level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the Student-t confidence interval of the mean.

    NaN values are ignored; with fewer than two values the interval is ``(nan, nan)``
    (and the mean NaN without any).
    """
    xs = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    if not xs:
        return math.nan, math.nan, math.nan
    m = statistics.fmean(xs)
    if len(xs) < 2:
        return m, math.nan, math.nan
    half = t_quantile(0.5 + level / 2.0, len(xs) - 1) * statistics.stdev(xs) / math.sqrt(len(xs))
    return m, m - half, m + half


def _num(row: Mapping, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None or v == "" else float(v)


def summarize(plan: SweepPlan, rows: Sequence[Mapping]) -> list[dict]:
    """``sweep_summary.csv`` rows: one per (params, fleet size), in plan order.

    Means and 95 % intervals are over the seeds whose run completed; runs that stopped
    early (``complete=false`` with a report) or raised are counted, not averaged.
    ``marginal_throughput_per_agv`` is the throughput gained per AGV added since the
    previous fleet size of the sweep, paired by seed (common random numbers).
    """
    by_key: dict[tuple[Params, int], list[Mapping]] = {}
    for r in rows:
        by_key.setdefault((_combo(plan, r), int(r["fleet_size"])), []).append(r)
    out = []
    for combo in plan.combos:
        prev: tuple[int, dict[int, float]] | None = None
        for n in plan.fleets:
            group = by_key.get((combo, n), [])
            good = [r for r in group if r.get("complete") is True]
            row: dict = dict(combo)
            row.update({"fleet_size": n, "seeds": len(plan.seeds), "runs_complete": len(good),
                        "runs_incomplete": sum(1 for r in group if r.get("complete") is not True
                                               and "throughput_per_hour" in r),
                        "runs_failed": sum(1 for r in group if "throughput_per_hour" not in r)})
            for m in METRICS:
                mean, lo, hi = mean_ci(_num(r, m) for r in good)
                row.update({f"{m}_mean": mean, f"{m}_ci95_low": lo, f"{m}_ci95_high": hi})
            thr = {int(r["seed"]): _num(r, "throughput_per_hour") for r in good}
            if prev is None:
                mean = lo = hi = math.nan
            else:
                pn, pthr = prev
                diffs = [(thr[s] - pthr[s]) / (n - pn) for s in sorted(thr) if s in pthr]
                mean, lo, hi = mean_ci(diffs)
            row.update({"marginal_throughput_per_agv_mean": mean,
                        "marginal_throughput_per_agv_ci95_low": lo,
                        "marginal_throughput_per_agv_ci95_high": hi})
            out.append(row)
            prev = (n, thr)
    return out


# ----------------------------------------------------------------------------------------
# recommendation
# ----------------------------------------------------------------------------------------
def rule_text(within_pct: float, max_lead_p95_s: float | None) -> str:
    lead = "" if max_lead_p95_s is None else \
        f" and whose mean lead time p95 is at most {max_lead_p95_s:g} s"
    return RULE.format(within_pct=within_pct, lead=lead)


@dataclass(frozen=True)
class Recommendation:
    """The fleet size :data:`RULE` picks for one set of parameter values (None: none fits)."""

    params: Params
    fleet_size: int | None
    throughput_per_hour: float
    lead_time_p95_s: float
    best_fleet_size: int | None
    best_throughput_per_hour: float
    reason: str

    def describe(self, plan: SweepPlan | None = None) -> str:
        head = (plan.label(self.params) if plan is not None
                else ", ".join(f"{k}={v}" for k, v in self.params) or "sweep")
        if self.fleet_size is None:
            return f"{head}: no recommendation: {self.reason}"
        lead = "" if math.isnan(self.lead_time_p95_s) else \
            f", lead time p95 {self.lead_time_p95_s:.0f} s"
        return (f"{head}: recommended fleet size {self.fleet_size} "
                f"({self.throughput_per_hour:.1f} tasks/h{lead}; best "
                f"{self.best_throughput_per_hour:.1f} tasks/h at {self.best_fleet_size} "
                f"AGV{'' if self.best_fleet_size == 1 else 's'})")


def recommend(summary: Sequence[Mapping], *, within_pct: float = 2.0,
              max_lead_p95_s: float | None = None, seeds: int | None = None,
              params: Params = ()) -> Recommendation:
    """Apply :data:`RULE` to the summary rows of one set of parameter values.

    A row needs ``fleet_size``, ``throughput_per_hour_mean``, ``lead_time_p95_s_mean`` and
    ``runs_complete``; with ``seeds`` only rows with ``runs_complete == seeds`` count.
    """
    if not 0.0 <= within_pct < 100.0:
        raise UsageError(f"--within: expected a percentage from 0 to below 100, got {within_pct:g}")
    eligible = [r for r in summary
                if (seeds is None or int(r["runs_complete"]) == seeds) and int(r["runs_complete"])
                and math.isfinite(_num(r, "throughput_per_hour_mean"))]
    nan = math.nan
    if not eligible:
        return Recommendation(params, None, nan, nan, None, nan,
                              "no fleet size has all its seeds completed")
    best = max(eligible, key=lambda r: (_num(r, "throughput_per_hour_mean"), -int(r["fleet_size"])))
    best_thr = _num(best, "throughput_per_hour_mean")
    floor = (1.0 - within_pct / 100.0) * best_thr
    fits = [r for r in eligible if _num(r, "throughput_per_hour_mean") >= floor - 1e-9]
    if max_lead_p95_s is not None:
        fits = [r for r in fits if _num(r, "lead_time_p95_s_mean") <= max_lead_p95_s]
    if not fits:
        return Recommendation(params, None, nan, nan, int(best["fleet_size"]), best_thr,
                              f"no fleet size within {within_pct:g} % of the best throughput "
                              f"has mean lead time p95 <= {max_lead_p95_s:g} s")
    pick = min(fits, key=lambda r: int(r["fleet_size"]))
    return Recommendation(params, int(pick["fleet_size"]), _num(pick, "throughput_per_hour_mean"),
                          _num(pick, "lead_time_p95_s_mean"), int(best["fleet_size"]), best_thr,
                          rule_text(within_pct, max_lead_p95_s))


# ----------------------------------------------------------------------------------------
# plot
# ----------------------------------------------------------------------------------------
def plot_sweep(plan: SweepPlan, summary: Sequence[Mapping], recs: Sequence[Recommendation],
               path: str | os.PathLike[str]) -> str:
    """Throughput and lead time p95 vs fleet size with 95 % bands; the recommendation dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_thr, ax_lead = fig.subplots(2, 1, sharex=True)
    chosen = {r.params: r.fleet_size for r in recs}
    for i, combo in enumerate(plan.combos):
        rows = [r for r in summary if _combo(plan, r) == combo and r["runs_complete"]]
        if not rows:
            continue
        colour = f"C{i % 10}"
        x = [int(r["fleet_size"]) for r in rows]
        for ax, m in ((ax_thr, "throughput_per_hour"), (ax_lead, "lead_time_p95_s")):
            y = [_num(r, f"{m}_mean") for r in rows]
            lo = [_num(r, f"{m}_ci95_low") for r in rows]
            hi = [_num(r, f"{m}_ci95_high") for r in rows]
            ax.plot(x, y, "o-", color=colour, label=plan.label(combo))
            ax.fill_between(x, lo, hi, color=colour, alpha=0.2, linewidth=0)
            if chosen.get(combo) is not None:
                ax.axvline(chosen[combo], color=colour, linestyle="--", linewidth=1)
    hours = plan.hours if plan.hours is not None else \
        next(iter(plan.scenarios.values())).shift.hours
    ax_thr.set_title(f"{plan.name}: {len(plan.seeds)} seeds x {hours:g} h "
                     f"(mean, 95 % CI; dashed: recommended)")
    ax_thr.set_ylabel("throughput (tasks/h)")
    ax_lead.set_ylabel("lead time p95 (s)")
    ax_lead.set_xlabel("fleet size (AGVs)")
    ax_lead.set_xticks(list(plan.fleets))
    for ax in (ax_thr, ax_lead):
        ax.grid(True, alpha=0.3)
    ax_thr.legend(fontsize="small")
    path = os.fspath(path)
    tmp = f"{path}.{os.getpid()}.tmp"
    fig.savefig(tmp, format="png", dpi=110)
    os.replace(tmp, path)
    return path
