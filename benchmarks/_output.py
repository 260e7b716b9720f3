"""What every benchmark script prints and writes: a plain-text table and its JSON results."""

from __future__ import annotations

import json
import os
import sys
from typing import Sequence


def print_table(head: Sequence[str], rows: Sequence[Sequence[object]], *, file=None) -> None:
    """``head`` and ``rows`` as left-aligned columns, two spaces apart (on ``file``,
    default stdout)."""
    widths = [max(len(str(r[i])) for r in [*rows, head]) for i in range(len(head))]
    for r in [head, *rows]:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)), file=file)


def write_json(path: str | None, results: object) -> None:
    """Write ``results`` to ``path`` (its folder made if missing), to stdout for ``-``;
    nothing without a path."""
    if not path:
        return
    if path == "-":
        json.dump(results, sys.stdout, indent=2)
        print()
        return
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(results, fh, indent=2)
