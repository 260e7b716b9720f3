"""The pictures of one run, as PNG files: routes on the map, SoC traces, time per state,
hourly throughput, congestion.

matplotlib is imported on first use, and only its object-oriented core (``Figure`` and the
Agg canvas): no pyplot, no global figure registry, no backend switch for the caller. Each
picture is one small figure with few artists (one line per AGV for all its routes, images for
grids), rendered once and written atomically.

**Fixed parts drawn ahead.** What a picture shows that does not depend on the shift's data
(the map, its axes and ticks, the sites, the title, the legend's place) is its *layout*:
:func:`prepare` builds a layout and renders it, and the picture later only adds the data and
draws the layers at and above the data's lowest z-order over that rendered background
(``restore_region``), in the z-order matplotlib would use; fixed artists above the data are
kept out of the background and drawn again on top, so the layering is that of one full draw.
The warm plotting workers (:mod:`reports.workers`) prepare the layouts of a run while it
runs; a picture whose layout was not prepared (or differs: another title after an
interrupted run) builds it on the spot, so the files do not depend on who prepared what.
``hourly.png`` has no fixed part worth it (both its y axes follow the data).
"""

from __future__ import annotations

import io
import os
import pickle
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from reports.files import write_bytes_atomic
from reports.spline import spline_pieces
from reports.states import CATEGORIES

__all__ = ["DPI", "routes_png", "soc_png", "states_png", "hourly_png", "congestion_png",
           "warm_up", "prepare", "forget", "routes_layout", "congestion_layout", "soc_layout",
           "states_layout"]

DPI = 100
# two font sizes only: matplotlib looks a font up (scoring every installed font) once per
# distinct size and weight
SMALL, LABEL = 7, 8
Cell = tuple[int, int]

#: colours of the state categories (stacked bars), fixed so every report reads the same
CATEGORY_COLOURS = {
    "travel_loaded": "#1f77b4", "travel_empty": "#aec7e8", "loading": "#2ca02c",
    "unloading": "#98df8a", "waiting_traffic": "#d62728", "waiting_queue": "#f7b6d2", "stranded": "#000000", "waiting_station": "#ff9896",
    "to_charger": "#c5b0d5", "waiting_charger": "#ff7f0e", "charging": "#9467bd",
    "idle": "#c7c7c7", "broken": "#000000", "idle_charging": "#dbdb8d",
}


def _figure(w_in: float, h_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str) -> str:
    """Draw the whole figure and write it (what ``print_png`` does)."""
    fig.canvas.draw()
    return _write_png(np.asarray(fig.canvas.buffer_rgba()), path)


@dataclass
class _Layout:
    """A figure whose fixed parts are rendered: ``background`` holds every artist below
    each axes' data layer; ``redraw`` the fixed artists at or above it, drawn again over
    the data; ``fixed`` the ids of what the layout had (anything else was added since)."""

    fig: Any
    axes: dict  # name -> Axes
    layers: list  # (Axes, lowest z-order of its data)
    background: Any = None
    redraw: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)


#: rendered layouts, by :func:`_key` (each used once)
_PREPARED: dict[bytes, _Layout] = {}
#: how many pictures found their layout prepared (the workers report it)
prepared_used = 0
_PREPARED_KINDS: set[str] = set()


def _key(kind: str, layout: Mapping[str, Any]) -> bytes:
    return pickle.dumps((kind, sorted(layout.items(), key=lambda kv: kv[0])), protocol=4)


def _render(lay: _Layout) -> _Layout:
    """Render ``lay``'s background. Drawn once in full first: matplotlib caches the text
    layouts per renderer, so the fixed labels drawn again later cost less."""
    canvas = lay.fig.canvas
    canvas.draw()
    for ax, zmin in lay.layers:
        lay.redraw[ax] = [a for a in ax.get_children()
                          if a is not ax.patch and a.get_visible() and a.get_zorder() >= zmin]
        for a in lay.redraw[ax]:
            a.set_visible(False)
    canvas.draw()
    lay.background = canvas.copy_from_bbox(lay.fig.bbox)
    for ax, _ in lay.layers:
        for a in lay.redraw[ax]:
            a.set_visible(True)
        lay.fixed[ax] = {id(a) for a in ax.get_children()}
    return lay


