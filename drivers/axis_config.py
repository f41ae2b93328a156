"""Configuration of one rotary axis, shared by every axis driver (Dynamixel or not).

A rig file describes each joint in an ``[axes.NAME]`` table whose keys are exactly the fields
of :class:`AxisConfig` (without ``name``, which is the table's name). The dataclass validates
itself on construction, so a bad rig file fails on load with a message that names the axis,
the field, the value and what was expected, before any hardware is touched.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from typing import Any, Mapping

ON_CLOSE_CHOICES = ("torque-off", "park")
"""What ``close()`` does after stopping: release the joint, or drive it to ``park_deg``."""


class AxisConfigError(ValueError):
    """An axis configuration value is invalid. ``axis`` and ``field`` name where."""

    def __init__(self, axis: str, field: str, message: str) -> None:
        self.axis, self.field = axis, field
        super().__init__(f"axis {axis!r}: {field} {message}")


@dataclass(frozen=True, kw_only=True)
class AxisConfig:
    """One rotary joint, in degrees at the joint.

    Parameters
    ----------
    name : str
        Axis name used everywhere else (plans, logs, errors), e.g. ``"light_zenith"``.
    bus : str
        Name of the bus (serial port entry of the rig file) the axis is on.
    id : int
        Device address on that bus (Dynamixel: 0-252).
    model : str
        Device model, e.g. ``"XM430-W350"``; the driver checks it against the hardware.
    gear_ratio : float
        Motor turns per joint turn (negative reverses the direction); nonzero.
    zero_offset_deg : float
        Joint angle, in degrees, at which the motor reads zero.
    min_deg, max_deg : float
        Soft limits at the joint, degrees; ``min_deg < max_deg``.
    max_velocity_deg_s : float
        Profile velocity limit at the joint, degrees per second; > 0.
    max_acceleration_deg_s2 : float
        Profile acceleration limit at the joint, degrees per second squared; > 0.
    tolerance_deg : float
        Arrival tolerance at the joint, degrees; > 0.
    park_deg : float
        Rest position, degrees, inside the limits.
    on_close : {"torque-off", "park"}
        What ``close()`` does after stopping.
    """

    name: str
    bus: str
    id: int
    model: str
    gear_ratio: float = 1.0
    zero_offset_deg: float = 0.0
    min_deg: float
    max_deg: float
    max_velocity_deg_s: float
    max_acceleration_deg_s2: float
    tolerance_deg: float = 0.2
    park_deg: float = 0.0
    on_close: str = "torque-off"

    def __post_init__(self) -> None:
        axis = self.name if isinstance(self.name, str) else repr(self.name)
        if not isinstance(self.name, str) or not self.name.strip():
            raise AxisConfigError(axis, "name", f"{self.name!r} must be a non-empty string")
        for key in ("bus", "model"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value.strip():
                raise AxisConfigError(axis, key, f"{value!r} must be a non-empty string")
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 0 <= self.id <= 252:
            raise AxisConfigError(axis, "id", f"{self.id!r} must be an integer in [0, 252]")
        # TOML gives ints for "90"; store floats so arithmetic and repr are uniform.
        for key in ("gear_ratio", "zero_offset_deg", "min_deg", "max_deg", "max_velocity_deg_s",
                    "max_acceleration_deg_s2", "tolerance_deg", "park_deg"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise AxisConfigError(axis, key, f"{value!r} must be a finite number")
            object.__setattr__(self, key, float(value))
        if self.gear_ratio == 0:
            raise AxisConfigError(axis, "gear_ratio", "0 must be nonzero (motor turns per joint turn)")
        if not self.min_deg < self.max_deg:
            raise AxisConfigError(axis, "min_deg", f"{self.min_deg:g} must be below max_deg {self.max_deg:g}")
        for key, unit in (("max_velocity_deg_s", "deg/s"), ("max_acceleration_deg_s2", "deg/s^2"),
                          ("tolerance_deg", "deg")):
            if getattr(self, key) <= 0:
                raise AxisConfigError(axis, key, f"{getattr(self, key):g} {unit} must be > 0")
        if not self.min_deg <= self.park_deg <= self.max_deg:
            raise AxisConfigError(axis, "park_deg", f"{self.park_deg:g} deg is outside the limits "
                                  f"[{self.min_deg:g}, {self.max_deg:g}] deg")
        if self.on_close not in ON_CLOSE_CHOICES:
            raise AxisConfigError(axis, "on_close", f"{self.on_close!r} must be one of {ON_CLOSE_CHOICES}")

    @classmethod
    def from_table(cls, name: str, table: Mapping[str, Any]) -> "AxisConfig":
        """Build from a rig file's ``[axes.NAME]`` table; unknown or missing keys are errors.

        Parameters
        ----------
        name : str
            The table's name (the axis name).
        table : mapping
            The table's keys and values, as :mod:`tomllib` gives them.
        """
        known = {f.name for f in fields(cls)} - {"name"}
        unknown = sorted(set(table) - known)
        if unknown:
            raise AxisConfigError(name, unknown[0], f"is not a known key; expected some of {sorted(known)}")
        required = {f.name for f in fields(cls) if f.default is MISSING} - {"name"}
        missing = sorted(required - set(table))
        if missing:
            raise AxisConfigError(name, missing[0], "is required but missing")
        return cls(name=name, **table)

    # -- conversions used by motor drivers --------------------------------------------------
    def motor_turns(self, joint_deg: float) -> float:
        """Motor shaft turns (from the motor's zero) for a joint angle in degrees."""
        return (joint_deg - self.zero_offset_deg) * self.gear_ratio / 360.0

    def joint_deg(self, motor_turns: float) -> float:
        """Joint angle in degrees for motor shaft turns (inverse of :meth:`motor_turns`)."""
        return motor_turns * 360.0 / self.gear_ratio + self.zero_offset_deg
