"""Joint units <-> Dynamixel register units (drivers/dynamixel/units.py): ticks, profile units, profile times."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.axis_config import AxisConfig, AxisConfigError
from drivers.dynamixel.units import (
    angle_to_ticks,
    profile_acceleration_units,
    profile_time_s,
    profile_velocity_units,
    ticks_per_s,
    ticks_per_s2,
    ticks_to_angle,
)


def axis(**kw):
    base = dict(name="a", bus="b", id=1, model="XM430-W350", min_deg=-90, max_deg=90,
                max_velocity_deg_s=30.0, max_acceleration_deg_s2=100.0)
    base.update(kw)
    return AxisConfig(**base)


def test_angle_ticks_formula():
    a = axis(gear_ratio=2.5, zero_offset_deg=-12.0)
    assert angle_to_ticks(a, 60.0) == round((60 + 12) * 2.5 * 4096 / 360) == 2048
    assert ticks_to_angle(a, 2048) == pytest.approx(60.0)
    assert angle_to_ticks(axis(), -30.0) == -341


@given(angle=st.floats(-90, 90), gear=st.floats(0.1, 50) | st.floats(-50, -0.1), zero=st.floats(-180, 180))
def test_angle_ticks_round_trip_within_half_a_tick(angle, gear, zero):
    a = axis(gear_ratio=gear, zero_offset_deg=zero)
    back = ticks_to_angle(a, angle_to_ticks(a, angle))
    assert abs(back - angle) <= 0.5 * 360 / 4096 / abs(gear) + 1e-9


@given(velocity=st.floats(1.4, 2000), acceleration=st.floats(21.5, 20000), gear=st.floats(1, 10))
def test_profile_units_round_down_and_never_to_zero(velocity, acceleration, gear):
    a = axis(gear_ratio=gear, max_velocity_deg_s=velocity, max_acceleration_deg_s2=acceleration)
    v, acc = profile_velocity_units(a), profile_acceleration_units(a)
    assert v >= 1 and acc >= 1
    if v < 32767:
        assert v * 0.229 * 6 / gear <= velocity * (1 + 1e-9) < (v + 1) * 0.229 * 6 / gear
    if acc < 32767:
        assert acc * 214.577 / 10 / gear <= acceleration * (1 + 1e-9) < (acc + 1) * 214.577 / 10 / gear


def test_exact_multiples_of_a_unit_are_not_lost_to_rounding():
    assert profile_velocity_units(axis(max_velocity_deg_s=0.229 * 6 * 7)) == 7
    with pytest.raises(AxisConfigError, match="max_acceleration_deg_s2 20 deg/s"):
        profile_acceleration_units(axis(max_acceleration_deg_s2=20.0))


def test_profile_time_shapes():
    v, a = ticks_per_s(100), ticks_per_s2(10)
    assert v == pytest.approx(100 * 0.229 / 60 * 4096) and a == pytest.approx(10 * 214.577 / 3600 * 4096)
    assert v / a == pytest.approx(0.064 * 100 / 10, rel=1e-3)  # e-manual: t1 = 64 ms x PV / PA
    d_switch = v * v / a
    assert profile_time_s(d_switch, 100, 10) == pytest.approx(2 * v / a)  # triangle meets trapezoid
    assert profile_time_s(4 * d_switch, 100, 10) == pytest.approx(4 * d_switch / v + v / a)
    assert profile_time_s(d_switch / 4, 100, 10) == pytest.approx(2 * math.sqrt(d_switch / 4 / a))
    assert profile_time_s(-1000, 100, 0) == pytest.approx(1000 / v)  # rectangular, either direction
    assert profile_time_s(1000, 0, 10) == 0.0 and profile_time_s(0, 100, 10) == 0.0
