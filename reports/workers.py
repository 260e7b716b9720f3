"""Warm plotting processes: the report's pictures drawn on the other core.

Why: matplotlib's import alone costs about 0.3 s, and drawing the five pictures with it
loaded another 0.35 s; on a short shift (``paper_map1``, 8 h in about 6 s) that is a tenth of
the run. A simulation is one busy thread (SimPy and libsumo share it), so the machine's second
core sits idle while the shift runs. :class:`PlotWorkers` starts a plotting process when the
run starts; it imports matplotlib, renders the fixed parts of the run's pictures (below),
draws a throw-away picture of every other kind (:func:`reports.plots.warm_up`: fonts,
colour maps, the PNG writer) and then forks the second worker, which inherits all of it for
the price of a fork. At shift end
:func:`reports.write_report` hands them the pictures and writes the CSV files while they
draw; the two workers share the pictures, so drawing takes about half as long as in one
process, and nothing of matplotlib is imported by the simulating process. Before that,
:func:`reports.prepare_report` (called when the run starts) has each worker lay out and
render the fixed parts of the run's pictures (:func:`reports.plots.prepare`: the map, the
sites, axes and titles), so at shift end a picture only draws its data.

Measured (``benchmarks/shift.py``, ``paper_map1`` 8 h, three runs side by side): the report
takes 0.14-0.22 s (2.3-3.4 % of the run) with the workers against 0.62-0.70 s
(10.4-10.8 %) drawn in the simulating process; each worker holds about 110 MB.

Design choices:

- **spawn, not fork.** A forked child would inherit the parent's threads' locks (numba,
  libsumo); a spawned one is a clean interpreter importing only ``reports``.
- **One warm-up, then a fork.** Work on the second core is not free: a busy loop there
  slows the simulation by about an eighth of its own length (measured: 3 s of it cost a
  paper_map1 shift 0.35-0.39 s, shared caches and memory). Two workers warming up each
  (2.5-3 s in all) cost as much as drawing in-process saved; one warm-up (0.7 s: imports
  and layouts) and a fork of the warm process (copy-on-write, matplotlib and the layouts
  shared) cost a quarter of that. The fork is safe: the first worker is a spawned
  interpreter with no threads.
- **SIGINT ignored in the workers** (set in the parent around the start, so it holds from the
  child's first instruction): a Ctrl-C stops the simulation, whose partial report is then
  still drawn by the workers, and no worker prints a ``KeyboardInterrupt`` traceback.
- **One picture per worker at a time,** most expensive first (the caller's order): the first
  idle worker takes the next picture; a worker still warming up takes one only when no
  worker is warm yet.
- **Always a report.** If a worker dies, hangs past :data:`JOB_TIMEOUT_S` on a picture (or
  past :data:`WARM_UP_TIMEOUT_S` getting warm while one waits), or a picture fails
  in it, that picture is drawn in the calling process instead (an error there is raised as it
  would be without workers), and a broken worker is not used again.
- **One core:** no workers (:func:`default_worker_count`); the pictures are drawn in the
  calling process, whole, and the files are the same.
- **Exit.** The workers are daemons: they end with the parent, and a worker whose parent has
  gone sees its pipe close and exits.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import time
import traceback
from typing import Any, Callable, Sequence

__all__ = ["PlotWorkers", "PlotJob", "JOB_TIMEOUT_S", "WARM_UP_TIMEOUT_S",
           "default_worker_count"]

log = logging.getLogger(__name__)

#: longest a worker may take over one picture before it is given up on (the 24 h factory
#: pictures take well under a second)
JOB_TIMEOUT_S = 120.0

#: longest a worker may take to get warm while a picture waits for it (a fresh matplotlib
#: builds its font cache on first import)
WARM_UP_TIMEOUT_S = 300.0

#: (plot function name in :mod:`reports.plots`, output path, positional args, keyword args)
PlotJob = tuple[str, str, tuple, dict]


def default_worker_count() -> int:
    """Two workers where there are two or more cores; none on one core, where a worker would
    only move matplotlib's cost onto the simulation's own core."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return 0 if (cores or 1) < 2 else 2


