"""AxisConfig (shared by every axis driver): validation messages name the axis and the field."""

import dataclasses

import pytest

from drivers.axis_config import AxisConfig, AxisConfigError

GOOD = dict(name="light_zenith", bus="arm", id=3, model="XM430-W350", min_deg=-90, max_deg=90,
            max_velocity_deg_s=30, max_acceleration_deg_s2=120)


def test_defaults_and_numbers_become_floats():
    c = AxisConfig(**GOOD)
    assert (c.gear_ratio, c.zero_offset_deg, c.tolerance_deg, c.park_deg, c.on_close) == (1.0, 0.0, 0.2, 0.0, "torque-off")
    assert isinstance(c.min_deg, float) and c.max_velocity_deg_s == 30.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.min_deg = 0.0


@pytest.mark.parametrize("key, value, message", [
    ("name", "", "axis '': name '' must be a non-empty string"),
    ("bus", 3, "bus 3 must be a non-empty string"),
    ("model", " ", "model ' ' must be a non-empty string"),
    ("id", 253, "id 253 must be an integer in [0, 252]"),
    ("id", True, "id True must be an integer"),
    ("id", 1.0, "id 1.0 must be an integer"),
    ("gear_ratio", 0, "gear_ratio 0 must be nonzero"),
    ("gear_ratio", float("inf"), "gear_ratio inf must be a finite number"),
    ("zero_offset_deg", "5", "zero_offset_deg '5' must be a finite number"),
    ("min_deg", 90, "min_deg 90 must be below max_deg 90"),
    ("max_velocity_deg_s", 0, "max_velocity_deg_s 0 deg/s must be > 0"),
    ("max_acceleration_deg_s2", -1, "max_acceleration_deg_s2 -1 deg/s^2 must be > 0"),
    ("tolerance_deg", 0.0, "tolerance_deg 0 deg must be > 0"),
    ("park_deg", 95, "park_deg 95 deg is outside the limits [-90, 90] deg"),
    ("on_close", "brake", "on_close 'brake' must be one of ('torque-off', 'park')"),
])
def test_invalid_values_name_axis_field_value_and_expectation(key, value, message):
    with pytest.raises(AxisConfigError) as info:
        AxisConfig(**(GOOD | {key: value}))
    assert message in str(info.value)
    assert info.value.field == key
    if key != "name":
        assert str(info.value).startswith("axis 'light_zenith': ")


def test_from_table_takes_exactly_the_rig_file_keys():
    table = {k: v for k, v in GOOD.items() if k != "name"} | {"on_close": "park", "park_deg": 10}
    c = AxisConfig.from_table("light_zenith", table)
    assert c.on_close == "park" and c.name == "light_zenith"
    with pytest.raises(AxisConfigError, match="axis 'x': speed is not a known key"):
        AxisConfig.from_table("x", table | {"speed": 3})
    with pytest.raises(AxisConfigError, match="axis 'x': max_deg is required but missing"):
        AxisConfig.from_table("x", {k: v for k, v in table.items() if k != "max_deg"})


def test_motor_turns_and_back():
    c = AxisConfig(**(GOOD | {"gear_ratio": -2.0, "zero_offset_deg": 15.0}))
    assert c.motor_turns(105.0) == pytest.approx(-0.5)
    assert c.joint_deg(-0.5) == pytest.approx(105.0)
