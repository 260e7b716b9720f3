"""Scenario files: every bad-input class with its exact message, overrides, hash, fuzz."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import pathlib
import pickle
import re
import signal

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agv_des.config.tomlpos import TomlPositions, dotted, parse_dotted
from agv_des.errors import AgvDesError, ScenarioError, UsageError
from agv_des.config import (FleetSpec, FlowSpec, InvalidField, PolicySpec, TaskSpec,
                              UniformSoc, load_scenario, parse_param, parse_scenario, schema_keys)
from planner.distance import distance_field
from planner.errors import MapFormatError

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"

TINY_MAP = """type octile
height 5
width 8
map
........
.@@..@@.
........
.@@..@@.
........
"""

TINY_SITES = """[stations]
A = [0, 0]
B = [7, 0]
C = [3, 2]

[chargers.C1]
cells = [[0, 4], [1, 4]]

[depots]
D1 = [5, 4]
D2 = [3, 4]
D3 = [7, 4]
"""

# line numbers matter: the tests below name them
TINY = """[scenario]
name = "tiny"
seed = 3

[layout]
map = "tiny.map"

[fleet]
count = 2
initial_soc_pct = [50, 60]

[tasks]
[[tasks.flow]]
from = "A"
to = "B"
rate_per_h = 10

[[tasks.flow]]
from = "B"
to = "C"
rate_per_h = 5
"""


@pytest.fixture
def tiny(tmp_path: pathlib.Path) -> pathlib.Path:
    (tmp_path / "tiny.map").write_text(TINY_MAP)
    (tmp_path / "tiny.sites.toml").write_text(TINY_SITES)
    (tmp_path / "s.toml").write_text(TINY)
    return tmp_path


def error(path: pathlib.Path, text: str | None = None, **overrides) -> str:
    if text is not None:
        path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, **overrides)
    message = str(info.value)
    assert "\n" not in message
    return message


def edit(old: str, new: str, text: str = TINY) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# ----------------------------------------------------------------------------------------
# the happy path
# ----------------------------------------------------------------------------------------
def test_tiny_scenario_loads_with_defaults(tiny):
    s = load_scenario(tiny / "s.toml")
    assert (s.name, s.seed, s.description) == ("tiny", 3, "")
    assert (s.grid.width, s.grid.height, s.grid.pitch) == (8, 5, 1.6)
    assert list(s.stations.items()) == [("A", (0, 0)), ("B", (7, 0)), ("C", (3, 2))]
    assert list(s.depots) == ["D1", "D2", "D3"] and s.start_depots == ("D1", "D2")
    assert s.fleet.depots == ("D1", "D2")  # resolved: the depot of each AGV
    assert s.start_cells == ((5, 4), (3, 4))
    c1 = s.chargers["C1"]
    assert (c1.cells, c1.points, c1.power_kw, c1.efficiency, c1.taper_above_pct) == \
        (((0, 4), (1, 4)), 2, 0.6, 0.92, 80.0)
    assert s.fleet.initial_soc_pct == (50.0, 60.0) and s.fleet.initial_socs() == (50.0, 60.0)
    assert [(f.from_, f.to, f.rate_per_h, f.priority) for f in s.tasks.flows] == \
        [("A", "B", 10.0, 0), ("B", "C", 5.0, 0)]
    assert s.tasks.kind == "poisson" and s.tasks.due_s is None and s.breakdowns is None
    assert (s.policy.dispatch, s.planner.name, s.shift.hours, s.sumo.step_s) == \
        ("nearest", "pp-iac", 8.0, 0.1)
    assert s.step_s == s.plan_step_s == 1.6 and s.dt_s == 1.5 and s.dt_steps == 1
    assert s.hash == s.content_hash and s.policy.urgent_agvs == ()
    assert s.planner.options() == {"restarts": 2, "ants": 20, "iterations": 30, "alpha": 1.0,
                                   "beta": 7.0, "rho": 0.3, "attempts": 5, "fallback": True,
                                   "straighten": True}
    assert s.planner.options("pp-sipp") == {"restarts": 2}
    assert (s.tasks.flows[0].origin, s.tasks.flows[0].destination) == ("A", "B")
    assert s.tasks.schedule == () and s.tasks.schedule_file is None
    assert s.map_path == tiny / "tiny.map" and s.sites_path == tiny / "tiny.sites.toml"
    assert re.fullmatch(r"[0-9a-f]{64}", s.content_hash)


def test_eq2_dt_steps_rounds_up(tiny):
    text = edit("initial_soc_pct = [50, 60]", "initial_soc_pct = 80\nlength_m = 1.0\n"
                "buffer_m = 1.1\nspeed_mps = 0.8")
    s = parse_scenario(text, path=tiny / "s.toml")
    assert math.isclose(s.dt_s, 2.1 / 0.8) and math.isclose(s.step_s, 1.6 / 0.8)
    assert s.dt_steps == 2  # ceil(2.1 / 1.6)
    assert s.fleet.initial_socs() == (80.0, 80.0)


def test_scenario_is_frozen_and_picklable(tiny):
    s = load_scenario(tiny / "s.toml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 4  # type: ignore[misc]
    with pytest.raises(TypeError):
        s.stations["Z"] = (0, 0)  # type: ignore[index]
    t = pickle.loads(pickle.dumps(s))
    assert t.content_hash == s.content_hash and t.with_overrides(seed=9).seed == 9


def test_uniform_initial_soc_is_drawn_by_the_callers_rng(tiny):
    text = edit("initial_soc_pct = [50, 60]", "initial_soc_pct = { low = 20, high = 40 }")
    s = parse_scenario(text, path=tiny / "s.toml")
    assert s.fleet.initial_soc_pct == UniformSoc(low=20.0, high=40.0)
    a = s.fleet.initial_socs(np.random.default_rng(5))
    assert a == s.fleet.initial_socs(np.random.default_rng(5)) and all(20 <= v <= 40 for v in a)
    with pytest.raises(TypeError):
        s.fleet.initial_socs()


# ----------------------------------------------------------------------------------------
# bad input, one class at a time, exact messages
# ----------------------------------------------------------------------------------------
def test_invalid_toml_names_the_line(tiny):
    p = tiny / "s.toml"
    assert error(p, edit("seed = 3", "seed = ")) == f"{p}:3: invalid TOML: invalid value (column 8)"
    assert error(p, edit("seed = 3", "seed = 3\nseed = 4")) == \
        f"{p}:4: invalid TOML: cannot overwrite a value (column 9)"
    assert error(p, TINY + "x = [1,\n") == \
        f"{p}:22: invalid TOML: invalid value (at end of file)"
    assert error(p, "x = " + "[" * 5000).startswith(f"{p}: invalid TOML: ")
    assert error(p, "x = " + "1" * 5000).startswith(f"{p}: invalid TOML: ")


def test_unknown_keys_suggest_the_closest(tiny):
    p = tiny / "s.toml"
    assert error(p, edit("count = 2", "count = 2\nsped_mps = 1")) == \
        f"{p}:10: fleet.sped_mps: unknown key (did you mean speed_mps?)"
    assert error(p, edit("[fleet]", "[fleeet]")) == \
        f"{p}:8: fleeet: unknown table (did you mean fleet?)"
    assert error(p, edit("rate_per_h = 5", "rate_per_hour = 5")) == \
        f"{p}:21: tasks.flow[1].rate_per_hour: unknown key (did you mean rate_per_h?)"
    assert error(p, edit("[50, 60]", "{ low = 20, hihg = 40 }")) == \
        f"{p}:10: fleet.initial_soc_pct.hihg: unknown key (did you mean high?)"
    assert error(p, edit("seed = 3", "seed = 3\nzzz = 1")) == \
        f"{p}:4: scenario.zzz: unknown key (expected one of name, seed, description)"


@pytest.mark.parametrize("old, new, where", [
    ("count = 2", "count = -3", "9: fleet.count: expected a positive integer, got -3"),
    ("count = 2", "count = true", "9: fleet.count: expected a positive integer, got true"),
    ("count = 2", "count = 2.0", "9: fleet.count: expected a positive integer, got 2.0"),
    ("seed = 3", "seed = -1", "3: scenario.seed: expected an integer from 0 to "
                              "9223372036854775807, got -1"),
    ("seed = 3", 'seed = "3"', '3: scenario.seed: expected an integer from 0 to '
                               '9223372036854775807, got "3"'),
    ("rate_per_h = 5", "rate_per_h = -5",
     "21: tasks.flow[1].rate_per_h: expected a number in (0, 10000] (tasks per hour), got -5"),
    ("rate_per_h = 5", "rate_per_h = nan",
     "21: tasks.flow[1].rate_per_h: expected a number in (0, 10000] (tasks per hour), got nan"),
    ("[50, 60]", "[50, 160]",
     "10: fleet.initial_soc_pct[1]: expected a number from 0 to 100 (%), got 160"),
    ("[50, 60]", "[50, false]",
     "10: fleet.initial_soc_pct[1]: expected a number from 0 to 100 (%), got false"),
    ("[50, 60]", '"full"', '10: fleet.initial_soc_pct: expected a percentage from 0 to 100, an '
                           'array of them (one per AGV) or a table {low, high}, got "full"'),
    ('map = "tiny.map"', 'map = "tiny.map"\npitch_m = "1.5 m"',
     '7: layout.pitch_m: expected a number in (0, 100] (m), got "1.5 m"'),
    ('map = "tiny.map"', 'map = "tiny.map"\nconnectivity = 6',
     "7: layout.connectivity: expected 4 or 8, got 6"),
    ("count = 2", "count = 2\nspeed_mps = 0",
     "10: fleet.speed_mps: expected a number in (0, 10] (m/s), got 0"),
    ("[tasks]", '[policy]\ndispatch = "closest"\n[tasks]',
     '13: policy.dispatch: expected one of "nearest", "fcfs", "battery", got "closest"'),
    ("[tasks]", "[sumo]\ngui = 1\n[tasks]", "13: sumo.gui: expected true or false, got 1"),
    ("[tasks]", "[sumo]\nstep_s = 0.0005\n[tasks]",
     "13: sumo.step_s: expected a number from 0.001 to 1 (s), got 0.0005"),
    ("[tasks]", "[sumo]\nstep_s = 1e-300\n[tasks]",
     "13: sumo.step_s: expected a number from 0.001 to 1 (s), got 1e-300"),
    ("[tasks]", "[policy]\nurgent_agvs = [1, 3]\n[tasks]",
     "13: policy.urgent_agvs[1]: expected an AGV number from 1 to 2 (fleet.count), got 3"),
    ("[tasks]", "[policy]\nurgent_agvs = [1, 1]\n[tasks]",
     "13: policy.urgent_agvs[1]: expected distinct AGV numbers, got 1 twice"),
    ("[tasks]", "[policy]\nurgent_agvs = 1\n[tasks]",
     "13: policy.urgent_agvs: expected an array of distinct AGV numbers (1 is the first AGV), "
     "got 1"),
    ('name = "tiny"', 'name = "a/b"', "2: scenario.name: expected a name of letters, digits, '_', "
                                      "'-' and '.' (at most 64, starting with a letter or digit), "
                                      'got "a/b"'),
    ("[tasks]", "[breakdowns]\nmtbf_h = 8\n[tasks]",
     "12: breakdowns.mttr_min: missing: expected a number in (0, 1000000] (min)"),
    # handling times: a number or a triangular {low, mode, high}, also per station
    ("[tasks]\n", "[tasks]\nload_s = \"x\"\n",
     '13: tasks.load_s: expected a number from 0 to 86400 (s) or a table {low, mode, high} (s), '
     'got "x"'),
    ("[tasks]\n", "[tasks]\nunload_s = -1\n",
     "13: tasks.unload_s: expected a number from 0 to 86400 (s) or a table {low, mode, high} (s), "
     "got -1"),
    ("[tasks]\n", "[tasks]\nload_s = { low = 10, mode = 5, high = 30 }\n",
     "13: tasks.load_s.mode: expected at least low (10 s), got 5"),
    ("[tasks]\n", "[tasks]\nload_s = { low = 10, mode = 20 }\n",
     "13: tasks.load_s.high: missing: expected a number from 0 to 86400 (s)"),
    ("[tasks]\n", "[tasks]\nload_s = { low = 10, mode = 20, high = 30, max = 40 }\n",
     "13: tasks.load_s.max: unknown key (expected one of low, mode, high)"),
    ("[tasks]", "[stations.A]\nunload_s = { low = 1, mode = 2, high = 1 }\n[tasks]",
     "13: stations.A.unload_s.high: expected at least mode (2 s), got 1"),
    ("[tasks]", "[stations.A]\nlod_s = 3\n[tasks]",
     "13: stations.A.lod_s: unknown key (did you mean load_s?)"),
    ("[tasks]", "[stations]\nA = 3\n[tasks]",
     "13: stations.A: expected a table [stations.A], got 3"),
    # breaks: [start_h, end_h] pairs, in order
    ("[tasks]", "[shift]\nbreaks_h = [[2, 1]]\n[tasks]",
     "13: shift.breaks_h[0]: expected an end after the start (2 h), got 1"),
    ("[tasks]", "[shift]\nbreaks_h = [[1, 2], [1.5, 3]]\n[tasks]",
     "13: shift.breaks_h[1]: expected a start at or after the previous break's end (2 h), got 1.5"),
    ("[tasks]", "[shift]\nbreaks_h = [[1, \"x\"]]\n[tasks]",
     '13: shift.breaks_h[0][1]: expected a number from 0 to 720 (h), got "x"'),
    ("[tasks]", "[shift]\nbreaks_h = 5\n[tasks]",
     "13: shift.breaks_h: expected an array of [start_h, end_h] pairs (h after the shift start), "
     "got 5"),
])
def test_types_ranges_and_units(tiny, old, new, where):
    p = tiny / "s.toml"
    assert error(p, edit(old, new)) == f"{p}:{where}"


@pytest.mark.parametrize("old, new, where", [
    ("[tasks]", "[policy]\nresume_above_pct = 10\n[tasks]",
     "13: policy.resume_above_pct: expected more than charge_below_pct (20 %), got 10"),
    ("[tasks]", "[policy]\nreserve_pct = 85\n[tasks]",
     "13: policy.reserve_pct: expected less than resume_above_pct (80 %), got 85"),
    ("[tasks]", "[shift]\nhours = 0.5\nwarmup_h = 1\n[tasks]",
     "14: shift.warmup_h: expected less than hours (0.5 h), got 1"),
    ("count = 2", "count = 2\nwh_per_m_loaded = 0.01",
     "10: fleet.wh_per_m_loaded: expected at least wh_per_m_empty (0.025 Wh/m), got 0.01"),
    ("[tasks]", "[sumo]\nstep_s = 1.0\n[tasks]\n",
     "14: sumo.step_s: expected at most the planner step layout.pitch_m / fleet.speed_mps = "
     "0.8 s, got 1"),
    ("count = 2", "count = 2\nlength_m = 1.2",
     "5: layout.pitch_m: expected at least 1.5 x fleet.length_m + 0.05 = 1.85 m (a standing "
     "AGV reaches half its length into the next cell), got 1.6"),
    ("count = 2", "count = 2\nwidth_m = 2",
     "10: fleet.width_m: expected at most layout.pitch_m (1.6 m, one lane), got 2"),
    ("count = 2", "count = 3", "10: fleet.initial_soc_pct: expected 3 numbers (one per AGV, "
                               "fleet.count = 3), got 2"),
    ('to = "C"', 'to = "B"', '20: tasks.flow[1].to: expected a station other than from (B), '
                             'got "B"'),
    ('from = "B"\nto = "C"', 'from = "A"\nto = "B"',
     "18: tasks.flow[1]: duplicate flow A -> B (also tasks.flow[0]); add up the rates"),
    ("[tasks]", '[tasks]\nschedule = "t.csv"',
     "13: tasks.schedule: expected either [[tasks.flow]] or schedule, got both"),
])
def test_relations_between_keys(tiny, old, new, where):
    p = tiny / "s.toml"
    text = edit(old, new)
    if "sumo" in new:
        text = edit("count = 2", "count = 2\nspeed_mps = 2", text)
    assert error(p, text) == f"{p}:{where}"


def test_a_table_that_is_not_a_table(tiny):
    p = tiny / "s.toml"
    text = "fleet = 3\n" + TINY.replace("[fleet]\ncount = 2\ninitial_soc_pct = [50, 60]\n", "")
    assert error(p, text) == f"{p}:1: fleet: expected a table [fleet], got 3"


def test_no_tasks_at_all(tiny):
    p = tiny / "s.toml"
    assert error(p, TINY.split("[[tasks.flow]]")[0]) == \
        f'{p}:12: tasks: expected [[tasks.flow]] tables or schedule = "file.csv", found neither'
    assert error(p, TINY.split("[tasks]")[0]) == \
        f'{p}: tasks: expected [[tasks.flow]] tables or schedule = "file.csv", found neither'


def test_missing_required_keys_point_at_their_table(tiny):
    p = tiny / "s.toml"
    assert error(p, edit('map = "tiny.map"', 'sites = "tiny.sites.toml"')) == \
        f"{p}:5: layout.map: missing: expected a path to a MovingAI .map file, relative to the " \
        f"scenario file"
    assert error(p, edit("count = 2\n", "")) == \
        f"{p}:8: fleet.count: missing: expected a positive integer"
    assert error(p, edit('to = "C"\n', "")) == \
        f"{p}:18: tasks.flow[1].to: missing: expected a station name"


def test_stations_must_exist(tiny):
    p = tiny / "s.toml"
    assert error(p, edit('to = "C"', 'to = "Q"')) == \
        f'{p}:20: tasks.flow[1].to: expected a station of {tiny}/tiny.sites.toml, got "Q" ' \
        f'(stations: A, B, C)'
    assert error(p, edit('to = "C"', 'to = "D1"')) == \
        f'{p}:20: tasks.flow[1].to: expected a station of {tiny}/tiny.sites.toml, got "D1" ' \
        f'(stations: A, B, C)'
    sites = TINY_SITES.replace("C = [3, 2]", "CNC1 = [3, 2]")
    (tiny / "tiny.sites.toml").write_text(sites)
    assert error(p, edit('to = "C"', 'to = "CNC2"')) == \
        f'{p}:20: tasks.flow[1].to: expected a station of {tiny}/tiny.sites.toml, got "CNC2" ' \
        f'(did you mean CNC1?)'


def test_duplicate_names_across_stations_chargers_and_depots(tiny):
    p, s = tiny / "s.toml", tiny / "tiny.sites.toml"
    s.write_text(TINY_SITES.replace("D1 = [5, 4]", "A = [5, 4]"))
    assert error(p) == f"{s}:10: depots.A: duplicate name: A is also stations.A ({s}:2); names " \
                       f"must be unique across stations, chargers, depots and waiting points"
    s.write_text(TINY_SITES.replace("[chargers.C1]", "[chargers.B]"))
    assert error(p) == f"{s}:6: chargers.B: duplicate name: B is also stations.B ({s}:3); names " \
                       f"must be unique across stations, chargers, depots and waiting points"
    s.write_text(TINY_SITES)
    assert error(p, edit("[tasks]", "[chargers.D2]\ncells = [[2, 4]]\n[tasks]")) == \
        f"{p}:12: chargers.D2: duplicate name: D2 is also depots.D2 ({s}:11); names must be " \
        f"unique across stations, chargers, depots and waiting points"


def test_cells_outside_the_map_on_obstacles_or_used_twice(tiny):
    p, s = tiny / "s.toml", tiny / "tiny.sites.toml"
    s.write_text(TINY_SITES.replace("A = [0, 0]", "A = [8, 0]"))
    assert error(p) == f"{s}:2: stations.A: expected a cell inside the 8x5 map tiny.map " \
                       f"(x 0-7, y 0-4), got [8, 0]"
    s.write_text(TINY_SITES.replace("A = [0, 0]", "A = [1, 1]"))
    assert error(p) == f"{s}:2: stations.A: expected a free cell, got [1, 1], an obstacle of " \
                       f"tiny.map"
    s.write_text(TINY_SITES.replace("[[0, 4], [1, 4]]", "[[0, 4],\n  [1, 1]]"))
    assert error(p) == f"{s}:8: chargers.C1.cells[1]: expected a free cell, got [1, 1], an " \
                       f"obstacle of tiny.map"
    s.write_text(TINY_SITES.replace("D2 = [3, 4]", "D2 = [5, 4]"))
    assert error(p) == f"{s}:11: depots.D2: cell [5, 4] is already used by depots.D1 ({s}:10)"
    s.write_text(TINY_SITES)
    assert error(p, edit("[tasks]", "[chargers.C1]\ncells = [[4, 0], [3, 2]]\n[tasks]")) == \
        f"{p}:13: chargers.C1.cells[1]: cell [3, 2] is already used by stations.C ({s}:4)"
    assert error(p, edit("[tasks]", "[chargers.C1]\ncells = [[-1, 0]]\n[tasks]")) == \
        f"{p}:13: chargers.C1.cells[0]: expected a cell [x, y] of two non-negative integers, " \
        f"got [-1, 0]"


def test_unreachable_places(tiny):
    p, s = tiny / "s.toml", tiny / "tiny.sites.toml"
    walled = TINY_MAP.replace(".@@..@@.\n........\n.@@..@@.", ".@@@@@@.\n..@.@...\n.@@@@@@.")
    (tiny / "tiny.map").write_text(walled)
    assert error(p) == f"{s}:4: stations.C: cell [3, 2] cannot be reached from depots.D1 [5, 4] " \
                       f"(4-connected moves)"
    # the diagonal neighbours of C are blocked too, so 8-connected moves do not help
    text = edit('map = "tiny.map"', 'map = "tiny.map"\nconnectivity = 8')
    assert error(p, text) == f"{s}:4: stations.C: cell [3, 2] cannot be reached from depots.D1 " \
                             f"[5, 4] (8-connected moves)"
    (tiny / "tiny.map").write_text(TINY_MAP.replace("........\n.@@..@@.\n", "........\n@@@@@@@@\n", 1))
    assert error(p, TINY) == f"{s}:2: stations.A: cell [0, 0] cannot be reached from depots.D1 " \
                             f"[5, 4] (4-connected moves)"


def test_fleet_larger_than_its_depots(tiny):
    p, s = tiny / "s.toml", tiny / "tiny.sites.toml"
    assert error(p, edit("count = 2\ninitial_soc_pct = [50, 60]", "count = 4")) == \
        f"{p}:9: fleet.count: expected at most 3 AGVs (one per depot cell of {s}), got 4"
    assert error(p, edit("count = 2", 'count = 2\ndepots = ["D3"]')) == \
        f"{p}:10: fleet.depots: expected at least 2 depots (one per AGV, fleet.count = 2), got 1"
    assert error(p, edit("count = 2", 'count = 2\ndepots = ["D3", "D9"]')) == \
        f'{p}:10: fleet.depots[1]: expected a depot of {s}, got "D9" (depots: D1, D2, D3)'
    assert error(p, edit("count = 2", 'count = 2\ndepots = ["D3", "D3"]')) == \
        f'{p}:10: fleet.depots[1]: expected distinct depot names, got "D3" twice'
    p.write_text(edit("count = 2", 'count = 2\ndepots = ["D3", "D1"]'))
    ok = load_scenario(p)
    assert ok.start_depots == ("D3", "D1") and ok.start_cells == ((7, 4), (5, 4))


def test_missing_files(tiny):
    p = tiny / "s.toml"
    assert error(tiny / "none.toml") == f"{tiny}/none.toml: file not found"
    assert error(p, edit('"tiny.map"', '"maps/nope.map"')) == \
        f"{p}:6: layout.map: file not found: {tiny}/maps/nope.map"
    assert error(p, edit('map = "tiny.map"', 'map = "tiny.map"\nsites = "x.toml"')) == \
        f"{p}:7: layout.sites: file not found: {tiny}/x.toml"
    (tiny / "tiny.sites.toml").unlink()
    assert error(p, TINY) == f"{p}:6: layout.map: file not found: {tiny}/tiny.sites.toml (the " \
                             f"default sites file; set layout.sites)"
    (tiny / "tiny.sites.toml").write_text(TINY_SITES)
    no_flows = TINY.split("[[tasks.flow]]")[0].replace("[tasks]", '[tasks]\nschedule = "t.csv"')
    assert error(p, no_flows) == f"{p}:13: tasks.schedule: file not found: {tiny}/t.csv"
    (tiny / "t.csv").mkdir()
    assert error(p) == f"{p}:13: tasks.schedule: {tiny}/t.csv: expected a file, got a directory"
    (tiny / "t.csv").rmdir()
    (tiny / "t.csv").write_bytes(b"time_s,from,to\n0,A,\xff\n")
    assert error(p) == f"{p}:13: tasks.schedule: {tiny}/t.csv: not UTF-8 text"


def test_malformed_sites_files(tiny):
    p, s = tiny / "s.toml", tiny / "tiny.sites.toml"
    cases = [
        (TINY_SITES.replace("A = [0, 0]", "A = [0, 0"), f"{s}:3: invalid TOML: unclosed array (column 1)"),
        (TINY_SITES.replace("A = [0, 0]", "A = [0]"),
         f"{s}:2: stations.A: expected a cell [x, y] of two non-negative integers, got [0]"),
        (TINY_SITES.replace("A = [0, 0]", "A = [0.5, 0]"),
         f"{s}:2: stations.A: expected a cell [x, y] of two non-negative integers, got [0.5, 0]"),
        (TINY_SITES.replace("A = [0, 0]", '"A 1" = [0, 0]'),
         f"{s}:2: stations.\"A 1\": expected a name of letters, digits, '_' or '-' (at most 64), "
         f"got \"A 1\""),
        (TINY_SITES.replace("[depots]", "[depot]"), f"{s}:9: depot: unknown table (did you mean depots?)"),
        (TINY_SITES.replace("cells = ", "cels = "), f"{s}:7: chargers.C1.cels: unknown key (did you mean cells?)"),
        (TINY_SITES.replace("cells = [[0, 4], [1, 4]]", "cells = [[0, 4], [0, 4]]"),
         f"{s}:7: chargers.C1.cells[1]: expected distinct cells, got [0, 4] twice"),
        ("chargers = 3\n" + TINY_SITES.replace("[chargers.C1]\ncells = [[0, 4], [1, 4]]", ""),
         f"{s}:1: chargers: expected a table [chargers], got 3"),
        (TINY_SITES.split("[depots]")[0],
         f"{s}: depots: expected a table [depots] with at least one depot name = [x, y], found none"),
        (TINY_SITES.replace("[chargers.C1]\ncells = [[0, 4], [1, 4]]", ""),
         f"{s}: chargers: expected at least one charger [chargers.<name>] with cells = [[x, y], "
         f"...] (here or in the scenario), found none"),
    ]
    for text, expected in cases:
        s.write_text(text)
        assert error(p) == expected


def test_scenario_chargers_override_or_add(tiny):
    p = tiny / "s.toml"
    text = edit("[tasks]", "[chargers.C1]\npower_kw = 1.2\n\n[chargers.C2]\ncells = [[4, 0]]\n"
                           "taper_above_pct = 100\n\n[tasks]")
    s = parse_scenario(text, path=p)
    assert list(s.chargers) == ["C1", "C2"]
    assert (s.chargers["C1"].power_kw, s.chargers["C1"].cells) == (1.2, ((0, 4), (1, 4)))
    assert (s.chargers["C2"].cells, s.chargers["C2"].taper_above_pct) == (((4, 0),), 100.0)
    assert error(p, edit("[tasks]", "[chargers.C9]\npower_kw = 2\n[tasks]")) == \
        f"{p}:12: chargers.C9.cells: missing: C9 is not a charger of {tiny}/tiny.sites.toml, " \
        f"so it needs cells = [[x, y], ...]"
    assert error(p, edit("[tasks]", "[chargers.C1]\npowr_kw = 2\n[tasks]")) == \
        f"{p}:13: chargers.C1.powr_kw: unknown key (did you mean power_kw?)"
    assert error(p, edit("[tasks]", "[chargers.C1]\nefficiency = 1.5\n[tasks]")) == \
        f"{p}:13: chargers.C1.efficiency: expected a number in (0, 1], got 1.5"
    (tiny / "tiny.sites.toml").write_text(TINY_SITES.replace("cells = [[0, 4], [1, 4]]",
                                                             "cells = [[0, 4], [1, 4]]\npower_kw = 0"))
    assert error(p, TINY) == f"{tiny}/tiny.sites.toml:8: chargers.C1.power_kw: expected a number " \
                             f"in (0, 1000] (kW), got 0"


def test_broken_map_files_keep_file_and_line(tiny):
    p, m = tiny / "s.toml", tiny / "tiny.map"
    cases = [
        (TINY_MAP.replace("height 5", "height x"), f"{m}:2: height: expected a positive integer, got 'x'"),
        (TINY_MAP.replace("width 8", "widht 8"), f"{m}:3: expected a header line 'type T', 'height H', "
                                                 f"'width W' or 'map', got 'widht 8'"),
        (TINY_MAP.replace("........\n", ".......\n", 1), f"{m}:5: expected 8 characters (width 8), found 7"),
        (TINY_MAP.replace(".@@..@@.\n", ".@@..x@.\n", 1), f"{m}:6: column 5: unknown character 'x' "
                                                          f"(free: . G S, blocked: @ O T W)"),
    ]
    for text, expected in cases:
        m.write_text(text)
        with pytest.raises(MapFormatError) as info:
            load_scenario(p)
        assert str(info.value) == expected
    m.write_bytes(b"\xff\xfe")
    assert error(p) == f"{p}:6: layout.map: {m}: not UTF-8 text"


SCHEDULE = "time_s,from,to\n0,A,B\n10,B,C\n"


@pytest.mark.parametrize("csv_text, expected", [
    (SCHEDULE + "5,A,B\n", "4: time_s: expected a time not before the previous row's 10 s, got 5"),
    (SCHEDULE + "-5,A,B\n", "4: time_s: expected a non-negative number (s), got -5"),
    (SCHEDULE + "x,A,B\n", "4: time_s: expected a non-negative number (s), got x"),
    (SCHEDULE + "inf,A,B\n", "4: time_s: expected a non-negative number (s), got inf"),
    (SCHEDULE + "20,A,Z\n", '4: to: expected a station of {sites}, got "Z" (stations: A, B, C)'),
    (SCHEDULE + "20,D1,A\n", '4: from: expected a station of {sites}, got "D1" (stations: A, B, C)'),
    (SCHEDULE + "20,A,A\n", '4: to: expected a station other than from (A), got "A"'),
    (SCHEDULE + "20,A\n", "4: expected 3 fields (time_s,from,to), found 2"),
    ("time_s,from,too\n0,A,B\n", "1: too: unknown column (did you mean to?)"),
    ("time_s,from\n0,A\n", "1: to: missing column (expected the header time_s,from,to[,priority])"),
    ("time_s,from,to,from\n0,A,B,A\n", "1: from: duplicate column"),
    ("time_s,from,to,priority\n0,A,B,x\n", '2: priority: expected an integer from 0 to 100, got "x"'),
    ("time_s,from,to,priority\n0,A,B,\u0663\n",
     '2: priority: expected an integer from 0 to 100, got "\u0663"'),
    ("# only a comment\n\n", "1: expected a header time_s,from,to[,priority], found an empty file"),
    ("time_s,from,to\n", "1: expected at least one task row after the header, found none"),
])
def test_schedule_errors_name_the_csv_line(tiny, csv_text, expected):
    p = tiny / "s.toml"
    p.write_text(TINY.split("[[tasks.flow]]")[0].replace("[tasks]", '[tasks]\nschedule = "t.csv"'))
    (tiny / "t.csv").write_text(csv_text)
    assert error(p) == f"{tiny}/t.csv:" + expected.format(sites=tiny / "tiny.sites.toml")


def test_schedule_rows(tiny):
    p = tiny / "s.toml"
    p.write_text(TINY.split("[[tasks.flow]]")[0].replace("[tasks]", '[tasks]\nschedule = "t.csv"\n'
                                                                    'due_s = 600'))
    (tiny / "t.csv").write_text("# comment\n\ntime_s, from ,to,priority\n0,A,B,1\n5,A,C,\n5,C,A,2\n")
    s = load_scenario(p)
    assert s.tasks.kind == "schedule" and s.tasks.due_s == 600.0
    assert s.tasks.schedule_file == "t.csv" and s.tasks.schedule[2].origin == "C"
    assert s.schedule_path == tiny / "t.csv"
    assert [(t.time_s, t.from_, t.to, t.priority) for t in s.tasks.schedule] == \
        [(0.0, "A", "B", 1), (5.0, "A", "C", 0), (5.0, "C", "A", 2)]


# ----------------------------------------------------------------------------------------
# specs built in code validate too
# ----------------------------------------------------------------------------------------
def test_specs_validate_in_post_init():
    with pytest.raises(InvalidField) as info:
        FleetSpec(count=-3)
    assert str(info.value) == "FleetSpec.count: expected a positive integer, got -3"
    assert isinstance(info.value, AgvDesError) and info.value.path == ("count",)
    with pytest.raises(InvalidField, match=r"^TaskSpec.flow\[0\].rate_per_h: expected a number"):
        TaskSpec(flows=({"from": "A", "to": "B", "rate_per_h": 0},))
    with pytest.raises(InvalidField, match="^PolicySpec.resume_above_pct: expected more than"):
        PolicySpec(charge_below_pct=50, resume_above_pct=40)
    f = FleetSpec(count=2, initial_soc_pct={"low": 10, "high": 20}, depots=["D1", "D2"])
    assert f.initial_soc_pct == UniformSoc(10.0, 20.0) and f.depots == ("D1", "D2")
    assert FlowSpec(from_="A", to="B", rate_per_h=3) == FlowSpec("A", "B", 3.0)
    assert dataclasses.replace(f, count=3).count == 3
    with pytest.raises(InvalidField):
        dataclasses.replace(f, speed_mps=-1)


# ----------------------------------------------------------------------------------------
# overrides
# ----------------------------------------------------------------------------------------
def test_overrides_replace_and_revalidate():
    s = load_scenario(SCENARIOS / "paper_map1.toml")
    t = s.with_overrides(seed=7, hours=0.5, planner="pp-sipp", gui=True)
    assert (t.seed, t.shift.hours, t.planner.name, t.sumo.gui) == (7, 0.5, "pp-sipp", True)
    assert (s.seed, s.shift.hours, s.planner.name) == (1, 8.0, "pp-iac")  # unchanged
    u = s.with_overrides(fleet_count=3, params={"fleet.initial_soc_pct": "50",
                                                "tasks.flow[0].rate_per_h": "30",
                                                "policy.dispatch": "fcfs",
                                                "chargers.C1.power_kw": 1})
    assert u.fleet.count == 3 and u.fleet.initial_socs() == (50.0,) * 3
    assert u.start_depots == ("D1", "D2", "D3")
    assert (u.tasks.flows[0].rate_per_h, u.policy.dispatch, u.chargers["C1"].power_kw) == \
        (30.0, "fcfs", 1.0)
    v = s.with_overrides(params=["fleet.initial_soc_pct={ low = 20, high = 60 }",
                                 "breakdowns.mtbf_h=8", "breakdowns.mttr_min=30"])
    assert v.fleet.initial_soc_pct == UniformSoc(20.0, 60.0)
    assert (v.breakdowns.mtbf_h, v.breakdowns.mttr_min) == (8.0, 30.0)
    w = v.with_overrides(params={"scenario.name": '"2024"'})  # overrides accumulate
    assert w.name == "2024" and w.breakdowns == v.breakdowns
    o = load_scenario(SCENARIOS / "paper_map1.toml", overrides={"shift.hours": "0.25"})
    assert o.shift.hours == 0.25


def test_override_errors_say_so(monkeypatch):
    monkeypatch.chdir(ROOT)
    p = pathlib.Path("scenarios") / "paper_map1.toml"
    s = load_scenario(p)
    cases = [
        (dict(planner="astar"), 'planner.name: expected one of "pp-iac", "pp-sipp", "pp-astar", got "astar" '
                                "(from an override)"),
        (dict(hours=-1), "shift.hours: expected a number in (0, 720] (h), got -1 (from an override)"),
        (dict(params={"fleet.sped_mps": "1"}),
         "fleet.sped_mps: unknown key (did you mean speed_mps?) (from an override)"),
        (dict(params={"tasks.flow[9].rate_per_h": "1"}),
         "tasks.flow[9]: expected an index below 8 (tasks.flow has 8 elements), got 9 (from an "
         "override)"),
        (dict(params={"fleet.count.x": "1"}), "fleet.count: expected a table here, got 4 (from an "
                                              "override)"),
        (dict(params={"fleet..x": "1"}), "fleet..x: expected a dotted key like fleet.speed_mps or "
                                         "tasks.flow[0].rate_per_h (from an override)"),
        (dict(fleet_count=9, params={"fleet.initial_soc_pct": 50}),
         "fleet.count: expected at most 4 AGVs (one per depot cell of scenarios/maps/"
         "factory1.sites.toml), got 9 (from an override)"),
        (dict(params={"sumo.gui": "yes"}), 'sumo.gui: expected true or false, got "yes" (from an '
                                           'override)'),
    ]
    for kwargs, expected in cases:
        with pytest.raises(ScenarioError) as info:
            s.with_overrides(**kwargs)
        assert str(info.value) == f"{p}: {expected}"
    # a value the override did not touch keeps its file line
    with pytest.raises(ScenarioError) as info:
        s.with_overrides(fleet_count=3)
    assert str(info.value) == f"{p}:23: fleet.initial_soc_pct: expected 3 numbers (one per AGV, " \
                              f"fleet.count = 3), got 4"
    with pytest.raises(UsageError, match="expected KEY=VALUE"):
        s.with_overrides(params=["fleet.count"])


def test_parse_param_and_dotted_keys():
    assert parse_param(" fleet.count = 6 ") == ("fleet.count", "6")
    assert parse_param("a.b=x=y") == ("a.b", "x=y")
    with pytest.raises(UsageError):
        parse_param("=3")
    assert parse_dotted("tasks.flow[0].rate_per_h") == ("tasks", "flow", 0, "rate_per_h")
    assert parse_dotted('chargers."C 1".cells[0][1]') == ("chargers", "C 1", "cells", 0, 1)
    for bad in ("", "a..b", "a.", "[0]", "a[x]", "a b"):
        assert parse_dotted(bad) is None
    for path in [("a",), ("tasks", "flow", 2, "from"), ("s", "A 1"), ("c", "x", "cells", 0, 1)]:
        assert parse_dotted(dotted(path)) == path


# ----------------------------------------------------------------------------------------
# hash
# ----------------------------------------------------------------------------------------
def test_content_hash(tiny):
    p = tiny / "s.toml"
    h = load_scenario(p).content_hash
    assert load_scenario(p).content_hash == h
    p.write_text("# a comment\n" + TINY.replace('name = "tiny"', 'name = "other"')
                 .replace("seed = 3", "seed = 4"))
    assert load_scenario(p).content_hash == h  # comments, name and seed do not count
    p.write_text(TINY)
    (tiny / "tiny.map").write_text(TINY_MAP.replace("........\n", "...@....\n", 1))
    h_map = load_scenario(p).content_hash
    (tiny / "tiny.map").write_text(TINY_MAP)
    (tiny / "tiny.sites.toml").write_text(TINY_SITES.replace("B = [7, 0]", "B = [6, 0]"))
    h_sites = load_scenario(p).content_hash
    assert len({h, h_map, h_sites}) == 3  # the map's cells and the sites both count
    s = load_scenario(p)
    assert s.with_overrides(seed=99).content_hash == s.content_hash
    assert s.with_overrides(params={"fleet.speed_mps": "1.2"}).content_hash != s.content_hash


# ----------------------------------------------------------------------------------------
# the shipped scenarios
# ----------------------------------------------------------------------------------------
SHIPPED = ["paper_map1", "paper_map2", "paper_avoidance", "factory_20"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    s = load_scenario(SCENARIOS / f"{name}.toml")
    assert s.name == name and s.description
    assert len(s.start_depots) == s.fleet.count
    assert s.dt_steps >= 1 and s.step_s > 0
    for cell in list(s.stations.values()) + list(s.depots.values()):
        assert s.grid.is_free(cell)


@pytest.mark.parametrize("name", ["paper_map1", "paper_map2"])
def test_paper_maps_give_priority_3_4_1_2(name):
    s = load_scenario(SCENARIOS / f"{name}.toml")
    soc = s.fleet.initial_socs()
    assert soc == (41.0, 45.0, 25.0, 30.0) and len(s.stations) == 6
    order = sorted(range(s.fleet.count), key=lambda i: (soc[i], i))
    assert [i + 1 for i in order] == [3, 4, 1, 2]
    assert s.planner.name == "pp-iac" and s.tasks.kind == "poisson"
    # a shift needs charging: the lowest AGV starts 5 % above its charging threshold
    assert min(soc) - s.policy.charge_below_pct <= 10


def test_avoidance_routes_cross_at_the_centre_at_the_same_time():
    s = load_scenario(SCENARIOS / "paper_avoidance.toml")
    g, centre = s.grid, (7, 7)
    first = s.tasks.schedule[:2]
    assert [(t.time_s, t.from_, t.to, t.priority) for t in first] == \
        [(0.0, "STORE", "WS1", 1), (0.0, "KIT", "WS2", 0)]
    soc = s.fleet.initial_socs()
    assert soc[0] > soc[1]  # battery order alone would put AGV 2 first
    assert s.policy.urgent_agvs == (1,)  # the material shortage overrides it
    arrive = []
    for agv, task in enumerate(first):
        start, pick, drop = s.start_cells[agv], s.stations[task.from_], s.stations[task.to]
        to_pick = distance_field(g, pick, connectivity=4)
        d = distance_field(g, centre, connectivity=4)
        assert to_pick[start[1], start[0]] == 1
        through = d[pick[1], pick[0]] + d[drop[1], drop[0]]
        assert through == distance_field(g, pick, connectivity=4)[drop[1], drop[0]]
        # the centre is on every shortest route: without it the route gets longer
        blocked = g.blocked.copy()
        blocked[centre[1], centre[0]] = True
        from planner.grid import Grid
        detour = distance_field(Grid(blocked), pick, connectivity=4)[drop[1], drop[0]]
        assert detour > through
        arrive.append(1 + d[pick[1], pick[0]])
    assert arrive[0] == arrive[1] == 7


def test_factory_20_layout():
    s = load_scenario(SCENARIOS / "factory_20.toml")
    assert s.fleet.count == 20 and len(s.depots) >= 20
    assert 50 <= s.grid.width <= 60 and 40 <= s.grid.height <= 50
    assert 8 <= len(s.stations) <= 12
    assert len(s.chargers) >= 3 and all(c.points >= 2 for c in s.chargers.values())
    assert s.planner.name == "pp-iac" and isinstance(s.fleet.initial_soc_pct, UniformSoc)
    assert s.with_overrides(planner="pp-iac").planner.ants == 20
    # aisles: every free cell that is not a depot bay has a free neighbour in line on both
    # sides or is part of a 2-wide corridor (checked as: no free cell with free cells on
    # exactly two opposite sides and walls on the other two, outside the depot row)
    free = ~s.grid.blocked
    narrow = []
    for y in range(1, s.grid.height - 2):
        for x in range(1, s.grid.width - 1):
            if free[y, x]:
                horiz = free[y, x - 1] and free[y, x + 1] and not free[y - 1, x] and not free[y + 1, x]
                vert = free[y - 1, x] and free[y + 1, x] and not free[y, x - 1] and not free[y, x + 1]
                if horiz or vert:
                    narrow.append((x, y))
    assert narrow == []


# ----------------------------------------------------------------------------------------
# TOML positions
# ----------------------------------------------------------------------------------------
def test_toml_positions():
    text = '''# comment [not.a.table]
[scenario]
name = "x # [not] a table"
[fleet]
count = 4
soc.low = 20
initial_soc_pct = { low = 20, high = 40 }
[[tasks.flow]]
from = "S1"
[[tasks.flow]]
from = "S2"
cells = [[1, 2],
  [3, 4],  # c
]
s = """
[fake]
x = 1
"""
d = 1979-05-27 07:32:00
[chargers."C 1"]
cells = [[1,2]]
[[a]]
[[a.b]]
x=1
[[a.b]]
x=2
[[a]]
[[a.b]]
x=3
[a.c]
y = 1
'''
    import tomllib
    tomllib.loads(text)
    pos = TomlPositions(text)
    expect = {("scenario",): 2, ("scenario", "name"): 3, ("fleet", "count"): 5,
              ("fleet", "soc", "low"): 6, ("fleet", "initial_soc_pct", "high"): 7,
              ("tasks", "flow"): 8, ("tasks", "flow", 0): 8, ("tasks", "flow", 1, "from"): 11,
              ("tasks", "flow", 1, "cells", 1, 0): 13, ("tasks", "flow", 1, "d"): 19,
              ("chargers", "C 1", "cells", 0): 21, ("a", 0, "b", 1, "x"): 26,
              ("a", 1, "b", 0, "x"): 29, ("a", 1, "c", "y"): 31}
    assert {k: pos.exact(k) for k in expect} == expect
    assert pos.exact(("fake",)) is None and pos.exact(("tasks", "flow", 1, "x")) is None
    assert pos.line(("fleet", "speed_mps")) == 4  # falls back to the table
    assert pos.line(("nothing",)) is None


@given(st.text(alphabet='[]{}=."\'#,\n x1-_a\\', max_size=80))
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
def test_toml_positions_never_raise(text):
    TomlPositions(text)


# ----------------------------------------------------------------------------------------
# fuzz: mutated scenario, sites and map text never give a traceback or a hang
# ----------------------------------------------------------------------------------------
FUZZ_SCENARIO = TINY.replace("[tasks]", """[chargers.C1]
power_kw = 1.0
[policy]
dispatch = "fcfs"
charge_below_pct = 15
[planner]
name = "pp-sipp"
ants = 5
[shift]
hours = 1.5
warmup_h = 0.25
[sumo]
step_s = 0.1
gui = false
[breakdowns]
mtbf_h = 4
mttr_min = 10
[tasks]
load_s = 10
due_s = 300""").replace("[50, 60]", "{ low = 20, high = 60 }")

TOML_PIECES = ["[", "]", "[[", "]]", "{", "}", "=", '"', "'", '"""', ",", ".", "#", "\n", " ",
               "\\", "0", "1", "-3", "2.5", "1e999", "nan", "inf", "true", "1979-05-27",
               "fleet", "count", "tasks", "flow", "low", "high", "chargers", "C1", "cells", "A",
               "D1", "x", "é", "\x00", "9" * 25, "tiny.map", "t.csv"]
