"""``stations.csv``: per station, how busy it was and how long AGVs queued for it.

From :class:`~reports.log.StationVisit` records (one per visit: asked, granted the slot,
arrived, left), over the measured period (after the warm-up), intervals clipped to it:

- ``visits``: arrivals on the station cell in the period;
- ``utilisation_pct``: time an AGV stood on the station (arrival to the commit of its route
  away) / the period;
- ``queue_mean`` / ``queue_max``: AGVs in the station's line (asked, no slot yet), time-weighted
  mean and maximum;
- ``queue_wait_mean_s`` / ``queue_wait_p95_s``: time from asking to the slot's grant, of the
  visits that asked in the period (0 when the station was free at once).
"""

from __future__ import annotations

from reports.log import RunLog
from reports.stats import mean, percentile

__all__ = ["STATION_COLUMNS", "station_rows"]

STATION_COLUMNS = ("station", "visits", "utilisation_pct", "queue_mean", "queue_max",
                   "queue_wait_mean_s", "queue_wait_p95_s")


def _overlap(a: float, b: float, lo: float, hi: float) -> float:
    return max(0.0, min(b, hi) - max(a, lo))


def station_rows(log: RunLog) -> list[dict[str, object]]:
    lo = log.warmup_hours * 3600.0
    hi = log.shift_hours * 3600.0
    span = max(hi - lo, 1e-9)
    by_station: dict[str, list] = {}   # one pass over the visits (a spool on disk)
    for v in log.station_visits:
        if v.kind == "station":
            by_station.setdefault(v.station, []).append(v)
    names = list(log.stations) or sorted(by_station)
    rows = []
    for name in names:
        visits = by_station.get(name, [])
        busy = sum(_overlap(v.arrived_s, hi if v.left_s is None else v.left_s, lo, hi)
                   for v in visits if v.arrived_s is not None)
        queued = 0.0
        events = []
        for v in visits:
            end = hi if v.slot_s is None else v.slot_s
            queued += _overlap(v.joined_s, end, lo, hi)
            if end > v.joined_s:
                events += [(v.joined_s, 1), (end, -1)]
        events.sort(key=lambda e: (e[0], e[1]))  # a grant before a join at the same instant
        depth = peak = 0
        for t, d in events:
            if t >= hi:
                break
            depth += d
            if t >= lo:
                peak = max(peak, depth)
            else:
                peak = depth  # the line as it stands when the period begins
        waits = [v.slot_s - v.joined_s for v in visits
                 if v.slot_s is not None and lo <= v.joined_s < hi]
        rows.append({
            "station": name,
            "visits": sum(1 for v in visits if v.arrived_s is not None and lo <= v.arrived_s < hi),
            "utilisation_pct": 100.0 * busy / span,
            "queue_mean": queued / span, "queue_max": peak,
            "queue_wait_mean_s": mean(waits), "queue_wait_p95_s": percentile(waits, 95),
        })
    return rows
