"""Stations with queues, waiting points and movable parked AGVs (agv_des/sim/places.py),
run with the real SUMO: the three jams of the old model, full queues, a charger queue that
spills to waiting points, the cycle-time throughput of a small line, and random layouts."""

from __future__ import annotations

import pathlib
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agv_des import ScenarioError, load_scenario, run_shift, summary_row
from reports.energy import charging_event_rows
from reports.states import spans_by_agv

FLEET = """[fleet]
count = {count}
initial_soc_pct = {soc}
capacity_wh = {capacity}
{turn}"""


def write_case(tmp: pathlib.Path, *, map_rows: list[str], sites: str, count: int,
               tasks: str, hours: float = 0.25, warmup: float = 0.0, soc: object = 90,
               capacity: float = 10000, extra: str = "",
               turn_s: float | None = None) -> pathlib.Path:
    """A scenario in ``tmp``: the map, its sites file, the scenario (defaults elsewhere;
    ``turn_s`` None: the fleet's default turning time)."""
    (tmp / "hall.map").write_text("type octile\nheight %d\nwidth %d\nmap\n%s\n"
                                  % (len(map_rows), len(map_rows[0]), "\n".join(map_rows)))
    (tmp / "hall.sites.toml").write_text(textwrap.dedent(sites))
    text = ("[layout]\nmap = \"hall.map\"\n" + FLEET.format(
                count=count, soc=soc, capacity=capacity,
                turn="" if turn_s is None else f"turn_s = {turn_s}\n")
            + textwrap.dedent(tasks) + f"[shift]\nhours = {hours}\nwarmup_h = {warmup}\n"
            + textwrap.dedent(extra))
    (tmp / "case.toml").write_text(text)
    return tmp / "case.toml"


def run(path: pathlib.Path, tmp: pathlib.Path):
    scenario = load_scenario(path)
    log = run_shift(scenario, out_dir=str(tmp / "out"))
    return scenario, log


def delivered(log) -> int:
    return sum(1 for t in log.tasks if t.delivered_s is not None)


def state_seconds(log, state: str) -> float:
    return sum(s.end_s - s.start_s for s in log.spans if s.state == state)


def kinds(log) -> list[str]:
    return [c.kind for c in log.conflicts]


# -- load-time refusal ----------------------------------------------------------------------
def test_three_depots_in_a_corner_are_refused_at_load_time(tmp_path):
    rows = ["@" * 8] + ["@......@"] * 18 + ["@" * 8]
    path = write_case(tmp_path, map_rows=rows, count=2, sites="""\
        [stations]
        A = [3, 3]
        B = [5, 10]
        [chargers.C1]
        cells = [[6, 1]]
        [depots]
        D1 = [1, 17]
        D2 = [1, 18]
        D3 = [2, 18]
        """, tasks="[tasks]\n[[tasks.flow]]\nfrom = \"A\"\nto = \"B\"\nrate_per_h = 20\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'hall.sites.toml'}:8: depots.D2: cell [1, 18] has no way "
                          "out: every neighbour is a place where AGVs wait (depots.D3, depots.D1)")
    assert "\n" not in msg


def test_a_queue_cell_walled_in_by_depots_is_refused_but_a_depot_behind_a_station_is_not(tmp_path):
    rows = ["@@@@@@@", "@.....@", "@.....@", "@@@@@@@"]
    tasks = "[tasks]\n[[tasks.flow]]\nfrom = \"A\"\nto = \"B\"\nrate_per_h = 20\n"
    bad = """\
        [stations]
        A = { cell = [3, 1], queue = [[1, 1]] }
        B = [5, 2]
        [chargers.C1]
        cells = [[4, 2]]
        [depots]
        D1 = [2, 1]
        D2 = [1, 2]
        """
    with pytest.raises(ScenarioError, match=r"hall.sites.toml:2: stations.A.queue\[0\]: cell "
                                            r"\[1, 1\] has no way out"):
        load_scenario(write_case(tmp_path, map_rows=rows, sites=bad, count=1, tasks=tasks))
    ok = bad.replace("queue = [[1, 1]]", "queue = [[4, 1]]").replace("D1 = [2, 1]", "D1 = [1, 1]")
    # D1 in the corner borders only the station's own queue? no: (1, 1) borders (2, 1), an aisle
    load_scenario(write_case(tmp_path, map_rows=rows, sites=ok, count=1, tasks=tasks))


