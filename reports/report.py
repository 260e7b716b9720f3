"""``write_report``: every file of one run's report, written next to each other.

CSV tables first (:mod:`reports.shift` and the modules it gathers), then the plots
(:mod:`reports.plots`), then ``report.html``, which shows the summary and the plots, and
``shift_summary.csv`` last. The map pictures (routes and congestion) need the map: pass
``blocked`` (and the sites to label them); without it they are skipped.

A folder holds one run's report, never a mix: the report files already in it (a previous
run's) are removed first, ``shift_summary.csv`` first of all, and ``shift_summary.csv`` is
written last, so its presence means the set is whole. ``.tmp-*`` files of a killed writer
are removed too.
"""

from __future__ import annotations

import gc
import logging
import os
import time
from contextlib import contextmanager
from typing import Iterator, Mapping, Sequence

import numpy as np

from reports.energy import CHARGER_COLUMNS
from reports.errors import ReportError
from reports.files import remove_stale_temporaries, write_csv, write_text_atomic
from reports.html import report_html
from reports.log import RunLog
from reports.shift import CSV_FILES, Tables, build_tables
from reports.states import CATEGORIES
from reports.workers import PlotJob, PlotWorkers

__all__ = ["write_report", "prepare_report", "PLOT_FILES", "SUMMARY_FILE", "REPORT_FILES"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]

#: plot file -> caption; the first two need the map
PLOT_FILES = {
    "routes.png": "Routes of each AGV over the shift (B-spline smoothed), with the sites",
    "congestion.png": "Congestion: planned route steps per cell (log scale)",
    "soc.png": "State of charge of each AGV",
    "states.png": "Where each AGV's time went (share of the shift per state)",
    "hourly.png": ("Tasks completed per hour and tasks open at each hour's end, with that "
                   "hour's lead time p50 and p95"),
}

#: Written last: its presence means the report set beside it is whole.
SUMMARY_FILE = "shift_summary.csv"
#: Every file a report may consist of (removed from a folder before a new report is written).
REPORT_FILES = (*CSV_FILES, *PLOT_FILES, "report.html")

_HTML_VEHICLE_COLUMNS = (("agv", "tasks_done", "utilisation_pct")
                         + tuple(f"{c}_pct" for c in CATEGORIES)
                         + ("distance_loaded_m", "distance_empty_m", "energy_consumed_wh",
                            "soc_min_pct", "charge_sessions"))
# (charged energy and Wh per task of each AGV stay in vehicles.csv, the fleet's Wh per task
# is on the page: its table must fit 1280 px)


def _cell(value: object, what: str) -> Cell:
    try:
        x, y = value  # type: ignore[misc]
        return (int(x), int(y))
    except (TypeError, ValueError):
        raise ReportError(f"{what}: expected a cell (x, y), got {value!r}") from None


def _cells(value: object, what: str) -> tuple[Cell, ...]:
    seq = list(value)  # type: ignore[call-overload]
    if len(seq) == 2 and all(isinstance(v, (int, np.integer)) for v in seq):
        return (_cell(seq, what),)  # one point given as a bare cell
    return tuple(_cell(c, f"{what}[{i}]") for i, c in enumerate(seq))


def _blocked(value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=bool)
    if arr.ndim != 2 or arr.size == 0:
        raise ReportError(f"blocked: expected a non-empty 2-D array indexed [y, x], "
                          f"got shape {arr.shape}")
    return arr


