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


def _modules_loaded_by_importing_all_of(package: str) -> set[str]:
    """``sys.modules`` of a fresh interpreter after importing every module of ``package``."""
    code = (
        f"import importlib, json, pkgutil, sys, {package} as p\n"
        f"for m in pkgutil.walk_packages(p.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return set(json.loads(out.stdout))


def test_planner_loads_no_simulation_or_plotting_module():
    loaded = _modules_loaded_by_importing_all_of("planner")
    hits = [m for m in loaded if m.split(".")[0] in FORBIDDEN_IN_PLANNER]
    assert hits == []
    assert "planner.astar" in loaded  # the walk really imported the modules


# -- the rooms of agv_des ------------------------------------------------------------------
AGV_DES = ROOT / "agv_des"
MAX_MODULE_LINES = 700


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _agv_des_modules() -> dict[str, pathlib.Path]:
    return {_module_name(p): p for p in sorted(AGV_DES.rglob("*.py"))}


def _import_targets(path: pathlib.Path, modules: dict[str, pathlib.Path]) -> set[str]:
    """The agv_des modules ``path`` imports, anywhere in it (function bodies and
    ``TYPE_CHECKING`` blocks included): ``from pkg import sub`` counts as ``pkg.sub``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else node.module)
    return out


def test_agv_des_has_no_import_cycle():
    import networkx as nx

    modules = _agv_des_modules()
    graph = nx.DiGraph()
    for name, path in modules.items():
        graph.add_node(name)
        for target in _import_targets(path, modules):
            if target != name and not name.startswith(target + "."):  # a package's own init
                graph.add_edge(name, target)
    cycles = list(nx.simple_cycles(graph))
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c + c[:1]) for c in cycles)
    assert graph.number_of_edges() > 30  # the graph is real


def test_no_module_of_agv_des_is_over_700_lines():
    long = []
    for package in ("agv_des",):
        for path in sorted((ROOT / package).rglob("*.py")):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_MODULE_LINES:
                long.append(f"{path.relative_to(ROOT)}: {n} lines")
    assert not long, "\n".join(long)


def test_the_rooms_exist_and_the_flat_modules_are_gone():
    for room in ("config", "sim", "sumo", "sweep", "commands"):
        assert (AGV_DES / room / "__init__.py").is_file(), room
    for old in ("scenario.py", "simulation.py", "sumo_bridge.py", "sweep.py", "agv.py",
                "dispatch.py", "traffic.py", "battery.py", "_tomlpos.py"):
        assert not (AGV_DES / old).exists(), old


def test_config_loads_no_simulation_sumo_or_plotting_module():
    loaded = _modules_loaded_by_importing_all_of("agv_des.config")
    assert "agv_des.config.loader" in loaded
    hits = [m for m in loaded if m.split(".")[0] in ("simpy", "libsumo", "traci", "matplotlib")
            or m.startswith(("agv_des.sim", "agv_des.sumo", "agv_des.sweep"))]
    assert hits == []


def test_only_the_sumo_bridge_imports_libsumo_or_traci():
    found = []
    for package in OURS:
        for path in sorted((ROOT / package).rglob("*.py")):
            for line, module in _imports(path):
                if module.split(".")[0] in ("libsumo", "traci"):
                    found.append(str(path.relative_to(ROOT)))
    assert set(found) == {"agv_des/sumo/bridge.py"}


def test_the_sweep_runs_simulations_only_through_the_public_run_function():
    used = []
    for path in sorted((AGV_DES / "sweep").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and \
                    node.module.startswith(("agv_des.sim", "agv_des.sumo")):
                used += [(node.module, a.name) for a in node.names]
            elif isinstance(node, ast.Import):
                used += [(a.name, "") for a in node.names
                         if a.name.startswith(("agv_des.sim", "agv_des.sumo"))]
    assert used == [("agv_des.sim", "run_shift")]


#: room of agv_des -> what it may import (of ours); the README's "What is inside" table
ROOMS = {
    "agv_des.config": {"agv_des.config", "agv_des.errors", "agv_des.version", "planner",
                       "networks.sites"},
    "agv_des.sumo": {"agv_des.sumo", "agv_des.config", "agv_des.errors", "networks", "planner"},
    "agv_des.sim": {"agv_des.sim", "agv_des.config", "agv_des.sumo", "agv_des.errors",
                    "agv_des.version", "planner", "reports"},
    "agv_des.sweep": {"agv_des.sweep", "agv_des.sim", "agv_des.errors", "agv_des.version",
                      "reports"},
}


def test_each_room_of_agv_des_imports_only_what_it_may():
    bad = []
    for room, allowed in ROOMS.items():
        for path in sorted((ROOT / room.replace(".", "/")).rglob("*.py")):
            for line, module in _imports(path):
                if module.split(".")[0] not in OURS:
                    continue
                if not any(module == a or module.startswith(a + ".") for a in allowed):
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports {module}")
    assert not bad, "\n".join(bad)
