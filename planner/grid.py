"""Occupancy grids: MovingAI ``.map`` files, numpy arrays, and the move rule.

Coordinates follow MovingAI: a cell is ``(x, y)`` with ``x`` the column and ``y`` the row
counted from the top; the blocked mask is indexed ``blocked[y, x]``. A cell's flat index is
``y * width + x`` (used by the compiled kernels and by the SUMO ids in ``networks/``).

Move rule (one rule for every planner, A* included):

* 4-connected: east, south, west, north, each of cost 1.
* 8-connected: the four above plus the diagonals, cost sqrt(2). A diagonal move never cuts a
  blocked corner: both orthogonal cells it passes between must be free (the MovingAI octile
  benchmark rule). ``corner_cutting=True`` relaxes this to "the target is free", as in the
  classic Matlab ACO grid code; it is an explicit opt-in.

Costs are in cells; multiply by :attr:`Grid.pitch` for metres.

Headings (turning in place, a differential-drive AGV): the heading of a move is its index in
:data:`MOVES_8` (and :data:`MOVES_4`, its first four), so a planner's move index ``m`` *is*
the heading it gives the agent::

    0 east (1, 0)    1 south (0, 1)    2 west (-1, 0)    3 north (0, -1)
    4 (1, 1)         5 (-1, 1)         6 (-1, -1)        7 (1, -1)

(``y`` grows downwards, as the rows of a map.) A rotation by the angle ``a`` costs
``ceil(a / 90 * turn_steps)`` steps, :func:`turn_cost`: with ``turn_steps = 2`` a quarter
turn costs 2 steps, a U-turn 4, a 45 degree turn 1 and a 135 degree turn 3. ``None`` is an
unknown heading (any heading): the first move from it costs no turn.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from planner.errors import GridError, MapFormatError, ParameterError

__all__ = [
    "MAX_MAP_CELLS",
    "Cell",
    "Grid",
    "MOVES_4",
    "MOVES_8",
    "SQRT2",
    "parse_map",
    "read_map",
    "moves",
    "end_heading",
    "heading",
    "turn_cost",
]

Cell = tuple[int, int]
SQRT2 = math.sqrt(2.0)

#: Move offsets ``(dx, dy)`` in a fixed order; the order makes every planner deterministic.
MOVES_4: tuple[Cell, ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))
MOVES_8: tuple[Cell, ...] = MOVES_4 + ((1, 1), (-1, 1), (-1, -1), (1, -1))

#: Heading -> its angle in eighths of a full turn (45 degree units), counter-clockwise on
#: the map as drawn: east 0, north-east 1, north 2, ... (a turn depends only on differences).
_OCTANT = (0, 6, 4, 2, 7, 5, 3, 1)
_HEADING = {d: i for i, d in enumerate(MOVES_8)}

_FREE = frozenset(".GS")
_BLOCKED = frozenset("@OTW")


def moves(connectivity: int) -> tuple[Cell, ...]:
    """The move offsets for ``connectivity`` 4 or 8."""
    if connectivity == 4:
        return MOVES_4
    if connectivity == 8:
        return MOVES_8
    raise ParameterError(f"connectivity: expected 4 or 8, got {connectivity!r}")


def heading(a: Cell, b: Cell) -> int:
    """The heading (direction index, module docstring) of the move from ``a`` to ``b``.

    Parameters
    ----------
    a, b : (x, y)
        Neighbouring cells (orthogonal or diagonal), ``a != b``.

    Returns
    -------
    int
        0..3 for east, south, west, north; 4..7 for the diagonals, as in :data:`MOVES_8`.

    Raises
    ------
    ParameterError
        ``b`` is not one move away from ``a``.

    Examples
    --------
    >>> heading((2, 2), (3, 2)), heading((2, 2), (2, 1)), heading((2, 2), (1, 3))
    (0, 3, 5)
    """
    return _move_heading(a, b)


def _move_heading(a: Cell, b: Cell) -> int:
    d = _HEADING.get((int(b[0]) - int(a[0]), int(b[1]) - int(a[1])))
    if d is None:
        raise ParameterError(f"heading: {tuple(a)} -> {tuple(b)} is not one move")
    return d


def _check_heading(h: object, what: str = "heading") -> int | None:
    if h is None:
        return None
    if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or not 0 <= h < 8:
        raise ParameterError(f"{what}: expected a direction index 0..7 or None, got {h!r}")
    return int(h)


def _check_turn_steps(turn_steps: object) -> int:
    if isinstance(turn_steps, bool) or not isinstance(turn_steps, (int, np.integer)) \
            or turn_steps < 0:
        raise ParameterError(f"turn_steps: expected a non-negative integer, got {turn_steps!r}")
    return int(turn_steps)


def turn_cost(h_from: int | None, h_to: int, turn_steps: int) -> int:
    """Steps to rotate in place from heading ``h_from`` to ``h_to``.

    Parameters
    ----------
    h_from : int or None
        The current heading (0..7); ``None`` (unknown, any) costs nothing.
    h_to : int
        The heading of the next move (0..7).
    turn_steps : int
        Steps of a 90 degree rotation, ``>= 0`` (0: omnidirectional).

    Returns
    -------
    int
        ``ceil(a / 90 * turn_steps)`` for the rotation angle ``a`` (0, 45, 90, 135 or 180
        degrees; the shorter way round).

    Raises
    ------
    ParameterError
        A heading outside 0..7 or a negative ``turn_steps``.

    Examples
    --------
    >>> turn_cost(0, 1, 2), turn_cost(0, 2, 2), turn_cost(0, 4, 3), turn_cost(None, 2, 2)
    (2, 4, 2, 0)
    """
    turn_steps = _check_turn_steps(turn_steps)
    h_to = _check_heading(h_to, "h_to")
    if h_to is None:
        raise ParameterError("h_to: expected a direction index 0..7, got None")
    h_from = _check_heading(h_from, "h_from")
    if h_from is None:
        return 0
    return _turn(h_from, h_to, turn_steps)


def _turn(h_from: int, h_to: int, turn_steps: int) -> int:
    eighths = (_OCTANT[h_from] - _OCTANT[h_to]) % 8
    eighths = min(eighths, 8 - eighths)
    # ceil(eighths * 45 / 90 * turn_steps) in integers
    return (eighths * turn_steps + 1) // 2


def turn_table(turn_steps: int) -> np.ndarray:
    """``(9, 8)`` int64: row ``h`` the turn cost from heading ``h`` to each heading, row 8 the
    unknown heading (zeros); what the compiled planners read. Read-only, made once per
    ``turn_steps`` (a planner call must not pay for it)."""
    return _turn_table(_check_turn_steps(turn_steps))


def turn_rows(turn_steps: int) -> tuple[tuple[int, ...], ...]:
    """:func:`turn_table` as nested tuples of Python ints, made once per ``turn_steps``: the
    lookup for loops in Python (``turn_rows(t)[h][d]``, row 8 the unknown heading)."""
    return _turn_rows(_check_turn_steps(turn_steps))


@functools.lru_cache(maxsize=64)
def _turn_rows(turn_steps: int) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(int(v) for v in row) for row in _turn_table(turn_steps))


@functools.lru_cache(maxsize=64)
def _turn_table(turn_steps: int) -> np.ndarray:
    out = np.zeros((9, 8), dtype=np.int64)
    for a in range(8):
        for b in range(8):
            out[a, b] = _turn(a, b, turn_steps)
    out.setflags(write=False)
    return out


def end_heading(cells: Sequence[Cell], heading: int | None) -> int | None:
    """The heading after following ``cells`` (a plan's cells) from the heading ``heading``.

    Parameters
    ----------
    cells : sequence of (x, y)
        Consecutive cells; a repeated cell is a wait.
    heading : int or None
        The heading before the first cell.

    Returns
    -------
    int or None
        The heading of the last real move, or ``heading`` if the cells never move.

    Raises
    ------
    ParameterError
        The last real move is not one move, or ``heading`` is not 0..7 or None.

    Examples
    --------
    >>> end_heading([(0, 0), (1, 0), (1, 0), (1, 1), (1, 1)], None)
    1
    >>> end_heading([(0, 0), (0, 0)], 2)
    2
    """
    start = _check_heading(heading)
    for k in range(len(cells) - 1, 0, -1):
        if tuple(cells[k]) != tuple(cells[k - 1]):
            return _move_heading(cells[k - 1], cells[k])
    return start


@dataclass(frozen=True, eq=False)
class Grid:
    """A 2-D occupancy grid. ``blocked[y, x]`` is True for an obstacle.

    ``pitch`` is the cell size in metres. The array is copied and made read-only.
    """

    blocked: np.ndarray
    pitch: float = 1.0
    name: str = "grid"
    _tables: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        arr = np.array(self.blocked, dtype=bool, copy=True)
        if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
            raise GridError(f"{self.name}: expected a non-empty 2-D array, got shape {arr.shape}")
        if not (isinstance(self.pitch, (int, float)) and math.isfinite(self.pitch) and self.pitch > 0):
            raise ParameterError(f"pitch: expected a positive number of metres, got {self.pitch!r}")
        arr.setflags(write=False)
        object.__setattr__(self, "blocked", arr)
        object.__setattr__(self, "pitch", float(self.pitch))

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_array(cls, array: np.ndarray | Sequence[Sequence[object]], *, pitch: float = 1.0,
                   name: str = "grid") -> "Grid":
        """Build from an array-like indexed ``[y][x]``; truthy entries are blocked."""
        return cls(np.asarray(array, dtype=bool), pitch=pitch, name=name)

    @classmethod
    def from_strings(cls, rows: Iterable[str], *, pitch: float = 1.0, name: str = "grid") -> "Grid":
        """Build from MovingAI-style rows (``.`` free, ``@`` blocked); handy in tests."""
        text = "\n".join(rows)
        body = text.splitlines()
        header = f"type octile\nheight {len(body)}\nwidth {len(body[0]) if body else 0}\nmap\n"
        return parse_map(header + text, source=name, pitch=pitch)

    # -- geometry -----------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def free_count(self) -> int:
        return int(self.blocked.size - np.count_nonzero(self.blocked))

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and not self.blocked[cell[1], cell[0]]

    def index(self, cell: Cell) -> int:
        """Flat index ``y * width + x``."""
        return cell[1] * self.width + cell[0]

    def cell(self, index: int) -> Cell:
        """Inverse of :meth:`index`."""
        y, x = divmod(int(index), self.width)
        return (x, y)

    def free_cells(self) -> list[Cell]:
        """All free cells in row-major order."""
        ys, xs = np.nonzero(~self.blocked)
        return [(int(x), int(y)) for y, x in zip(ys, xs)]

    def require_free(self, cell: Cell, what: str = "cell") -> Cell:
        """Return ``cell`` as a tuple of ints, or raise :class:`GridError` saying why not."""
        try:
            x, y = (int(cell[0]), int(cell[1]))
        except (TypeError, ValueError, IndexError):
            raise GridError(f"{what}: expected a cell (x, y), got {cell!r}") from None
        if not self.in_bounds((x, y)):
            raise GridError(f"{what} {(x, y)} is outside the {self.width}x{self.height} map {self.name}")
        if self.blocked[y, x]:
            raise GridError(f"{what} {(x, y)} is on an obstacle of map {self.name}")
        return (x, y)

    def can_move(self, a: Cell, b: Cell, *, connectivity: int = 8, corner_cutting: bool = False) -> bool:
        """True if one move of the move rule goes from ``a`` to ``b``."""
        dx, dy = b[0] - a[0], b[1] - a[1]
        if (dx, dy) not in moves(connectivity):
            return False
        if not (self.is_free(a) and self.is_free(b)):
            return False
        if dx and dy and not corner_cutting:
            return self.is_free((a[0] + dx, a[1])) and self.is_free((a[0], a[1] + dy))
        return True

    def neighbors(self, cell: Cell, *, connectivity: int = 8,
                  corner_cutting: bool = False) -> list[tuple[Cell, float]]:
        """Free neighbours of ``cell`` with their step cost in cells."""
        nbr, cost = self.neighbor_table(connectivity, corner_cutting=corner_cutting)
        i = self.index(cell)
        return [(self.cell(int(j)), float(c)) for j, c in zip(nbr[i], cost[i]) if j >= 0]

    def neighbor_table(self, connectivity: int = 8, *,
                       corner_cutting: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(nbr, cost)``: arrays of shape ``(width*height, k)``, k = 4 or 8.

        ``nbr[i, m]`` is the flat index reached from cell ``i`` by move ``m`` of
        :func:`moves`, or -1 where the move is not allowed; ``cost`` is 1 or sqrt(2) (cells).
        Computed once per grid and rule, read-only, shared by every planner.
        """
        key = (connectivity, bool(corner_cutting))
        if key not in self._tables:
            self._tables[key] = _build_table(self.blocked, moves(connectivity), corner_cutting)
        return self._tables[key]

    def legal_moves(self, connectivity: int = 8, *, corner_cutting: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(flat, src, dst, cost)`` of the allowed moves of :meth:`neighbor_table`: their
        flat positions ``i * k + m`` in it, source and target cells (flat indices, ``intp``)
        and costs, in that order. Computed once per grid and rule, read-only."""
        key = ("legal", connectivity, bool(corner_cutting))
        if key not in self._tables:
            nbr, cost = self.neighbor_table(connectivity, corner_cutting=corner_cutting)
            flat = np.flatnonzero(nbr.ravel() >= 0)
            arrays = (flat, flat // nbr.shape[1], nbr.ravel()[flat].astype(np.intp),
                      cost.ravel()[flat])
            for a in arrays:
                a.setflags(write=False)
            self._tables[key] = arrays
        return self._tables[key]


def _build_table(blocked: np.ndarray, offsets: tuple[Cell, ...],
                 corner_cutting: bool) -> tuple[np.ndarray, np.ndarray]:
    h, w = blocked.shape
    free = ~blocked
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    ys, xs = np.mgrid[0:h, 0:w]
    nbr = np.full((h * w, len(offsets)), -1, dtype=np.int32)
    cost = np.zeros((h * w, len(offsets)), dtype=np.float64)
    for m, (dx, dy) in enumerate(offsets):
        ok = free & padded[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
        if dx and dy and not corner_cutting:
            ok &= padded[1:h + 1, 1 + dx:w + 1 + dx] & padded[1 + dy:h + 1 + dy, 1:w + 1]
        target = (ys + dy) * w + (xs + dx)
        nbr[:, m] = np.where(ok, target, -1).ravel()
        cost[:, m] = np.where(ok, SQRT2 if (dx and dy) else 1.0, 0.0).ravel()
    nbr.setflags(write=False)
    cost.setflags(write=False)
    return nbr, cost


#: Largest map (cells): the largest MovingAI benchmark maps (1024 x 1024) fit; the planners'
#: per-cell tables and the colonies' per-ant arrays stay within memory below it.
MAX_MAP_CELLS = 1024 * 1024


def parse_map(text: str, *, source: str = "<map>", pitch: float = 1.0) -> Grid:
    """Parse MovingAI map text (``type``, ``height``, ``width``, ``map``, then rows).

    Raises :class:`MapFormatError` naming ``source`` and the 1-based line of the first fault.
    """
    lines = text.splitlines()
    header: dict[str, str] = {}
    expected = ("type", "height", "width")
    i = 0
    while i < len(lines):
        raw = lines[i].strip()
        i += 1
        if not raw:
            continue
        if raw == "map":
            break
        parts = raw.split()
        if len(parts) != 2 or parts[0] not in expected:
            raise MapFormatError(
                f"expected a header line 'type T', 'height H', 'width W' or 'map', got {raw[:40]!r}",
                source=source, line=i)
        if parts[0] in header:
            raise MapFormatError(f"duplicate header field {parts[0]!r}", source=source, line=i)
        header[parts[0]] = parts[1]
    else:
        raise MapFormatError("missing 'map' line before the grid rows", source=source,
                             line=max(len(lines), 1))
    map_line = i
    for key in ("height", "width"):
        if key not in header:
            raise MapFormatError(f"missing header field {key!r}", source=source, line=map_line)
    dims = {}
    for key in ("height", "width"):
        try:
            dims[key] = int(header[key])
        except ValueError:
            dims[key] = -1
        if dims[key] <= 0:
            line = next(n for n, l in enumerate(lines, 1) if l.strip().startswith(key))
            raise MapFormatError(f"{key}: expected a positive integer, got {header[key]!r}",
                                 source=source, line=line)
    h, w = dims["height"], dims["width"]
    if h * w > MAX_MAP_CELLS:
        line = next(n for n, l in enumerate(lines, 1) if l.strip().startswith("height"))
        raise MapFormatError(f"{w} x {h} = {h * w} cells: at most {MAX_MAP_CELLS} cells "
                             f"(1024 x 1024) are supported", source=source, line=line)
    rows = lines[i:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != h:
        raise MapFormatError(f"expected {h} grid rows (height {h}), found {len(rows)}",
                             source=source, line=map_line + min(len(rows), h) + (len(rows) < h))
    blocked = np.zeros((h, w), dtype=bool)
    for r, row in enumerate(rows):
        row = row.rstrip("\r")
        lineno = map_line + r + 1
        if len(row) != w:
            raise MapFormatError(f"expected {w} characters (width {w}), found {len(row)}",
                                 source=source, line=lineno)
        for c, ch in enumerate(row):
            if ch in _BLOCKED:
                blocked[r, c] = True
            elif ch not in _FREE:
                raise MapFormatError(
                    f"column {c}: unknown character {ch!r} (free: . G S, blocked: @ O T W)",
                    source=source, line=lineno)
    name = os.path.splitext(os.path.basename(source))[0] if source != "<map>" else "grid"
    return Grid(blocked, pitch=pitch, name=name)


def read_map(path: str | os.PathLike[str], *, pitch: float = 1.0) -> Grid:
    """Read a MovingAI ``.map`` file; see :func:`parse_map`."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError:
        raise MapFormatError("not a text file (expected MovingAI map text)", source=path) from None
    except OSError as exc:
        raise MapFormatError(f"cannot read map: {exc.strerror or exc}", source=path) from None
    return parse_map(text, source=path, pitch=pitch)
