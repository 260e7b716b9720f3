import pytest

from networks import AgvType, build_network
from networks.errors import VehicleTypeError
from networks.vtype import VCLASS, vtype_element
from planner import Grid


def test_defaults_are_a_compact_factory_agv():
    t = AgvType()
    assert (t.length_m, t.width_m, t.max_speed_mps, t.accel_mps2, t.decel_mps2) == (
        1.0, 0.7, 1.0, 0.5, 0.5)
    assert t.emergency_decel_mps2 == 1.5
    el = vtype_element(t)
    assert el.get("vClass") == VCLASS == "custom1"
    assert (el.get("sigma"), el.get("speedDev")) == ("0", "0")  # deterministic


@pytest.mark.parametrize("kw, words", [
    ({"length_m": 0}, "vtype.length_m: expected a positive number"),
    ({"max_speed_mps": float("nan")}, "vtype.max_speed_mps"),
    ({"accel_mps2": True}, "vtype.accel_mps2"),
    ({"min_gap_m": -0.1}, "vtype.min_gap_m: expected a non-negative"),
    ({"decel_mps2": 2.0, "emergency_decel_mps2": 1.0}, "at least decel_mps2"),
    ({"id": "agv 1"}, "vtype.id"),
])
def test_bad_values_name_the_field(kw, words):
    with pytest.raises(VehicleTypeError, match=words):
        AgvType(**kw)


def test_faster_than_the_lanes_is_refused(tmp_path):
    with pytest.raises(VehicleTypeError, match="at most 10.0 m/s"):
        build_network(Grid.from_strings([".."]), out_dir=tmp_path,
                      vtype=AgvType(max_speed_mps=12.0))
