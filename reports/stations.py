"""``stations.csv``: per station, how busy it was and how long AGVs queued for it.

From :class:`~reports.log.StationVisit` records (one per visit: asked, granted the slot,
arrived, left) and the AGVs' state spans, over the measured period (after the warm-up),
intervals clipped to it:

- ``visits``: arrivals on the station cell in the period;
- ``utilisation_pct``: time an AGV stood on the station (arrival to the commit of its route
  away) / the period;
- ``queue_mean`` / ``queue_max``: AGVs *standing* in the station's line (on its queue cells or
  at a parking place, states ``waiting_queue`` and ``waiting_station``, between asking and the
  slot's grant), time-weighted mean and maximum;
- ``queue_wait_mean_s`` / ``queue_wait_p95_s``: per visit that asked in the period, the time
  its AGV stood in the line (0 when it drove straight to the slot);
- ``line_wait_mean_s``: per visit that asked in the period, the time from asking to the slot's
  grant, driving included.

Why standing, not asking to grant: an AGV asks for the station when it sets off towards it,
so the time to the grant includes its drive there behind the AGVs ahead. Counted as queueing
(as before 2026-12-17), that drive made factory_20's busiest station (2 h, seed 1: S09, 31 %
occupied) show a mean queue wait of 54.6 s and 0.80 AGVs in line, where its AGVs stood in
line 16.4 s a visit on average, 0.24 AGVs. A queue at a station (AnyLogic's Material Handling
stations, the anchor) is what stands there; the time to the grant stays beside it as
``line_wait_mean_s``.
"""

from __future__ import annotations

from reports.log import RunLog, StateSpan
from reports.stats import mean, percentile
from reports.states import spans_by_agv, time_within

__all__ = ["STATION_COLUMNS", "station_rows"]

STATION_COLUMNS = ("station", "visits", "utilisation_pct", "queue_mean", "queue_max",
                   "queue_wait_mean_s", "queue_wait_p95_s", "line_wait_mean_s")

#: the states of an AGV standing in a station's line
LINE_STATES = frozenset({"waiting_queue", "waiting_station"})


def _overlap(a: float, b: float, lo: float, hi: float) -> float:
    return max(0.0, min(b, hi) - max(a, lo))


def station_rows(log: RunLog, spans: dict[int, list[StateSpan]] | None = None
                 ) -> list[dict[str, object]]:
    """The rows of ``stations.csv`` (module docstring); ``spans``: the log's
    :func:`~reports.states.spans_by_agv`, when the caller has them already."""
    lo = log.warmup_hours * 3600.0
    hi = log.shift_hours * 3600.0
    span = max(hi - lo, 1e-9)
    by_station: dict[str, list] = {}   # one pass over the visits (a spool on disk)
    for v in log.station_visits:
        if v.kind == "station":
            by_station.setdefault(v.station, []).append(v)
    line = {agv: [s for s in lst if s.state in LINE_STATES]
            for agv, lst in (spans_by_agv(log) if spans is None else spans).items()}
    starts = {agv: [s.start_s for s in lst] for agv, lst in line.items()}
    names = list(log.stations) or sorted(by_station)
    rows = []
    for name in names:
        visits = by_station.get(name, [])
        busy = sum(_overlap(v.arrived_s, hi if v.left_s is None else v.left_s, lo, hi)
                   for v in visits if v.arrived_s is not None)
        queued = 0.0
        events = []
        waits, lines = [], []
        for v in visits:
            end = hi if v.slot_s is None else v.slot_s
            stood = time_within(line.get(v.agv, []), v.joined_s, end, starts.get(v.agv))
            for a, b in stood:
                queued += _overlap(a, b, lo, hi)
                events += [(a, 1), (b, -1)]
            if v.slot_s is not None and lo <= v.joined_s < hi:
                waits.append(sum(b - a for a, b in stood))
                lines.append(v.slot_s - v.joined_s)
        # at one instant, an AGV that stops standing before one that starts
        events.sort(key=lambda e: (e[0], e[1]))
        depth = peak = 0
        for t, d in events:
            if t >= hi:
                break
            depth += d
            if t >= lo:
                peak = max(peak, depth)
            else:
                peak = depth  # the line as it stands when the period begins
        rows.append({
            "station": name,
            "visits": sum(1 for v in visits if v.arrived_s is not None and lo <= v.arrived_s < hi),
            "utilisation_pct": 100.0 * busy / span,
            "queue_mean": queued / span, "queue_max": peak,
            "queue_wait_mean_s": mean(waits), "queue_wait_p95_s": percentile(waits, 95),
            "line_wait_mean_s": mean(lines),
        })
    return rows
