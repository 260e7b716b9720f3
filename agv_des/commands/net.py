"""``agv-des net``: build the SUMO network and additional file of a map."""

from __future__ import annotations

import argparse
import os

from agv_des.commands._args import positive_float, writable_dir
from agv_des.config import LayoutSpec, load_sites
from agv_des.config.sites import network_sites
from networks import build_network
from networks.errors import SitesError
from networks.sites import sites_path_for
from planner import read_map

#: The scenarios' default cell pitch (``layout.pitch_m``), so ``net`` draws what ``run`` drives.
DEFAULT_PITCH_M = LayoutSpec.__dataclass_fields__["pitch_m"].default

__all__ = ["add_parser", "run", "DEFAULT_OUT"]

DEFAULT_OUT = os.path.join("build", "networks")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("net", help="build the SUMO network (.net.xml, .add.xml) of a map",
                       description="Build DIR/<name>.net.xml and DIR/<name>.add.xml from a "
                                   "MovingAI map and the <name>.sites.toml beside it.")
    p.add_argument("map", help="MovingAI .map file")
    p.add_argument("--pitch", type=positive_float, default=DEFAULT_PITCH_M, metavar="M",
                   help=f"cell size in metres (default {DEFAULT_PITCH_M:g}, as in the scenarios)")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=4,
                   help="4: orthogonal moves; 8: also diagonals (default 4)")
    p.add_argument("--out", type=writable_dir, default=DEFAULT_OUT, metavar="DIR",
                   help=f"output directory (default {DEFAULT_OUT})")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    grid = read_map(args.map, pitch=args.pitch)
    sites_file = sites_path_for(args.map)
    sites = None
    if os.path.exists(sites_file):
        # the scenario loader's own sites reader: net and run accept the same files
        checked = load_sites(sites_file, grid, connectivity=args.connectivity)
        sites = network_sites(checked.stations, checked.chargers, checked.depots)
    try:
        net = build_network(grid, connectivity=args.connectivity, out_dir=args.out, sites=sites)
    except SitesError as exc:  # a site on a cell without a free neighbour
        if sites is None or exc.source:
            raise
        raise SitesError(exc.reason, key=exc.key, source=sites_file) from None
    where = "cached" if net.from_cache else "built"
    print(f"{grid.name}: {net.nodes} nodes, {net.edges} edges, "
          f"{net.lane_length_m:.1f} m of lanes ({args.connectivity}-connected, "
          f"pitch {grid.pitch:g} m; {where} in {net.seconds:.2f} s)")
    if sites is not None:
        print(f"sites from {sites_file}: {len(sites.stations)} stations, "
              f"{sum(len(c.cells) for c in sites.chargers.values())} charging points, "
              f"{len(sites.depots)} depots ({len(net.places)} stopping places)")
    print(f"wrote {net.net_file} and {net.add_file}")
    print(f"open it: {net.gui_command()}")
    return 0
