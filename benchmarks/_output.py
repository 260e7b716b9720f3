"""What every benchmark script prints and writes: a plain-text table and its JSON results."""

from __future__ import annotations

import json
import os
from typing import Sequence


def print_table(head: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    """``head`` and ``rows`` as left-aligned columns, two spaces apart."""
    widths = [max(len(str(r[i])) for r in [*rows, head]) for i in range(len(head))]
    for r in [head, *rows]:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


def write_json(path: str | None, results: object) -> None:
    """Write ``results`` to ``path`` (its folder made if missing); nothing without a path."""
    if not path:
        return
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(results, fh, indent=2)
