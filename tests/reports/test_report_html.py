"""The page's content on the hand-made log: headline figures first, rounding for people,
identity only in the footer, every summary column somewhere, the banner of an incomplete run,
a stations table when there are station rows (and none otherwise)."""

from __future__ import annotations

import re

import pytest

from reports import write_report
from reports.html import human, label, report_html
from reports.shift import build_tables
from tests.reports.test_shift_kpis import CHARGERS, toy


def _page(**kw) -> str:
    t = build_tables(toy(), chargers=CHARGERS)
    summary = {**t.summary, **kw.pop("summary", {})}
    return report_html(summary, vehicles=t.vehicles, vehicle_columns=("agv", "tasks_done"),
                       chargers=t.chargers, charger_columns=("charger", "points"),
                       images=[("soc.png", "SoC")], files=["shift_summary.csv"], **kw)


@pytest.mark.parametrize("column, value, text", [
    ("on_time_pct", 66.66666, "66.7"), ("lead_time_p95_s", 1234.56, "1\u202f235"),
    ("min_separation_m", 1.08712, "1.09"), ("distance_m", 29759.9, "29\u202f760"),
    ("wh_per_task", 10.0598, "10.1"), ("throughput_per_hour", 176.0, "176.0"),
    ("tasks_arrived", 197, "197"), ("shift_hours", 8.0, "8"), ("complete", False, "no"),
    ("lead_time_p50_s", float("nan"), "\u2013"), ("reason", "", "\u2013"),
])
def test_numbers_are_rounded_for_people(column, value, text):
    assert human(column, value) == text


def test_labels_carry_units():
    assert label("lead_time_p50_s") == "Lead time p50 (s)"
    assert label("wh_per_task") == "Energy per task (Wh)"
    assert label("some_new_thing_pct") == "Some new thing (%)"


def test_headline_first_identity_in_the_footer_only():
    page = _page()
    cards = page.index('class="cards"')
    assert cards < page.index("<figure") < page.index("<h2>Summary")
    for title in ("Throughput", "Lead time p50", "Lead time p95", "On time", "Utilisation",
                  "Energy per task", "Collisions"):
        assert f'<div class="k">{title}</div>' in page
    footer = page[page.index("<footer>"):]
    body = page[:page.index("<footer>")]
    assert "abc" in footer and "9.9" in footer  # the toy's hash and version
    assert '<td>abc</td>' not in body and 'class="banner"' not in body


def test_every_summary_column_is_shown():
    t = build_tables(toy(), chargers=CHARGERS)
    page = _page()
    cells = set(re.findall(r"<tr><td>([^<]+)</td>", page))
    identity = {"scenario", "seed", "version", "scenario_hash", "planner"}
    missing = [c for c in t.summary if c not in identity and label(c) not in cells
               and c != "reason"]
    assert missing == []


def test_an_incomplete_run_has_a_red_banner_with_its_reason():
    page = _page(summary={"complete": False, "reason": "SUMO connection lost."})
    banner = re.search(r'<div class="banner"[^>]*>(.*?)</div>', page).group(1)
    assert banner.startswith("Run incomplete: SUMO connection lost. Every figure")
    assert page.index('class="banner"') < page.index('class="cards"')


def test_stations_table_only_with_station_rows():
    assert "<h2>Stations</h2>" not in _page()
    assert "<h2>Stations</h2>" not in _page(stations=[])
    rows = [{"station": "S1", "visits": 12, "queue_wait_mean_s": 12.4}]
    page = _page(stations=rows)
    table = page[page.index("<h2>Stations</h2>"):]
    assert ">S1<" in table and ">12<" in table and "Queue wait mean (s)" in table
    assert "AGVs standing in the station's line" in table   # what the queue columns count


def test_thresholds_are_listed_under_charging(tmp_path):
    write_report(toy(), tmp_path, plots=False, charge_below_pct=25, resume_above_pct=80)
    page = (tmp_path / "report.html").read_text()
    charging = page[page.index("<h3>Charging</h3>"):]
    assert "<td>Charge below (%)</td><td>25.0</td>" in charging
    assert "<td>Resume above (%)</td><td>80.0</td>" in charging
