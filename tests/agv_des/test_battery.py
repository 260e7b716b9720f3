import math

import pytest

from agv_des.sim.battery import Battery, charge_energy_wh, charge_time_h


def _integrate(soc0, hours, cap, p, taper, n=200_000):
    s = soc0
    dt = hours / n
    for _ in range(n):
        pw = p if s < taper else p * (100 - s) / (100 - taper)
        s += pw * dt / cap * 100
    return s


def test_constant_power_below_taper():
    assert charge_time_h(20, 60, capacity_wh=1000, power_w=500, taper_above_pct=80) == pytest.approx(0.8)
    assert charge_energy_wh(20, 0.8, capacity_wh=1000, power_w=500, taper_above_pct=80) == pytest.approx(400)


def test_taper_matches_numerical_integration():
    h = charge_time_h(50, 95, capacity_wh=2000, power_w=1000, taper_above_pct=80)
    assert _integrate(50, h, 2000, 1000, 80) == pytest.approx(95, abs=0.01)
    wh = charge_energy_wh(50, h, capacity_wh=2000, power_w=1000, taper_above_pct=80)
    assert wh == pytest.approx(0.45 * 2000)
    assert math.isinf(charge_time_h(50, 100, capacity_wh=2000, power_w=1000, taper_above_pct=80))


def test_charging_in_chunks_equals_one_session():
    one = Battery(capacity_wh=1000, energy_wh=300, idle_w=20)
    many = Battery(capacity_wh=1000, energy_wh=300, idle_w=20)
    t = one.time_to_charge_s(90, power_w=800, taper_above_pct=75)
    one.charge(0, t, power_w=800, taper_above_pct=75)
    step = t / 7
    for k in range(7):
        many.charge(k * step, (k + 1) * step, power_w=800, taper_above_pct=75)
    assert one.soc == pytest.approx(90) and many.soc == pytest.approx(90)
    assert one.charged_wh == pytest.approx(many.charged_wh)


def test_energy_balance_and_flat_pack():
    b = Battery(capacity_wh=500, energy_wh=100, idle_w=36)
    b.drive(100, 400, 0.2)          # 1 Wh idle + 80 Wh driving
    assert b.energy_wh == pytest.approx(19)
    b.drive(200, 1000, 0.2)         # wants 201 Wh, 19 left: flat, counted
    assert b.energy_wh == 0 and b.depleted == 1 and b.flat
    assert b.unserved_wh == pytest.approx(201 - 19)
    b.drive(300, 10, 0.2)           # still flat: the same event, not a second one
    b.idle_until(400)
    assert b.depleted == 1
    b.charge(400, 4000, power_w=136, taper_above_pct=100)
    assert not b.flat
    b.drive(500, 1e6, 0.2)          # flat again after a charge: a second event
    assert b.depleted == 2
    b.top_up(600, 20)
    assert b.soc == pytest.approx(20) and not b.flat
    assert 100 + b.charged_wh - b.consumed_wh == pytest.approx(b.energy_wh)
    assert 0 <= b.soc <= 100
