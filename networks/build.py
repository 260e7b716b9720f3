"""Grid -> SUMO network: plain XML, netconvert, read-back check, additional file, cache.

:func:`build_network` is the entry point. netconvert comes from the ``eclipse-sumo`` package
(resolved once per process), runs with its exit code checked and the tail of its stderr
kept in the error, and its output is read back with ``sumolib`` and compared with the grid:
node and edge ids, one lane per edge, every edge exactly ``pitch`` or ``sqrt(2) * pitch``
long, every expected connection, junction type and vehicle class. Any difference raises
:class:`~networks.errors.NetworkMismatchError`.

Why these netconvert options (:data:`NETCONVERT_OPTIONS`)
    ``--no-internal-links``: no junction-internal lanes, so a route of k straight moves is
    exactly k * pitch long (vehicles jump across the node). Consequence, measured with
    SUMO 1.28: SUMO counts collisions only between vehicles on the same lane (a rear-end, or
    two AGVs entering the same edge); two AGVs crossing a node at the same time, or swapping
    cells head-on on the two lanes of an aisle, are *not* counted, with or without
    ``--collision.check-junctions``. Vertex and swap conflicts must be checked outside SUMO
    (from :func:`networks.geometry.lane_cell`).
    ``--offset.disable-normalization``: keep the workshop coordinates.
    ``--default.junctions.radius 0``, ``--junctions.corner-detail 0`` and
    ``--junctions.limit-turn-speed -1``: small square junctions and no turn speed limit.
    ``--precision 6``: lengths to the micrometre (the default, 2 digits, rounds sqrt(2)).
    ``--no-warnings``: netconvert warns about every junction of such grids (harmless
    "connection is only 0.00m short" and the like); errors still reach stderr.

The cache
    ``DIR/<name>.build.json`` records a hash of every input of the network (grid cells,
    pitch, connectivity, options, SUMO version, format version) and, separately, of the
    additional file (that hash plus sites and vehicle type), with the sha256 of each output.
    An unchanged input set with intact outputs is returned without running netconvert; a
    changed vehicle type or site rewrites only the additional file.

The store (``store=``)
    A folder shared by every run on the machine (``agv_des.sumo.start`` passes
    ``~/.cache/agv-des/networks``): one entry per network input hash, the ``.net.xml`` and
    its stats with the file's sha256. A build whose ``out_dir`` has no valid network copies
    the store's file instead of running netconvert (on the 100-AGV warehouse map that is
    3.5 s of a 4.2 s start: the plain XML, netconvert and the read-back check), and a build
    that did run netconvert puts its file there. The network is the same either way (same
    inputs, same SUMO version; only netconvert's header comment, with its time and input
    file names, is the first build's), so no answer changes; the copy is checked against
    the entry's sha256. Entries are written to a temporary name and renamed, so parallel
    runs (a sweep's workers) never read half a file; a damaged entry is rebuilt; a store
    that cannot be written (read-only, full) is skipped with a warning: it only saves time.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import logging
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from networks.additional import StoppingPlace, additional_tree, stopping_places, write_additional
from networks.errors import (EmptyNetworkError, NetconvertError, NetconvertInterrupted,
                             NetworkMismatchError)
from networks.errors import SumoNotFoundError, VehicleTypeError
from networks.ids import edge_id, node_id
from networks.plainxml import JUNCTION_TYPE, LANE_SPEED_MPS, GridGraph, grid_graph, write_plain
from networks.sites import Sites
from networks.vtype import VCLASS, AgvType
from planner.grid import Grid, moves

__all__ = [
    "BuiltNetwork",
    "build_network",
    "verify_network",
    "netconvert_binary",
    "sumo_binary",
    "run_netconvert",
    "sumo_gui_command",
    "NETCONVERT_OPTIONS",
    "SUMO_OPTIONS",
    "FORMAT_VERSION",
]

log = logging.getLogger(__name__)

#: Bump when the files this module writes change for the same inputs (invalidates caches).
FORMAT_VERSION = 1
PRECISION = 6
NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--no-internal-links", "true",
    "--offset.disable-normalization", "true",
    "--default.junctions.radius", "0",
    "--junctions.corner-detail", "0",
    "--junctions.limit-turn-speed", "-1",
    "--precision", str(PRECISION),
    "--no-warnings", "true",
)
#: Suggested ``sumo`` options for AGV runs on these networks: count physical contact only
#: (``mingap-factor 0``), never teleport. ``check-junctions`` is harmless but, without
#: internal links, adds no detection (see the module docstring).
SUMO_OPTIONS: tuple[str, ...] = (
    "--collision.action", "warn",
    "--collision.check-junctions", "true",
    "--collision.mingap-factor", "0",
    "--time-to-teleport", "-1",
)
_TAIL_LINES = 15
_TAIL_CHARS = 2000


# -- netconvert -------------------------------------------------------------------------------
@functools.cache
def _sumo_home() -> str:
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError:
        raise SumoNotFoundError(
            "SUMO is not installed: netconvert comes from the eclipse-sumo package "
            "(pip install eclipse-sumo)") from None
    return os.fspath(sumo.SUMO_HOME)


@functools.cache
def sumo_binary(name: str) -> str:
    """Path of a SUMO binary (``netconvert``, ``sumo``, ``sumo-gui``) in the ``eclipse-sumo``
    package: the one locator every part of the product uses (resolved once per process)."""
    exe = name + (".exe" if os.name == "nt" else "")
    path = os.path.join(_sumo_home(), "bin", exe)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise SumoNotFoundError(f"{name} not found at {path}: reinstall the eclipse-sumo "
                                f"package (pip install --force-reinstall eclipse-sumo)")
    return path


@functools.cache
def netconvert_binary() -> str:
    """Path of netconvert in the ``eclipse-sumo`` package (resolved once per process)."""
    return sumo_binary("netconvert")


def sumo_gui_command(net_file: str | os.PathLike[str], add_file: str | os.PathLike[str]) -> str:
    """The shell command that opens a network and its additional file in sumo-gui."""
    gui = shutil.which("sumo-gui")
    if gui is None:  # a venv's console script beside the interpreter, else the package binary
        beside = os.path.join(os.path.dirname(sys.executable), "sumo-gui")
        gui = beside if os.path.exists(beside) else os.path.join(_sumo_home(), "bin", "sumo-gui")
    return " ".join(shlex.quote(a) for a in (gui, "-n", os.fspath(net_file),
                                            "-a", os.fspath(add_file)))


def _tail(text: str) -> str:
    lines = text.strip().splitlines()[-_TAIL_LINES:]
    return "\n".join(lines)[-_TAIL_CHARS:]


def run_netconvert(args: list[str], *, binary: str | None = None) -> subprocess.CompletedProcess:
    """Run netconvert with ``args``; raise :class:`NetconvertError` unless it exits with 0."""
    exe = binary if binary is not None else netconvert_binary()
    cmd = [exe, *args]
    env = dict(os.environ)
    if binary is None:
        env["SUMO_HOME"] = _sumo_home()  # lets netconvert find its XML schemas
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    except OSError as exc:
        raise SumoNotFoundError(f"cannot run netconvert ({exe}): {exc.strerror or exc}; it "
                                f"comes from the eclipse-sumo package") from None
    if proc.returncode == -signal.SIGINT:  # Ctrl-C reached netconvert (and so the user's group)
        raise KeyboardInterrupt
    if -proc.returncode in _STOP_SIGNALS:
        raise NetconvertInterrupted(-proc.returncode, cmd)
    if proc.returncode < 0:
        raise NetconvertError(proc.returncode, f"killed by {_signal_name(-proc.returncode)}", cmd)
    if proc.returncode != 0:
        raise NetconvertError(proc.returncode, _tail(proc.stderr), cmd)
    return proc


#: Signals that ask a program to end (not a crash): netconvert ended by one is an interruption.
_STOP_SIGNALS = frozenset(int(s) for s in (signal.SIGTERM, signal.SIGHUP))


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _sumo_version() -> str:
    try:
        return importlib.metadata.version("eclipse-sumo")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


# -- read-back check --------------------------------------------------------------------------
@dataclass(frozen=True)
class NetStats:
    nodes: int
    edges: int
    connections: int
    lane_length_m: float


def verify_network(net_file: str | os.PathLike[str], graph: GridGraph, pitch: float) -> NetStats:
    """Read ``net_file`` with sumolib and check it is exactly ``graph`` at ``pitch``.

    Raises :class:`NetworkMismatchError` listing the first differences found.
    """
    import sumolib  # heavy; only needed here

    net = sumolib.net.readNet(os.fspath(net_file), withPrograms=False, withFoes=False,
                              withConnections=True)
    problems: list[str] = []
    want_nodes = {node_id(c) for c in graph.nodes}
    got_nodes = {n.getID(): n for n in net.getNodes()}
    if len(got_nodes) != len(want_nodes):
        problems.append(f"{len(got_nodes)} nodes, expected {len(want_nodes)}")
    problems += [f"node {n} missing" for n in sorted(want_nodes - set(got_nodes))[:3]]
    problems += [f"node {n}: type {got_nodes[n].getType()}, expected {JUNCTION_TYPE}"
                 for n in sorted(want_nodes & set(got_nodes))
                 if got_nodes[n].getType() != JUNCTION_TYPE][:3]
    got_edges = {e.getID(): e for e in net.getEdges()}
    if len(got_edges) != len(graph.edges):
        problems.append(f"{len(got_edges)} edges, expected {len(graph.edges)}")
    out = graph.outgoing()
    tol = 0.6 * 10.0 ** -PRECISION
    connections = 0
    lane_length = 0.0
    for a, b in graph.edges:
        if len(problems) >= 8:
            break
        eid = edge_id(a, b)
        e = got_edges.get(eid)
        if e is None:
            problems.append(f"edge {eid} missing")
            continue
        want = pitch * (math.sqrt(2.0) if (a[0] != b[0] and a[1] != b[1]) else 1.0)
        lanes = e.getLanes()
        if len(lanes) != 1:
            problems.append(f"edge {eid}: {len(lanes)} lanes, expected 1")
        for lane in lanes:
            lane_length += lane.getLength()
            if abs(lane.getLength() - want) > tol:
                problems.append(f"edge {eid}: length {lane.getLength():.6f} m, "
                                f"expected {want:.6f} m")
            if not lane.allows(VCLASS) or lane.allows("passenger"):
                problems.append(f"lane {lane.getID()}: must allow exactly {VCLASS}")
        if (e.getFromNode().getID(), e.getToNode().getID()) != (node_id(a), node_id(b)):
            problems.append(f"edge {eid}: runs {e.getFromNode().getID()} -> "
                            f"{e.getToNode().getID()}")
        got_next = {t.getID() for t in e.getOutgoing()}
        want_next = {edge_id(c, d) for c, d in out[b]}
        if got_next != want_next:
            missing = sorted(want_next - got_next)[:2]
            extra = sorted(got_next - want_next)[:2]
            problems.append(f"edge {eid}: connections missing {missing}, unexpected {extra}")
        connections += sum(len(v) for v in e.getOutgoing().values())
    if problems:
        raise NetworkMismatchError(f"{os.fspath(net_file)}: the network netconvert built is not "
                                   f"the grid's: " + "; ".join(problems))
    return NetStats(len(got_nodes), len(got_edges), connections, lane_length)


# -- the build --------------------------------------------------------------------------------
@dataclass(frozen=True)
class BuiltNetwork:
    """A built network and its additional file.

    ``nodes``/``edges``/``connections`` are the counts read back from ``net_file``;
    ``lane_length_m`` the summed lane length (metres). ``places`` are the stopping places of
    the sites in ``add_file``. ``from_cache`` says whether netconvert was skipped.
    """

    net_file: Path
    add_file: Path
    nodes: int
    edges: int
    lane_length_m: float
    vtype_id: str
    connections: int
    pitch: float
    connectivity: int
    places: tuple[StoppingPlace, ...]
    key: str
    from_cache: bool
    seconds: float

    def sumo_args(self) -> list[str]:
        """``sumo`` arguments that load the network with the options of :data:`SUMO_OPTIONS`."""
        return ["-n", str(self.net_file), "-a", str(self.add_file), *SUMO_OPTIONS]

    def gui_command(self) -> str:
        return sumo_gui_command(self.net_file, self.add_file)


def _digest(data: object) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _file_sha(path: Path) -> str | None:
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except OSError:
        return None


def _net_key(grid: Grid, connectivity: int) -> str:
    return _digest({
        "format": FORMAT_VERSION, "sumo": _sumo_version(), "options": list(NETCONVERT_OPTIONS),
        "shape": list(grid.blocked.shape),
        "cells": hashlib.sha256(grid.blocked.tobytes()).hexdigest(),
        "pitch": grid.pitch, "connectivity": connectivity,
    })


def _read_manifest(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _atomic_write_json(path: Path, data: dict) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                               suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=True)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; it is an ordinary output file
    os.replace(tmp, path)


def build_network(grid: Grid, *, out_dir: str | os.PathLike[str], connectivity: int = 4,
                  sites: Sites | None = None, vtype: AgvType | None = None,
                  cache: bool = True,
                  store: str | os.PathLike[str] | None = None) -> BuiltNetwork:
    """Build ``out_dir/<grid.name>.net.xml`` and ``.add.xml`` for ``grid`` at ``grid.pitch``.

    ``connectivity`` is 4 or 8 (diagonals never cut a blocked corner). ``sites`` default to
    none and ``vtype`` to :class:`AgvType` defaults. With ``cache`` an unchanged build is
    returned from ``out_dir`` (see the module docstring); without it everything is rebuilt.
    ``store``: a folder of networks shared by every build (module docstring), used with
    ``cache``.

    Raises :class:`EmptyNetworkError` for a grid without a free cell or without a move,
    :class:`~networks.errors.SitesError` for a site off the network,
    :class:`SumoNotFoundError`, :class:`NetconvertError` and :class:`NetworkMismatchError`.
    """
    t0 = time.perf_counter()
    moves(connectivity)  # validates connectivity
    sites = sites if sites is not None else Sites()
    vtype = vtype if vtype is not None else AgvType()
    if grid.free_count == 0:
        raise EmptyNetworkError(f"map {grid.name} has no free cell: nothing to drive on")
    graph = grid_graph(grid, connectivity)
    if not graph.edges:
        raise EmptyNetworkError(f"map {grid.name} has no two neighbouring free cells "
                                f"({connectivity}-connected): nothing to drive on")
    if vtype.max_speed_mps > LANE_SPEED_MPS:
        raise VehicleTypeError(f"vtype.max_speed_mps: at most {LANE_SPEED_MPS} m/s on these networks, "
                    f"got {vtype.max_speed_mps}")
    if vtype.length_m > grid.pitch:
        log.warning("AGV length %.3g m exceeds the pitch %.3g m of %s: a stopped AGV reaches "
                    "into the cell behind it", vtype.length_m, grid.pitch, grid.name)
    if graph.isolated:
        log.info("%s: %d free cells without a free neighbour get no node", grid.name,
                 len(graph.isolated))
    places = stopping_places(graph, grid, sites)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    net_file, add_file = out / f"{grid.name}.net.xml", out / f"{grid.name}.add.xml"
    manifest_file = out / f"{grid.name}.build.json"
    _remove_leftovers(out, grid.name)
    net_key = _net_key(grid, connectivity)
    add_key = _digest({"net": net_key, "sites": sites.as_dict(), "vtype": vtype.as_dict(),
                       "format": FORMAT_VERSION})
    old = _read_manifest(manifest_file) if cache else {}

    stats = _cached_stats(old, net_key, net_file)
    entry = Path(store) / net_key if store is not None and cache else None
    if stats is None and entry is not None:
        stats = _from_store(entry, net_file)
    net_cached = stats is not None
    if stats is None:
        stats = _build_net(graph, grid, net_file)
        if entry is not None:
            _to_store(entry, net_file, stats)
    net_sha = _file_sha(net_file)
    add_cached = (net_cached and old.get("add_key") == add_key
                  and old.get("add_sha256") == _file_sha(add_file))
    if not add_cached:
        tmp = add_file.with_name(f".{add_file.name}.{os.getpid()}.tmp")
        write_additional(additional_tree(grid, places, sites, vtype), tmp)
        os.replace(tmp, add_file)
    _atomic_write_json(manifest_file, {
        "net_key": net_key, "add_key": add_key, "net_sha256": net_sha,
        "add_sha256": _file_sha(add_file), "stats": stats.__dict__,
        "map": grid.name, "pitch": grid.pitch, "connectivity": connectivity,
        "sumo": _sumo_version(),
    })
    seconds = time.perf_counter() - t0
    log.info("%s: %s network, %d nodes, %d edges in %.2f s", grid.name,
             "cached" if net_cached else "built", stats.nodes, stats.edges, seconds)
    return BuiltNetwork(net_file=net_file, add_file=add_file, nodes=stats.nodes,
                        edges=stats.edges, lane_length_m=stats.lane_length_m,
                        vtype_id=vtype.id, connections=stats.connections, pitch=grid.pitch,
                        connectivity=connectivity, places=places, key=add_key,
                        from_cache=net_cached, seconds=seconds)


def _cached_stats(manifest: dict, net_key: str, net_file: Path) -> NetStats | None:
    """The recorded stats if the manifest is for ``net_key`` and the net file is intact."""
    if manifest.get("net_key") != net_key or manifest.get("net_sha256") != _file_sha(net_file):
        return None
    try:
        return NetStats(**manifest["stats"])
    except (KeyError, TypeError):
        return None


_STORE_NET = "net.xml"
_STORE_MANIFEST = "build.json"


def _from_store(entry: Path, net_file: Path) -> NetStats | None:
    """Copy the store's network of this entry to ``net_file``; its stats, or None when the
    entry is missing or damaged (its file not the one its manifest names)."""
    manifest = _read_manifest(entry / _STORE_MANIFEST)
    if not manifest or not (entry / _STORE_NET).exists():
        return None
    try:
        stats = NetStats(**manifest["stats"])
    except (KeyError, TypeError):
        return None
    tmp = net_file.with_name(f".{net_file.name}.{os.getpid()}.tmp")
    try:
        shutil.copyfile(entry / _STORE_NET, tmp)
        # the copy itself is checked: a damaged entry, or one replaced while being copied
        if _file_sha(tmp) != manifest.get("net_sha256"):
            tmp.unlink()
            return None
        os.replace(tmp, net_file)
    except OSError as exc:   # the store vanished meanwhile: build instead
        log.warning("network store %s: cannot copy (%s); building the network", entry, exc)
        tmp.unlink(missing_ok=True)
        return None
    log.info("network %s copied from the store %s", net_file.name, entry)
    return stats


def _to_store(entry: Path, net_file: Path, stats: NetStats) -> None:
    """Put a freshly built network into the store (temporary name, then renamed); a store
    that cannot be written is skipped with a warning."""
    tmp = entry / f".{_STORE_NET}.{os.getpid()}.tmp"
    try:
        entry.mkdir(parents=True, exist_ok=True)
        for name in os.listdir(entry):   # what a killed writer left
            m = re.fullmatch(r"\.(?:net\.xml|build\.json)\.(\d+)\.(?:.+\.)?tmp", name)
            if m and not _pid_alive(int(m.group(1))):
                (entry / name).unlink(missing_ok=True)
        shutil.copyfile(net_file, tmp)
        os.replace(tmp, entry / _STORE_NET)
        _atomic_write_json(entry / _STORE_MANIFEST, {
            "net_sha256": _file_sha(entry / _STORE_NET), "stats": stats.__dict__,
            "sumo": _sumo_version(), "format": FORMAT_VERSION})
    except OSError as exc:
        log.warning("network store %s: not written (%s); runs will build this network "
                    "again", entry, exc)
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


def _build_net(graph: GridGraph, grid: Grid, net_file: Path) -> NetStats:
    work = Path(tempfile.mkdtemp(dir=net_file.parent, prefix=f".{grid.name}-build-{os.getpid()}-"))
    try:
        plain = write_plain(graph, grid, work / grid.name)
        tmp_net = work / net_file.name
        run_netconvert(["--node-files", plain.nodes, "--edge-files", plain.edges,
                        "--connection-files", plain.connections,
                        "--output-file", os.fspath(tmp_net), *NETCONVERT_OPTIONS])
        stats = verify_network(tmp_net, graph, grid.pitch)
        os.replace(tmp_net, net_file)
        return stats
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _leftover_patterns(name: str) -> tuple[re.Pattern[str], ...]:
    """Names of this module's temporaries for map ``name``, each with its writer's pid."""
    n = re.escape(name)
    return (re.compile(rf"\.{n}-build-(\d+)-.+"),                      # netconvert's work dir
            re.compile(rf"\.{n}\.add\.xml\.(\d+)\.tmp"),                 # additional file
            re.compile(rf"\.{n}\.net\.xml\.(\d+)\.tmp"),                 # copy from the store
            re.compile(rf"\.{n}\.build\.json\.(\d+)\..+\.tmp"))          # manifest


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def _remove_leftovers(out: Path, name: str) -> None:
    """Remove what a killed build of map ``name`` left in ``out`` (a half-built work folder,
    temporary files); those of a build still running (its pid alive) are left alone."""
    patterns = _leftover_patterns(name)
    for entry in os.listdir(out):
        for pattern in patterns:
            m = pattern.fullmatch(entry)
            if m is None or _pid_alive(int(m.group(1))):
                continue
            path = out / entry
            log.info("removing %s, left by a build that was killed", path)
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
            break
