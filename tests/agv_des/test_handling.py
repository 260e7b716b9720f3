"""Handling times (agv_des/sim/handling.py), run with the real SUMO: a station's own times
(``[stations.<name>]``), triangular times drawn per visit, and the same draws for the k-th
visit at a station whatever the fleet size."""

from __future__ import annotations

import pathlib

import pytest

from tests.agv_des.test_places import LINE, PARK_LINE_SITES, run, write_case

LOAD = {"low": 10.0, "mode": 15.0, "high": 35.0}   # mean 20 s


def _case(tmp: pathlib.Path, count: int):
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tasks.csv").write_text("time_s,from,to\n" + "".join(
        f"{45 * i},S1,S2\n" for i in range(40)))
    extra = ("[stations.S1]\nload_s = { low = %(low)g, mode = %(mode)g, high = %(high)g }\n"
             % LOAD + "[stations.S2]\nunload_s = { low = 5, mode = 7, high = 9 }\n")
    path = write_case(tmp, map_rows=LINE, sites=PARK_LINE_SITES + "    D2 = [29, 1]\n",
                      count=count, hours=0.5,
                      tasks="[tasks]\nschedule = \"tasks.csv\"\nunload_s = 30\n", extra=extra)
    return run(path, tmp)


def _loads(log) -> list[float]:
    done = sorted((t for t in log.tasks if t.picked_s is not None), key=lambda t: t.picked_s)
    return [t.picked_s - t.arrived_pickup_s for t in done]


def test_a_station_draws_its_own_triangular_times_the_same_for_any_fleet(tmp_path):
    scenario, one = _case(tmp_path / "one", 1)
    _, two = _case(tmp_path / "two", 2)
    assert one.complete and two.complete
    a, b = _loads(one), _loads(two)
    assert len(a) >= 15 and len(b) > len(a)
    # the k-th load at S1 takes the same time with one AGV or two (common random numbers)
    assert a == pytest.approx(b[:len(a)], abs=1e-9)
    assert all(LOAD["low"] <= x <= LOAD["high"] for x in b)
    assert len(set(round(x, 6) for x in b)) == len(b)   # drawn afresh every visit
    assert sum(b) / len(b) == pytest.approx(20.0, abs=3.0)
    # the drop station's own times, not [tasks]'s 30 s; drawn from a stream of their own,
    # so S1's loads above did not depend on how the unloads at S2 interleaved with them
    unloads = [t.delivered_s - t.arrived_drop_s for t in two.tasks if t.delivered_s is not None]
    assert unloads and all(5.0 <= u <= 9.0 for u in unloads) and len(set(unloads)) > 1
    assert scenario.handling_s("S2", "load") == 20.0   # (neither S2's nor [tasks]' load set)
    assert scenario.handling_s("S1", "unload") == 30.0
