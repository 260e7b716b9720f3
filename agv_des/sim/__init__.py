"""The simulation of one shift: SimPy processes on one clock with SUMO.

Rooms: :mod:`~agv_des.sim.shift` (:func:`run_shift`, the public run function),
:mod:`~agv_des.sim.world` (what the processes share, arrivals, stepper, sampler, watchdog),
:mod:`~agv_des.sim.services` (the narrow interfaces an AGV and the dispatcher see),
:mod:`~agv_des.sim.agv` (one AGV process), :mod:`~agv_des.sim.dispatch` (which AGV serves
which task), :mod:`~agv_des.sim.traffic` (route requests, prioritized planning, deadlocks),
:mod:`~agv_des.sim.battery` (energy and CC/CV charging), :mod:`~agv_des.sim.arrivals` (the
task stream) and :mod:`~agv_des.sim.stop` (stop requests).
"""

from agv_des.sim.arrivals import task_stream
from agv_des.sim.shift import run_shift
from agv_des.sim.stop import StopRequest
from agv_des.sim.world import WATCHDOG_S, World

__all__ = ["StopRequest", "WATCHDOG_S", "World", "run_shift", "task_stream"]
