"""A report folder holds one run's report, never a mix: the old set goes first, the summary
is written last (its presence means the set is whole), leftovers of a kill are cleaned."""

from __future__ import annotations

import os
import pathlib

import pytest

import reports.report as report_mod
from reports import PLOT_FILES, write_report
from reports.files import remove_stale_temporaries, write_text_atomic
from reports.report import REPORT_FILES, SUMMARY_FILE
from reports.shift import CSV_FILES
from tests.reports.test_shift_kpis import CHARGERS, toy

DEAD_PID = 2**22 + 12345  # above Linux's largest pid (2**22): no such process


def test_the_old_set_is_removed_before_the_new_one_and_the_summary_comes_last(tmp_path,
                                                                              monkeypatch):
    out = tmp_path / "r"
    write_report(toy(), out, chargers=CHARGERS, plots=False)
    (out / "routes.png").write_bytes(b"old picture")  # an old file the new run will not write
    (out / "notes.txt").write_text("mine")            # not a report file: kept
    order: list[str] = []
    real = report_mod.write_csv

    def spy(path, *a, **kw):
        order.append(os.path.basename(path))
        present = set(os.listdir(out))
        # while the new set is written, nothing of the old set is left beside it
        assert SUMMARY_FILE not in present and "routes.png" not in present
        return real(path, *a, **kw)

    monkeypatch.setattr(report_mod, "write_csv", spy)
    write_report(toy(), out, chargers=CHARGERS, plots=False)
    assert order[-1] == SUMMARY_FILE and order.count(SUMMARY_FILE) == 1
    assert set(os.listdir(out)) == {*CSV_FILES, "report.html", "notes.txt"}


def test_a_failure_midway_leaves_no_summary(tmp_path, monkeypatch):
    out = tmp_path / "r"
    write_report(toy(), out, chargers=CHARGERS, plots=False)

    def broken(*a, **kw):
        raise OSError("disk full")

    monkeypatch.setattr(report_mod, "report_html", broken)
    with pytest.raises(OSError):
        write_report(toy(), out, chargers=CHARGERS, plots=False)
    assert not (out / SUMMARY_FILE).exists()  # the set is not whole, and says so


def test_temporaries_of_dead_writers_are_removed_live_ones_kept(tmp_path):
    write_text_atomic(tmp_path / "a.csv", "x")
    dead = tmp_path / f".tmp-{DEAD_PID}-abc"
    old_style = tmp_path / ".tmp-k2j4h5g6"  # no pid: written before pids were in the name
    live = tmp_path / f".tmp-{os.getppid()}-abc"
    for p in (dead, old_style, live):
        p.write_text("half")
    assert sorted(remove_stale_temporaries(tmp_path)) == sorted([dead.name, old_style.name])
    assert live.exists() and (tmp_path / "a.csv").exists()
    # write_report cleans them too
    dead.write_text("half")
    write_report(toy(), tmp_path, chargers=CHARGERS, plots=False)
    assert not dead.exists() and live.exists()


def test_report_files_name_every_file_write_report_writes(tmp_path):
    import numpy as np

    names = {pathlib.Path(p).name for p in write_report(
        toy(), tmp_path, blocked=np.zeros((10, 12), bool), chargers=CHARGERS)}
    assert names == set(REPORT_FILES) == {*CSV_FILES, *PLOT_FILES, "report.html"}
