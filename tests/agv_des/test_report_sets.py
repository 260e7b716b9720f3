"""SIGKILL while ``agv-des run`` writes its report: the folder never mixes two runs, and
``shift_summary.csv`` exists only beside a whole set; the next run cleans what the kill left."""

from __future__ import annotations

import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

from reports import PLOT_FILES
from reports.shift import CSV_FILES

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios" / "paper_avoidance.toml"
REPORT_FILES = (*CSV_FILES, *PLOT_FILES, "report.html")
SUMMARY_FILE = "shift_summary.csv"


def _run(out: pathlib.Path, seed: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "agv_des", "run", str(SCEN), "--hours", "0.05",
                             "--seed", str(seed), "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _report_files(out: pathlib.Path) -> dict[str, int]:
    """Report file -> mtime (ns), for those present."""
    found = {}
    for name in REPORT_FILES:
        try:
            found[name] = (out / name).stat().st_mtime_ns
        except FileNotFoundError:
            pass
    return found


def _kill_at_first_report_file(out: pathlib.Path, seed: int, since_ns: int) -> dict[str, int]:
    """Start a run and SIGKILL its whole group as soon as a report file newer than
    ``since_ns`` appears; returns the report files left."""
    proc = _run(out, seed)
    deadline = time.monotonic() + 120
    try:
        while not any(t >= since_ns for t in _report_files(out).values()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no report file appeared"
            time.sleep(0.002)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    return _report_files(out)


def _check_one_run(left: dict[str, int], since_ns: int) -> None:
    assert all(t >= since_ns for t in left.values()), "files of the previous run are left"
    if SUMMARY_FILE in left:  # its presence means the set is whole
        assert set(left) == set(REPORT_FILES), sorted(left)


def _summary(out: pathlib.Path) -> dict:
    with open(out / SUMMARY_FILE, newline="") as fh:
        return next(csv.DictReader(fh))


def test_a_kill_during_the_report_never_leaves_a_mixed_or_falsely_whole_folder(tmp_path):
    out = tmp_path / "run"
    # a fresh folder: killed as its first report file appears
    _check_one_run(_kill_at_first_report_file(out, 1, 0), 0)
    assert not (out / SUMMARY_FILE).exists()
    # a finished run, then a second run into its folder, killed the same way
    first = _run(out, 1)
    assert first.wait(timeout=120) == 0, first.communicate()
    first.communicate()
    assert set(_report_files(out)) == set(REPORT_FILES) and _summary(out)["seed"] == "1"
    since = time.time_ns()
    _check_one_run(_kill_at_first_report_file(out, 2, since), since)
    assert not (out / SUMMARY_FILE).exists()
    # what the kills left (temporaries, a half-written set) is cleaned by the next run
    (out / "net" / f".avoidance-build-{2**22 + 12345}-x1y2").mkdir(parents=True)
    (out / f".tmp-{2**22 + 12345}-abcd").write_text("half")
    third = _run(out, 3)
    stdout, stderr = third.communicate(timeout=120)
    assert third.returncode == 0, stderr
    assert set(_report_files(out)) == set(REPORT_FILES) and _summary(out)["seed"] == "3"
    assert not list(out.glob(".tmp-*")) and not list((out / "net").glob(".*-build-*"))
