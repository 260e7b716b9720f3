"""MovingAI MAPF files: ``.scen`` reading and ``solution.csv`` writing.

A ``.scen`` file is ``version 1`` then one tab-separated row per agent:
``bucket  map  width  height  start_x  start_y  goal_x  goal_y  optimal_length`` with x the
column and y the row from the top. Following the MovingAI protocol, an instance with k
agents is the first k rows. Errors name the file and the 1-based line:
``random-1.scen:7: start_x: expected a non-negative integer, got 'a'``.

``solution.csv`` has the header ``agent,t,x,y`` and, for each agent in id order, one row per
step ``t = 0, 1, ...`` up to the step where it reaches its goal and stays there.
"""

from __future__ import annotations

import io
import os
import tempfile
from dataclasses import dataclass
from typing import Iterable, Mapping

from agv_des.errors import ScenarioError
from planner.grid import Cell, Grid
from planner.reservations import Plan

__all__ = ["ScenEntry", "parse_scen", "read_scen", "check_scen", "solution_csv", "write_solution"]

_FIELDS = ("bucket", "map", "width", "height", "start_x", "start_y", "goal_x", "goal_y",
           "optimal_length")


@dataclass(frozen=True)
class ScenEntry:
    """One agent of a scen file; ``line`` is its 1-based line number."""

    line: int
    bucket: int
    map_name: str
    width: int
    height: int
    start: Cell
    goal: Cell
    optimal_length: float


def _int(text: str, name: str, source: str, line: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise ScenarioError(source, f"expected a non-negative integer, got {text!r}", key=name, line=line)
    return value


def parse_scen(text: str, *, source: str = "<scen>", limit: int | None = None) -> list[ScenEntry]:
    """Parse scen text; with ``limit`` only the first ``limit`` agent rows are read."""
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("version"):
        raise ScenarioError(source, "expected the header line 'version 1'", line=1)
    out: list[ScenEntry] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        if limit is not None and len(out) >= limit:
            break
        if not raw.strip():
            continue
        parts = raw.rstrip("\r\n").split("\t") if "\t" in raw else raw.split()
        if len(parts) != len(_FIELDS):
            raise ScenarioError(source, f"expected {len(_FIELDS)} tab-separated fields "
                                        f"({' '.join(_FIELDS)}), found {len(parts)}", line=lineno)
        nums = {name: _int(parts[i].strip(), name, source, lineno)
                for i, name in enumerate(_FIELDS) if name not in ("map", "optimal_length")}
        try:
            optimal = float(parts[8])
        except ValueError:
            raise ScenarioError(source, f"expected a number, got {parts[8]!r}", key="optimal_length",
                                line=lineno) from None
        out.append(ScenEntry(lineno, nums["bucket"], parts[1].strip(), nums["width"], nums["height"],
                             (nums["start_x"], nums["start_y"]), (nums["goal_x"], nums["goal_y"]),
                             optimal))
    return out


def read_scen(path: str | os.PathLike[str], *, limit: int | None = None) -> list[ScenEntry]:
    """Read a scen file; see :func:`parse_scen`."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError:
        raise ScenarioError(path, "not a text file (expected a MovingAI .scen file)") from None
    except OSError as exc:
        raise ScenarioError(path, f"cannot read scen: {exc.strerror or exc}") from None
    return parse_scen(text, source=path, limit=limit)


def check_scen(entries: Iterable[ScenEntry], grid: Grid, *, source: str) -> None:
    """Raise :class:`ScenarioError` (file:line) if a row does not fit ``grid``."""
    for e in entries:
        if (e.width, e.height) != (grid.width, grid.height):
            raise ScenarioError(source, f"the row is for a {e.width}x{e.height} map, "
                                        f"{grid.name} is {grid.width}x{grid.height}", line=e.line)
        for what, cell in (("start", e.start), ("goal", e.goal)):
            if not grid.is_free(cell):
                where = "outside the map" if not grid.in_bounds(cell) else "on an obstacle"
                raise ScenarioError(source, f"{what} {cell} is {where} of {grid.name}", line=e.line)


def solution_csv(plans: Mapping[int, Plan]) -> str:
    """The ``agent,t,x,y`` text of ``plans`` (one row per step from 0 to arrival)."""
    buf = io.StringIO()
    buf.write("agent,t,x,y\n")
    for agent in sorted(plans):
        p = plans[agent]
        for t in range(p.end_time + 1):
            x, y = p.at(t) if t >= p.start_time else p.start
            buf.write(f"{agent},{t},{x},{y}\n")
    return buf.getvalue()


def write_solution(path: str | os.PathLike[str], plans: Mapping[int, Plan]) -> str:
    """Write :func:`solution_csv` to ``path`` atomically; returns the path."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    text = solution_csv(plans)
    tmp = None
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".solution-", suffix=".csv", dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise ScenarioError(path, f"cannot write the solution: {exc.strerror or exc}") from None
    return path
