"""Golden outputs: the four shipped scenarios, 1 h at their own seed, give exactly the
``tasks.csv``, ``vehicles.csv`` and ``shift_summary.csv`` committed in ``tests/fixtures/golden``
(wall-time columns aside).

The files were written before ``agv_des`` was split into its rooms (config, sim, sumo, sweep),
so this test proves the move changed no behaviour. A change that is meant to alter the
simulation's answers regenerates them on purpose (``python -m tests.test_golden``) and says
so in its commit message.
"""

from __future__ import annotations

import csv
import io
import pathlib
import sys

import pytest

from agv_des.cli import main
from reports import WALL_COLUMNS

ROOT = pathlib.Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "fixtures" / "golden"
SHIPPED = ("paper_map1", "paper_map2", "paper_avoidance", "factory_20")
FILES = ("tasks.csv", "vehicles.csv", "shift_summary.csv")
HOURS = "1"


def _run(name: str, out: pathlib.Path) -> None:
    assert main(["run", str(ROOT / "scenarios" / f"{name}.toml"), "--hours", HOURS,
                 "--out", str(out)]) == 0


def _comparable(path: pathlib.Path) -> str:
    """The file's text with the machine-dependent columns blanked, and the version (it names
    the code's digest: :mod:`agv_des.version`)."""
    text = path.read_text()
    if path.name != "shift_summary.csv":
        return text
    rows = list(csv.DictReader(io.StringIO(text)))
    for row in rows:
        for col in (*WALL_COLUMNS, "version"):
            row[col] = ""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_match_their_golden_files(name, tmp_path):
    _run(name, tmp_path)
    for f in FILES:
        assert _comparable(tmp_path / f) == _comparable(GOLDEN / name / f), f"{name}/{f} differs"


if __name__ == "__main__":  # regenerate on purpose
    for name in sys.argv[1:] or SHIPPED:
        out = GOLDEN / name
        tmp = pathlib.Path("/tmp") / f"golden-{name}"
        _run(name, tmp)
        out.mkdir(parents=True, exist_ok=True)
        for f in FILES:
            (out / f).write_text((tmp / f).read_text())
