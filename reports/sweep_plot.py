"""The sweep picture: throughput and lead time p95 against fleet size, with their spread.

Where a point has a 95 % interval (3 seeds or more) it is a shaded band; where it has not
(fewer seeds, or an interval that would leave what the quantity can be) the seeds' min-max
is drawn as an error bar, and the legend says so. Overloaded fleet sizes have hollow markers.

Takes plain data (the sweep prepares it), so this package imports nothing of the simulator.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

__all__ = ["plot_sweep"]

#: (series key, y-axis label) of the two panels
PANELS = (("throughput_per_hour", "throughput (tasks/h)"), ("lead_time_p95_s", "lead time p95 (s)"))


def plot_sweep(series: Sequence[Mapping], path: str | os.PathLike[str], *, title: str,
               fleets: Sequence[int]) -> str:
    """Draw ``series`` into the PNG at ``path``; returns the path.

    Each series is ``{"label", "fleet": [n, ...], "chosen": n | None, "stable": [True |
    False | None, ...], "throughput_per_hour": {"mean", "low", "high", "band"},
    "lead_time_p95_s": {...}}`` with ``band`` per point ``"ci95"`` or ``"min-max"`` (``stable``
    and ``band`` optional: all stable, all intervals); the chosen fleet size is dashed.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    import numpy as np

    any_minmax = any_over = False
    for i, s in enumerate(series):
        colour = f"C{i % 10}"
        x = np.asarray(s["fleet"], dtype=float)
        stable = list(s.get("stable") or [True] * len(x))
        over = np.array([v is False for v in stable])
        any_over |= bool(over.any())
        for ax, (key, _) in zip(axes, PANELS):
            y = s[key]
            mean = np.asarray(y["mean"], dtype=float)
            low, high = np.asarray(y["low"], dtype=float), np.asarray(y["high"], dtype=float)
            band = list(y.get("band") or ["ci95"] * len(x))
            ci = np.array([b == "ci95" for b in band])
            ax.plot(x, mean, "-", color=colour, label=s["label"])
            ax.plot(x[~over], mean[~over], "o", color=colour)
            ax.plot(x[over], mean[over], "o", color=colour, markerfacecolor="white")
            if ci.any():  # the interval as a band, only where there is one
                ax.fill_between(x, np.where(ci, low, np.nan), np.where(ci, high, np.nan),
                                color=colour, alpha=0.2, linewidth=0)
            mm = ~ci & np.isfinite(low) & np.isfinite(high)
            if mm.any():
                any_minmax = True
                ax.errorbar(x[mm], mean[mm], yerr=[mean[mm] - low[mm], high[mm] - mean[mm]],
                            fmt="none", ecolor=colour, elinewidth=1, capsize=4)
            if s.get("chosen") is not None:
                ax.axvline(s["chosen"], color=colour, linestyle="--", linewidth=1)
    axes[0].set_title(title)
    for ax, (_, label) in zip(axes, PANELS):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("fleet size (AGVs)")
    axes[1].set_xticks(list(fleets))
    from matplotlib.lines import Line2D

    handles, _ = axes[0].get_legend_handles_labels()
    if any_minmax:
        handles.append(Line2D([], [], color="0.4", marker="|", markersize=10, linestyle="none",
                              label="bars: min-max of the seeds (no interval)"))
    if any_over:
        handles.append(Line2D([], [], color="0.4", marker="o", markerfacecolor="white",
                              linestyle="none", label="overloaded"))
    axes[0].legend(handles=handles, fontsize="small")
    path = os.fspath(path)
    tmp = f"{path}.{os.getpid()}.tmp"
    fig.savefig(tmp, format="png", dpi=110)
    os.replace(tmp, path)
    return path
