import pytest

from planner.errors import ParameterError
from planner.priority import battery_order, distance_order, priority_order


def test_the_papers_battery_examples():
    # Section 2.2: 1-AGV 35 %, 2-AGV 50 %, 3-AGV 28 %, 4-AGV 47 % -> 3 > 1 > 4 > 2
    assert battery_order({1: 35, 2: 50, 3: 28, 4: 47}) == [3, 1, 4, 2]
    # Section 4.1: 41 / 45 / 25 / 30 % -> 3 > 4 > 1 > 2
    assert battery_order({1: 41, 2: 45, 3: 25, 4: 30}) == [3, 4, 1, 2]


def test_battery_ties_go_to_the_smaller_id():
    assert battery_order({7: 30.0, 2: 30.0, 5: 10.0}) == [5, 2, 7]


def test_urgent_override_goes_first_then_the_rule():
    # Section 4.2: a material shortage gives AGV 1 the top priority
    bat = {1: 90, 2: 20, 3: 50}
    assert priority_order([1, 2, 3], "battery", battery=bat.get) == [2, 3, 1]
    assert priority_order([1, 2, 3], "battery", battery=bat.get, urgent=(1,)) == [1, 2, 3]
    assert priority_order([1, 2, 3], "battery", battery=bat.get, urgent=(3, 1)) == [3, 1, 2]


def test_given_and_distance_orders():
    assert priority_order([4, 2, 9], "given") == [4, 2, 9]
    d = {4: 10, 2: 3, 9: 3}
    assert distance_order(d) == [2, 9, 4]
    assert priority_order([4, 2, 9], "distance", distance=d.get, urgent=(4,)) == [4, 2, 9]


def test_errors_name_the_problem():
    with pytest.raises(ParameterError, match="priority: expected one of battery, given, distance"):
        priority_order([1], "fastest")
    with pytest.raises(ParameterError, match="agent 2: battery: expected a finite number"):
        priority_order([1, 2], "battery", battery={1: 5.0, 2: None}.get)
    with pytest.raises(ParameterError, match="urgent: agent 7 is not among"):
        priority_order([1, 2], "given", urgent=(7,))
    with pytest.raises(ParameterError, match="unique"):
        priority_order([1, 1], "given")
