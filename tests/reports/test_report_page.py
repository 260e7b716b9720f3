"""``report.html`` in a real browser: Debian's headless Chromium loads the page of a short
real run (``agv-des run`` through ``main([...])``) at 1280 px and checks that every picture
loaded and that nothing is wider than the window; a screenshot of the whole page is kept as
``report_screenshot.png`` in the run folder (``AGV_DES_PAGE_DIR`` chooses that folder's
parent; default: pytest's temporary directory).

Chromium is driven without a protocol client: a copy of the page gets a small script that,
on load, measures the page and writes the result as JSON into an element, and
``--dump-dom`` (with a virtual time budget, so the load event has fired) prints the DOM.
Without Chromium the tests fail when ``CI`` is set and are skipped otherwise.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import subprocess
import tempfile

import pytest

from agv_des.cli import main
from reports.html import report_html
from reports.report import _HTML_VEHICLE_COLUMNS
from reports.shift import CSV_FILES, VEHICLE_COLUMNS
from reports.states import CATEGORIES

ROOT = pathlib.Path(__file__).resolve().parents[2]
WIDTH = 1280
#: scenario -> hours simulated (past the warm-up: factory_20 has half an hour)
HOURS = {"paper_map1": "0.25", "factory_20": "0.6"}

# measured on load; elements inside a box that scrolls on its own (.box) are the box's
# business, the box itself must fit
_CHECK = """<script>
window.addEventListener("load", function () {
  var W = window.innerWidth, out = {width: W, broken: [], wide: [], images: 0};
  Array.prototype.forEach.call(document.images, function (img) {
    out.images += 1;
    if (!(img.complete && img.naturalWidth > 0)) out.broken.push(img.getAttribute("src"));
  });
  Array.prototype.forEach.call(document.querySelectorAll("body *"), function (el) {
    if (el.closest(".box") && !el.classList.contains("box")) return;
    var r = el.getBoundingClientRect();
    if (r.right > W + 0.5 || r.left < -0.5)
      out.wide.push(el.tagName.toLowerCase() + "." + el.className + " " + Math.round(r.width));
  });
  var boxes = document.querySelectorAll(".box");
  out.boxes = Array.prototype.map.call(boxes, function (b) {
    return [b.scrollWidth, b.clientWidth];
  });
  var fit = document.querySelector("table.fit");
  out.vehicles = fit ? [fit.parentNode.scrollWidth, fit.parentNode.clientWidth] : null;
  out.cut = fit ? Array.prototype.filter.call(fit.querySelectorAll("td, th"), function (c) {
    return c.scrollWidth > c.clientWidth + 1;  // a number cut off, a header word too long
  }).map(function (c) { return c.textContent; }) : [];
  out.scrollWidth = document.documentElement.scrollWidth;
  out.height = document.documentElement.scrollHeight;
  out.banner = document.querySelector(".banner") ? document.querySelector(".banner").textContent : "";
  var pre = document.createElement("pre");
  pre.id = "page-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def chromium() -> str:
    path = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium")
                                        else None)
    if path is None:
        why = ("Chromium not found (install Debian's package: apt-get install -y chromium; "
               ".ci/run does it)")
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    return path


def _browser(*args: str, height: int = 900) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="agv-des-chromium-") as profile:
        cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--hide-scrollbars", "--mute-audio",
               f"--user-data-dir={profile}", f"--window-size={WIDTH},{height}", *args]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if done.returncode != 0:
        raise AssertionError(f"chromium exited {done.returncode}: {' '.join(cmd)}\n"
                             f"{done.stderr[-3000:]}")
    return done


def check_page(page: pathlib.Path) -> dict:
    """Load ``page`` (its pictures next to it) at 1280 px; the measurements of the script."""
    probe = page.with_name(f".check-{page.name}")
    html = page.read_text(encoding="utf-8")
    probe.write_text(html.replace("</body>", _CHECK + "</body>"), encoding="utf-8")
    try:
        done = _browser("--virtual-time-budget=10000", "--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    found = re.search(r'<pre id="page-check">(.*?)</pre>', done.stdout, re.S)
    assert found, f"the check script did not run:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&")
                      .replace("&lt;", "<").replace("&gt;", ">"))


