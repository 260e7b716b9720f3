"""The warm plotting workers: same pictures as drawn in-process, and a report whatever
happens to a worker (killed, hung, failing on a picture, interrupted)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

import reports.workers as workers_mod
from reports import PLOT_FILES, ReportError, prepare_report, write_report
from reports.workers import PlotWorkers
from tests.reports.test_shift_kpis import CHARGERS, toy

BLOCKED = np.zeros((10, 12), dtype=bool)
BLOCKED[4, 2:9] = True
SITES = dict(blocked=BLOCKED, pitch_m=1.6, stations={"S1": (1, 1), "S2": (9, 8)},
             chargers=CHARGERS, depots={"D1": (0, 9)})


def _log():
    log = toy()
    log.routes = {1: [[(0, 0), (1, 0), (2, 0), (3, 0)], [(3, 0), (3, 1), (3, 2)]],
                  2: [[(9, 9), (9, 8), (8, 8)]]}
    log.cell_visits = {(0, 0): 3, (1, 0): 2, (3, 1): 7, (9, 8): 1}
    return log


def _files(out):
    return {name: (out / name).read_bytes() for name in sorted(os.listdir(out))}


@pytest.fixture(scope="module")
def workers():
    with PlotWorkers(2) as w:
        yield w


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("in-process")
    write_report(_log(), out, **SITES)
    return _files(out)


def _pids(w: PlotWorkers) -> list[int]:
    return [x.pid for x in w._workers if x.alive and x.pid is not None]


def _gone(pid: int, timeout: float = 10.0) -> bool:
    """Wait until ``pid`` has ended (``reports.workers._ended``: gone, or a zombie)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if workers_mod._ended(pid):
            return True
        time.sleep(0.05)
    return False


def test_workers_draw_the_same_bytes_as_the_calling_process(workers, in_process, tmp_path):
    paths = write_report(_log(), tmp_path, workers=workers, **SITES)
    assert [os.path.basename(p) for p in paths][-len(PLOT_FILES) - 2:] == [
        *PLOT_FILES, "report.html", "shift_summary.csv"]  # the summary last
    assert _files(tmp_path) == in_process
    assert len(workers) == 2  # both still there for the next report


def _prepare(w: PlotWorkers, log, **changes) -> None:
    header = dict(scenario=log.scenario, seed=log.seed, agvs=[1, 2], hours=log.shift_hours)
    prepare_report(w, **{**header, **changes}, **SITES)


def _prepared(w: PlotWorkers) -> dict[str, bool]:
    return {os.path.basename(p): v["prepared"] for p, v in w.stats["pictures"].items()}


def test_prepared_layouts_give_the_same_bytes_as_one_full_draw(in_process, tmp_path):
    """The fixed parts rendered ahead and the data drawn over them: pixel for pixel what
    one full draw of the whole figure gives (the calling process draws in full)."""
    log = _log()
    with PlotWorkers(2) as w:
        _prepare(w, log)
        write_report(log, tmp_path / "a", workers=w, **SITES)
        assert _prepared(w) == {"routes.png": True, "congestion.png": True, "soc.png": True,
                                "states.png": True, "hourly.png": False}
        _prepare(w, log, hours=2.0)  # another title and x range: not what the run gives
        write_report(log, tmp_path / "b", workers=w, **SITES)
        assert not any(_prepared(w).values())
    for out in ("a", "b"):
        assert _files(tmp_path / out) == in_process


def test_a_killed_worker_leaves_the_pictures_to_the_others(in_process, tmp_path):
    with PlotWorkers(2) as w:
        write_report(_log(), tmp_path / "warm", workers=w, **SITES)  # both warm
        killed = _pids(w)[0]
        os.kill(killed, signal.SIGKILL)
        assert _gone(killed)
        write_report(_log(), tmp_path / "after", workers=w, **SITES)
        assert len(w) == 1
        left = _pids(w)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
        assert all(_gone(pid) for pid in left)
        write_report(_log(), tmp_path / "none", workers=w, **SITES)  # drawn here
        assert len(w) == 0
    for out in ("after", "none"):
        assert _files(tmp_path / out) == in_process


