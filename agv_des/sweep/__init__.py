"""Fleet-size sweeps: every (fleet size, parameter values, seed) run of a scenario, in parallel.

Rooms: :mod:`~agv_des.sweep.plan` (command-line values, the plan of runs),
:mod:`~agv_des.sweep.runners` (one run per process, locally or on Dask, through the public
:func:`agv_des.sim.run_shift`), :mod:`~agv_des.sweep.store` (the output folder, resume,
summary) and :mod:`~agv_des.sweep.stats` (intervals, recommendation). The picture is
:func:`reports.sweep_plot.plot_sweep`.
"""

from agv_des.sweep.plan import (MAX_FLEET, MAX_FLEET_SIZES, MAX_RUNS, MAX_SEEDS, SOC_RULE,
                                RunSpec, SweepPlan, cycled_soc, default_workers, parse_fleet,
                                parse_param_values, plan_sweep)
from agv_des.sweep.runners import (RunResult, RunTask, default_run_timeout_s, execute_run,
                                   write_run_report)
from agv_des.sweep.stats import (LARGEST_WARNING, METRICS, RULE, STABILITY_RULE, Recommendation,
                                 backlog, mean_ci, recommend, rule_text, spread, stability,
                                 summarize, t_quantile)
from agv_des.sweep.store import SWEEP_WALL_COLUMNS, Sweep
from agv_des.version import package_version

__all__ = [
    "LARGEST_WARNING", "MAX_FLEET", "MAX_FLEET_SIZES", "MAX_RUNS", "MAX_SEEDS", "SOC_RULE",
    "STABILITY_RULE", "backlog", "cycled_soc", "default_run_timeout_s", "spread", "stability",
    "METRICS", "RULE", "SWEEP_WALL_COLUMNS", "Recommendation", "RunResult", "RunSpec", "RunTask",
    "Sweep", "SweepPlan", "default_workers", "execute_run", "mean_ci", "package_version",
    "parse_fleet", "parse_param_values", "plan_sweep", "recommend", "rule_text", "summarize",
    "t_quantile", "write_run_report",
]
