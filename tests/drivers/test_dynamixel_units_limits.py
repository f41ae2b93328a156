"""An axis's configured maxima in Dynamixel register units (drivers/dynamixel/units.py): rounded
down, capped, and a limit below one unit refused with a message naming the key and the smallest
value the servo can take."""

import re

import pytest

from drivers.axis_config import AxisConfig, AxisConfigError
from drivers.dynamixel.control_table import PROFILE_MAX_UNITS
from drivers.dynamixel.units import (
    acceleration_unit_deg_s2,
    profile_acceleration_units,
    profile_velocity_units,
    velocity_unit_deg_s,
)


def axis(**kw):
    base = dict(name="tilt", bus="b", id=1, model="XM430-W350", min_deg=-90, max_deg=90,
                max_velocity_deg_s=30.0, max_acceleration_deg_s2=100.0, gear_ratio=2.0)
    base.update(kw)
    return AxisConfig(**base)


def test_limits_round_down_to_whole_units_and_are_capped():
    a = axis()
    assert profile_velocity_units(a) == int(30.0 / velocity_unit_deg_s(a)) == 43  # 30 deg/s / 0.687 deg/s
    assert profile_acceleration_units(a) == int(100.0 / acceleration_unit_deg_s2(a)) == 9
    huge = axis(max_velocity_deg_s=1e9, max_acceleration_deg_s2=1e12)
    assert profile_velocity_units(huge) == profile_acceleration_units(huge) == PROFILE_MAX_UNITS


def test_a_velocity_below_one_unit_is_refused_naming_the_key():
    message = ("axis 'tilt': max_velocity_deg_s 0.5 deg/s is below the servo's smallest profile velocity "
               "0.687 deg/s at the joint")
    with pytest.raises(AxisConfigError, match=f"^{re.escape(message)}$") as caught:
        profile_velocity_units(axis(max_velocity_deg_s=0.5))
    assert (caught.value.axis, caught.value.field) == ("tilt", "max_velocity_deg_s")


def test_an_acceleration_below_one_unit_is_refused_naming_the_key():
    message = ("axis 'tilt': max_acceleration_deg_s2 10 deg/s^2 is below the servo's smallest profile acceleration "
               "10.73 deg/s^2 at the joint")
    with pytest.raises(AxisConfigError, match=f"^{re.escape(message)}$") as caught:
        profile_acceleration_units(axis(max_acceleration_deg_s2=10.0))
    assert caught.value.field == "max_acceleration_deg_s2"