def test_a_hung_worker_is_given_up_and_its_picture_drawn_here(in_process, tmp_path,
                                                               monkeypatch):
    monkeypatch.setattr(workers_mod, "JOB_TIMEOUT_S", 1.0)
    with PlotWorkers(1) as w:
        write_report(_log(), tmp_path / "warm", workers=w, **SITES)
        (pid,) = _pids(w)
        os.kill(pid, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            write_report(_log(), tmp_path / "out", workers=w, **SITES)
            assert time.monotonic() - t0 < 30
        finally:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass  # killed by the timeout, as it should be
        assert len(w) == 0
    assert _files(tmp_path / "out") == in_process


def test_a_picture_that_fails_in_a_worker_fails_as_it_would_here(workers, tmp_path):
    job = ("soc_png", str(tmp_path / "soc.png"), ({1: "not a series"},), {"title": "x"})
    with pytest.raises(TypeError) as here:
        PlotWorkers(0).draw([job])
    with pytest.raises(here.type):
        workers.draw([job])
    assert len(workers) == 2  # a failing picture does not cost the worker


def test_unknown_plot_names_are_refused(workers, tmp_path):
    with pytest.raises(ValueError, match="unknown plot 'warm_up'"):
        workers.draw([("warm_up", str(tmp_path / "x.png"), (), {})])


def _ignores(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has ``sig`` set to SIG_IGN (Linux: /proc/<pid>/status)."""
    with open(f"/proc/{pid}/status") as fh:
        mask = next(int(l.split()[1], 16) for l in fh if l.startswith("SigIgn:"))
    return bool(mask >> (sig - 1) & 1)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the signal mask in /proc")
def test_workers_ignore_ctrl_c_and_end_with_close(tmp_path, in_process):
    w = PlotWorkers(2)
    write_report(_log(), tmp_path / "first", workers=w, **SITES)  # both up (one forked)
    pids = _pids(w)
    assert len(pids) == 2 and len(set(pids)) == 2
    for pid in pids:
        # ignored, not handled: the kernel drops the signal as it is sent, so nothing can be
        # pending when the next report starts (no sleep needed, none would prove anything)
        assert _ignores(pid, signal.SIGINT)
        os.kill(pid, signal.SIGINT)  # as a Ctrl-C at the terminal reaches the whole group
    assert len(_pids(w)) == 2
    write_report(_log(), tmp_path / "again", workers=w, **SITES)
    assert len(w) == 2 and _files(tmp_path / "again") == in_process
    assert sorted(os.path.basename(p) for p in w.stats["pictures"]) == sorted(PLOT_FILES)
    w.close()
    w.close()  # idempotent
    assert all(_gone(pid) for pid in pids)


def test_no_workers_draws_here(tmp_path, in_process):
    with PlotWorkers(0) as w:
        assert len(w) == 0
        write_report(_log(), tmp_path, workers=w, **SITES)
    assert _files(tmp_path) == in_process
    with pytest.raises(ValueError, match="workers: expected >= 0"):
        PlotWorkers(-1)


def test_small_maps_per_agv_and_thresholds_drawn_ahead_give_the_same_bytes(tmp_path):
    """Many AGVs: a small map each (every map a layer over the prepared background), and the
    charging thresholds on soc.png: pixel for pixel one full draw."""
    log = _log()
    log.routes = {a: [[(0, a), (1, a), (2, a), (2, a + 1)], [(2, a + 1), (3, a + 1), (2, a + 1)]]
                  for a in range(1, 9)}
    log.fleet_size = 8  # as the titles say (AGVs 3-8 only drive: no records of their own)
    kw = dict(SITES, charge_below_pct=25.0, resume_above_pct=80.0)
    write_report(log, tmp_path / "here", **kw)
    with PlotWorkers(2) as w:
        prepare_report(w, scenario=log.scenario, seed=log.seed, agvs=range(1, 9),
                       hours=log.shift_hours, **kw)
        write_report(log, tmp_path / "workers", workers=w, **kw)
        used = _prepared(w)
    assert used["routes.png"] and used["soc.png"]
    assert _files(tmp_path / "workers") == _files(tmp_path / "here")


def test_thresholds_are_checked(tmp_path):
    with pytest.raises(ReportError, match="resume_above_pct: expected a per cent"):
        write_report(_log(), tmp_path, plots=False, resume_above_pct=180)
