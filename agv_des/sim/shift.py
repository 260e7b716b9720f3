"""One simulated shift: SimPy drives the logic, SUMO moves the vehicles, on one clock.

``run_shift(scenario, ...) -> RunLog``:

1. the SUMO network of the scenario's map is built (cached) by :mod:`networks`;
2. SUMO starts through :mod:`agv_des.sumo`; every AGV is inserted at its depot;
3. SimPy processes: task arrivals, one process per AGV (:mod:`agv_des.sim.agv`), the
   dispatcher (:mod:`agv_des.sim.dispatch`), the SoC sampler, and the *stepper*, which
   advances SUMO one step (``sumo.step_s``) at a time while any AGV moves, turns SUMO's
   arrivals into SimPy events within that step, and sleeps while nothing moves (SUMO then
   catches up in one call when the next vehicle departs);
4. at the end of the shift every AGV's open state is closed, energy booked, and the log
   handed to :mod:`reports`.
"""

from __future__ import annotations

from typing import Callable

from agv_des.sim.stop import StopRequest
from agv_des.sim.world import World
from reports.log import RunLog

__all__ = ["run_shift"]


def run_shift(scenario, *, seed: int | None = None, hours: float | None = None,
              out_dir: str = "runs", planner: str | None = None, gui: bool = False,
              progress: Callable[[float, int], None] | None = None,
              stop: StopRequest | None = None) -> RunLog:
    """Simulate one shift of ``scenario`` with SimPy and SUMO; returns its log.

    Parameters
    ----------
    scenario : Scenario
        From :func:`agv_des.load_scenario`.
    seed : int, optional
        The run's seed (default: the scenario's); the task stream depends only on it.
    hours : float, optional
        Shift length in hours (default: ``scenario.shift.hours``).
    out_dir : str
        Folder of the run's SUMO network (``out_dir/net``, cached by content).
    planner : str, optional
        A fleet planner of :data:`planner.registry.FLEET_PLANNERS` (default: the scenario's).
    gui : bool
        Watch the run in sumo-gui (needs a display).
    progress : callable ``(simulated_s, tasks_done)``, optional
        Called every simulated minute.
    stop : StopRequest, optional
        A signal handler's flag; the run stops at the next event when it is set.

    Returns
    -------
    reports.RunLog
        Tasks, state spans, charging sessions, conflicts, per-vehicle records and the safety
        figures. A run stopped early (signal, SUMO failure, watchdog) has ``complete`` False
        and the reason in ``reason``; :func:`reports.write_report` writes the report files.

    Raises
    ------
    SimulationError
        The run could not start (e.g. an 8-connected layout).

    Examples
    --------
    >>> import tempfile
    >>> from agv_des import load_scenario
    >>> s = load_scenario("scenarios/paper_avoidance.toml")
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     log = run_shift(s, hours=0.05, out_dir=tmp)
    >>> log.complete, log.collisions, log.fleet_size
    (True, 0, 2)
    >>> sum(t.delivered_s is not None for t in log.tasks) > 0
    True
    """
    world = World(scenario, seed=scenario.seed if seed is None else seed,
                  hours=scenario.shift.hours if hours is None else hours, out_dir=out_dir,
                  planner=planner, gui=gui, progress=progress, stop=stop)
    try:
        return world.run()
    finally:
        world.close()