# -- the corridor: an idle AGV in the only way is moved aside ---------------------------------
CORRIDOR = [".@@@@@@@.", ".........", ".@@@@@@@."]
CORRIDOR_SITES = """\
    [stations]
    W = [0, 2]
    E = [8, 0]
    [chargers.C1]
    cells = [[0, 1]]
    [waiting]
    P1 = [8, 2]
    [depots]
    D1 = [0, 0]
    D2 = [4, 1]
    """


@pytest.mark.slow
def test_an_idle_agv_in_a_one_lane_corridor_is_moved_aside_and_every_task_is_delivered(tmp_path):
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n0,W,E\n200,E,W\n")
    path = write_case(tmp_path, map_rows=CORRIDOR, sites=CORRIDOR_SITES, count=2, turn_s=0,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra="[policy]\ndispatch = \"fcfs\"\n[planner]\nname = \"pp-sipp\"\n")
    scenario, log = run(path, tmp_path)
    assert log.complete, log.reason
    assert delivered(log) == 2
    moves = [c for c in log.conflicts if c.kind == "move_aside"]
    assert moves and moves[0].agv == 2 and "to (8, 2)" in moves[0].detail
    assert "watchdog" not in kinds(log)
    assert log.collisions == 0 and log.min_separation_m >= scenario.fleet.length_m


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_breakdowns_while_moving_aside_or_waiting_keep_the_run_whole(tmp_path, seed):
    tasks = "".join(f"{20 * i},{'W' if i % 2 else 'E'},{'E' if i % 2 else 'W'}\n" for i in range(30))
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n" + tasks)
    # omnidirectional (turn_s = 0): without breakdowns the corridor delivers all 30 tasks in
    # the half hour; with 2 s turns it delivers 24 (measured), and the bound below means less
    path = write_case(tmp_path, map_rows=CORRIDOR, sites=CORRIDOR_SITES, count=2, hours=0.5,
                      turn_s=0,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra=f"[scenario]\nseed = {seed}\n[breakdowns]\nmtbf_h = 0.03\n"
                            "mttr_min = 0.5\n")
    scenario, log = run(path, tmp_path)
    assert log.complete, log.reason
    assert "breakdown" in kinds(log)
    assert delivered(log) + sum(1 for t in log.tasks if t.delivered_s is None) == len(log.tasks)
    assert delivered(log) >= 20
    assert log.collisions == 0


# -- a small line: the fleet's cycle time, not the station rules, sets the throughput --------
LINE = ["@" * 31] + ["@" + "." * 29 + "@"] * 5 + ["@" * 31]
LINE_SITES = """\
    [stations]
    P = { cell = [3, 3], queue = [[3, 2], [3, 1]] }
    D = { cell = [27, 3], queue = [[26, 3], [25, 3]] }
    [chargers.C1]
    cells = [[15, 5]]
    [depots]
    D1 = [14, 1]
    D2 = [15, 1]
    D3 = [16, 1]
    """


def _line_run(tmp: pathlib.Path, count: int, turn_s: float | None):
    path = write_case(tmp, map_rows=LINE, sites=LINE_SITES, count=count, hours=1.25,
                      warmup=0.25, tasks="[tasks]\nload_s = 20\nunload_s = 20\n[[tasks.flow]]\n"
                                         "from = \"P\"\nto = \"D\"\nrate_per_h = 400\n",
                      turn_s=turn_s)
    return run(path, tmp)