MAP_PIECES = [".", "@", "G", "T", "x", " ", "\n", "\r", "height", "width", "map", "type", "0",
              "-1", "99999", "3", "\t"]

toml_values = st.recursive(
    st.one_of(st.integers(-10**20, 10**20), st.floats(), st.booleans(),
              st.text(max_size=6), st.sampled_from(["A", "B", "C", "D1", "D9", "tiny.map",
                                                     "pp-iac", "nearest", "t.csv"])),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.sampled_from(["low", "high", "x", "cells"]), inner,
                                            max_size=3)),
    max_leaves=6)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if value != value else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"


@st.composite
def mutated(draw, text: str, pieces: list[str], values: bool):
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(("insert", "delete", "replace", "line", "value")))
        i = draw(st.integers(0, len(text)))
        if kind == "insert":
            text = text[:i] + draw(st.sampled_from(pieces)) + text[i:]
        elif kind == "delete":
            text = text[:i] + text[draw(st.integers(i, min(len(text), i + 12))):]
        elif kind == "replace":
            text = text[:i] + draw(st.sampled_from(pieces)) + text[i + 1:]
        elif kind == "line":
            lines = text.split("\n")
            k = draw(st.integers(0, len(lines) - 1))
            op = draw(st.sampled_from(("drop", "dup", "swap")))
            if op == "drop":
                del lines[k]
            elif op == "dup":
                lines.insert(k, lines[k])
            else:
                j = draw(st.integers(0, len(lines) - 1))
                lines[k], lines[j] = lines[j], lines[k]
            text = "\n".join(lines)
        elif values:
            lines = text.split("\n")
            candidates = [n for n, line in enumerate(lines) if " = " in line]
            if candidates:
                n = draw(st.sampled_from(candidates))
                key = lines[n].split(" = ")[0]
                lines[n] = f"{key} = {_toml(draw(toml_values))}"
            text = "\n".join(lines)
    return text


