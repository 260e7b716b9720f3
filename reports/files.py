"""Atomic, deterministic files: CSV with fixed number formatting, text and bytes.

Every file is written to a temporary name in its folder and renamed into place, so a reader
never sees a half-written file. Whole numbers are written as integers (``1980``, also when
held as a float: ``1980.0``), other floats with 4 decimals (``-0.0000`` as ``0.0000``), NaN
and ``None`` as an empty field, booleans as ``true``/``false``: the same rows give
byte-identical files.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from typing import Iterable, Sequence

__all__ = ["fmt", "write_bytes_atomic", "write_csv", "write_text_atomic"]


#: floats at least this large keep their decimals: beyond 2**53 not every integer is a float
_WHOLE_LIMIT = 2.0 ** 53


def fmt(value: object) -> str:
    """One CSV field.

    >>> [fmt(v) for v in (1980.0, 1980, 12.5, -0.0, -0.00001, float("nan"), True, None)]
    ['1980', '1980', '12.5000', '0', '0.0000', '', 'true', '']
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if value.is_integer() and abs(value) < _WHOLE_LIMIT:
            return str(int(value))
        text = f"{value:.4f}"
        return "0.0000" if text == "-0.0000" else text
    if isinstance(value, (int, str)):
        return str(value)
    try:  # numpy scalars
        return fmt(value.item())  # type: ignore[attr-defined]
    except AttributeError:
        return str(value)


def write_csv(path: str | os.PathLike[str], rows: Iterable[dict[str, object]],
              columns: Sequence[str] | None = None) -> str:
    """Write ``rows`` as CSV atomically; returns the path. ``columns`` fixes the header
    (missing keys become empty fields); without it the first row's keys are the header."""
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([fmt(row.get(c)) for c in columns] for row in rows)
    return write_text_atomic(path, buf.getvalue())


def write_text_atomic(path: str | os.PathLike[str], text: str) -> str:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> str:
    """Write ``data`` to ``path`` atomically (temporary file + rename); returns the path."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        # mkstemp makes the file private (0600); a report is for everyone the umask allows
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


_UMASK: int | None = None


def _umask() -> int:
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)  # read it the only way POSIX offers, and put it back
        os.umask(_UMASK)
    return _UMASK