def _call(job: PlotJob) -> str:
    from reports import plots

    name, path, args, kwargs = job
    if name not in plots.__all__ or not name.endswith("_png"):
        raise ValueError(f"unknown plot {name!r}")
    fn: Callable[..., str] = getattr(plots, name)
    return fn(path, *args, **kwargs)


def _serve(conns: list, warm: bool = True) -> None:
    """The first worker: import, then serve ``conns[0]``; on ``("fork",)`` warm up what was
    not prepared and fork one worker per further pipe (they inherit the warm interpreter and
    the prepared layouts).

    Messages in: a job (answered ``("done", path, seconds, drawn on a prepared layout)`` or
    ``("error", text)``), ``("prepare", kind, layout)`` (:func:`reports.plots.prepare`),
    ``("forget",)`` (drop unused layouts), ``("fork",)``, ``None`` (end). Each worker says
    ``("ready", seconds to get ready, pid)`` once warm: the first after the ``fork`` step,
    the forks at once.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    t0 = time.perf_counter()
    try:
        from reports import plots

        plots.import_matplotlib()
        # what is alive now (matplotlib, its caches) lives as long as the worker: out of the
        # cyclic collector's sight (and unshared pages after a fork stay shared)
        gc.collect()
        gc.freeze()
        _loop(conns[0], plots, conns[1:], warm, t0)
    except (EOFError, BrokenPipeError, ConnectionResetError, KeyboardInterrupt):
        return  # the parent has gone or closed the pipe


def _loop(conn, plots, forks: list, warm: bool, t0: float) -> None:
    while True:
        job = conn.recv()
        if job is None:
            return
        kind = job[0]
        if kind == "prepare":
            try:
                plots.prepare(job[1], job[2])
            except Exception:  # noqa: BLE001 - the picture then builds it itself
                log.warning("plot worker: preparing %s failed:\n%s", job[1],
                            traceback.format_exc(limit=4))
        elif kind == "forget":
            plots.forget()
        elif kind == "fork":
            if warm:
                plots.warm_up(skip=plots.prepared_kinds())
                warm = False
            signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # forked workers reap themselves
            while forks:
                t_fork = time.perf_counter()
                mine = forks.pop(0)
                if os.fork() == 0:  # the new worker: serve its own pipe only
                    conn.close()
                    for other in forks:
                        other.close()
                    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
                    mine.send(("ready", time.perf_counter() - t_fork, os.getpid()))
                    conn, forks = mine, []
                    break
                mine.close()
            else:  # the first worker: ready once warm (a job's time limit starts then)
                conn.send(("ready", time.perf_counter() - t0, os.getpid()))
        else:
            try:
                t, used = time.perf_counter(), plots.prepared_used
                path = _call(job)
                conn.send(("done", path, time.perf_counter() - t, plots.prepared_used > used))
            except Exception:  # noqa: BLE001 - reported to the parent, which redraws it
                conn.send(("error", traceback.format_exc(limit=4)))


def _wait_gone(pid: int, timeout: float) -> None:
    """Wait for a process that is not our child to end; kill it after ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _ended(pid):
            return
        time.sleep(0.01)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _ended(pid: int) -> bool:
    """Whether ``pid`` has ended: no such process, or a zombie (dead, its exit status not yet
    read by its parent)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return _zombie(pid)


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


class _Worker:
    def __init__(self, conn, process=None) -> None:
        self.conn = conn
        self.process = process  # the first worker only; the others are its forks
        self.pid: int | None = None if process is None else process.pid
        self.warm = False
        self.job: int | None = None  # index of the job it is drawing
        self.since = 0.0
        self.alive = True


class PlotWorkers:
    """Warm plotting processes; use as a context manager around the whole run.

    ``PlotWorkers(0)`` (or one core) starts nothing and :meth:`draw` draws in the calling
    process, so callers need no second code path.
    """

    def __init__(self, workers: int | None = None) -> None:
        n = default_worker_count() if workers is None else int(workers)
        if n < 0:
            raise ValueError(f"workers: expected >= 0, got {n}")
        self._workers: list[_Worker] = []
        #: of the last :meth:`draw`: ``wait_s`` (the caller's wait after ``between``),
        #: ``drawn_here`` (pictures drawn in the caller), ``pictures`` (path -> seconds a
        #: worker took and whether its layout was prepared), ``warm_up_s`` (each worker's
        #: warm-up, once known)
        self.stats: dict[str, Any] = {"warm_up_s": []}
        self._forked = True  # nothing to fork (reset below when there are workers)
        if n == 0:
            return
        ctx = multiprocessing.get_context("spawn")
        pipes = [ctx.Pipe() for _ in range(n)]
        process = ctx.Process(target=_serve, args=([child for _, child in pipes],),
                              name="agv-des-plot", daemon=True)
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by the children
        try:
            process.start()
        finally:
            signal.signal(signal.SIGINT, old)
        for k, (mine, child) in enumerate(pipes):
            child.close()  # the worker's end: EOF here once no process holds it
            self._workers.append(_Worker(mine, process if k == 0 else None))
        self._forked = False  # "fork" also warms up the first worker: sent with one, too

    def __len__(self) -> int:
        return sum(1 for w in self._workers if w.alive)

    def __enter__(self) -> "PlotWorkers":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def draw(self, jobs: Sequence[PlotJob], *, then: Callable[[], Sequence[PlotJob]] | None = None,
             between: Callable[[], Any] | None = None) -> list[str]:
        """Draw every job; returns their paths in job order (``jobs``, then ``then()``'s).

        ``then`` is called once ``jobs`` are handed out and returns more jobs (the report
        builds its tables there, which the later pictures need); ``between`` is called once
        all are handed out, while the workers draw (the report writes its CSV files there).
        Pictures a worker cannot deliver are drawn here.
        """
        jobs = list(jobs)
        pictures: dict[str, dict] = {}
        self.stats.update(wait_s=0.0, drawn_here=0, pictures=pictures)
        done: dict[int, str] = {}
        failed: list[int] = []
        queue = list(range(len(jobs)))
        self._fork()
        live = [w for w in self._workers if w.alive]
        for w in list(live):  # take the "ready" of workers that warmed up since the last call
            while not w.warm and w.conn.poll(0):
                msg = self._recv(w)
                if msg is None:
                    live.remove(w)
                    break
                if msg[0] == "ready":
                    self._ready(w, msg)
        self._hand_out(live, jobs, queue)
        if then is not None:
            more = list(then())
            queue += range(len(jobs), len(jobs) + len(more))
            jobs += more
            self._hand_out(live, jobs, queue)
        if not live:
            failed, queue = queue, []
        if between is not None:
            try:
                between()
            except BaseException:
                for w in live:  # their answers would be read by the next draw
                    self._kill(w)
                raise
        t_wait = time.perf_counter()
        while live and (queue or any(w.job is not None for w in live)):
            conns = [w.conn for w in live]
            ready = multiprocessing.connection.wait(conns, timeout=1.0)
            now = time.monotonic()
            for w in list(live):
                if w.conn in ready:
                    msg = self._recv(w)
                    if msg is None:  # died
                        if w.job is not None:
                            failed.append(w.job)
                        w.job = None
                        live.remove(w)
                        continue
                    if msg[0] == "ready":
                        self._ready(w, msg)
                        w.since = now  # a job sent during the warm-up starts now
                    elif w.job is not None:
                        if msg[0] == "done":
                            done[w.job] = msg[1]
                            pictures[msg[1]] = {"s": msg[2], "prepared": msg[3]}
                        else:
                            log.warning("plot worker failed on %s; drawing it here:\n%s",
                                        jobs[w.job][1], msg[1])
                            failed.append(w.job)
                        w.job = None
                elif w.job is not None and now - w.since > (JOB_TIMEOUT_S if w.warm
                                                             else WARM_UP_TIMEOUT_S):
                    log.warning("plot worker took over %.0f s on %s; drawing it here",
                                now - w.since, jobs[w.job][1])
                    failed.append(w.job)
                    w.job = None
                    self._kill(w)
                    live.remove(w)
            self._hand_out(live, jobs, queue)
            if queue and not live:
                failed += queue
                queue = []
        for w in live:  # layouts the other worker used stay unused: drop them
            try:
                w.conn.send(("forget",))
            except (OSError, ValueError):
                self._kill(w)
        for i in sorted(failed):
            done[i] = _call(jobs[i])
        self.stats.update(wait_s=time.perf_counter() - t_wait, drawn_here=len(failed))
        return [done[i] for i in range(len(jobs))]

    def _ready(self, w: _Worker, msg: tuple) -> None:
        w.warm, w.pid = True, msg[2]
        self.stats["warm_up_s"].append(msg[1])

    def _fork(self) -> None:
        """Ask the first worker, once, to warm up the rest and fork the others."""
        if self._forked or not self._workers:
            return
        self._forked = True
        first = self._workers[0]
        if not first.alive:
            return
        try:
            first.conn.send(("fork",))
        except (OSError, ValueError):
            self._kill(first)

    def prepare(self, layouts: Sequence[tuple[str, dict]]) -> None:
        """Have every worker render these picture layouts (``(plot function name, what its
        ``*_layout`` function returns)``) as soon as it is warm: the pictures with the same
        fixed parts then only draw their data. Nothing is answered; a failure only costs
        the time saved. The first worker renders them, then forks the others, which inherit
        them: call it once, when the run starts (a later call reaches the forks too)."""
        for w in self._workers:
            if not w.alive or (not self._forked and w is not self._workers[0]):
                continue  # not forked yet: they will inherit the first worker's layouts
            for kind, layout in layouts:
                try:
                    w.conn.send(("prepare", kind, layout))
                except (OSError, ValueError):
                    self._kill(w)
                    break
        self._fork()

    def _hand_out(self, live: list[_Worker], jobs: Sequence[PlotJob], queue: list[int]) -> None:
        """Give the next job to each worker that is free; workers still warming up get one
        only when no warm worker exists yet (it then waits in their pipe)."""
        free = [w for w in live if w.job is None and w.warm]
        if not free and not any(w.job is not None for w in live):
            free = [w for w in live if w.job is None][:1]
        for w in free:
            if not queue:
                return
            i = queue.pop(0)
            try:
                w.conn.send(jobs[i])
            except (OSError, ValueError):
                queue.insert(0, i)
                self._kill(w)
                live.remove(w)
                continue
            w.job, w.since = i, time.monotonic()

    def _recv(self, w: _Worker):
        try:
            return w.conn.recv()
        except (EOFError, OSError):
            self._kill(w)
            return None

    @staticmethod
    def _kill(w: _Worker) -> None:
        w.alive = False
        if w.process is not None:
            if w.process.is_alive():
                w.process.kill()
            w.process.join(timeout=5)
        elif w.pid is not None:
            try:
                os.kill(w.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        w.conn.close()

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        for w in self._workers:
            if not w.alive:
                continue
            w.alive = False
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
        for w in self._workers:
            if w.process is not None:
                w.process.join(timeout=5)
                if w.process.is_alive():
                    w.process.kill()
                    w.process.join(timeout=5)
            elif w.pid is not None:  # a fork: it ends on the message (or its pipe closing)
                _wait_gone(w.pid, 5.0)
            w.conn.close()
        self._workers = []