def screenshot(page: pathlib.Path, out: pathlib.Path, height: int) -> pathlib.Path:
    _browser("--virtual-time-budget=10000", f"--screenshot={out}", page.as_uri(),
             height=min(max(height, 600), 16000))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return out


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> pathlib.Path:
    chromium()  # before the runs: fail or skip at once
    chosen = os.environ.get("AGV_DES_PAGE_DIR")
    if chosen:
        pathlib.Path(chosen).mkdir(parents=True, exist_ok=True)
        return pathlib.Path(chosen)
    return tmp_path_factory.mktemp("pages")


@pytest.fixture(scope="module", params=["paper_map1", "factory_20"])
def run_dir(request, base) -> pathlib.Path:
    hours = HOURS[request.param]
    out = base / f"{request.param}-{hours}h"
    code = main(["run", str(ROOT / "scenarios" / f"{request.param}.toml"), "--hours", hours,
                 "--out", str(out)])
    assert code == 0
    return out


def _assert_fits(result: dict) -> None:
    assert result["width"] == WIDTH
    assert result["scrollWidth"] <= WIDTH, result
    assert result["wide"] == [], result["wide"]
    assert result["vehicles"] is not None
    scroll, client = result["vehicles"]
    assert scroll <= client, f"the vehicles table scrolls: {scroll} > {client} px"
    assert result["cut"] == [], "cut off in the vehicles table"


def test_the_page_of_a_real_run_loads_and_fits_1280_px(run_dir):
    page = run_dir / "report.html"
    result = check_page(page)
    pictures = set(re.findall(r'<img src="([^"]+)"', page.read_text()))
    assert result["images"] == len(pictures) == 5
    assert result["broken"] == []
    _assert_fits(result)
    assert result["banner"] == ""  # a complete run
    shot = screenshot(page, run_dir / "report_screenshot.png", result["height"])
    assert shot.stat().st_size > 50_000


def test_an_incomplete_run_with_every_state_shows_its_banner_and_still_fits(run_dir):
    """The widest vehicles table there can be (every state, large numbers, 30 AGVs), the
    banner of an incomplete run, and a stations table: still no overflow at 1280 px."""
    counts = ("tasks_done", "waits", "plans_failed", "charge_sessions", "depletions")
    vehicles = [{c: (a if c == "agv" else 12345 if c in counts else 99.99 if c.endswith("_pct")
                     else 12345.678) for c in VEHICLE_COLUMNS} for a in range(1, 31)]
    summary = {"scenario": "worst_case_with_a_long_name", "seed": 123456, "version": "0.1.0",
               "scenario_hash": "f" * 64, "planner": "pp-sipp", "fleet_size": 30,
               "shift_hours": 24.0, "warmup_h": 0.5, "complete": False,
               "reason": "SUMO failed: " + "connection closed by the simulator " * 4,
               **{f"{c}_pct": 100.0 / len(CATEGORIES) for c in CATEGORIES}}
    stations = [{"station": f"S{i:02d}", "x_cell": i, "y_cell": 2 * i, "visits": 1000 + i,
                 "queue_wait_mean_s": 12.5, "busy_pct": 43.21} for i in range(12)]
    images = [(name, name) for name in ("routes.png", "soc.png")]
    page = run_dir / "report_incomplete.html"
    page.write_text(report_html(summary, vehicles=vehicles, vehicle_columns=_HTML_VEHICLE_COLUMNS, chargers=[],
                                charger_columns=(), images=images, files=list(CSV_FILES),
                                stations=stations), encoding="utf-8")
    result = check_page(page)
    assert result["broken"] == [] and result["images"] == 2
    _assert_fits(result)
    assert result["banner"].startswith("Run incomplete: SUMO failed")
    screenshot(page, run_dir / "report_incomplete_screenshot.png", result["height"])
