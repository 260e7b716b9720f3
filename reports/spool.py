"""An append-only list that keeps its records on disk, so the run log does not grow in memory.

Why: a shift's log grows with the shift. On warehouse_100 the state spans, SoC samples,
station visits and conflicts come to some 16,000 records an hour and the lateness of every
node reached to 84,000 numbers an hour: about 3.5 MB of memory an hour, most of the growth of
a run's peak RSS from 8 h to 24 h (679 -> 746 MB before this module, 657 -> 689 MB with it). A :class:`Spool` holds
only its newest :data:`CHUNK` items in memory; each full chunk is pickled (numbers: written as
raw doubles) to an unnamed temporary file and read back, chunk by chunk, when the spool is
iterated (the report reads each list once or twice, front to back).

Choices:

- **Unnamed temporary file** (:func:`tempfile.TemporaryFile`): it has no name from the
  start, so a killed run leaves nothing behind, and it lives in ``$TMPDIR``. About 60 bytes
  a record on disk (a 24 h warehouse_100 shift: some 25 MB).
- **Only final items go to disk**: a chunk on disk cannot be changed. Records that are final
  when appended (the frozen records of :mod:`reports.log`, numbers, arrays not changed
  afterwards) are written a chunk at a time. Records the simulator updates later (tasks)
  take ``final``, a test of when one is done: a chunk is written only when every record in
  it is, so the oldest open record holds the ones after it in memory (a task delivered
  within minutes holds a few; one never served holds the rest of the shift, as a list
  would). The tasks of warehouse_100 came to 0.3 MB an hour (850 of 336 bytes).
- **A list to everyone else**: ``len``, iteration, indexing, slices, ``==`` with a list,
  and pickling as the list of its items (a plot worker or a test gets the plain list).
  ``numpy.asarray`` of a number spool reads the chunks as arrays (no list of floats).
"""

from __future__ import annotations

import pickle
import tempfile
from array import array
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, BinaryIO, Generic, TypeVar, overload

import numpy as np

__all__ = ["CHUNK", "Spool"]

T = TypeVar("T")

#: items kept in memory; each full chunk goes to disk
CHUNK = 4096


class Spool(Sequence[T], Generic[T]):
    """Append-only; ``numbers=True`` for floats (stored as doubles, read as ``float``);
    ``final``: items may change until ``final(item)`` is true (then never again)."""

    def __init__(self, items: Iterable[T] = (), *, numbers: bool = False,
                 chunk: int = CHUNK, final: Callable[[T], bool] | None = None) -> None:
        if chunk < 1:
            raise ValueError(f"chunk: expected a positive size, got {chunk!r}")
        if numbers and final is not None:
            raise ValueError("final: numbers are final when appended")
        self.numbers = bool(numbers)
        self._chunk = int(chunk)
        self._final = final
        self._settled = 0   # with final: the tail's leading items known to be final
        self._tail: list[Any] | array = array("d") if self.numbers else []
        self._file: BinaryIO | None = None
        self._at: list[tuple[int, int]] = []   # (offset, bytes) of each chunk on disk
        self._end = 0
        self.extend(items)

    # -- writing --------------------------------------------------------------------------
    def append(self, item: T) -> None:
        self._tail.append(item)   # type: ignore[arg-type]
        if len(self._tail) >= self._chunk:
            if self._final is None:
                self._write(self._tail)
                self._tail = array("d") if self.numbers else []
            else:
                self._write_settled()

    def extend(self, items: Iterable[T]) -> None:
        for item in items:
            self.append(item)

    def _write_settled(self) -> None:
        """Write the tail's first chunks whose items are all final (re-tests one open item
        an append while it stays open). A failed write leaves the tail as it was."""
        final, n, tail, k = self._final, self._chunk, self._tail, self._settled
        assert final is not None and isinstance(tail, list)
        while True:
            while k < min(n, len(tail)) and final(tail[k]):
                k += 1
            if k < n:
                break
            self._write(tail[:n])
            del tail[:n]
            k = 0
        self._settled = k

    def _write(self, items: list[Any] | array) -> None:
        """Append one chunk of ``items`` to the file."""
        data = items.tobytes() if isinstance(items, array) else \
            pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            if self._file is None:
                self._file = tempfile.TemporaryFile(prefix="agv-des-log-")
            self._file.seek(self._end)
            self._file.write(data)
        except OSError as exc:    # a full disk, a temporary directory gone
            raise OSError(exc.errno, f"cannot keep the run log in a temporary file in "
                                     f"{tempfile.gettempdir()}: {exc.strerror or exc}") from None
        self._at.append((self._end, len(data)))
        self._end += len(data)

    # -- reading --------------------------------------------------------------------------
    def _load(self, k: int) -> list[Any] | array:
        assert self._file is not None
        off, n = self._at[k]
        self._file.seek(off)
        data = self._file.read(n)
        if self.numbers:
            out = array("d")
            out.frombytes(data)
            return out
        return pickle.loads(data)

    def chunks(self) -> Iterator[Sequence[T]]:
        """The items chunk by chunk, oldest first (the last one is the in-memory tail)."""
        for k in range(len(self._at)):
            yield self._load(k)   # type: ignore[misc]
        yield self._tail          # type: ignore[misc]

    def __iter__(self) -> Iterator[T]:
        for chunk in self.chunks():
            yield from chunk

    def __reversed__(self) -> Iterator[T]:
        yield from reversed(self._tail)   # type: ignore[misc]
        for k in reversed(range(len(self._at))):
            yield from reversed(self._load(k))   # type: ignore[misc]

    def __len__(self) -> int:
        return len(self._at) * self._chunk + len(self._tail)

    @overload
    def __getitem__(self, i: int) -> T: ...
    @overload
    def __getitem__(self, i: slice) -> list[T]: ...

    def __getitem__(self, i):
        if isinstance(i, slice):
            return list(self)[i]
        n = len(self)
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise IndexError(f"spool index {i} out of range ({n} items)")
        k, r = divmod(j, self._chunk)
        return (self._load(k) if k < len(self._at) else self._tail)[r]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        if self.numbers:
            parts = [np.frombuffer(c, dtype=float) if len(c) else np.empty(0)
                     for c in self.chunks()]
            out = np.concatenate(parts)
            return out if dtype is None else out.astype(dtype)
        return np.asarray(list(self), dtype=dtype)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (Spool, list, tuple)):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]   # mutable, like a list

    def __repr__(self) -> str:
        where = f", {len(self._at)} chunk(s) on disk" if self._at else ""
        return f"Spool({len(self)} items{where})"

    def __reduce__(self) -> tuple:
        return (list, (list(self),))
