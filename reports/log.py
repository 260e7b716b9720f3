"""The event log of one simulated shift: plain records, filled by the simulator.

Times are simulated seconds from the start of the shift; energies in Wh; SoC in %.

The lists that grow with the shift (state spans, conflicts, SoC samples, station visits,
node lateness, tasks) are :class:`~reports.spool.Spool` s: kept on disk but for their newest
few thousand items, so a 24 h shift needs no more memory than an 8 h one. A task changes
until it is delivered (or failed), so its spool writes a chunk only when every task in it is
(:func:`task_final`).

The records have slots, not instance dictionaries: a big floor logs some 16,000 of them an
hour (state spans, SoC samples, station visits, conflicts, tasks), and the dictionaries had
been a quarter of a kilobyte each, about 4 MB per simulated hour on warehouse_100.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial

from reports.spline import RoutePieces
from reports.spool import Spool

__all__ = ["STATES", "TaskRecord", "task_final", "StateSpan", "ChargeRecord", "ConflictRecord",
           "VehicleRecord", "SocSample", "StationVisit", "RunLog"]

#: AGV states of :class:`StateSpan`; ``vehicles.csv`` folds them into the categories of
#: :mod:`reports.states`.
STATES: tuple[str, ...] = (
    "idle",             # at its depot (or park cell) with nothing to do
    "to_pickup",        # travelling empty to a task's pickup station
    "loading",
    "to_drop",          # travelling loaded to the drop station
    "unloading",
    "to_charger",
    "waiting_charger",  # queued for a charging point (on its queue cells or a parking place)
    "charging",
    "idle_charging",    # charging at a point while free for work (policy.idle_charge_below_pct)
    "parking",          # travelling empty to its depot
    "waiting_traffic",  # held in place: no conflict-free route yet (planning retry)
    "waiting_queue",    # on a queue cell of the next station (pickup or drop), in its line
    "waiting_station",  # in a station's line away from its queue cells (a waiting point, a depot)
    "broken",           # broken down (fault model)
    "stranded",         # ran flat where it stands, waiting for its rescue
)


@dataclass(slots=True)
class TaskRecord:
    id: int
    origin: str
    destination: str
    created_s: float
    assigned_s: float | None = None
    picked_s: float | None = None       # loading finished
    delivered_s: float | None = None    # unloading finished
    agv: int | None = None
    due_s: float | None = None          # absolute due time, when the scenario gives one
    failed: str = ""                    # why the task was abandoned, if it was
    arrived_pickup_s: float | None = None
    arrived_drop_s: float | None = None
    group: str = ""                     # the [groups] group it was sent to, if any
    from_group: str = ""                # the [groups] group it was fetched from, if any
    priority: int = 0                   # urgency, 0-100: higher is dispatched first
    started_s: float | None = None      # its AGV, free, started on it (after its task before,
                                        # for one kept for it: the dispatcher's look-ahead)


def task_final(task: TaskRecord) -> bool:
    """The task will not change any more: delivered (its last field set) or failed."""
    return task.delivered_s is not None or bool(task.failed)


@dataclass(frozen=True, slots=True)
class StateSpan:
    agv: int
    state: str
    start_s: float
    end_s: float


@dataclass(slots=True)
class ChargeRecord:
    agv: int
    charger: str
    point: int
    queued_s: float
    start_s: float
    end_s: float
    soc_in_pct: float
    soc_out_pct: float
    wh: float
    reason: str = "low"  # "low" (below charge_below_pct), "task" (could not afford a task), "idle",
    #                      "station" (a station's charging contacts, while it loaded or unloaded)


@dataclass(frozen=True, slots=True)
class ConflictRecord:
    t_s: float
    kind: str          # "wait" | "replan" | "plan_failed" | "deadlock" | "watchdog" ...
    agv: int | None
    seconds: float = 0.0
    detail: str = ""


@dataclass(slots=True)
class VehicleRecord:
    agv: int
    depot: str
    soc_start_pct: float
    soc_end_pct: float = 0.0
    energy_consumed_wh: float = 0.0
    energy_charged_wh: float = 0.0
    distance_m: float = 0.0
    distance_loaded_m: float = 0.0
    tasks_done: int = 0
    depletions: int = 0
    turning_s: float = 0.0    # rotating in place at turn cells
    delayed_s: float = 0.0    # held by execution delays (people, pallets, safety fields)
    held_s: float = 0.0       # held by the dependency graph, waiting for a late AGV ahead


@dataclass(frozen=True, slots=True)
class StationVisit:
    """One AGV's visit to a station or charger: asked (``joined_s``), granted a slot
    (``slot_s``), arrived on it (``arrived_s``), route away committed (``left_s``); ``None``
    for what had not happened by the end of the shift."""

    station: str
    kind: str                 # "station" | "charger"
    agv: int
    joined_s: float
    slot_s: float | None
    arrived_s: float | None
    left_s: float | None


@dataclass(frozen=True, slots=True)
class SocSample:
    """One AGV's battery at ``t_s``; the energies are cumulative since the shift start."""

    t_s: float
    agv: int
    soc_pct: float
    consumed_wh: float = 0.0
    charged_wh: float = 0.0


@dataclass
class RunLog:
    """Everything a report needs about one run."""

    scenario: str
    seed: int
    fleet_size: int
    shift_hours: float
    warmup_hours: float = 0.0
    scenario_hash: str = ""
    version: str = ""
    planner: str = ""
    tasks: Sequence[TaskRecord] = field(default_factory=partial(Spool, final=task_final))
    spans: Sequence[StateSpan] = field(default_factory=Spool)
    charges: list[ChargeRecord] = field(default_factory=list)
    conflicts: Sequence[ConflictRecord] = field(default_factory=Spool)
    vehicles: list[VehicleRecord] = field(default_factory=list)
    soc_samples: Sequence[SocSample] = field(default_factory=Spool)
    #: routes per AGV for the route plot: sequences of cells or (n, 2) int arrays, or (from
    #: the simulator) the :class:`~reports.spline.RoutePieces` they were gathered into (a
    #: :class:`~reports.spline.RouteBook`: each AGV's built when asked for)
    routes: Mapping[int, Sequence[Sequence[Sequence[int]]] | RoutePieces] = field(
        default_factory=dict)
    cell_visits: dict[tuple[int, int], int] = field(default_factory=dict)
    cell_waits: dict[tuple[int, int], int] = field(default_factory=dict)  # planned wait steps
    station_visits: Sequence[StationVisit] = field(default_factory=Spool)
    #: lateness at every node an AGV reached, SUMO time minus planned time (s)
    arrival_lags: Sequence[float] = field(default_factory=partial(Spool, numbers=True))
    stations: tuple[str, ...] = ()      # station names, in file order (rows of stations.csv)
    soc_sample_s: float = 60.0          # interval of ``soc_samples``
    collisions: int = 0
    teleports: int = 0
    min_separation_m: float = float("inf")
    replans: int = 0
    planner_calls: int = 0
    planner_seconds: float = 0.0
    #: pp-iac plans that came from its SIPP fallback (``planner.pp_iac``, ``fallback=True``)
    planner_fallbacks: int = 0
    wall_seconds: float = 0.0
    complete: bool = True
    reason: str = ""
    #: clock time of the shift start in seconds after midnight (scenario ``shift.start``);
    #: with it the files get ``<time>_clock`` columns beside the seconds
    shift_start_s: float | None = None
