import pytest

from planner.errors import ValidationError
from planner.grid import Grid
from planner.prioritized import Agent
from planner.reservations import Plan
from planner.validate import validate, violations

OPEN = Grid.from_strings(["....", "....", "...."])


def _raises(plans, *, match, agent, t, **kw):
    with pytest.raises(ValidationError, match=match) as info:
        validate(kw.pop("grid", OPEN), plans, **kw)
    assert (info.value.agent, info.value.t) == (agent, t)


def test_valid_plans_pass():
    plans = [Plan(1, 0, [(0, 0), (1, 0), (2, 0)]), Plan(2, 0, [(0, 1), (0, 1), (1, 1), (1, 2)])]
    validate(OPEN, plans, agents=[Agent(1, (0, 0), (2, 0)), Agent(2, (0, 1), (1, 2))])
    assert violations(OPEN, plans) == []


def test_continuity_free_cells_start_and_goal():
    _raises([Plan(1, 0, [(0, 0), (2, 0)])], match="not a legal 4-connected move", agent=1, t=0)
    _raises([Plan(1, 0, [(0, 0), (1, 1)])], match="not a legal", agent=1, t=0)
    validate(OPEN, [Plan(1, 0, [(0, 0), (1, 1)])], connectivity=8)
    wall = Grid.from_strings([".@", ".."])
    _raises([Plan(1, 3, [(0, 0), (1, 0)])], grid=wall, match=r"cell \(1, 0\) is blocked", agent=1, t=4)
    # no corner cutting: (0,0) -> (1,1) passes the blocked corner (1,0)
    _raises([Plan(1, 0, [(0, 0), (1, 1)])], grid=wall, connectivity=8, match="not a legal", agent=1, t=0)
    _raises([Plan(1, 0, [(0, 0), (1, 0)])], agents=[Agent(1, (0, 0), (2, 0))],
            match=r"ends at \(1, 0\), expected the goal \(2, 0\)", agent=1, t=1)
    _raises([Plan(1, 2, [(0, 0), (1, 0)])], agents=[Agent(1, (0, 0), (1, 0))],
            match="expected .* at t=0", agent=1, t=2)
    _raises([], agents=[Agent(4, (0, 0), (1, 0))], match="agent 4: no plan", agent=4, t=0)


def test_vertex_conflict_and_parked_goal():
    a = Plan(1, 0, [(0, 0), (1, 0), (2, 0)])
    b = Plan(2, 0, [(1, 1), (1, 0)])
    _raises([a, b], match=r"agent 2 at t=1: cell \(1, 0\) is occupied by agent 1", agent=2, t=1)
    # agent 1 parks on (2, 0) from t=2: passing there at t=7 is a collision
    c = Plan(3, 5, [(2, 2), (2, 1), (2, 0), (3, 0)])
    _raises([a, c], match=r"agent 3 at t=7: cell \(2, 0\) is occupied by agent 1", agent=3, t=7)


def test_safety_window_inside_rejected_just_outside_accepted():
    high = Plan(1, 0, [(0, 1), (1, 1), (2, 1), (3, 1)])          # on (1, 1) at t=1
    for dt in (0, 1, 2, 3):
        # the low-priority AGV reaches (1, 1) at t = 1 + dt + 1: just outside the window
        ok = Plan(2, 0, [(1, 0)] * (dt + 2) + [(1, 1), (1, 2)])
        validate(OPEN, [high, ok], dt_steps=dt)
        inside = Plan(2, 0, [(1, 0)] * (dt + 1) + [(1, 1), (1, 2)])   # at t = 1 + dt
        _raises([high, inside], dt_steps=dt, match="window", agent=2, t=1 + dt)


def test_swap_and_diagonal_crossing():
    a = Plan(1, 0, [(0, 0), (1, 0), (2, 0)])
    b = Plan(2, 0, [(1, 0), (0, 0), (0, 1)])
    _raises([a, b], match=r"swap \(0, 0\) <-> \(1, 0\)", agent=2, t=0)
    d1 = Plan(1, 0, [(0, 0), (1, 1), (2, 1)])
    d2 = Plan(2, 0, [(1, 0), (0, 1), (0, 2)])
    _raises([d1, d2], connectivity=8, match="crosses the diagonal move of agent 1", agent=2, t=0)
    later = Plan(2, 0, [(1, 0), (1, 0), (0, 1), (0, 2)])
    validate(OPEN, [d1, later], connectivity=8)
    _raises([d1, later], connectivity=8, dt_steps=1, match="crosses the diagonal", agent=2, t=1)


def test_the_earliest_violation_is_reported_and_the_rest_counted():
    a = Plan(1, 0, [(0, 0), (1, 0), (2, 0), (3, 0)])
    b = Plan(2, 0, [(2, 1), (2, 0), (2, 0)])          # on (2, 0) from t=1; agent 1 arrives at t=2
    c = Plan(3, 0, [(3, 1), (3, 1), (3, 1), (3, 0)])  # t=3, also parked-on
    found = violations(OPEN, [a, b, c])
    assert [v.t for v in found] == sorted(v.t for v in found) and found[0].t == 2
    with pytest.raises(ValidationError, match="more"):
        validate(OPEN, [a, b, c])
