"""The run log's spool: a list to its readers, on disk but for its newest chunk."""

from __future__ import annotations

import os
import pickle
import tempfile
import tracemalloc

import numpy as np
import pytest

from reports.log import RunLog, SocSample, StateSpan, TaskRecord, task_final
from reports.spool import Spool


def test_a_spool_reads_back_what_was_appended_in_order():
    items = [StateSpan(i % 7, "idle", float(i), float(i) + 0.5) for i in range(1000)]
    sp = Spool(chunk=64)
    sp.extend(items)
    assert len(sp) == 1000 and list(sp) == items and sp == items
    assert [sp[i] for i in (0, 63, 64, 999, -1, -1000)] == \
        [items[i] for i in (0, 63, 64, 999, -1, -1000)]
    assert sp[10:200:7] == items[10:200:7]
    assert list(reversed(sp)) == items[::-1]
    with pytest.raises(IndexError):
        sp[1000]
    assert pickle.loads(pickle.dumps(sp)) == items            # a list to a plot worker
    assert type(pickle.loads(pickle.dumps(sp))) is list


def test_numbers_come_back_as_the_same_doubles():
    values = [((i * 7919) % 1000) / 7.0 - 30.0 for i in range(10_000)]
    sp = Spool(values, numbers=True, chunk=1000)
    assert list(sp) == values and min(sp) == min(values)
    assert np.array_equal(np.asarray(sp), np.asarray(values))
    assert np.percentile(np.asarray(sp, dtype=float), 95) == np.percentile(values, 95)
    assert np.asarray(Spool(numbers=True)).shape == (0,)


def test_memory_stays_at_one_chunk_and_the_file_has_no_name(monkeypatch):
    with tempfile.TemporaryDirectory() as tmp:
        monkeypatch.setattr(tempfile, "tempdir", tmp)
        tracemalloc.start()
        try:
            sp = Spool(chunk=1000)
            before = tracemalloc.get_traced_memory()[0]
            for i in range(100_000):
                sp.append(SocSample(float(i), i % 100, 50.0 + i % 50, float(i), 0.5 * i))
            grown = tracemalloc.get_traced_memory()[0] - before
        finally:
            tracemalloc.stop()
        # a list of these 100,000 samples holds about 20 MB; the spool one chunk of them
        assert grown < 1_000_000, grown
        assert os.listdir(tmp) == []          # nothing named: a killed run leaves nothing
        assert sum(1 for _ in sp) == 100_000 and sp[54_321].t_s == 54_321.0


def test_the_run_log_spools_what_grows_with_the_shift():
    log = RunLog(scenario="s", seed=1, fleet_size=1, shift_hours=1.0)
    for name in ("spans", "conflicts", "soc_samples", "station_visits", "arrival_lags",
                 "tasks"):
        assert isinstance(getattr(log, name), Spool), name
    assert log.arrival_lags.numbers and not log.spans.numbers


def test_a_full_disk_is_one_clear_error(monkeypatch):
    import errno
    import types

    import reports.spool as spool

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(spool, "tempfile", types.SimpleNamespace(
        TemporaryFile=full, gettempdir=lambda: "/some/tmp"))
    sp = Spool(chunk=2)
    sp.append(1)
    with pytest.raises(OSError, match=r"cannot keep the run log in a temporary file in "
                                      r"/some/tmp: No space left on device"):
        sp.append(2)


def test_records_that_change_go_to_disk_only_once_final():
    """Tasks are updated after they are appended: a chunk is written only when all of its
    tasks are delivered, so no later change is lost, and an open task holds the rest."""
    sp = Spool(chunk=10, final=task_final)
    tasks = [TaskRecord(i, "A", "B", created_s=float(i)) for i in range(100)]
    for t in tasks[:30]:
        sp.append(t)
    assert len(sp._at) == 0                       # nothing delivered yet: all in memory
    for t in tasks[1:30]:
        t.delivered_s = t.created_s + 5.0
    for t in tasks[30:]:                          # task 0 is still open: it holds the rest
        sp.append(t)
        t.picked_s = t.created_s + 1.0
        t.delivered_s = t.created_s + 2.0
    assert len(sp._at) == 0 and len(sp._tail) == 100
    tasks[0].picked_s = 3.0                       # changed while in the spool's memory
    tasks[0].delivered_s = 9.0
    sp.append(TaskRecord(100, "A", "B", created_s=100.0))
    assert len(sp._at) == 10 and len(sp._tail) == 1    # every delivered chunk went out
    back = list(sp)
    assert [t.id for t in back] == list(range(101))
    assert back[0].picked_s == 3.0 and back[0].delivered_s == 9.0
    assert back[29].delivered_s == 34.0 and back[57].picked_s == 58.0
    assert sp[42] == tasks[42] and sp[-1].delivered_s is None
    failed = TaskRecord(101, "A", "B", created_s=1.0, failed="unreachable")
    assert task_final(failed) and not task_final(TaskRecord(102, "A", "B", created_s=1.0))
    with pytest.raises(ValueError, match="numbers are final"):
        Spool(numbers=True, final=task_final)


def test_a_full_disk_loses_no_changing_record(monkeypatch):
    import errno
    import types

    import reports.spool as spool

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    sp = Spool(chunk=2, final=task_final)
    done = [TaskRecord(i, "A", "B", created_s=0.0, delivered_s=1.0) for i in range(3)]
    sp.append(done[0])
    monkeypatch.setattr(spool, "tempfile", types.SimpleNamespace(
        TemporaryFile=full, gettempdir=lambda: "/some/tmp"))
    with pytest.raises(OSError, match="No space left on device"):
        sp.append(done[1])
    assert list(sp) == done[:2]