def _layout(kind: str, layout: Mapping[str, Any]) -> _Layout:
    """The layout ``kind`` with these fixed inputs: the rendered one if prepared, else built
    now and left unrendered (one full draw at the end is then cheapest)."""
    global prepared_used
    lay = _PREPARED.pop(_key(kind, layout), None)
    if lay is None:
        return _BUILDERS[kind](**layout)
    prepared_used += 1
    return lay


def prepare(kind: str, layout: Mapping[str, Any]) -> None:
    """Build and render a layout now (``kind``: a picture function's name; ``layout``: what
    its ``*_layout`` function returns) so that the picture with the same fixed inputs only
    draws its data."""
    _PREPARED[_key(kind, layout)] = _render(_BUILDERS[kind](**layout))
    _PREPARED_KINDS.add(kind)


def forget() -> None:
    """Drop the prepared layouts not used (the report they were for is written)."""
    _PREPARED.clear()


def _finish(lay: _Layout, path: str, *, new_axes: Sequence = ()) -> str:
    """Draw the data and the layers above it over the background (a full draw when the
    layout was not rendered ahead: the same pixels, see the tests); write the PNG."""
    if lay.background is None:
        return _save(lay.fig, path)
    canvas = lay.fig.canvas
    canvas.restore_region(lay.background)
    renderer = canvas.get_renderer()
    for ax, _ in lay.layers:
        again = {id(a) for a in lay.redraw[ax]}
        fixed = lay.fixed[ax]
        for a in sorted(ax.get_children(), key=lambda a: a.get_zorder()):  # as Axes.draw
            if (id(a) in again or id(a) not in fixed) and a.get_visible():
                a.draw(renderer)
    for ax in new_axes:
        ax.draw(renderer)
    return _write_png(np.asarray(canvas.buffer_rgba()), path)


def _write_png(rgba: np.ndarray, path: str) -> str:
    from matplotlib.image import imsave

    buf = io.BytesIO()
    # no "Software" stamp: the same log gives the same bytes whatever matplotlib wrote them;
    # compress_level 3 instead of Pillow's 6: a quarter less encoding time, files ~10 % larger
    imsave(buf, rgba, format="png", metadata={"Software": None},
           pil_kwargs={"compress_level": 3})
    return write_bytes_atomic(path, buf.getvalue())


def _title(ax, text: str) -> None:
    # an explicit y turns off matplotlib's automatic title placement, which measures every
    # tick label of the axes at draw time (a tenth of the rendering time of a plot)
    ax.set_title(text, fontsize=LABEL, y=1.0, pad=4)


def _ticks(axis, n: int = 5) -> None:
    """At most ``n`` ticks on round values: each tick is a few artists to build and draw."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(nbins=n - 1, steps=[1, 2, 5, 10], integer=True,
                                       min_n_ticks=2))


def _bars(x0, x1, y0, y1, *, color, label: str):
    """Rectangles ``[x0, x1] x [y0, y1]`` as one collection: one artist however many bars
    (``bar``/``barh`` make a patch per bar, each a costly artist)."""
    from matplotlib.collections import PolyCollection

    x0, x1, y0, y1 = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x0, x1, y0, y1)))
    verts = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1),
                      np.stack([x0, y1], 1)], axis=1)
    return PolyCollection(verts, facecolors=color, edgecolors="none", linewidths=0, label=label)


#: line styles cycled with the ten qualitative colours, so 40 AGVs keep distinct lines
LINE_STYLES = ("-", "--", ":", "-.")


def agv_styles(agvs: Sequence[int]) -> dict[int, tuple[tuple, str]]:
    """AGV -> (colour, line style): the ten ``tab10`` colours, then again with the next line
    style (``tab20``'s light/dark pairs are too alike for neighbouring lines)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {a: (cmap(i % 10), LINE_STYLES[(i // 10) % len(LINE_STYLES)])
            for i, a in enumerate(agvs)}


