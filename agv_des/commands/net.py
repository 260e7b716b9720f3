"""``agv-des net``: build the SUMO network and additional file of a map."""

from __future__ import annotations

import argparse
import os

from agv_des.commands._args import positive_float
from networks import build_network, read_sites
from networks.errors import SitesError
from networks.sites import sites_path_for
from planner import read_map

__all__ = ["add_parser", "run", "DEFAULT_OUT"]

DEFAULT_OUT = os.path.join("build", "networks")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("net", help="build the SUMO network (.net.xml, .add.xml) of a map",
                       description="Build DIR/<name>.net.xml and DIR/<name>.add.xml from a "
                                   "MovingAI map and the <name>.sites.toml beside it.")
    p.add_argument("map", help="MovingAI .map file")
    p.add_argument("--pitch", type=positive_float, default=1.0, metavar="M",
                   help="cell size in metres (default 1.0)")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=4,
                   help="4: orthogonal moves; 8: also diagonals (default 4)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output directory (default {DEFAULT_OUT})")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    grid = read_map(args.map, pitch=args.pitch)
    sites_file = sites_path_for(args.map)
    sites = None
    if os.path.exists(sites_file):
        sites = read_sites(sites_file)
        try:
            sites.check(grid)
        except SitesError as exc:
            raise SitesError(exc.reason, key=exc.key, source=sites_file) from None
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
