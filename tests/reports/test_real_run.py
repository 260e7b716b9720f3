"""The report of a short real run (paper_map1, 0.3 h, real SUMO), re-read and cross-checked:
every AGV's time adds up to the shift, the hours add up to the totals, the chargers delivered
what the AGVs charged; the pictures exist and the page shows them all; same log, same bytes."""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import re
import subprocess
import sys

import pytest

from agv_des.config import load_scenario
from agv_des.sim import run_shift
from reports import CATEGORIES, PLOT_FILES, prepare_report, write_report
from reports.shift import CSV_FILES, WALL_COLUMNS
from reports.workers import PlotWorkers
from tests.pictures import assert_drawn

ROOT = pathlib.Path(__file__).resolve().parents[2]
HOURS = 0.3


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _f(x: str) -> float:
    return float(x) if x != "" else float("nan")


def site_kwargs(scenario) -> dict:
    """What ``agv-des run`` passes to ``write_report`` besides the log."""
    return dict(blocked=scenario.grid.blocked, pitch_m=scenario.grid.pitch,
                stations=dict(scenario.stations), depots=dict(scenario.depots),
                chargers={n: c.cells for n, c in scenario.chargers.items()})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scenario = load_scenario(ROOT / "scenarios" / "paper_map1.toml")
    # AGV 1 starts below the charging threshold: a charging session cut by the shift end
    scenario = dataclasses.replace(scenario, fleet=dataclasses.replace(
        scenario.fleet, initial_soc_pct=(19.0, 45.0, 25.0, 30.0)))
    work = tmp_path_factory.mktemp("run")
    log = run_shift(scenario, hours=HOURS, out_dir=str(work))
    out = work / "report"
    paths = write_report(log, out, **site_kwargs(scenario))
    return scenario, log, out, paths


def test_every_file_is_written(run):
    _, _, out, paths = run
    names = [pathlib.Path(p).name for p in paths]
    others = [f for f in CSV_FILES if f != "shift_summary.csv"]
    assert names == [*others, *PLOT_FILES, "report.html", "shift_summary.csv"]  # summary last
    assert not list(out.glob(".tmp-*"))


def test_state_seconds_add_up_to_the_shift(run):
    _, log, out, _ = run
    vehicles = _rows(out / "vehicles.csv")
    assert len(vehicles) == log.fleet_size
    for v in vehicles:
        assert sum(_f(v[f"{c}_s"]) for c in CATEGORIES) == pytest.approx(HOURS * 3600, abs=1e-3)
        assert sum(_f(v[f"{c}_pct"]) for c in CATEGORIES) == pytest.approx(100, abs=1e-3)
        assert all(_f(v[f"{c}_s"]) >= 0 for c in CATEGORIES)
        assert _f(v["distance_loaded_m"]) + _f(v["distance_empty_m"]) == pytest.approx(_f(v["distance_m"]), abs=1e-3)
    summary = _rows(out / "shift_summary.csv")[0]
    assert sum(_f(summary[f"{c}_pct"]) for c in CATEGORIES) == pytest.approx(100, abs=1e-3)


def test_hours_add_up_to_the_totals(run):
    _, log, out, _ = run
    summary = _rows(out / "shift_summary.csv")[0]
    hourly = _rows(out / "hourly.csv")
    assert len(hourly) == 1 and _f(hourly[0]["end_s"]) == pytest.approx(HOURS * 3600)
    assert sum(int(h["tasks_completed"]) for h in hourly) == int(summary["tasks_completed"]) > 0
    assert sum(int(h["tasks_created"]) for h in hourly) == int(summary["tasks_arrived"])
    for col in ("energy_consumed_wh", "energy_charged_wh"):
        assert sum(_f(h[col]) for h in hourly) == pytest.approx(_f(summary[col]), abs=1e-3)
    last = hourly[-1]
    assert int(last["open_at_end"]) == int(summary["tasks_open_at_end"])
    assert int(last["open_max"]) >= int(last["open_at_end"]) >= int(last["waiting_at_end"])
    tasks = _rows(out / "tasks.csv")
    assert len(tasks) == int(summary["tasks_arrived"])
    assert sum(1 for t in tasks if t["delivered_s"]) == int(summary["tasks_completed"])
    for t in tasks:
        if t["delivered_s"]:
            parts = sum(_f(t[k]) for k in ("queue_wait_s", "approach_s", "loading_s",
                                            "transport_s", "unloading_s"))
            assert parts == pytest.approx(_f(t["lead_time_s"]), abs=1e-3)
            assert t["on_time"] in ("true", "false")


def test_chargers_delivered_what_the_agvs_charged(run):
    _, log, out, _ = run
    vehicles = _rows(out / "vehicles.csv")
    chargers = _rows(out / "chargers.csv")
    events = _rows(out / "charging_events.csv")
    assert [c["charger"] for c in chargers] == ["C1"] and chargers[0]["points"] == "3"
    assert len(events) >= 1
    charged = sum(_f(v["energy_charged_wh"]) for v in vehicles)
    assert sum(_f(c["wh_delivered"]) for c in chargers) == pytest.approx(charged, abs=1e-3)
    assert sum(_f(e["wh"]) for e in events) == pytest.approx(charged, abs=1e-3)
    assert sum(int(c["sessions"]) for c in chargers) == len(events)
    for e in events:
        assert _f(e["queued_s"]) <= _f(e["start_s"]) <= _f(e["end_s"])
        assert 0 <= _f(e["queue_wait_s"]) <= _f(e["start_s"]) - _f(e["queued_s"]) + 1e-9