@pytest.mark.slow
@pytest.mark.parametrize("turn_s, share", [(0, 0.9), (None, 0.85)])
def test_three_agvs_between_two_queued_stations_reach_their_cycle_time(tmp_path, turn_s, share):
    """The old model (station held from dispatch, waiting at the own depot) gave 57 of the 89
    deliveries per hour such a fleet can do, with 67 % more loaded metres per task.

    Omnidirectional AGVs reach 90 % of three times one AGV's throughput (81 of 90 per hour,
    measured). With the default turning time (2 s per quarter turn) one AGV alone does 26 per
    hour and three do 67 (86 %): passing each other and leaving a station with the next AGV
    in its queue costs turns that an AGV alone never makes.

    Loaded metres per task: 38.4 m is the shortest route; executed by the plans' times alone
    three omnidirectional AGVs drive 39.0 m, through the dependency graph 40.4 m and 81 instead
    of 83 per hour (measured): plans ignore the acceleration after a stop, so a follower on
    time meets a leader that is a fraction of a second late, waits for it, and its next plans
    start elsewhere than planned."""
    (tmp_path / "one").mkdir()
    (tmp_path / "three").mkdir()
    _, alone = _line_run(tmp_path / "one", 1, turn_s)
    scenario, log = _line_run(tmp_path / "three", 3, turn_s)
    assert alone.complete and log.complete, (alone.reason, log.reason)
    # what the fleet's cycle time allows: three times one AGV's throughput when it is alone
    # (its cycle includes acceleration, braking, turns and the planner's step boundaries)
    allowed = 3 * summary_row(alone)["throughput_per_hour"]
    got = summary_row(log)["throughput_per_hour"]
    assert got >= share * allowed, (got, allowed)
    legs = 24 * scenario.pitch_m                          # P -> D, the shortest route
    if scenario.fleet.turn_s == 0:
        assert 3600 * 3 / (2 * legs / scenario.fleet.speed_mps + 40) == pytest.approx(allowed,
                                                                                  rel=0.1)
    loaded = sum(v.distance_loaded_m for v in log.vehicles)
    tasks = sum(v.tasks_done for v in log.vehicles)
    assert loaded / tasks == pytest.approx(legs, rel=0.06)
    waited = state_seconds(log, "waiting_queue") + state_seconds(log, "waiting_station")
    assert waited > 0                                     # the line really formed
    # turns are driving, not waiting: an AGV alone plans no waits for traffic
    assert not [c for c in alone.conflicts if c.kind == "wait"]


# -- full queues, every AGV for one station, a charger queue spilling to waiting points -----
HALL = ["@" * 16] + ["@" + "." * 14 + "@"] * 6 + ["@" * 16]


