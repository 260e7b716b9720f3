"""The SUMO side of the simulation: the only module that imports libsumo (or traci for --gui).

One clock: SUMO time equals SimPy time. The simulation calls :meth:`SumoBridge.advance` with
the SimPy time; the bridge steps SUMO up to it (one or more SUMO steps) and reports the AGVs
that reached the end of their route during those steps, read from SUMO's own stop-event list
(``getStopStartingVehiclesIDList``) rather than by polling every vehicle.

How a planned path is executed:

* an AGV standing at cell ``c`` is a SUMO vehicle stopped at the end of an edge that leads into
  ``c`` (position = edge length, so the front of the body is on the cell's node);
* :meth:`drive` gets the plan as one cell per planner step with the absolute time of each
  step. The route becomes ``[edge into c] + edges of the moves``; every planned wait at an
  intermediate cell becomes a stop at the end of the edge into that cell held ``until`` the
  planned departure; the goal gets an open-ended stop;
* the vehicle is released (``resume``) at the first SUMO step at or after its planned
  departure. SUMO's acceleration makes it a little late, never early; the planner's safety
  window dt absorbs the lag, and every wait re-aligns it to the plan.

Measured every SUMO step while any AGV moves (one batched subscription query):

* ``min_separation_m``: the smallest distance between two AGV *centres* in workshop
  coordinates. The centre is taken half a body length behind SUMO's front position along the
  route, on the grid's own geometry (cell centres at ``(x, y) * pitch``), not SUMO's lane
  shapes, which netconvert offsets and shortens;
* collisions as SUMO registers them (``--collision.action warn``, physical contact only:
  ``--collision.mingap-factor 0``), counted once per colliding pair and episode;
* teleports (``--time-to-teleport -1`` disables them, so any count is a fault).

libsumo exceptions become :class:`~agv_des.errors.SimulationError` carrying only the message
text, so they can cross process boundaries (sweeps) and print as one line.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from agv_des.errors import SimulationError

__all__ = ["Mover", "SumoBridge", "veh_id"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]

_PARK_S = 1.0e7  # an open-ended stop: longer than any shift
#: Stops sit this far before the end of the edge into their cell. SUMO passes over a stop
#: placed exactly at the lane end of a through route (measured with libsumo 1.28: the
#: vehicle slows down and drives on); 1 mm before it holds. 1 cm is safe against rounding.
STOP_BACKOFF_M = 0.01


def veh_id(agv: int) -> str:
    """SUMO vehicle id of AGV ``agv``."""
    return f"agv{agv}"


class Mover(Protocol):
    """What the SimPy side needs from whatever moves the vehicles."""

    def add_agv(self, agv: int, cell: Cell) -> None: ...
    def drive(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> None: ...
    def advance(self, t: float) -> list[int]: ...
    def distance_m(self, agv: int) -> float: ...
    def moving_count(self) -> int: ...
    def close(self) -> None: ...


@dataclass
class _Vehicle:
    agv: int
    vid: str
    cell: Cell
    edge_in: str                 # the edge the vehicle stands on (ends at ``cell``)
    route: list[str] = field(default_factory=list)
    depart_at: float | None = None
    moving: bool = False
    route_base: int = 0          # SUMO's route index of ``route[0]`` (SUMO keeps the past)
    stopped_step: int = 1        # SUMO step in which the vehicle's current stop began
    pending: tuple | None = None  # (route, [(edge, until)], depart_at) not yet given to SUMO


class SumoBridge:
    """Runs one SUMO simulation (libsumo: one per process) for the AGVs of a shift.

    ``edges`` maps ``(cell_a, cell_b)`` to SUMO edge ids (``networks.ids``); ``into`` maps a
    cell to one edge that ends in it (where a standing vehicle waits).
    """

    def __init__(self, *, net_file: str, add_file: str | None, edges: dict[tuple[Cell, Cell], str],
                 pitch_m: float, length_m: float, vtype_id: str, step_s: float = 0.1,
                 gui: bool = False, seed: int = 0, extra_args: Sequence[str] = ()) -> None:
        self.step_s = float(step_s)
        self.pitch = float(pitch_m)
        self.half_length = 0.5 * float(length_m)
        self.vtype_id = vtype_id
        self._edges = edges
        self._into: dict[Cell, str] = {}
        for (a, b), e in sorted(edges.items()):
            self._into.setdefault(b, e)
        # edge id -> (ax, ay, ux, uy, length) in workshop metres, y down as in the grid
        self._geom: dict[str, tuple[float, float, float, float, float]] = {}
        for (a, b), e in edges.items():
            dx, dy = (b[0] - a[0]) * self.pitch, (b[1] - a[1]) * self.pitch
            length = math.hypot(dx, dy)
            self._geom[e] = (a[0] * self.pitch, a[1] * self.pitch, dx / length, dy / length, length)
        self._vehicles: dict[int, _Vehicle] = {}
        self._by_vid: dict[str, _Vehicle] = {}
        self._step = 0
        self.collisions = 0
        self.teleports = 0
        self.min_separation_m = math.inf
        self.min_separation_at: tuple[float, int, int] | None = None  # (t, agv, agv)
        self.collision_log: list[tuple[float, int, int]] = []
        self.steps_run = 0
        self._colliding: set[tuple[str, str]] = set()
        self._traci = None
        self._start(net_file, add_file, gui, seed, extra_args)

    # -- life cycle -----------------------------------------------------------------------
    def _start(self, net_file: str, add_file: str | None, gui: bool, seed: int,
               extra_args: Sequence[str]) -> None:
        args = ["-n", net_file, "--step-length", f"{self.step_s}", "--begin", "0",
                "--time-to-teleport", "-1", "--collision.action", "warn",
                "--collision.mingap-factor", "0", "--collision.check-junctions", "true",
                "--no-step-log", "true", "--no-warnings", "true", "--seed", str(int(seed)),
                "--default.action-step-length", f"{self.step_s}"]
        if add_file:
            args += ["-a", add_file]
        args += list(extra_args)
        if gui:
            import traci  # sumo-gui needs a socket connection; libsumo has no GUI

            binary = _sumo_binary("sumo-gui")
            traci.start([binary, "--start", "--quit-on-end"] + args)
            self._traci = traci
        else:
            import libsumo

            libsumo.start([_sumo_binary("sumo")] + args)
            self._traci = libsumo
        from traci import constants as tc

        self._vars = (tc.VAR_ROAD_ID, tc.VAR_LANEPOSITION, tc.VAR_ROUTE_INDEX)
        self._tc = tc

    def close(self) -> None:
        if self._traci is not None:
            try:
                self._traci.close()
            except Exception:  # closing an already failed simulation: nothing left to save
                pass
            self._traci = None

    def __enter__(self) -> "SumoBridge":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # libsumo.TraCIException and friends: text only
            if isinstance(exc, SimulationError):
                raise
            raise SimulationError(f"SUMO: {exc}") from None

    # -- vehicles -------------------------------------------------------------------------
    def add_agv(self, agv: int, cell: Cell) -> None:
        """Insert AGV ``agv`` standing at ``cell`` (its depot)."""
        t = self._traci
        edge = self._into.get(tuple(cell))
        if edge is None:
            raise SimulationError(f"cell {cell} has no edge leading into it in the SUMO network")
        vid = veh_id(agv)
        pos = self._stop_pos(edge)
        self._call(t.route.add, f"r_{vid}", [edge])
        self._call(t.vehicle.add, vid, f"r_{vid}", typeID=self.vtype_id, depart="now",
                   departPos=f"{pos:.3f}", departSpeed="0")
        self._call(t.vehicle.setStop, vid, edge, pos=pos, laneIndex=0, duration=_PARK_S)
        v = _Vehicle(agv=agv, vid=vid, cell=tuple(cell), edge_in=edge, route=[edge])
        self._vehicles[agv] = v
        self._by_vid[vid] = v
        self._call(t.vehicle.subscribe, vid, list(self._vars))

    def drive(self, agv: int, cells: Sequence[Cell], times: Sequence[float]) -> None:
        """Execute a plan: ``cells[i]`` is to be reached at absolute time ``times[i]`` (s).

        ``cells[0]`` must be where the AGV stands. A plan without a move does nothing.
        """
        v = self._vehicles[agv]
        cells = [tuple(c) for c in cells]
        if cells[0] != v.cell:
            raise SimulationError(f"AGV {agv}: plan starts at {cells[0]}, vehicle stands at {v.cell}")
        # collapse waits: runs of equal cells -> [cell, arrival time, departure time]
        legs: list[list] = []
        for c, tc_ in zip(cells, times):
            if legs and legs[-1][0] == c:
                legs[-1][2] = tc_
            else:
                legs.append([c, tc_, tc_])
        if len(legs) == 1:
            return
        route = [v.edge_in]
        for (a, _, _), (b, _, _) in zip(legs, legs[1:]):
            try:
                route.append(self._edges[(a, b)])
            except KeyError:
                raise SimulationError(f"AGV {agv}: no SUMO edge for the move {a} -> {b}") from None
        waits = [(route[k], legs[k][2]) for k in range(1, len(legs) - 1)
                 if legs[k][2] > legs[k][1] + 1e-9]  # a stop only where the plan waits
        v.pending = (route, waits, legs[0][2])
        v.cell = legs[-1][0]
        v.edge_in = route[-1]
        v.moving = True

    def _apply(self, v: _Vehicle) -> None:
        """Give a pending route to SUMO.

        Called only once the vehicle is at a standstill, at least one step after its stop
        began: SUMO reports a stop as started while the vehicle still creeps towards it, and
        a route replaced before the vehicle halts drops that stop, so the vehicle would leave
        early (measured with libsumo 1.28; tests/agv_des/test_sumo_bridge.py).
        """
        route, waits, depart_at = v.pending
        t = self._traci
        vid = v.vid
        base = int(self._call(t.vehicle.getRouteIndex, vid))
        self._call(t.vehicle.setRoute, vid, route)
        for e, until in waits:
            # duration 0 and until: leave at ``until`` (without duration SUMO waits forever)
            self._call(t.vehicle.setStop, vid, e, pos=self._stop_pos(e), laneIndex=0,
                       duration=0.0, until=until)
        last = route[-1]
        self._call(t.vehicle.setStop, vid, last, pos=self._stop_pos(last), laneIndex=0,
                   duration=_PARK_S)
        v.route = route
        v.route_base = max(base, 0)
        v.depart_at = depart_at
        v.pending = None

    def _stop_pos(self, edge: str) -> float:
        return self._geom[edge][4] - STOP_BACKOFF_M

    def distance_m(self, agv: int) -> float:
        """SUMO's odometer of the AGV (m driven since insertion; 0 before it is inserted,
        where SUMO answers with its invalid-value sentinel)."""
        d = float(self._call(self._traci.vehicle.getDistance, self._vehicles[agv].vid))
        return d if d >= 0.0 else 0.0

    def moving_count(self) -> int:
        return sum(1 for v in self._vehicles.values() if v.moving)

    def position_m(self, agv: int) -> tuple[float, float]:
        """Centre of the AGV in workshop metres (x right, y down), from SUMO's state."""
        v = self._vehicles[agv]
        res = self._traci.vehicle.getSubscriptionResults(v.vid)
        return self._centre(v, res)

    # -- time -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._step * self.step_s

    def advance(self, t: float) -> list[int]:
        """Step SUMO up to simulated time ``t``; returns AGVs that reached their goal cell."""
        arrived: list[int] = []
        target = int(math.floor(t / self.step_s + 1e-9))
        tr = self._traci
        while self._step < target:
            now = self._step * self.step_s
            for v in self._vehicles.values():
                if (v.pending is not None and self._step > v.stopped_step
                        and tr.vehicle.getSpeed(v.vid) == 0.0):
                    self._apply(v)
                if v.depart_at is not None and v.depart_at <= now + 1e-9:
                    self._call(tr.vehicle.resume, v.vid)
                    v.depart_at = None
            if not any(v.moving for v in self._vehicles.values()):
                # nobody moves until the next departure: let SUMO run that stretch in one call
                self._step = target
                self._call(tr.simulationStep, self._step * self.step_s)
                break
            self._step += 1
            self._call(tr.simulationStep, self._step * self.step_s)
            self.steps_run += 1
            for vid in tr.simulation.getStopStartingVehiclesIDList():
                v = self._by_vid.get(vid)
                # the goal stop: on the last edge, with no planned wait left after it
                if (v is not None and v.moving and v.pending is None
                        and tr.vehicle.getRoadID(vid) == v.route[-1]
                        and len(tr.vehicle.getStops(vid, 2)) == 1):
                    v.moving = False
                    v.stopped_step = self._step
                    arrived.append(v.agv)
            self._check_safety(tr)
        return arrived

    def _check_safety(self, tr) -> None:
        n_tel = tr.simulation.getStartingTeleportNumber()
        if n_tel:
            self.teleports += n_tel
        if tr.simulation.getCollidingVehiclesNumber():
            pairs = {tuple(sorted((c.collider, c.victim))) for c in tr.simulation.getCollisions()}
            for a, b in sorted(pairs - self._colliding):
                self.collision_log.append((self.time, self._by_vid[a].agv, self._by_vid[b].agv))
            self.collisions += len(pairs - self._colliding)
            self._colliding = pairs
        elif self._colliding:
            self._colliding = set()
        if len(self._vehicles) < 2:
            return
        results = tr.vehicle.getAllSubscriptionResults()
        ids = [vid for vid in results if vid in self._by_vid]
        if len(ids) >= 2:
            pts = np.array([self._centre(self._by_vid[vid], results[vid]) for vid in ids])
            d = pts[:, None, :] - pts[None, :, :]
            dist = np.sqrt((d * d).sum(axis=2))
            np.fill_diagonal(dist, np.inf)
            k = int(dist.argmin())
            m = float(dist.flat[k])
            if m < self.min_separation_m:
                self.min_separation_m = m
                i, j = divmod(k, len(ids))
                self.min_separation_at = (self.time, self._by_vid[ids[i]].agv,
                                          self._by_vid[ids[j]].agv)

    def _centre(self, v: _Vehicle, res: dict) -> tuple[float, float]:
        tc = self._tc
        edge = res.get(tc.VAR_ROAD_ID, "")
        pos = float(res.get(tc.VAR_LANEPOSITION, 0.0)) - self.half_length
        idx = int(res.get(tc.VAR_ROUTE_INDEX, 0)) - v.route_base
        geom = self._geom.get(edge)
        if geom is None:  # on no known edge (cannot happen without internal lanes)
            geom = self._geom[v.edge_in]
            pos = geom[4] - self.half_length
        while pos < 0 and idx > 0 and idx - 1 < len(v.route):
            idx -= 1
            geom = self._geom[v.route[idx]]
            pos += geom[4]
        pos = max(pos, 0.0)
        ax, ay, ux, uy, _ = geom
        return (ax + ux * pos, ay + uy * pos)


def _sumo_binary(name: str) -> str:
    """Path of the ``sumo`` / ``sumo-gui`` binary from the eclipse-sumo package."""
    try:
        import sumo

        path = os.path.join(sumo.SUMO_HOME, "bin", name)
        if os.path.exists(path):
            return path
    except ImportError:
        pass
    found = shutil.which(name)
    if found:
        return found
    raise SimulationError(f"cannot find the '{name}' binary: install the eclipse-sumo package "
                          "(pip install eclipse-sumo)")
