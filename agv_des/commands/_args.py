"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse

__all__ = ["cell_arg", "positive_int", "positive_float", "nonneg_int", "nonneg_float"]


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