@contextlib.contextmanager
def time_limit(seconds: float):
    def hung(signum, frame):
        raise TimeoutError(f"the loader took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, hung)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _load_or_clean_error(path: pathlib.Path) -> None:
    with time_limit(5):
        try:
            load_scenario(path)
        except (ScenarioError, MapFormatError) as exc:
            message = str(exc)
            assert "\n" not in message and message.split(":")[0].endswith((".toml", ".map", ".csv"))


FUZZ = settings(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def test_fuzz_scenario_text(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-scenario")
    (d / "tiny.map").write_text(TINY_MAP)
    (d / "tiny.sites.toml").write_text(TINY_SITES)
    (d / "t.csv").write_text(SCHEDULE)
    load_scenario(_write(d / "s.toml", FUZZ_SCENARIO))  # the unmutated text is valid

    @settings(FUZZ, max_examples=400)
    @given(mutated(FUZZ_SCENARIO, TOML_PIECES, values=True))
    def check(text):
        _load_or_clean_error(_write(d / "s.toml", text))

    check()


def test_fuzz_sites_and_map_text(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-map")
    scenario = _write(d / "s.toml", FUZZ_SCENARIO)

    @settings(FUZZ, max_examples=300)
    @given(mutated(TINY_MAP, MAP_PIECES, values=False),
           mutated(TINY_SITES, TOML_PIECES, values=True) | st.just(TINY_SITES))
    def check(map_text, sites_text):
        _write(d / "tiny.map", map_text)
        _write(d / "tiny.sites.toml", sites_text)
        _load_or_clean_error(scenario)

    check()


def test_fuzz_overrides():
    s = load_scenario(SCENARIOS / "paper_map1.toml")
    keys = st.sampled_from(schema_keys() + ["fleet.count.x", "tasks.flow[3].from", "x", "a..b",
                                            "tasks.flow[99].to", "chargers.C1.cells[0]"])
    keys = keys.map(lambda k: k.replace("<name>", "C1").replace("tasks.flow.", "tasks.flow[1]."))

    @settings(FUZZ, max_examples=200)
    @given(st.dictionaries(keys, toml_values.map(_toml) | st.text(max_size=8), max_size=3))
    def check(params):
        with time_limit(5):
            try:
                s.with_overrides(params=params)
            except ScenarioError as exc:
                assert "\n" not in str(exc)

    check()


def _write(path: pathlib.Path, text: str) -> pathlib.Path:
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    return path


# ----------------------------------------------------------------------------------------
# the README documents every key
# ----------------------------------------------------------------------------------------
def test_readme_documents_every_key():
    text = (SCENARIOS / "README.md").read_text()
    documented: set[str] = set()
    table = None
    for line in text.splitlines():
        m = re.match(r"^### `\[\[?([a-z_.<>]+)\]\]?`", line)
        if m:
            table = m.group(1)
            continue
        m = re.match(r"^\| `([a-z0-9_.]+)` \|", line)
        if m and table:
            documented.add(f"{table}.{m.group(1)}")
    expected = set(schema_keys())
    assert documented == expected


def test_shift_start_is_an_optional_clock_time_that_changes_no_hash():
    from agv_des.config import load_scenario
    from agv_des.errors import ScenarioError

    base = load_scenario(SCENARIOS / "paper_avoidance.toml")
    assert base.shift.start is None and base.shift.start_s is None
    six = base.with_overrides(params={"shift.start": '"06:30"'})
    assert six.shift.start == "06:30" and six.shift.start_s == 6.5 * 3600
    assert base.with_overrides(params={"shift.hours": 0.25}).hash == base.hash
    assert six.hash != base.hash  # the files differ (clock columns)
    for bad in ('"6:30"', '"24:00"', '"06:60"', "630"):
        with pytest.raises(ScenarioError, match='shift.start: expected a clock time "HH:MM"'):
            base.with_overrides(params={"shift.start": bad})


def test_connectivity_8_loads_but_run_refuses_it_naming_the_line(tiny, capsys, monkeypatch):
    from agv_des.cli import main
    from agv_des.config import check_simulable
    import agv_des.sim.world as world

    p = tiny / "s.toml"
    p.write_text(edit('map = "tiny.map"', 'map = "tiny.map"\nconnectivity = 8'))
    s = load_scenario(p)  # plan and mapf take 8-connected moves: the file is valid
    reason = ("layout.connectivity: expected 4: the simulation moves AGVs 4-connected, got 8 "
              "(8 is for 'agv-des plan' and 'agv-des mapf')")
    with pytest.raises(ScenarioError) as info:
        check_simulable(s)
    assert str(info.value) == f"{p}:7: {reason}"
    with pytest.raises(ScenarioError) as info:  # set by an override: no line to name
        check_simulable(load_scenario(tiny / "s.toml", overrides={"layout.connectivity": 4})
                        .with_overrides(params={"layout.connectivity": 8}))
    assert str(info.value) == f"{p}: {reason} (from an override)"
    monkeypatch.setattr(world, "start_sumo", lambda *a, **k: pytest.fail("SUMO started"))
    assert main(["run", str(p), "--out", str(tiny / "out")]) == 2
    err = capsys.readouterr().err
    assert err == f"agv-des: error: {p}:7: {reason}\n"


def test_a_scenario_that_is_a_fifo_or_a_device_or_too_big_is_refused_at_once(tmp_path):
    import os
    import threading

    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    result: list = []
    # nobody writes to the FIFO: opening it would block forever; the loader must not open it
    worker = threading.Thread(target=lambda: result.append(error(fifo)), daemon=True)
    worker.start()
    worker.join(timeout=10)
    assert not worker.is_alive(), "the loader blocked on a FIFO"
    assert result[0] == f"{fifo}: expected a regular file, got a pipe, socket or device"
    assert error(pathlib.Path("/dev/zero")) == \
        "/dev/zero: expected a regular file, got a pipe, socket or device"
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(65 * 2**20)  # sparse: 65 MiB of zeros
    assert error(big) == f"{big}: expected a file of at most 64 MiB, got 65 MiB"


def test_opportunity_charging_and_station_times_change_the_hash_only_when_used():
    from agv_des.config import load_scenario

    base = load_scenario(SCENARIOS / "paper_avoidance.toml")
    off = base.with_overrides(params={"policy.idle_charge_below_pct": 0})
    assert off.hash == base.hash and off.content_hash == base.content_hash
    on = base.with_overrides(params={"policy.idle_charge_below_pct": 60})
    assert on.content_hash != base.content_hash
    # the look-ahead (added later, on by default): hashed only when turned off
    assert base.with_overrides(params={"policy.look_ahead": True}).hash == base.hash
    assert base.with_overrides(params={"policy.look_ahead": False}).hash != base.hash
    station = next(iter(base.stations))
    own = base.with_overrides(params={f"stations.{station}.load_s": 30})
    assert own.content_hash != base.content_hash
    assert own.handling_s(station, "load") == 30.0 and own.handling_s(station, "unload") == 20.0
    # the hash it had before charging contacts existed (charge_kw unset drops out of it)
    assert own.content_hash == "eb925a9a99105c6122667bc40ae8a099ba0d6ac7d5cdbde02bc3bd5b73428a46"
    contacts = own.with_overrides(params={f"stations.{station}.charge_kw": 0.6})
    assert contacts.content_hash != own.content_hash and contacts.contact_kw(station) == 0.6
    assert own.contact_kw(station) == 0.0
    for bad in (0, -1, "x", 5000):
        with pytest.raises(ScenarioError, match=rf"stations.{station}.charge_kw: expected"):
            own.with_overrides(params={f"stations.{station}.charge_kw": bad})
