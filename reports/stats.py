"""Small statistics shared by the report tables: NaN for no data, never an exception."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["mean", "percentile"]


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (linear interpolation), NaN for no values."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else math.nan


def mean(values: Sequence[float]) -> float:
    """The arithmetic mean, NaN for no values."""
    return float(np.mean(np.asarray(values, dtype=float))) if len(values) else math.nan