def agv_colours(agvs: Sequence[int]) -> dict[int, tuple]:
    return {a: c for a, (c, _) in agv_styles(agvs).items()}


def _legend(ax, n: int, **kw) -> None:
    if not ax.get_legend_handles_labels()[0]:  # nothing drawn (e.g. a run with no route)
        return
    ax.legend(fontsize=SMALL, ncol=1 if n <= 12 else 2, frameon=False, handlelength=1.2,
              borderaxespad=0.2, **kw)


OBSTACLE_RGBA = (0.64, 0.64, 0.64, 1.0)


def _map_rgba(blocked: np.ndarray) -> np.ndarray:
    """The map as an RGBA image: obstacles grey, free cells white."""
    img = np.ones(blocked.shape + (4,))
    img[blocked] = OBSTACLE_RGBA
    return img


def _map_axes(image: np.ndarray, title: str, *, legend_room: float):
    """A figure sized to the map, showing ``image`` (RGBA, indexed [y, x]) cell by cell."""
    h, w = image.shape[:2]
    scale = 5.5 / max(h, w)
    fig = _figure(w * scale + legend_room + 0.6, h * scale + 0.7)
    fw, fh = fig.get_size_inches()
    ax = fig.add_axes((0.45 / fw, 0.35 / fh, w * scale / fw, h * scale / fh))
    # one image with the colours already applied: a single resampling pass when drawn
    ax.imshow(image, interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    _ticks(ax.xaxis)
    _ticks(ax.yaxis)
    _title(ax, title)
    ax.tick_params(labelsize=SMALL)
    return fig, ax


def _sites(ax, stations: Mapping[str, Cell], chargers: Mapping[str, Sequence[Cell]],
           depots: Mapping[str, Cell], *, size: float = 1.0, names: bool = True,
           clip: bool = True) -> None:
    """The sites as markers (``size`` scales them), named unless ``names`` is false
    (``clip``: names cut at the axes' edge)."""
    label = dict(fontsize=SMALL, ha="left", va="bottom", clip_on=clip)
    if stations:
        xy = np.array(list(stations.values()), dtype=float)
        ax.scatter(xy[:, 0], xy[:, 1], marker="s", s=30 * size, facecolor="white",
                   edgecolor="black", linewidth=0.8 * size, zorder=4)
        for name, (x, y) in stations.items() if names else ():
            ax.text(x + 0.45, y - 0.45, name, fontweight="bold", zorder=5, **label)
    pts = [(name, c) for name, cells in chargers.items() for c in cells]
    if pts:
        xy = np.array([c for _, c in pts], dtype=float)
        ax.scatter(xy[:, 0], xy[:, 1], marker="^", s=30 * size, color="#2ca02c",
                   edgecolor="black", linewidth=0.5 * size, zorder=4)
        for name, cells in chargers.items() if names else ():
            if len(cells):
                ax.text(cells[0][0] + 0.45, cells[0][1] - 0.45, name, color="#1a6b1a",
                        fontweight="bold", zorder=5, **label)
    if depots:
        xy = np.array(list(depots.values()), dtype=float)
        ax.scatter(xy[:, 0], xy[:, 1], marker="o", s=12 * size, facecolor="#6baed6",
                   edgecolor="black", linewidth=0.4 * size, zorder=4)
        if names and len(depots) <= 12:
            for name, (x, y) in depots.items():
                ax.text(x + 0.35, y + 0.35, name, color="#08519c", va="top", ha="left",
                        fontsize=SMALL, clip_on=clip, zorder=5)


def _legend_room(n: int) -> float:
    return 1.1 if n <= 12 else 1.8


def _map_sites(blocked, stations, chargers) -> dict:
    """The map and sites as layout inputs: plain, comparable values."""
    return dict(blocked=np.asarray(blocked, dtype=bool), stations=dict(stations),
                chargers={k: tuple(map(tuple, v)) for k, v in chargers.items()})


#: the overview map shows at most this many AGVs (side by side in each aisle); more get a
#: small map each
OVERVIEW_AGVS = 6
#: smallest gap between two AGVs' lines in one aisle of the overview (pixels)
LANE_PX = 2.5


def _cell_px(blocked: np.ndarray) -> float:
    return 5.5 / max(blocked.shape) * DPI  # as _map_axes sizes the map


def _overview(blocked: np.ndarray, agvs: int) -> bool:
    """One map for all (few enough AGVs, and their lanes fit into a cell) or a map each."""
    return agvs <= OVERVIEW_AGVS and max(agvs - 1, 1) * LANE_PX <= 0.6 * _cell_px(blocked)


def routes_layout(blocked: np.ndarray, *, stations: Mapping[str, Cell],
                  chargers: Mapping[str, Sequence[Cell]], depots: Mapping[str, Cell],
                  title: str, agvs: Sequence[int]) -> dict:
    """The fixed inputs of :func:`routes_png` (``agvs``: the AGVs shown, in order)."""
    agvs = tuple(int(a) for a in agvs)
    panels = None if _overview(np.asarray(blocked), len(agvs)) else tuple(f"AGV {a}" for a in agvs)
    return dict(_map_sites(blocked, stations, chargers), depots=dict(depots), title=title,
                legend_room=_legend_room(len(agvs)), panels=panels)


def _routes_build(blocked, stations, chargers, depots, title, legend_room, panels) -> _Layout:
    if panels is not None:
        return _panels_build(blocked, stations, chargers, depots, title, panels)
    fig, ax = _map_axes(_map_rgba(blocked), title, legend_room=legend_room)
    _sites(ax, stations, chargers, depots)
    return _Layout(fig, {"map": ax}, [(ax, ROUTE_Z)])


PANEL_W_IN = 12.0  # small multiples: the figure's width (the page shows it at 1:1)


def _panels_build(blocked, stations, chargers, depots, title, panels) -> _Layout:
    """The map once with the sites named, then a small map per AGV (its routes only)."""
    h, w = blocked.shape
    total = len(panels) + 1
    cols = min(total, 4 if total <= 8 else 5 if total <= 20 else 6 if total <= 36 else 8)
    rows = -(-total // cols)
    gap, head, top = 0.12, 0.2, 0.35  # inches: between panels, a panel's title, the title
    pw = (PANEL_W_IN - 0.2 - gap * (cols - 1)) / cols
    ph = pw * h / w
    fig = _figure(PANEL_W_IN, top + rows * (ph + head) + 0.1)
    fw, fh = fig.get_size_inches()
    fig.text(0.5, 1 - 0.22 / fh, title, ha="center", va="baseline", fontsize=LABEL)
    image = _map_rgba(blocked)
    size = min(1.0, pw / 5.5 * max(h, w) / 30)  # markers as on a 30-cell overview map
    axes, layers = {}, []
    for k, name in enumerate(("sites",) + tuple(panels)):
        r, c = divmod(k, cols)
        ax = fig.add_axes((0.1 / fw + c * (pw + gap) / fw,
                           1 - (top + (r + 1) * (ph + head) - 0.02) / fh, pw / fw, ph / fh))
        ax.imshow(image, interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title("sites" if k == 0 else name, fontsize=SMALL, y=1.0, pad=2)
        _sites(ax, stations, chargers, depots, size=max(size, 0.35), names=k == 0, clip=False)
        axes[name] = ax
        if k:
            layers.append((ax, ROUTE_Z))
    return _Layout(fig, axes, layers)


ROUTE_Z = 3  # routes above the map and the axes, below the sites (4, 5)


def routes_png(path: str, routes: Mapping[int, Sequence[Sequence[Cell]]], blocked: np.ndarray, *,
               stations: Mapping[str, Cell], chargers: Mapping[str, Sequence[Cell]],
               depots: Mapping[str, Cell], title: str,
               agvs: Sequence[int] | None = None) -> str:
    """Every AGV's routes, B-spline smoothed (:mod:`reports.spline`), each distinct path
    drawn once, on the map with the sites labelled (the paper's Figure 3).

    Up to :data:`OVERVIEW_AGVS` AGVs share one map, each in its colour and moved a little
    across the aisle so that AGVs on the same aisle show side by side; more AGVs get a
    small map each, after one with the sites named. ``agvs``: the AGVs to show (default:
    those with routes)."""
    agvs = sorted(set(routes) | set(agvs or ()))
    lay = _layout("routes_png", routes_layout(blocked, stations=stations, chargers=chargers,
                                              depots=depots, title=title, agvs=agvs))
    styles = agv_styles(agvs)
    panels = "map" not in lay.axes
    lane = min(0.18, 0.6 / max(len(agvs) - 1, 1))
    for i, agv in enumerate(agvs):
        # each distinct piece of the smoothed curves once: a few thousand short pieces
        # instead of every route's full curve (8 h of routes revisit the same aisles)
        xy = spline_pieces(routes.get(agv, ()), samples=3)
        if not len(xy):
            continue
        colour = styles[agv][0]
        if panels:
            lay.axes[f"AGV {agv}"].plot(xy[:, 0], xy[:, 1], color=colour, lw=0.9,
                                        solid_capstyle="round", zorder=ROUTE_Z)
            continue
        # one shift along both axes moves a horizontal aisle's line down and a vertical
        # one's to the right: each AGV gets its own lane
        d = (i - (len(agvs) - 1) / 2) * lane
        lay.axes["map"].plot(xy[:, 0] + d, xy[:, 1] + d, color=colour, lw=1.0,
                             label=f"AGV {agv}", solid_capstyle="round", zorder=ROUTE_Z)
    if agvs and not panels:
        _legend(lay.axes["map"], len(agvs), loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _finish(lay, path)


def congestion_layout(blocked: np.ndarray, *, stations: Mapping[str, Cell],
                      chargers: Mapping[str, Sequence[Cell]], depots: Mapping[str, Cell],
                      title: str) -> dict:
    """The fixed inputs of :func:`congestion_png` (depots are not drawn on it)."""
    return dict(_map_sites(blocked, stations, chargers), title=title)


HEAT_Z = 0.5  # the heat image over the map image (0), below the axes (1.5) and sites


def _congestion_build(blocked, stations, chargers, title) -> _Layout:
    fig, ax = _map_axes(_map_rgba(blocked), title, legend_room=1.0)
    _sites(ax, stations, chargers, {})
    return _Layout(fig, {"map": ax}, [(ax, HEAT_Z)])


def congestion_png(path: str, visits: Mapping[Cell, int], blocked: np.ndarray, *,
                   stations: Mapping[str, Cell], chargers: Mapping[str, Sequence[Cell]],
                   depots: Mapping[str, Cell], title: str) -> str:
    """Route steps per cell on a log colour scale; cells never used are left blank."""
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import FuncFormatter

    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable

    lay = _layout("congestion_png", congestion_layout(blocked, stations=stations,
                                                      chargers=chargers, depots=depots,
                                                      title=title))
    ax, fig = lay.axes["map"], lay.fig
    h, w = blocked.shape
    grid = np.zeros((h, w))
    for (x, y), n in visits.items():
        if 0 <= y < h and 0 <= x < w and n > 0:
            grid[y, x] = n
    used = grid > 0
    new_axes = []
    if used.any():
        norm = LogNorm(vmin=1, vmax=max(grid.max(), 2))
        cmap = colormaps["inferno_r"]
        heat = np.zeros((h, w, 4))  # transparent where unused: the map shows through
        heat[used] = cmap(norm(grid[used]))
        ax.imshow(heat, interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5),
                  zorder=HEAT_Z)
        ax.set_xlim(-0.5, w - 0.5)  # imshow would reset them
        ax.set_ylim(h - 0.5, -0.5)
        pos = ax.get_position()
        cax = fig.add_axes((pos.x1 + 0.02, pos.y0, 0.025, pos.height))
        cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax)
        cb.set_label("route steps per cell", fontsize=SMALL)
        cb.minorticks_off()
        # plain numbers: the default 10^k labels would build the mathtext parser (0.1 s)
        cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        cb.ax.tick_params(labelsize=SMALL)
        new_axes.append(cax)
    return _finish(lay, path, new_axes=new_axes)


def soc_layout(*, title: str, agvs: int, hours: float,
               thresholds: Sequence[tuple[float, str]] = ()) -> dict:
    """The fixed inputs of :func:`soc_png` (``thresholds``: (SoC %, label) lines)."""
    return dict(title=title, wide=agvs <= 12, hours=float(hours),
                thresholds=tuple((float(v), str(t)) for v, t in thresholds))


THRESHOLD_Z = 1.8  # the charging thresholds: over the grid, under the SoC lines (2)


def _soc_build(title, wide, hours, thresholds) -> _Layout:
    fig = _figure(7.0, 3.6)
    ax = fig.add_axes((0.08, 0.13, 0.74 if wide else 0.64, 0.78))
    ax.set_xlim(0, max(hours, 1e-6))
    ax.set_ylim(0, 100)
    ax.set_yticks([0, 25, 50, 75, 100])
    _ticks(ax.xaxis, n=9)
    ax.set_xlabel("time (h)", fontsize=LABEL)
    ax.set_ylabel("state of charge (%)", fontsize=LABEL)
    _title(ax, title)
    ax.tick_params(labelsize=SMALL)
    ax.grid(alpha=0.3, lw=0.5)
    for value, text in thresholds:
        ax.axhline(value, color="#555555", lw=0.9, ls=(0, (4, 3)), zorder=THRESHOLD_Z)
        # the label over the SoC lines (redrawn on top of them, see _Layout), on a light box
        ax.text(0.005, value + 1.0, f"{text} {value:g} %", transform=ax.get_yaxis_transform(),
                fontsize=SMALL, color="#333333", ha="left", va="bottom", zorder=2.5,
                bbox=dict(facecolor="white", alpha=0.8, edgecolor="none", pad=1.0))
    return _Layout(fig, {"soc": ax}, [(ax, 2)])  # lines: z-order 2


def soc_thresholds(charge_below_pct: float | None, resume_above_pct: float | None,
                   idle_charge_below_pct: float | None = None) -> tuple[tuple[float, str], ...]:
    """The charging thresholds given, as :func:`soc_layout` draws them."""
    return tuple((float(v), t) for v, t in ((charge_below_pct, "charge below"),
                                            (resume_above_pct, "resume above"),
                                            (idle_charge_below_pct, "charge idle below"))
                 if v is not None)


def soc_png(path: str, series: Mapping[int, np.ndarray], *, title: str,
            hours: float | None = None, charge_below_pct: float | None = None,
            resume_above_pct: float | None = None,
            idle_charge_below_pct: float | None = None) -> str:
    """SoC over the shift (``hours``: its length, the x range; default: the last sample),
    one line per AGV; the charging thresholds as dashed grey lines when given."""
    agvs = sorted(series)
    if hours is None:
        hours = max((float(a[-1, 0]) for a in series.values() if len(a)), default=0.0) / 3600.0
    lay = _layout("soc_png", soc_layout(title=title, agvs=len(agvs), hours=hours,
                                        thresholds=soc_thresholds(charge_below_pct,
                                                                  resume_above_pct,
                                                                  idle_charge_below_pct)))
    ax = lay.axes["soc"]
    styles = agv_styles(agvs)
    for agv in agvs:
        arr = series[agv]
        if len(arr):
            colour, style = styles[agv]
            ax.plot(arr[:, 0] / 3600.0, arr[:, 1], color=colour, ls=style, lw=1.0,
                    label=f"AGV {agv}")
    if agvs:
        _legend(ax, len(agvs), loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _finish(lay, path)


def states_layout(agvs: Sequence[int], *, title: str) -> dict:
    """The fixed inputs of :func:`states_png`: the AGVs (in row order), the title."""
    return dict(names=tuple(f"AGV {a}" for a in agvs), title=title)


def _states_build(names, title) -> _Layout:
    n = len(names)
    fig = _figure(7.0, min(1.2 + 0.22 * n, 7.0))
    fw, fh = fig.get_size_inches()
    ax = fig.add_axes((0.1, 0.5 / fh, 0.6, 1 - 0.85 / fh))
    ax.set_yticks(np.arange(n), list(names))
    ax.set_ylim(max(n, 1) - 0.5, -0.5)
    ax.set_xlim(0, 100)
    ax.set_xticks([0, 25, 50, 75, 100])
    ax.set_xlabel("share of the shift (%)", fontsize=LABEL)
    _title(ax, title)
    ax.tick_params(labelsize=SMALL)
    return _Layout(fig, {"states": ax}, [(ax, 1)])  # bars: z-order 1, below the axes


#: narrowest drawn state segment (% of the shift): a state an AGV spent a few seconds in
#: still shows; the width comes off the AGV's widest segment, so a bar stays 100 % long
MIN_SEGMENT_PCT = 0.6


def _visible_widths(shares: np.ndarray) -> np.ndarray:
    """``shares`` (AGVs x categories, %) with every non-zero share at least
    :data:`MIN_SEGMENT_PCT` wide, the difference taken from each row's widest."""
    widths = np.where(shares > 0, np.maximum(shares, MIN_SEGMENT_PCT), 0.0)
    extra = widths.sum(axis=1) - shares.sum(axis=1)
    if len(widths):
        widest = np.argmax(widths, axis=1)
        widths[np.arange(len(widths)), widest] -= extra
    return widths


def states_png(path: str, vehicles: Sequence[Mapping[str, object]], *, title: str) -> str:
    """Per AGV, the share of the shift in each state category, as stacked bars; the legend
    gives the fleet's share of each. A state under :data:`MIN_SEGMENT_PCT` is drawn that
    wide (taken from the widest state of the bar), so a few seconds still show."""
    lay = _layout("states_png", states_layout([v["agv"] for v in vehicles],  # type: ignore[misc]
                                              title=title))
    ax = lay.axes["states"]
    n = len(vehicles)
    y = np.arange(n)
    shares = np.array([[float(v[f"{c}_pct"]) for c in CATEGORIES]  # type: ignore[arg-type]
                       for v in vehicles]).reshape(n, len(CATEGORIES))
    widths = _visible_widths(shares)
    fleet = shares.mean(axis=0) if n else np.zeros(len(CATEGORIES))
    left = np.zeros(n)
    for j, c in enumerate(CATEGORIES):
        vals = widths[:, j]
        if vals.any():
            ax.add_collection(_bars(left, left + vals, y - 0.4, y + 0.4, color=CATEGORY_COLOURS[c],
                                    label=f"{c.replace('_', ' ')} {fleet[j]:.1f} %"),
                              autolim=False)
            left += vals
    if left.any():
        ax.legend(fontsize=SMALL, frameon=False, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  title="fleet share", title_fontsize=SMALL, alignment="left")
    return _finish(lay, path)


def hourly_png(path: str, hourly: Sequence[Mapping[str, object]], *, title: str) -> str:
    """Tasks completed per hour (bars), the tasks open at each hour's end (the backlog, on
    the same axis: tasks) and that hour's lead time p50 and p95 (lines)."""
    from matplotlib.ticker import MaxNLocator

    fig = _figure(7.0, 3.6)
    ax = fig.add_axes((0.08, 0.23, 0.78, 0.68))
    x = np.array([int(r["hour"]) for r in hourly])  # type: ignore[call-overload]
    done = np.array([int(r["tasks_completed"]) for r in hourly])  # type: ignore[call-overload]
    ax.add_collection(_bars(x - 0.4, x + 0.4, np.zeros(len(x)), done, color="#1f77b4",
                            label="tasks completed"), autolim=False)
    backlog = np.array([int(r["open_at_end"]) for r in hourly])  # type: ignore[call-overload]
    ax.plot(x, backlog, ":", color="black", marker="s", ms=3, lw=1.0,
            label="open at the hour's end")
    ax.set_xlim(-0.6, max(len(x), 1) - 0.4)
    ax.set_ylim(0, max(int(done.max(initial=0)), int(backlog.max(initial=0)), 1) * 1.1)
    ax.set_xlabel("hour of the shift", fontsize=LABEL)
    ax.set_ylabel("tasks", fontsize=LABEL)
    if len(x) <= 12:
        ax.set_xticks(x)
    else:
        _ticks(ax.xaxis, n=9)
    _ticks(ax.yaxis)
    ax.tick_params(labelsize=SMALL)
    _title(ax, title)
    ax2 = ax.twinx()
    top = 0.0
    for q, style in (("p50", "-"), ("p95", "--")):
        v = np.array([float(r[f"lead_time_{q}_s"]) if r[f"lead_time_{q}_s"] is not None
                      else np.nan for r in hourly]) / 60.0
        top = max(top, float(np.nanmax(v, initial=0.0)) if len(v) else 0.0)
        ax2.plot(x, v, style, color="#d62728", marker="o", ms=3, lw=1.2, label=f"lead time {q}")
    ax2.set_ylabel("lead time (min)", fontsize=LABEL, color="#d62728")
    ax2.set_ylim(0, max(top, 1.0) * 1.15)
    # four to six round values, fractions of a minute allowed: a short range keeps its ticks
    ax2.yaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10], min_n_ticks=4))
    ax2.tick_params(labelsize=SMALL)
    handles = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    # under the axis label, out of the bars' and lines' way
    ax2.legend(handles=handles, fontsize=SMALL, frameon=False, loc="upper center", ncol=4,
               bbox_to_anchor=(0.5, -0.15), borderaxespad=0.0)
    return _save(fig, path)