def write_report(log_: RunLog, out_dir: str | os.PathLike[str], *,
                 blocked: np.ndarray | None = None, pitch_m: float | None = None,
                 stations: Mapping[str, Cell] | None = None,
                 chargers: Mapping[str, Sequence[Cell] | Cell] | None = None,
                 depots: Mapping[str, Cell] | None = None,
                 charge_below_pct: float | None = None, resume_above_pct: float | None = None,
                 idle_charge_below_pct: float | None = None,
                 plots: bool = True, workers: PlotWorkers | None = None) -> list[str]:
    """Write the report of one run into ``out_dir``; returns the paths written, in order
    (``shift_summary.csv`` last: see the module docstring).

    ``blocked``: the map's obstacle mask, a bool array indexed ``[y, x]`` (needed for the
    routes and congestion pictures); ``pitch_m``: the cell size, shown on the map pictures;
    ``stations`` / ``depots``: name -> cell; ``chargers``: name -> its charging points' cells
    in point order (also lists chargers that had no session in ``chargers.csv``);
    ``charge_below_pct`` / ``resume_above_pct`` / ``idle_charge_below_pct``: the charging
    policy's thresholds, drawn on ``soc.png`` and shown on the page when given (the last,
    opportunity charging, only when above 0); ``plots=False`` writes the CSV files and the page only; ``workers``: warm plotting
    processes (:class:`reports.workers.PlotWorkers`, started when the run started) that draw
    the pictures while the CSV files are written; without them the pictures are drawn here.
    The files are the same either way.

    Parameters
    ----------
    log_ : RunLog
        The log of a run.
    out_dir : path
        The run folder (created; an old report in it is removed first).
    blocked, pitch_m, stations, chargers, depots, charge_below_pct, resume_above_pct,
    idle_charge_below_pct, plots, workers
        As above; ``Scenario.report_inputs()`` gives the first eight for a scenario.

    Returns
    -------
    list of str
        The files written, ``shift_summary.csv`` last.

    Raises
    ------
    ReportError
        A file could not be written or a table not computed.

    Examples
    --------
    >>> import os, tempfile
    >>> from reports import RunLog
    >>> log = RunLog(scenario="demo", seed=1, fleet_size=1, shift_hours=1.0)
    >>> with tempfile.TemporaryDirectory() as out:
    ...     paths = write_report(log, out, plots=False)
    ...     [os.path.basename(p) for p in paths][-2:]
    ['report.html', 'shift_summary.csv']
    """
    with _caller_heap_frozen():
        return _write_report(log_, out_dir, blocked=blocked, pitch_m=pitch_m, stations=stations,
                             chargers=chargers, depots=depots,
                             thresholds=_thresholds(charge_below_pct, resume_above_pct,
                                                    idle_charge_below_pct),
                             plots=plots, workers=workers or PlotWorkers(0))


