"""The package layering of the brief, enforced: who may import whom, and a pure planner."""

from __future__ import annotations

import ast
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
OURS = ("agv_des", "planner", "networks", "reports")
# package -> the packages (or modules) of ours it may import
ALLOWED = {
    "agv_des": {"agv_des", "planner", "networks", "reports"},
    "networks": {"networks", "planner.grid", "planner.errors"},
    "planner": {"planner"},
    "reports": {"reports"},
}
FORBIDDEN_IN_PLANNER = ("simpy", "libsumo", "traci", "sumolib", "matplotlib")


def _imports(path: pathlib.Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def _allowed(package: str, module: str) -> bool:
    return any(module == a or module.startswith(a + ".") for a in ALLOWED[package])


def test_packages_import_only_what_the_layering_allows():
    bad = []
    for package in OURS:
        for path in sorted((ROOT / package).rglob("*.py")):
            for line, module in _imports(path):
                if module.split(".")[0] in OURS and not _allowed(package, module):
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports {module}")
    assert not bad, "\n".join(bad)


def test_planner_loads_no_simulation_or_plotting_module():
    code = (
        "import importlib, json, pkgutil, sys, planner\n"
        "for m in pkgutil.walk_packages(planner.__path__, 'planner.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    loaded = set(json.loads(out.stdout))
    hits = [m for m in loaded if m.split(".")[0] in FORBIDDEN_IN_PLANNER]
    assert hits == []
    assert "planner.astar" in loaded  # the walk really imported the modules
