"""Atomic, deterministic files: CSV with fixed number formatting, text and bytes.

Every file is written to a temporary name in its folder (``.tmp-<pid>-...``) and renamed
into place, so a reader never sees a half-written file; :func:`remove_stale_temporaries`
removes those a killed process left behind. Whole numbers are written as integers (``1980``,
also when held as a float: ``1980.0``), other floats with 4 decimals (``-0.0000`` as
``0.0000``), NaN and ``None`` as an empty field, booleans as ``true``/``false``: the same rows
give byte-identical files.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tempfile
from typing import Iterable, Sequence

__all__ = ["fmt", "write_bytes_atomic", "write_csv", "write_text_atomic",
           "remove_stale_temporaries", "pid_alive"]

_TMP_PREFIX = ".tmp-"
_TMP_PID = re.compile(r"\.tmp-(\d+)-")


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
    fd, tmp = tempfile.mkstemp(prefix=f"{_TMP_PREFIX}{os.getpid()}-", dir=folder)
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


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (this process counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    except OverflowError:  # beyond any pid
        return False
    return True


def remove_stale_temporaries(folder: str | os.PathLike[str]) -> list[str]:
    """Remove the ``.tmp-*`` files in ``folder`` whose writer is gone (killed mid-write);
    those of a live process are left alone. Returns the names removed."""
    removed = []
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return removed
    for name in names:
        if not name.startswith(_TMP_PREFIX):
            continue
        m = _TMP_PID.match(name)
        if m is not None and pid_alive(int(m.group(1))):
            continue
        try:
            os.unlink(os.path.join(folder, name))
            removed.append(name)
        except IsADirectoryError:
            continue
        except FileNotFoundError:
            pass
    return removed


_UMASK: int | None = None


def _umask() -> int:
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)  # read it the only way POSIX offers, and put it back
        os.umask(_UMASK)
    return _UMASK