_BUILDERS: dict[str, Callable[..., _Layout]] = {
    "routes_png": _routes_build, "congestion_png": _congestion_build, "soc_png": _soc_build,
    "states_png": _states_build,
}


def import_matplotlib() -> None:
    """Import what the pictures use (a plotting worker does it before any picture)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.collections  # noqa: F401
    import matplotlib.colors  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.image  # noqa: F401
    import matplotlib.ticker  # noqa: F401


def prepared_kinds() -> set[str]:
    """The picture kinds rendered ahead in this process (:func:`prepare`)."""
    return set(_PREPARED_KINDS)


def warm_up(skip: set[str] | frozenset[str] = frozenset()) -> None:
    """Draw one tiny picture of every kind not in ``skip`` and throw it away.

    What a process pays once, before its first real picture: matplotlib's import, the font
    look-up of each size and weight used, the colour maps, the spline and the PNG writer
    (measured: the first routes picture takes 0.5 s, the next 0.15 s). Used by the warm
    plotting workers (:mod:`reports.workers`) for the kinds they did not prepare (a
    prepared layout has done the same).
    """
    import tempfile

    blocked = np.zeros((6, 6), dtype=bool)
    blocked[2, 2:4] = True
    sites = dict(stations={"S": (0, 0)}, chargers={"C": ((5, 5),)}, depots={"D": (5, 0)})
    routes = {0: [[(0, 0), (1, 0), (1, 1), (1, 2), (1, 3)]], 1: [[(5, 0), (4, 0), (4, 1)]]}
    series = {0: np.array([[0.0, 90.0], [3600.0, 60.0]]), 1: np.array([[0.0, 80.0], [3600.0, 70.0]])}
    vehicles = [{"agv": a, **{f"{c}_pct": 100.0 / len(CATEGORIES) for c in CATEGORIES}}
                for a in (0, 1)]
    hourly = [{"hour": 0, "tasks_completed": 3, "lead_time_p50_s": 60.0, "lead_time_p95_s": 90.0,
               "open_at_end": 2}]
    with tempfile.TemporaryDirectory(prefix="agv-des-warm-") as tmp:
        if "routes_png" not in skip:
            routes_png(os.path.join(tmp, "r.png"), routes, blocked, title="warm", **sites)
        if "congestion_png" not in skip:
            congestion_png(os.path.join(tmp, "c.png"), {(0, 0): 3, (1, 0): 1}, blocked,
                           title="warm", **sites)
        if "soc_png" not in skip:
            soc_png(os.path.join(tmp, "s.png"), series, title="warm")
        if "states_png" not in skip:
            states_png(os.path.join(tmp, "v.png"), vehicles, title="warm")
        if "hourly_png" not in skip:
            hourly_png(os.path.join(tmp, "h.png"), hourly, title="warm")