@contextmanager
def _caller_heap_frozen() -> Iterator[None]:
    """Keep the cyclic garbage collector off the objects that exist before the report.

    The log and whatever the caller holds (a finished simulation: hundreds of thousands of
    objects) are long-lived; matplotlib allocates many objects while it imports and draws,
    and each full collection then walks the whole heap (measured: 0.1-0.2 s of a 0.7 s
    report after an 8 h run). ``gc.freeze`` moves them out of the collector's sight until
    ``gc.unfreeze``; garbage made by the report itself is still collected. Left alone when
    the caller already uses the permanent generation.
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _write_report(log_: RunLog, out_dir: str | os.PathLike[str], *,
                  blocked: np.ndarray | None, pitch_m: float | None,
                  stations: Mapping[str, Cell] | None,
                  chargers: Mapping[str, Sequence[Cell] | Cell] | None,
                  depots: Mapping[str, Cell] | None, thresholds: dict[str, float | None],
                  plots: bool, workers: PlotWorkers) -> list[str]:
    t0 = time.perf_counter()
    out_dir = os.fspath(out_dir)
    mask = None if blocked is None else _blocked(blocked)
    st, ch, dp = _site_args(stations, chargers, depots)
    tables: Tables | None = None
    paths: list[str] = []

    def tabulate() -> Tables:
        nonlocal tables
        if tables is None:
            tables = build_tables(log_, chargers=ch)
        return tables

    def write_csv_file(name: str) -> None:
        tables = tabulate()
        rows = getattr(tables, CSV_FILES[name][0])
        paths.append(write_csv(os.path.join(out_dir, name),
                               [rows] if isinstance(rows, dict) else rows,
                               columns=tables.columns(name)))

    def write_csvs() -> None:
        for name in CSV_FILES:
            if name != SUMMARY_FILE:  # last of all, after the pictures and the page
                write_csv_file(name)

    _clear_report(out_dir)

    images: list[tuple[str, str]] = []
    note = ""
    if plots:
        # the map pictures need only the log: handed out before the tables are built
        first = _map_jobs(log_, out_dir, mask, pitch_m, st, ch or {}, dp)
        later: list[tuple[str, PlotJob]] = []

        def chart_jobs() -> list[PlotJob]:
            later.extend(_chart_jobs(log_, tabulate(), out_dir, thresholds))
            return [job for _, job in later]

        workers.draw([job for _, job in first], then=chart_jobs, between=write_csvs)
        images = [(f, PLOT_FILES[f]) for f, _ in first + later]
        paths += [os.path.join(out_dir, name) for name, _ in images]
        if mask is None:
            note = "Routes and congestion pictures need the map (write_report(..., blocked=...))."
    else:
        write_csvs()
    tables = tabulate()
    t1 = time.perf_counter()
    # a stations table when the tables have one (``stations.csv``, added by its own module)
    station_rows = getattr(tables, "stations", None)
    page = report_html(tables.summary, vehicles=tables.vehicles,
                       vehicle_columns=_HTML_VEHICLE_COLUMNS, chargers=tables.chargers,
                       charger_columns=CHARGER_COLUMNS, images=images, files=list(CSV_FILES),
                       note=note, stations=station_rows,
                       station_columns=CSV_FILES.get("stations.csv", ("", None))[1],
                       policy=thresholds)
    paths.append(write_text_atomic(os.path.join(out_dir, "report.html"), page))
    write_csv_file(SUMMARY_FILE)
    log.debug("report in %.3f s (CSV files and plots %.3f s, %d plot workers)",
              time.perf_counter() - t0, t1 - t0, len(workers))
    return paths


def _clear_report(out_dir: str) -> None:
    """Make ``out_dir`` hold no report: a previous run's files go before any new one is
    written (the summary first, so a kill midway leaves a set without a summary, never a
    mix), with the ``.tmp-*`` files of a killed writer. Other files are left alone."""
    os.makedirs(out_dir, exist_ok=True)
    remove_stale_temporaries(out_dir)
    for name in (SUMMARY_FILE, *(f for f in REPORT_FILES if f != SUMMARY_FILE)):
        try:
            os.unlink(os.path.join(out_dir, name))
        except FileNotFoundError:
            pass


def _thresholds(charge_below_pct: float | None, resume_above_pct: float | None,
                idle_charge_below_pct: float | None = None) -> dict[str, float | None]:
    """The charging thresholds, checked (each ``None`` or a per cent; opportunity charging
    only when on)."""
    out: dict[str, float | None] = {}
    for name, value in (("charge_below_pct", charge_below_pct),
                        ("resume_above_pct", resume_above_pct),
                        ("idle_charge_below_pct", idle_charge_below_pct or None)):
        if value is not None:
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ReportError(f"{name}: expected a number (%), got {value!r}") from None
            if not 0.0 <= value <= 100.0:
                raise ReportError(f"{name}: expected a per cent from 0 to 100, got {value:g}")
        out[name] = value
    return out


def _site_args(stations: Mapping[str, Cell] | None,
               chargers: Mapping[str, Sequence[Cell] | Cell] | None,
               depots: Mapping[str, Cell] | None):
    """The sites as the pictures take them (checked); chargers stay ``None`` if not given."""
    st = {str(k): _cell(v, f"stations[{k!r}]") for k, v in (stations or {}).items()}
    dp = {str(k): _cell(v, f"depots[{k!r}]") for k, v in (depots or {}).items()}
    ch = None if chargers is None else {str(k): _cells(v, f"chargers[{k!r}]")
                                        for k, v in chargers.items()}
    return st, ch, dp


def _titles(scenario: str, seed: int, fleet_size: int, hours: float,
            pitch_m: float | None) -> dict[str, str]:
    """Picture file -> its title (the prepared layouts are matched on them)."""
    name = f"{scenario} seed {seed}, {fleet_size} AGVs, {hours:g} h"
    cell = f", 1 cell = {pitch_m:g} m" if pitch_m else ""
    return {"routes.png": f"Routes: {name}{cell}", "congestion.png": f"Congestion: {name}",
            "soc.png": f"State of charge: {name}", "states.png": f"Time per state: {name}",
            "hourly.png": f"Hourly throughput: {name}"}


def _log_titles(log_: RunLog, pitch_m: float | None = None) -> dict[str, str]:
    return _titles(log_.scenario, log_.seed, log_.fleet_size, log_.shift_hours, pitch_m)


def prepare_report(workers: PlotWorkers, *, scenario: str, seed: int, agvs: Sequence[int],
                   hours: float, blocked: np.ndarray | None = None, pitch_m: float | None = None,
                   stations: Mapping[str, Cell] | None = None,
                   chargers: Mapping[str, Sequence[Cell] | Cell] | None = None,
                   depots: Mapping[str, Cell] | None = None,
                   charge_below_pct: float | None = None,
                   resume_above_pct: float | None = None,
                   idle_charge_below_pct: float | None = None) -> None:
    """Have the plot workers render the fixed parts of this run's pictures now (the map,
    the sites, the axes, the titles), while the run goes on; call it when the run starts,
    with what :func:`write_report` will get at its end (``agvs``: the AGV ids). A picture
    whose fixed parts turn out different (an interrupted run has another title) is simply
    drawn whole; the files are the same either way."""
    from reports import plots  # numpy only: the layouts are plain data

    if not len(workers):
        return
    mask = None if blocked is None else _blocked(blocked)
    st, ch, dp = _site_args(stations, chargers, depots)
    agvs = sorted(int(a) for a in agvs)
    title = _titles(scenario, seed, len(agvs), hours, pitch_m)
    layouts = []
    if mask is not None:
        sites = dict(stations=st, chargers=ch or {}, depots=dp)
        layouts += [("routes_png", plots.routes_layout(mask, **sites, title=title["routes.png"],
                                                       agvs=agvs)),
                    ("congestion_png", plots.congestion_layout(
                        mask, **sites, title=title["congestion.png"]))]
    layouts += [("soc_png", plots.soc_layout(
                    title=title["soc.png"], agvs=len(agvs), hours=hours,
                    thresholds=plots.soc_thresholds(**_thresholds(
                        charge_below_pct, resume_above_pct, idle_charge_below_pct)))),
                ("states_png", plots.states_layout(agvs, title=title["states.png"]))]
    workers.prepare(layouts)


def _map_jobs(log_: RunLog, out_dir: str, mask: np.ndarray | None, pitch_m: float | None,
              stations: Mapping[str, Cell], chargers: Mapping[str, Sequence[Cell]],
              depots: Mapping[str, Cell]) -> list[tuple[str, PlotJob]]:
    """(file, job) of the map pictures (none without the map), the costliest first."""
    if mask is None:
        return []
    title = _log_titles(log_, pitch_m)
    sites = dict(stations=dict(stations), chargers=dict(chargers), depots=dict(depots))
    agvs = sorted(v.agv for v in log_.vehicles)  # every AGV, also one that never moved
    return [(f, (fn, os.path.join(out_dir, f), (data, mask), dict(sites, title=title[f], **extra)))
            for f, fn, data, extra in (
                ("routes.png", "routes_png", dict(log_.routes), {"agvs": agvs}),
                ("congestion.png", "congestion_png", dict(log_.cell_visits), {}))]


def _chart_jobs(log_: RunLog, tables: Tables, out_dir: str,
                thresholds: Mapping[str, float | None]) -> list[tuple[str, PlotJob]]:
    """(file, job) of the pictures drawn from the tables."""
    title = _log_titles(log_)
    return [(f, (fn, os.path.join(out_dir, f), (data,), {"title": title[f], **extra}))
            for f, fn, data, extra in (
                ("soc.png", "soc_png", tables.series, {"hours": log_.shift_hours,
                                                       **thresholds}),
                ("states.png", "states_png", tables.vehicles, {}),
                ("hourly.png", "hourly_png", tables.hourly, {}))]
