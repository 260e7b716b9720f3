"""Generate the big-floor scenarios on the public ``warehouse-10-20-10-2-1`` map (161 x 63).

One generator for every fleet size, so the shipped 100-AGV floor and the 500- and 1000-AGV
benchmark floors are laid out by the same rules::

    .venv/bin/python benchmarks/make_warehouse.py                  # the shipped 100-AGV files
    .venv/bin/python benchmarks/make_warehouse.py --agvs 500 --out /tmp/wh500

The map: 10 x 20 shelf blocks (10 x 2 cells) with one-cell aisles between the block rows and
one-cell gaps (two-cell *pockets*) between the blocks of a row; open areas of 25 columns on
the west and east sides. The layout, mirrored on both sides (x -> 160 - x):

* **pick stations** in the pockets, off the aisles: the station on the pocket's north cell,
  its queue cell on the south cell (one per pocket: a pocket has two cells). Pockets are
  used in a checkerboard: every other pocket stays free as a connector between aisles.
* **waiting points** (100 AGVs) in the remaining pockets of the checkerboard's other colour,
  near the pick stations, so that idle AGVs wait close to the work and off the aisles.
* **packing stations** in a service column at x = 20 (east of it a 5-column transit zone to
  the shelf aisles), each with two queue cells to its west (x = 19, 18; x = 17 is an aisle).
* **chargers** in the same service column: four points on consecutive rows, two queue cells
  beside the second point.
* **depots** in columns west of the service column (x = 15, 14, 12, 11, ...; two depot columns
  between one-cell aisles), rows 2-60 except cross aisles every 10 rows; filled alternately
  west and east, nearest the floor first; 1.5 times the fleet (at most the 1080 cells of the
  depot field), so that fleet-size sweeps can try larger fleets on the same floor: the
  shipped 100-AGV floor holds 150 (``agv-des sweep scenarios/warehouse_100.toml --fleet
  60:140:20``). The AGVs start on the first depots, nearest the floor, as before; the
  spare ones are parking places too, which changed nothing on the 100-AGV floor (seed 1's
  hour, to the byte) and let the 500-AGV floor deliver 1405 instead of 1402 tasks in
  seed 1's hour.

Demand: every pick station sends one Poisson flow to a packing station of its nearer side
(:func:`flows`); the total rate scales with the fleet (``--rate-per-agv``). The default, 8.5
per AGV, is the shipped 100-AGV floor's (850/h, stable); the service columns hold at most 28
packing stations, and they cap what bigger floors carry: the 500-AGV benchmark floor is
stable at 3 per AGV (1500/h) and not at 4 (README, *Benchmarks*)::

    .venv/bin/python benchmarks/make_warehouse.py --agvs 500 --rate-per-agv 3 --out /tmp/wh500
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import shutil
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAP_NAME = "warehouse-10-20-10-2-1"
SOURCE_MAP = pathlib.Path("/work/shared/benchmarks/movingai/maps") / f"{MAP_NAME}.map"
W, H = 161, 63
GAP_X = [36 + 11 * j for j in range(9)]        # pocket columns between shelf blocks
BLOCK_Y = [2 + 3 * i for i in range(20)]        # north rows of the shelf block rows
SERVICE_X, QUEUE_X, AISLE_X = 20, (19, 18), 17
DEPOT_X = (15, 14, 12, 11, 9, 8, 6, 5, 3, 2)    # nearest the floor first
CROSS_Y = (11, 21, 31, 41, 51)                  # cross aisles through the depot field
ROWS = range(2, 61)
#: depots for this many times the fleet (as far as the depot field goes: 1080 cells), so that
#: a sweep can try bigger fleets on the same floor (``--fleet 60:140:20`` on the shipped one)
DEPOT_ROOM = 1.5


def mirror(cell: tuple[int, int], side: int) -> tuple[int, int]:
    return cell if side == 0 else (W - 1 - cell[0], cell[1])


def _spread(n: int, lo: int, hi: int) -> list[int]:
    """``n`` integers spread evenly over [lo, hi]."""
    if n == 1:
        return [(lo + hi) // 2]
    return [round(lo + k * (hi - lo) / (n - 1)) for k in range(n)]


def layout(agvs: int) -> dict:
    """The sites of an ``agvs``-AGV floor: a dict of lists of (name, cell, extra)."""
    big = agvs > 100
    n_chargers = max(2, min(6, math.ceil(agvs * 0.06 / 2)))   # per side, 4 points each
    # per side; what the service column has room for beside the chargers
    n_pack = max(4, min(math.ceil(agvs * 0.24 / 2), (len(ROWS) - 5 * n_chargers) // 2))
    # the service column, rows 2-60: a packing station takes 2 rows (station + a free row
    # for crossing traffic), a charger 5 (4 points + a free row)
    blocks = ["P"] * n_pack + ["C"] * n_chargers
    # interleave chargers evenly among packing stations
    order: list[str] = []
    c_at = {round((k + 0.5) * len(blocks) / n_chargers) for k in range(n_chargers)}
    p, c = n_pack, n_chargers
    for k in range(len(blocks)):
        if k in c_at and c:
            order.append("C"); c -= 1
        elif p:
            order.append("P"); p -= 1
        else:
            order.append("C"); c -= 1
    need = sum(2 if b == "P" else 5 for b in order)
    if need > len(ROWS):
        raise SystemExit(f"{agvs} AGVs: the service column needs {need} rows, has {len(ROWS)}")
    slack = len(ROWS) - need
    gaps = [slack // (len(order) + 1)] * (len(order) + 1)
    for k in range(slack - sum(gaps)):
        gaps[k + 1] += 1
    packs: list[tuple[str, tuple, list]] = []
    chargers: list[tuple[str, list, list]] = []
    for side in (0, 1):
        y = ROWS.start + gaps[0]
        for k, b in enumerate(order):
            if b == "P":
                packs.append((f"P{len(packs) + 1:02d}", mirror((SERVICE_X, y), side),
                              [mirror((qx, y), side) for qx in QUEUE_X]))
                y += 2
            else:
                pts = [mirror((SERVICE_X, y + r), side) for r in range(4)]
                queue = [mirror((qx, y + 1), side) for qx in QUEUE_X]
                chargers.append((f"C{len(chargers) + 1}", pts, queue))
                y += 5
            y += gaps[k + 1]
    picks, waiting = [], []
    for i, yb in enumerate(BLOCK_Y):
        for j, xg in enumerate(GAP_X):
            if (i + j) % 2:
                continue  # a free connector pocket
            if big or (i + j) % 4 == 0:
                picks.append((f"A{len(picks) + 1:03d}", (xg, yb), [(xg, yb + 1)]))
            else:
                waiting.append((f"W{len(waiting) + 1:02d}", (xg, yb)))
    columns = [[mirror((x, y), side) for y in ROWS if y not in CROSS_Y]
               for x in DEPOT_X for side in (0, 1)]
    cells = [c for col in columns for c in col]
    n_depots = max(agvs + 4, math.ceil(agvs * 1.04))   # the fleet and a few spare
    if n_depots > len(cells):
        raise SystemExit(f"{agvs} AGVs: {n_depots} depots wanted, {len(cells)} depot cells")
    # room for fleet-size what-ifs: a scenario holds as many AGVs as it has depots
    n_depots = max(n_depots, min(len(cells), math.ceil(agvs * DEPOT_ROOM)))
    # fill column by column, but list them alternately west / east so that AGV i and i + 1
    # start on opposite sides
    used = cells[:n_depots]
    west = [c for c in used if c[0] < W // 2]
    east = [c for c in used if c[0] > W // 2]
    depots = [d for pair in zip(west, east) for d in pair] + west[len(east):] + east[len(west):]
    return {"picks": picks, "packs": packs, "chargers": chargers, "waiting": waiting,
            "depots": [(f"D{k + 1:04d}", c) for k, c in enumerate(depots)]}


def _cell(c) -> str:
    return f"[{c[0]}, {c[1]}]"


def sites_toml(agvs: int, sites: dict, power_kw: float) -> str:
    out = [f"# Sites of {MAP_NAME}.map (161 x 63) for {agvs} AGVs, generated by",
           f"# benchmarks/make_warehouse.py --agvs {agvs} (its docstring explains the layout).",
           "# Cells are [x, y]: x = column, y = row from the top.", "", "[stations]",
           "# pick stations in the pockets between shelf blocks (queue cell: the pocket's south cell)"]
    for name, cell, queue in sites["picks"]:
        out.append(f"{name} = {{ cell = {_cell(cell)}, queue = [{', '.join(map(_cell, queue))}] }}")
    out.append("# packing stations in the service columns of the west and east sides")
    for name, cell, queue in sites["packs"]:
        out.append(f"{name} = {{ cell = {_cell(cell)}, queue = [{', '.join(map(_cell, queue))}] }}")
    for name, pts, queue in sites["chargers"]:
        out += ["", f"[chargers.{name}]", f"cells = [{', '.join(map(_cell, pts))}]",
                f"queue = [{', '.join(map(_cell, queue))}]", f"power_kw = {power_kw}"]
    if sites["waiting"]:
        out += ["", "[waiting]", "# in the pockets of the checkerboard's other colour"]
        out += [f"{name} = {_cell(c)}" for name, c in sites["waiting"]]
    out += ["", "[depots]"] + [f"{name} = {_cell(c)}" for name, c in sites["depots"]]
    return "\n".join(out) + "\n"


def flows(sites: dict, total_per_h: float) -> list[tuple[str, str, float]]:
    """Every pick station to a packing station of its nearer side (the middle pocket column
    alternates), in bands of rows: a side's pick stations, in row order, are split into as
    many equal groups as the side has packing stations, and group k goes to the k-th packing
    station from the north, so every packing station gets the same share."""
    sides = ([p for p in sites["packs"] if p[1][0] < W // 2],
             [p for p in sites["packs"] if p[1][0] > W // 2])
    members: tuple[list, list] = ([], [])
    for k, (name, (x, y), _) in enumerate(sites["picks"]):
        side = 0 if x < W // 2 else 1 if x > W // 2 else k % 2
        members[side].append((y, x, name))
    rate = total_per_h / len(sites["picks"])
    out = []
    for packs, picks in zip(sides, members):
        packs = sorted(packs, key=lambda p: p[1][1])
        picks.sort()
        for i, (_, _, name) in enumerate(picks):
            out.append((name, packs[i * len(packs) // len(picks)][0], rate))
    return sorted(out, key=lambda f: f[0])


#: the comment written beside a turning time whose meaning is known
TURN_NOTE = {1.575: ("                     # a quarter turn in place (57 deg/s); with the "
                     "stop's braking\n                                   # and acceleration "
                     "it takes exactly 2 plan steps")}


def scenario_toml(agvs: int, name: str, map_rel: str, sites_rel: str | None,
                  total_per_h: float, sites: dict, planner: str, turn_s: float,
                  drop_groups: bool = False) -> str:
    n_chg = len(sites["chargers"])
    lines = [
        f"# {agvs} AGVs on the public MovingAI warehouse map {MAP_NAME} (161 x 63 cells, "
        f"257.6 m x 100.8 m",
        f"# at 1.6 m): {len(sites['picks'])} pick stations in the pockets between shelf "
        f"blocks, {len(sites['packs'])} packing",
        f"# stations and {n_chg} chargers x 4 points on the west and east sides, "
        f"{len(sites['depots'])} depots.",
        f"# Generated by benchmarks/make_warehouse.py --agvs {agvs}; format: scenarios/README.md.",
        "",
        "[scenario]",
        f'name = "{name}"',
        "seed = 1",
        f'description = "{agvs} AGVs, pick stations along the aisles to packing stations on '
        f'the sides, about {total_per_h:.0f} tasks per hour"',
        "",
        "[layout]",
        f'map = "{map_rel}"',
    ]
    if sites_rel:
        lines.append(f'sites = "{sites_rel}"')
    lines += [
        "pitch_m = 1.6",
        "connectivity = 4",
        "",
        "[fleet]",
        f"count = {agvs}",
        "initial_soc_pct = { low = 35, high = 90 }   # drawn per AGV from the scenario seed",
        "capacity_wh = 960",
        "speed_mps = 1.0",
        "length_m = 1.0",
        "width_m = 0.7",
        "buffer_m = 0.5",
        "accel_mps2 = 0.5",
        "decel_mps2 = 0.8",
        "wh_per_m_empty = 0.025",
        "wh_per_m_loaded = 0.040",
        "idle_w = 35",
        f"turn_s = {turn_s:g}" + TURN_NOTE.get(turn_s, ""),
        "",
        "[tasks]",
        "load_s = 20",
        "unload_s = 20",
        "due_s = 1200",
        "",
        "# every pick station to a packing station of its nearer side, in bands of rows",
    ]
    if drop_groups:
        lines[-1] = ("# every pick station to whichever packing station of its nearer side "
                     "it expects to start unloading at soonest ([groups])")
    else:
        lines += ["# (benchmarks/make_warehouse.py --drop-groups --out DIR: to any packing "
                  "station of that side)"]
    side_of = {p[0]: ("west" if p[1][0] < W // 2 else "east") for p in sites["packs"]}
    for a, b, r in flows(sites, total_per_h):
        to = f"packing_{side_of[b]}" if drop_groups else b
        lines += ["[[tasks.flow]]", f'from = "{a}"', f'to = "{to}"', f"rate_per_h = {r:.4g}"]
    if drop_groups:
        lines += ["", "[groups]"] + [
            f"packing_{side} = [" + ", ".join(f'"{n}"' for n, s in side_of.items() if s == side)
            + "]" for side in ("west", "east")]
    lines += [
        "",
        "[policy]",
        'dispatch = "nearest"',
        "charge_below_pct = 25",
        "resume_above_pct = 80",
        "reserve_pct = 10",
        "idle_charge_below_pct = 0          # opportunity charging off; 70 = charge when idle "
        "below 70 % (README, Charging)",
        'park = "waiting"                   # idle AGVs wait at the waiting points by the picks, '
        "depots only when those are full (README, Parking)",
        "",
        "[planner]",
        f'name = "{planner}"',
        "ants = 20",
        "iterations = 30",
        "max_attempts = 5",
        "restarts = 2",
        "",
        "[shift]",
        "hours = 8",
        "warmup_h = 0.25",
        "",
        "[sumo]",
        "step_s = 0.2                       # 0.05 to 0.2 s give the same answers (README, "
        "SUMO's step)",
        "gui = false",
    ]
    return "\n".join(lines) + "\n"


def write(agvs: int, out: pathlib.Path, *, rate_per_agv: float, power_kw: float,
          planner: str, turn_s: float = 1.575, drop_groups: bool = False) -> pathlib.Path:
    """Write the scenario (and its sites file) of an ``agvs``-AGV floor; returns its path.

    For the shipped floor (``out`` = ``scenarios/``) the map is copied into
    ``scenarios/maps/`` with its default sites file beside it; elsewhere the scenario names
    the shipped map and its own sites file.
    """
    maps = ROOT / "scenarios" / "maps"
    map_path = maps / f"{MAP_NAME}.map"
    if not map_path.exists():
        shutil.copyfile(SOURCE_MAP, map_path)
    sites = layout(agvs)
    name = f"warehouse_{agvs}" + ("_groups" if drop_groups else "")
    out.mkdir(parents=True, exist_ok=True)
    shipped = out.resolve() == (ROOT / "scenarios").resolve()
    if shipped and drop_groups:
        raise ValueError("--drop-groups writes a what-if, not a shipped floor: give --out DIR")
    if shipped:
        sites_path = maps / f"{MAP_NAME}.sites.toml"
        sites_rel = None
    else:
        sites_path = out / f"{name}.sites.toml"
        sites_rel = sites_path.name
    sites_path.write_text(sites_toml(agvs, sites, power_kw))
    path = out / f"{name}.toml"
    map_rel = os.path.relpath(map_path, out)
    path.write_text(scenario_toml(agvs, name, map_rel, sites_rel, rate_per_agv * agvs, sites,
                                  planner, turn_s, drop_groups))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agvs", type=int, default=100)
    p.add_argument("--out", default=str(ROOT / "scenarios"),
                   help="folder of the scenario (default: scenarios/, the shipped files)")
    p.add_argument("--rate-per-agv", type=float, default=8.5,
                   help="tasks per hour per AGV (default 8.5)")
    p.add_argument("--power-kw", type=float, default=1.2, help="charging power per point")
    p.add_argument("--planner", default="pp-iac")
    p.add_argument("--turn-s", type=float, default=1.575,
                   help="seconds per quarter turn in place (default 1.575; 0: omnidirectional)")
    p.add_argument("--drop-groups", action="store_true",
                   help="send each flow to any packing station of its side ([groups]), the "
                        "one where the AGV expects to unload soonest, not to a fixed one")
    args = p.parse_args(argv)
    if args.drop_groups and pathlib.Path(args.out).resolve() == (ROOT / "scenarios").resolve():
        p.error("--drop-groups writes a what-if, not the shipped floor: give --out DIR")
    path = write(args.agvs, pathlib.Path(args.out), rate_per_agv=args.rate_per_agv,
                 power_kw=args.power_kw, planner=args.planner, turn_s=args.turn_s,
                 drop_groups=args.drop_groups)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
