"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse
import os
import tempfile

from agv_des.errors import UsageError

__all__ = ["cell_arg", "positive_int", "positive_float", "nonneg_int", "nonneg_float",
           "writable_dir", "check_writable_dir", "dir_problem"]


def cell_arg(text: str) -> tuple[int, int]:
    """``"X,Y"`` -> ``(x, y)``."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return (int(parts[0]), int(parts[1]))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y with integers, got {text!r}") from None


def _number(kind, text: str, *, allow_zero: bool):
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or value < 0 or (value == 0 and not allow_zero) or value != value:
        what = "a non-negative" if allow_zero else "a positive"
        noun = "integer" if kind is int else "number"
        raise argparse.ArgumentTypeError(f"expected {what} {noun}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return _number(int, text, allow_zero=False)


def nonneg_int(text: str) -> int:
    return _number(int, text, allow_zero=True)


def positive_float(text: str) -> float:
    return _number(float, text, allow_zero=False)


def nonneg_float(text: str) -> float:
    return _number(float, text, allow_zero=True)


def dir_problem(path: str) -> str | None:
    """Why ``path`` cannot be an output folder, or ``None`` if it can.

    Checked by doing it: the folder is created (with its parents) and a file is written in
    it, then whatever this check created is removed again. So ``/proc/x``, ``/dev/null``, a
    path under a file and a read-only folder are caught whatever the user's rights (root
    may write into a folder without write permission; a permission check would lie).
    """
    if path == "":
        return "expected a folder path, got ''"
    target = os.path.abspath(path)
    created: list[str] = []
    head = target
    while not os.path.lexists(head):  # the folders this check would create, deepest first
        created.append(head)
        parent = os.path.dirname(head)
        if parent == head:
            break
        head = parent
    try:
        try:
            if os.path.lexists(target) and not os.path.isdir(target):
                return f"cannot use {path!r} as a folder: it exists and is not a folder"
            os.makedirs(target, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".agv-des-probe-", dir=target)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            return f"cannot write into folder {path!r}: {exc.strerror or exc}"
    finally:
        for folder in created:  # deepest first: leave no trace of the check
            try:
                os.rmdir(folder)
            except OSError:
                break
    return None


def writable_dir(text: str) -> str:
    """argparse type of an output folder (``--out DIR``): refused before any work when it
    cannot be created or written (see :func:`dir_problem`); returns ``text``."""
    problem = dir_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def check_writable_dir(path: str, option: str = "--out") -> str:
    """:func:`writable_dir` for a folder chosen by the program (a default): raises
    :class:`~agv_des.errors.UsageError` naming ``option``."""
    problem = dir_problem(path)
    if problem is not None:
        raise UsageError(f"{option}: {problem}")
    return path
