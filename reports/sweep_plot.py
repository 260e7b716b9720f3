"""The sweep picture: throughput and lead time p95 against fleet size, with 95 % bands.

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

    Each series is ``{"label", "fleet": [n, ...], "chosen": n | None, "throughput_per_hour":
    {"mean", "low", "high"}, "lead_time_p95_s": {...}}``; the chosen fleet size is dashed.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    for i, s in enumerate(series):
        colour = f"C{i % 10}"
        for ax, (key, _) in zip(axes, PANELS):
            y = s[key]
            ax.plot(s["fleet"], y["mean"], "o-", color=colour, label=s["label"])
            ax.fill_between(s["fleet"], y["low"], y["high"], color=colour, alpha=0.2, linewidth=0)
            if s.get("chosen") is not None:
                ax.axvline(s["chosen"], color=colour, linestyle="--", linewidth=1)
    axes[0].set_title(title)
    for ax, (_, label) in zip(axes, PANELS):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("fleet size (AGVs)")
    axes[1].set_xticks(list(fleets))
    axes[0].legend(fontsize="small")
    path = os.fspath(path)
    tmp = f"{path}.{os.getpid()}.tmp"
    fig.savefig(tmp, format="png", dpi=110)
    os.replace(tmp, path)
    return path