def test_trace_conflicts_and_congestion_agree_with_the_log(run):
    _, log, out, _ = run
    soc = _rows(out / "soc_trace.csv")
    vehicles = {int(v["agv"]): v for v in _rows(out / "vehicles.csv")}
    ends = {int(r["agv"]): r for r in soc if _f(r["t_s"]) == pytest.approx(HOURS * 3600)}
    assert set(ends) == set(vehicles)
    for agv, r in ends.items():
        assert _f(r["soc_pct"]) == pytest.approx(_f(vehicles[agv]["soc_end_pct"]), abs=1e-3)
    times = sorted({_f(r["t_s"]) for r in soc})
    assert times[1] - times[0] == log.soc_sample_s
    assert len(_rows(out / "conflicts.csv")) == len(log.conflicts)
    cong = _rows(out / "congestion.csv")
    assert sum(int(c["visits"]) for c in cong) == sum(log.cell_visits.values())
    routed = set().union(*(rs.cells() for rs in log.routes.values()))
    assert routed <= {(int(c["x_cell"]), int(c["y_cell"])) for c in cong}  # distinct routes
    summary = _rows(out / "shift_summary.csv")[0]
    assert int(summary["waits"]) == sum(1 for c in log.conflicts if c.kind == "wait")


def test_plots_exist_and_the_page_shows_them(run):
    _, _, out, _ = run
    for name in PLOT_FILES:
        assert_drawn(out / name)
    page = (out / "report.html").read_text()
    shown = set(re.findall(r'<img src="([^"]+)"', page))
    assert shown == set(PLOT_FILES)
    assert "http://" not in page and "https://" not in page  # offline
    assert "Throughput" in page and log_hash(out) in page  # the headline, the identity


def log_hash(out) -> str:
    return _rows(out / "shift_summary.csv")[0]["scenario_hash"]


def test_same_log_same_bytes(run, tmp_path):
    scenario, log, out, _ = run
    again = tmp_path / "again"
    write_report(log, again, **site_kwargs(scenario))
    for name in [*CSV_FILES, *PLOT_FILES, "report.html"]:
        assert (out / name).read_bytes() == (again / name).read_bytes(), name


def test_plot_workers_with_prepared_layouts_write_the_same_bytes(run, tmp_path):
    """As ``agv-des run`` draws: layouts prepared when the run starts, pictures drawn in the
    workers over them; the same files as one full draw in the calling process."""
    scenario, log, out, _ = run
    with PlotWorkers(2) as w:
        prepare_report(w, scenario=scenario.name, seed=scenario.seed,
                       agvs=range(1, scenario.fleet.count + 1), hours=HOURS,
                       **site_kwargs(scenario))
        write_report(log, tmp_path, workers=w, **site_kwargs(scenario))
        used = {pathlib.Path(p).name: v["prepared"] for p, v in w.stats["pictures"].items()}
    assert used == {"routes.png": True, "congestion.png": True, "soc.png": True,
                    "states.png": True, "hourly.png": False}
    for name in [*CSV_FILES, *PLOT_FILES, "report.html"]:
        assert (out / name).read_bytes() == (tmp_path / name).read_bytes(), name


def test_without_the_map_the_map_pictures_are_skipped(run, tmp_path):
    _, log, _, _ = run
    names = [pathlib.Path(p).name for p in write_report(log, tmp_path)]
    assert "routes.png" not in names and "congestion.png" not in names
    assert {"soc.png", "states.png", "hourly.png", "report.html"} <= set(names)
    assert set(re.findall(r'<img src="([^"]+)"', (tmp_path / "report.html").read_text())) == {
        "soc.png", "states.png", "hourly.png"}


def test_importing_reports_does_not_load_matplotlib():
    code = "import sys, reports; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_wall_columns_are_the_only_machine_dependent_ones(run, tmp_path):
    """The same run measured on a slower machine: exactly the WALL_COLUMNS change."""
    scenario, log, out, _ = run
    slow = dataclasses.replace(log, planner_seconds=log.planner_seconds * 3 + 1.0,
                               wall_seconds=log.wall_seconds * 3 + 1.0)
    write_report(slow, tmp_path, plots=False, **site_kwargs(scenario))
    a, b = _rows(out / "shift_summary.csv")[0], _rows(tmp_path / "shift_summary.csv")[0]
    assert {k for k in a if a[k] != b[k]} == set(WALL_COLUMNS)
    for name in CSV_FILES:  # nothing else of the report depends on them
        if name != "shift_summary.csv":
            assert (out / name).read_bytes() == (tmp_path / name).read_bytes(), name
