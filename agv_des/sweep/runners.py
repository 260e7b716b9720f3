"""Executing a sweep's runs: one simulation per process (libsumo holds one per process).

Locally each run gets a fresh process, at most ``workers`` at once (forkserver or spawn;
:class:`_PoolRunner` says why not ``ProcessPoolExecutor``); with a Dask scheduler the runs go
to the cluster (``"local"`` starts a ``LocalCluster``). Every run goes through
:func:`agv_des.sim.run_shift`, the public run function, and comes back as a plain
:class:`RunResult` (libsumo errors do not survive pickling).
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import statistics
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from agv_des.errors import AgvDesError, UsageError
from agv_des.sweep.plan import RunSpec
from agv_des.version import package_version
from reports.shift import summary_row, vehicle_rows

__all__ = ["RunResult", "RunTask", "execute_run", "write_run_report", "PRELOAD",
           "CONNECT_TIMEOUT_S", "default_run_timeout_s"]

log = logging.getLogger(__name__)

#: Seconds to wait for a Dask scheduler (``--scheduler ADDRESS``).
CONNECT_TIMEOUT_S = 10.0


def default_run_timeout_s(shift_hours: float) -> float:
    """The default ``--run-timeout``: 300 s + a tenth of the simulated time.

    A run must then go at least 10x faster than real time; measured runs go 800-1300x
    (factory_20, 8 h: 23-37 s, against a limit of 3180 s), so only a hung run reaches it.
    """
    return 300.0 + 0.1 * shift_hours * 3600.0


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
    :func:`reports.write_report`, so its options are set here: the same map, sites and
    thresholds as ``agv-des run``, so every run folder holds the full report."""
    from reports import write_report

    return write_report(run_log, out_dir, **scenario.report_inputs())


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
    from agv_des.sweep.stats import backlog

    row.update(backlog(run_log.tasks, start_s=run_log.warmup_hours * 3600.0,
                       end_s=run_log.shift_hours * 3600.0))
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
            from agv_des.sim import run_shift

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


_HELD = {signal.SIGINT, signal.SIGTERM}


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """While child processes start: SIGINT ignored (they inherit that), and SIGINT and
    SIGTERM held pending, so that a stop request is handled only once the start is over and
    the new process has its pid (a SIGTERM inside ``Process.start`` left a started child that
    the sweep could not kill, holding the sweep's output pipes open). Main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)  # a pending signal is handled here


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
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)  # a spawned child inherits the mask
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

    def __init__(self, workers: int, fn: Callable[[RunTask], RunResult] | None = None, *,
                 timeout_s: float | None = None) -> None:
        self.timeout_s = timeout_s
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
        self.started: dict[object, float] = {}

    def _start(self, task: RunTask) -> None:
        parent, child = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_pool_child, args=(child, self.fn, task),
                                name=f"agv-des-run-{task.spec.run_id}", daemon=True)
        # registered before it starts: a SIGTERM during the start still finds it in close()
        self.running[parent] = (proc, task)
        self.started[parent] = time.monotonic()
        with _sigint_ignored():
            proc.start()
        child.close()  # the parent's copy: the pipe reports EOF once the child is gone

    def results(self, tasks: Sequence[RunTask]) -> Iterator[RunResult]:
        todo = list(tasks)
        while todo or self.running:
            while todo and len(self.running) < self.workers:
                self._start(todo.pop(0))
            by_sentinel = {proc.sentinel: conn for conn, (proc, _) in self.running.items()}
            wait_s = None
            if self.timeout_s is not None:
                first = min(self.started[c] for c in self.running)
                wait_s = max(first + self.timeout_s - time.monotonic(), 0.0)
            ready = multiprocessing.connection.wait([*self.running, *by_sentinel], wait_s)
            if not ready:  # a run over its time limit: kill it, record it as failed
                yield from self._expire()
                continue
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
                del self.started[conn]
                conn.close()
                proc.join(30)
                yield result

    def _expire(self) -> Iterator[RunResult]:
        now = time.monotonic()
        for conn, t0 in [(c, t) for c, t in self.started.items() if now - t >= self.timeout_s]:
            proc, task = self.running.pop(conn)
            del self.started[conn]
            proc.kill()
            proc.join(30)
            conn.close()
            result = _failure(task, AgvDesError(
                f"the run took longer than --run-timeout {self.timeout_s:g} s and was stopped"))
            result.row["run_wall_seconds"] = now - t0
            yield result

    def close(self, *, abort: bool = False) -> None:
        for conn, (proc, _) in self.running.items():
            if proc.pid is not None:  # started
                if abort and proc.is_alive():
                    proc.kill()
                proc.join(30)
            conn.close()
        self.running.clear()
        self.started.clear()


class _DaskRunner:
    """An existing Dask cluster (``address``) or a LocalCluster (``"local"``)."""

    def __init__(self, address: str, workers: int, *, timeout_s: float | None = None) -> None:
        self.timeout_s = timeout_s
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
        from dask.distributed import wait as dask_wait

        by_future = {}
        for t in tasks:
            fut = self.client.submit(execute_run, t, pure=False, priority=t.spec.fleet)
            by_future[fut] = t
        self.futures = list(by_future)
        pending = set(self.futures)
        started: dict = {}
        while pending:
            try:
                done, _ = dask_wait(list(pending), timeout=1.0 if self.timeout_s else None,
                                    return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in [f for f in self.futures if f in done]:
                pending.discard(fut)
                try:
                    yield fut.result()
                except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                    yield _failure(by_future[fut], AgvDesError(
                        f"Dask: {type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else ''}; rerun the sweep to retry"))
            if self.timeout_s and pending:
                yield from self._expire(pending, started, by_future)

    def _expire(self, pending: set, started: dict, by_future: dict) -> Iterator[RunResult]:
        """Best effort: a run's clock starts when the scheduler first reports it processing on
        a worker; past the limit the future is cancelled and the run recorded as failed. Dask
        cannot stop a running task's thread: that worker stays busy until the run ends."""
        now = time.monotonic()
        try:
            busy = {k for keys in self.client.processing().values() for k in keys}
        except Exception:  # noqa: BLE001 - an older or newer scheduler API: clock from now
            busy = {f.key for f in pending}
        for fut in [f for f in self.futures if f in pending]:
            if fut.key in busy:
                started.setdefault(fut, now)
            if fut in started and now - started[fut] >= self.timeout_s:
                pending.discard(fut)
                self.client.cancel([fut], force=True)
                result = _failure(by_future[fut], AgvDesError(
                    f"the run took longer than --run-timeout {self.timeout_s:g} s and was "
                    "cancelled (Dask: its worker may go on until the run ends)"))
                result.row["run_wall_seconds"] = now - started[fut]
                yield result

    def close(self, *, abort: bool = False) -> None:
        try:
            if abort and self.futures:
                self.client.cancel(self.futures, force=True)
            self.client.close(timeout=10)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10)