@pytest.mark.slow
def test_every_agv_for_one_station_with_a_full_queue_waits_nearby_and_all_deliver(tmp_path):
    sites = """\
        [stations]
        P = { cell = [2, 3], queue = [[2, 2]] }
        D = [13, 3]
        [chargers.C1]
        cells = [[7, 6]]
        [waiting]
        W1 = [4, 1]
        W2 = [5, 1]
        [depots]
        D1 = [9, 6]
        D2 = [10, 6]
        D3 = [11, 6]
        D4 = [12, 6]
        D5 = [13, 6]
        """
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n" + "0,P,D\n" * 5)
    path = write_case(tmp_path, map_rows=HALL, sites=sites, count=5, hours=0.2,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n")
    scenario, log = run(path, tmp_path)
    assert log.complete, log.reason
    assert delivered(log) == 5
    assert state_seconds(log, "waiting_queue") > 0 and state_seconds(log, "waiting_station") > 0
    visits = [v for v in log.station_visits if v.station == "P"]
    assert len(visits) == 5 and all(v.left_s is not None for v in visits)
    # first come first served: slots granted in the order the AGVs asked
    order = sorted(visits, key=lambda v: (v.joined_s, v.slot_s))
    assert [v.slot_s for v in order] == sorted(v.slot_s for v in order)
    # the waits beyond the queue cell were at the two waiting points next to P, not at the
    # AGVs' own depots in the far east corner
    ends = set().union(*(routes.ends() for routes in log.routes.values()))
    assert {(4, 1), (5, 1)} <= ends


@pytest.mark.slow
def test_a_charger_queue_spills_to_waiting_points(tmp_path):
    sites = """\
        [stations]
        P = [2, 3]
        D = [13, 3]
        [chargers.C1]
        cells = [[7, 1]]
        queue = [[8, 1]]
        [waiting]
        W1 = [9, 1]
        W2 = [10, 1]
        [depots]
        D1 = [9, 6]
        D2 = [10, 6]
        D3 = [11, 6]
        D4 = [12, 6]
        """
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n600,P,D\n")
    path = write_case(tmp_path, map_rows=HALL, sites=sites, count=4, hours=0.6, soc=15,
                      capacity=200, tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra="[chargers.C1]\npower_kw = 3.0\n")
    scenario, log = run(path, tmp_path)
    assert log.complete, log.reason
    assert sorted({c.agv for c in log.charges}) == [1, 2, 3, 4]
    assert state_seconds(log, "waiting_charger") > 0
    assert delivered(log) == 1
    # standing on the charger's queue cell is waiting for the charger, not a station queue
    # (no station here has queue cells), and the charging sessions' queue waits count it
    assert state_seconds(log, "waiting_queue") == 0
    events = charging_event_rows(log, spans_by_agv(log))
    assert sum(e["queue_wait_s"] for e in events) == pytest.approx(
        state_seconds(log, "waiting_charger"))


# -- random layouts: complete, or refused at load time; never the watchdog -------------------
@st.composite
def layouts(draw):
    w, h = draw(st.integers(6, 10)), draw(st.integers(4, 7))
    free = [(x, y) for y in range(h) for x in range(w)]
    blocked = set(draw(st.lists(st.sampled_from(free), max_size=(w * h) // 6, unique=True)))
    cells = [c for c in free if c not in blocked]
    n_agv = draw(st.integers(1, 3))
    k = 2 + 1 + n_agv + 3  # stations, charger, depots, queue/waiting
    if len(cells) < k + 3:
        blocked = set()
        cells = free
    picks = draw(st.lists(st.sampled_from(cells), min_size=k, max_size=k, unique=True))
    rows = ["".join("@" if (x, y) in blocked else "." for x in range(w)) for y in range(h)]
    a, b, ch, *rest = picks
    depots, extra = rest[:n_agv], rest[n_agv:]
    q = draw(st.integers(0, 2))
    queue = extra[:q]
    waiting = extra[q:]
    cell = lambda c: f"[{c[0]}, {c[1]}]"  # noqa: E731
    sites = (f"[stations]\nA = {{ cell = {cell(a)}, queue = [{', '.join(map(cell, queue))}] }}\n"
             f"B = {cell(b)}\n[chargers.C1]\ncells = [{cell(ch)}]\n"
             + ("[waiting]\n" + "".join(f"W{i} = {cell(c)}\n" for i, c in enumerate(waiting))
                if waiting else "")
             + "[depots]\n" + "".join(f"D{i} = {cell(c)}\n" for i, c in enumerate(depots)))
    rate = draw(st.sampled_from([30, 120, 400]))
    return rows, sites, n_agv, rate


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(layouts())
def test_random_layouts_end_complete_or_are_refused_never_by_the_watchdog(tmp_path_factory, case):
    rows, sites, n_agv, rate = case
    tmp = tmp_path_factory.mktemp("case")
    tasks = ("[tasks]\n[[tasks.flow]]\nfrom = \"A\"\nto = \"B\"\nrate_per_h = %d\n"
             "[[tasks.flow]]\nfrom = \"B\"\nto = \"A\"\nrate_per_h = %d\n" % (rate, rate))
    path = write_case(tmp, map_rows=rows, sites=sites, count=n_agv, hours=0.15, tasks=tasks)
    try:
        scenario = load_scenario(path)
    except ScenarioError:
        return  # refused at load time, with file, line and reason
    log = run_shift(scenario, out_dir=str(tmp / "out"))
    assert "watchdog" not in kinds(log), log.reason
    assert log.complete, log.reason
    assert log.collisions == 0


@pytest.mark.slow
def test_an_agv_that_runs_flat_is_stranded_once_rescued_and_charged(tmp_path):
    sites = """\
        [stations]
        P = [2, 3]
        D = [13, 3]
        [chargers.C1]
        cells = [[7, 6]]
        [depots]
        D1 = [9, 6]
        """
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n0,P,D\n100,D,P\n")
    # 2 Wh at 5 % with a 400 W idle draw: gone in 18 s, long before the first trip ends (the
    # task is dispatched: reserve 0 %, charging threshold 1 %); later the idle draw empties
    # the pack of the idle AGV faster than the 60 s checks see it fall below the threshold
    path = write_case(tmp_path, map_rows=HALL, sites=sites, count=1, hours=1.0, soc=5,
                      capacity=40, tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra="[policy]\ncharge_below_pct = 1\nresume_above_pct = 60\n"
                            "reserve_pct = 0\nrescue_min = 10\n")
    path.write_text(path.read_text().replace("capacity_wh = 40\n",
                                             "capacity_wh = 40\nidle_w = 400\n"))
    scenario, log = run(path, tmp_path)
    assert log.complete, log.reason
    stranded = [c for c in log.conflicts if c.kind == "stranded"]
    assert len(stranded) == log.vehicles[0].depletions >= 1
    spans = [sp for sp in log.spans if sp.state == "stranded"]
    assert len(spans) == len(stranded)
    assert all(sp.end_s - sp.start_s == pytest.approx(600) for sp in spans
               if sp.end_s < 3600.0 - 1e-6)  # the rescue comes after rescue_min
    assert log.charges  # rescued, then charged
    v = log.vehicles[0]
    start = v.soc_start_pct / 100 * scenario.fleet.capacity_wh
    end = v.soc_end_pct / 100 * scenario.fleet.capacity_wh
    assert start + v.energy_charged_wh - v.energy_consumed_wh == pytest.approx(end, abs=1e-6)


@pytest.mark.slow
def test_a_signal_during_a_long_idle_stretch_stops_the_run_within_seconds(tmp_path):
    """A 720 h shift whose 6 tasks end after minutes: hundreds of idle hours follow (SimPy's
    samples, SUMO's catch-up in chunks of ``IDLE_CHUNK_S``); SIGINT must end the run at once
    (exit 130, the partial report), not when the stretch ends."""
    import signal
    import sys
    import time

    from tests.agv_des.test_reliability import _start_on_a_terminal

    root = pathlib.Path(__file__).resolve().parents[2]
    text = (root / "scenarios" / "paper_avoidance.toml").read_text()
    text = text.replace('"maps/avoidance.map"', f'"{root}/scenarios/maps/avoidance.map"')
    text = text.replace('"paper_avoidance.tasks.csv"', f'"{root}/scenarios/paper_avoidance.tasks.csv"')
    text = text.replace("hours = 0.25 ", "hours = 720 ")
    assert "hours = 720" in text
    (tmp_path / "long.toml").write_text(text)
    out = tmp_path / "out"
    proc, stderr = _start_on_a_terminal([sys.executable, "-m", "agv_des", "run",
                                         str(tmp_path / "long.toml"), "--out", str(out)],
                                        group=False)
    deadline = time.monotonic() + 120
    while "6 tasks done" not in stderr() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # a condition: every task delivered, only idle hours are left
    assert proc.poll() is None, stderr(final=True)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert time.monotonic() - t0 < 5.0, "the signal waited for the idle stretch to end"
    err = stderr(final=True)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted by SIGINT" in (out / "shift_summary.csv").read_text()


def test_recorded_routes_are_kept_as_pieces_bounded_by_the_map():
    import types

    import numpy as np

    from agv_des.sim.agv import ROUTE_FOLD, Agv
    from reports.spline import RouteBook, spline_pieces

    agv = Agv.__new__(Agv)   # record_route needs its list and the world's route book
    agv.idx, agv._new_routes = 7, []
    agv.world = types.SimpleNamespace(route_book=RouteBook())
    rng = np.random.default_rng(0)
    routes = []
    for _ in range(100):                      # routes between a few stations of a 6 x 6 area
        a, b = (int(v) for v in rng.integers(0, 6, size=2))
        routes.append([(a, 0), (a, 1), (a, 1)] + [(a, y) for y in range(2, 6)] +
                      [(x, 5) for x in range(a + 1, 6)] + [(5, y) for y in range(4, b - 1, -1)])
    sizes = []
    for rounds in range(4):
        for r in routes:
            agv.record_route(r)
        agv.fold_routes()
        sizes.append(agv.world.route_book.rows)
    assert len(agv._new_routes) == 0 and ROUTE_FOLD < len(routes)
    assert sizes[0] == sizes[-1] > 0          # driving the same aisles again costs nothing
    held = agv.world.route_book[7]
    assert np.array_equal(spline_pieces(held), spline_pieces(routes), equal_nan=True)
    assert held.ends() == {r[0] for r in routes} | {r[-1] for r in routes}


# -- a task for an AGV on its way to park (policy.redirect_parking) ----------------------------
PARK_LINE_SITES = """\
    [stations]
    S1 = [4, 3]
    S2 = [26, 3]
    [chargers.C1]
    cells = [[15, 5]]
    [depots]
    D1 = [1, 1]
    """


def _park_line(tmp: pathlib.Path, schedule: str, redirect: bool):
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tasks.csv").write_text("time_s,from,to\n" + schedule)
    path = write_case(tmp, map_rows=LINE, sites=PARK_LINE_SITES, count=1, hours=0.1,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra=f"[policy]\nredirect_parking = {str(redirect).lower()}\n")
    return run(path, tmp)


@pytest.mark.parametrize("redirect", [True, False])
def test_an_agv_on_its_way_to_park_turns_back_for_a_task(tmp_path, redirect):
    """One AGV delivers S1 -> S2 and sets off for its depot at the far west end; 8 s later a
    task from S2 comes. With ``redirect_parking`` it takes the task at once and turns back
    from its route (openTCS's parking orders are dispensable); without, it drives to the
    depot first and all the way back (measured: at S2 101.6 s after the task came)."""
    _, first = _park_line(tmp_path / "first", "0,S1,S2\n", redirect=False)
    done = first.tasks[0].delivered_s
    scenario, log = _park_line(tmp_path / "case", f"0,S1,S2\n{done + 8:.1f},S2,S1\n", redirect)
    assert log.complete, log.reason
    assert delivered(log) == 2 and log.collisions == 0
    task = log.tasks[1]
    to_pickup = task.arrived_pickup_s - task.created_s
    parking = [s for s in log.spans if s.state == "parking" and s.start_s >= done]
    if redirect:
        assert task.assigned_s == task.created_s
        # the branch: the first node three plan steps ahead, planned at the next boundary
        assert parking[0].end_s <= task.created_s + scenario.plan_step_s + 1e-6
        assert to_pickup < 40.0
    else:
        assert task.assigned_s > task.created_s + 30.0   # when it stood at the depot
        assert to_pickup > 90.0


def _watch_places(world) -> dict[str, object]:
    """Probes of ``world``'s parking places and queue-cell claims, filled as it runs:
    ``double_s``, the longest an AGV held two parking places; ``stray``, queue-cell claims
    not held by their AGV; ``elsewhere_s``, the longest a queue cell stayed claimed by an
    AGV neither standing on it nor driving to it.

    A turn for a place nearer the front on the way (lines.InLine._line_drive) claims the
    cell before its branch is planned (for at most a plan step) and gives the claim back
    when no branch is found; an AGV given a task on its way to park that finds no branch
    parks first and gives its claim up (it had leaked)."""
    seen: dict[str, object] = {"double_s": 0.0, "stray": [], "elsewhere_s": 0.0}
    since: dict[tuple[int, tuple[int, int]], float] = {}
    elsewhere: dict[tuple[int, tuple[int, int]], float] = {}

    def longest(key: str, open_: dict, now_held: set, now: float) -> None:
        for k in list(open_):
            if k not in now_held:
                del open_[k]
        for k in now_held:
            seen[key] = max(seen[key], now - open_.setdefault(k, now))

    def places():
        while True:
            yield world.env.timeout(10.0)
            double = {(a.idx, h.cell) for a in world.agvs
                      if sum(h.cell in world.parking.names for h in a.held) > 1
                      for h in a.held if h.cell in world.parking.names}
            longest("double_s", since, double, world.env.now)

    def claims():
        while True:
            yield world.env.timeout(1.0)
            away = set()
            for server in world.station_servers.values():
                for cell, agv in server.queue_holder.items():
                    a = world.agvs[agv - 1]
                    if cell not in [h.cell for h in a.held]:
                        seen["stray"].append((world.env.now, server.name, cell, agv))
                    if cell not in (a.cell, world.traffic.cells.get(agv)):
                        away.add((agv, cell))
            longest("elsewhere_s", elsewhere, away, world.env.now)

    world.env.process(places())
    world.env.process(claims())
    return seen


@pytest.mark.slow
def test_no_agv_keeps_two_parking_places_or_queue_cells_for_long(tmp_path):
    """factory_20 (2 h, seed 3) with AGVs given tasks on their way to park: an AGV holds two
    parking places only for the drive from one to the other. An AGV that left its route for a
    station whose queue cells were full had claimed a place beyond them, parked first and
    kept that claim (measured before the fix: 630 s on seed 1, 24 AGVs holding two places
    after 7.5 h on warehouse_100). Likewise a queue cell claimed for such an AGV that parked
    first and then got the slot: held 736 s here by an AGV working elsewhere, before the
    fix (2026-12-18)."""
    from agv_des.sim import World

    scenario = load_scenario(pathlib.Path(__file__).resolve().parents[2]
                             / "scenarios" / "factory_20.toml")
    world = World(scenario, seed=3, hours=2.0, out_dir=str(tmp_path))
    seen = _watch_places(world)
    try:
        log = world.run()
    finally:
        world.close()
    assert log.complete and scenario.policy.redirect_parking
    assert seen["double_s"] <= 120.0, seen["double_s"]
    assert not seen["stray"], seen["stray"][:5]
    assert seen["elsewhere_s"] <= 5.0, seen["elsewhere_s"]   # a plan step or two


def test_when_no_branch_is_ever_found_claims_are_given_back_and_the_shift_runs_whole(
        tmp_path, monkeypatch):
    """Every branch off a route under way is refused (the planner finds no route: faked
    here after the plan step a request takes), so every turn for a place nearer the front
    and every task on the way to park falls back. A queue cell claimed for such a turn goes
    back when the branch is not found; kept, the AGV drove on to its old place holding it,
    and the line behind could not move up into it. factory_20, 12 AGVs, seed 0, 1 h."""
    from agv_des.sim import World
    from agv_des.sim.lines import InLine

    refused = [0]

    def no_branch(self, goal, bp):
        yield self.world.env.timeout(self.world.traffic.step_s)
        refused[0] += 1
        return None

    monkeypatch.setattr(InLine, "_try_branch", no_branch)
    scenario = load_scenario(pathlib.Path(__file__).resolve().parents[2]
                             / "scenarios" / "factory_20.toml").with_overrides(fleet_count=12)
    world = World(scenario, seed=0, hours=1.0, out_dir=str(tmp_path))
    seen = _watch_places(world)
    try:
        log = world.run()
    finally:
        world.close()
    assert log.complete and refused[0] > 50, refused[0]   # 204 (2026-12-18)
    # 185 of 193 delivered, as with branches, the lead time 187 s against 155 s with them
    assert delivered(log) >= 0.93 * len(log.tasks)
    assert not seen["stray"], seen["stray"][:5]
    assert seen["elsewhere_s"] <= 5.0, seen["elsewhere_s"]


# -- moving up in a line while on the way there (agv_des/sim/lines.py) ------------------------
ON_THE_WAY_SITES = """\
    [stations]
    P = [2, 3]
    D = [8, 6]
    [chargers.C1]
    cells = [[7, 6]]
    [waiting]
    W1 = [1, 6]
    [depots]
    D1 = [13, 6]
    D2 = [13, 1]
    """


def test_a_loaded_agv_sent_to_wait_turns_for_the_drop_once_its_slot_is_granted(tmp_path):
    """Two tasks P -> D, 30 s apart. The second AGV, loaded, finds D held by the first
    (unloading) and, D having no queue cell, sets off for the parking place nearest to D
    (W1, in the far corner); D's slot is granted to it on the way, and it turns for D from
    the next node it can (measured: at D 16.0 s after the grant, 48.0 m driven). Driven to
    W1 first, as before lines.InLine._line_drive, it took 38.4 s and 64.0 m."""
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n0,P,D\n30,P,D\n")
    path = write_case(tmp_path, map_rows=HALL, sites=ON_THE_WAY_SITES, count=2, hours=0.1,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n")
    scenario, log = run(path, tmp_path)
    assert log.complete and delivered(log) == 2 and log.collisions == 0
    second = log.tasks[1]
    (visit,) = [v for v in log.station_visits if v.station == "D" and v.agv == second.agv]
    assert visit.slot_s > visit.joined_s + scenario.plan_step_s   # it did wait in D's line
    assert visit.arrived_s - visit.slot_s < 25.0
    (vehicle,) = [v for v in log.vehicles if v.agv == second.agv]
    assert vehicle.distance_m < 56.0


@pytest.mark.slow
def test_a_busy_floor_with_line_drives_runs_its_shift_whole(tmp_path):
    """factory_20 with 12 AGVs, charging contacts at every station, seed 2, 5 h: a busy
    floor with many line drives. With the line read at once after a line drive's route was
    planned, this run had ended at 4.88 h with an internal error (two AGVs sharing a start
    cell in the planner's view, 2026-12-18): two branches off one node in one batch, which
    the planner refuses; the traffic now plans the one due first
    (``test_traffic.test_of_two_branches_off_one_node_in_one_batch_...``)."""
    from agv_des.sim import World

    scenario = load_scenario(pathlib.Path(__file__).resolve().parents[2]
                             / "scenarios" / "factory_20.toml").with_overrides(params={
        "fleet.count": "12", **{f"stations.S{i:02d}.charge_kw": "0.6" for i in range(1, 11)}})
    world = World(scenario, seed=2, hours=5.0, out_dir=str(tmp_path))
    try:
        log = world.run()
    finally:
        world.close()
    assert log.complete, log.reason
    assert log.collisions == 0


def test_an_agv_served_again_on_its_slot_keeps_it_ahead_of_the_line():
    """places.Server.stay: AGV 1 unloaded on S's one slot and loads there next, while AGV 2
    waits in S's line. Its visit ends and the next starts on the same slot at once (it never
    left it); AGV 2 gets the slot only when AGV 1 drives away. Before, AGV 1 joined the
    line behind AGV 2 (dispatch docstring, *Look-ahead*)."""
    import simpy

    from agv_des.sim.places import Server

    env = simpy.Environment()
    visits = []
    s = Server(env, "S", "station", ((3, 3),), ((3, 4),), visits)
    first = s.join(1)
    waiting = s.join(2)
    assert first.slot == 0 and waiting.slot is None and s.line == [waiting]
    env.run(until=25.0)
    assert s.stay(2, (3, 3)) is None   # AGV 2 holds no slot
    assert s.stay(1, (3, 4)) is None   # not the cell of its slot
    again = s.stay(1, (3, 3))
    assert again is not None and again.slot == 0 and again.slot_s == 25.0
    assert s.holder == [again] and s.line == [waiting]
    assert [(v.agv, v.left_s) for v in visits] == [(1, 25.0)]
    env.run(until=45.0)
    s.release(again)
    assert waiting.slot == 0 and s.line == []
    assert [(v.agv, v.slot_s, v.left_s) for v in visits] == [(1, 0.0, 25.0), (1, 25.0, 45.0)]


WAIT_LINE_SITES = """\
    [stations]
    S1 = [4, 3]
    S2 = [26, 3]
    [chargers.C1]
    cells = [[15, 5]]
    [waiting]
    W1 = [4, 1]
    [depots]
    D1 = [27, 1]
    """


@pytest.mark.parametrize("park", ["nearest", "waiting"])
def test_park_waiting_sends_an_idle_agv_to_a_waiting_point_before_a_nearer_depot(tmp_path,
                                                                                    park):
    """One AGV carries S1 -> S2, its depot D1 beside S2, the waiting point W1 beside S1;
    a second task from S1 comes 200 s in. ``park = "waiting"``: after its drop it drives
    to W1 (a waiting point before any depot) and reaches S1 in seconds; ``"nearest"``: it
    parks at D1 and drives the hall's length back."""
    (tmp_path / "tasks.csv").write_text("time_s,from,to\n0,S1,S2\n200,S1,S2\n")
    path = write_case(tmp_path, map_rows=LINE, sites=WAIT_LINE_SITES, count=1, hours=0.12,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\n",
                      extra=f"[policy]\npark = \"{park}\"\n")
    scenario, log = run(path, tmp_path)
    assert log.complete and delivered(log) == 2 and scenario.policy.park == park
    first, second = log.tasks
    assert first.delivered_s < 150.0   # parked before the second task came
    approach = second.arrived_pickup_s - second.started_s
    if park == "waiting":
        assert approach < 10.0, approach
    else:
        assert approach > 30.0, approach
