"""Conversions between joint units (degrees, deg/s, deg/s²) and Dynamixel register units.

Joint angle -> motor ticks in Extended Position Control Mode (4096 ticks per motor turn)::

    ticks = round((angle_deg - zero_offset_deg) * gear_ratio * 4096 / 360)

Profile Velocity is in 0.229 rev/min per unit and Profile Acceleration in 214.577 rev/min²
per unit (ROBOTIS e-manual, X-series control table); both are rounded *down* so the servo is
never faster than the configured limit, and an axis whose limit is below one unit is refused
(0 would mean "unlimited").

A profile's timing is :mod:`drivers.motion`'s trapezoid in ticks, ticks/s and ticks/s²
(imported when a profile is timed: numpy, which ``gonio status`` does without).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from ..axis_config import AxisConfig, AxisConfigError
from ..errors import LimitError
from .control_table import ACCELERATION_UNIT_RPM2, PROFILE_MAX_UNITS, TICKS_PER_TURN, VELOCITY_UNIT_RPM

if TYPE_CHECKING:
    import numpy as np

# Relative slack when flooring a unit count: a limit that is an exact multiple of the unit
# must not lose a unit to binary rounding (e.g. 1.374 deg/s -> 0.99999999 units).
_FLOOR_EPS = 1e-9


def angle_to_ticks(cfg: AxisConfig, angle_deg: float) -> int:
    """Motor position in ticks for a joint angle in degrees (round to nearest)."""
    return round(cfg.motor_turns(angle_deg) * TICKS_PER_TURN)


def ticks_to_angle(cfg: AxisConfig, ticks: float) -> float:
    """Joint angle in degrees for a motor position in ticks (a register's, or an unrounded shaft's)."""
    return cfg.joint_deg(ticks / TICKS_PER_TURN)


def ticks_per_s(velocity_units: int) -> float:
    """Motor speed in ticks/s for a Profile Velocity in units of 0.229 rev/min."""
    return velocity_units * VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_TURN


def ticks_per_s2(acceleration_units: int) -> float:
    """Motor acceleration in ticks/s² for a Profile Acceleration in units of 214.577 rev/min²."""
    return acceleration_units * ACCELERATION_UNIT_RPM2 / 3600.0 * TICKS_PER_TURN


def _floor_units(value: float) -> int:
    return math.floor(value * (1 + _FLOOR_EPS))


def velocity_unit_deg_s(cfg: AxisConfig) -> float:
    """One unit of Profile Velocity (0.229 rev/min of the motor) at the joint, deg/s."""
    return VELOCITY_UNIT_RPM * 6.0 / abs(cfg.gear_ratio)


def acceleration_unit_deg_s2(cfg: AxisConfig) -> float:
    """One unit of Profile Acceleration (214.577 rev/min² of the motor) at the joint, deg/s²."""
    return ACCELERATION_UNIT_RPM2 / 10.0 / abs(cfg.gear_ratio)


def _limit_units(cfg: AxisConfig, key: str, motor_value: float, motor_unit: float, smallest_deg: float,
                 quantity: str, unit: str) -> int:
    """A configured limit ``cfg.<key>`` (``motor_value`` at the motor) in register units of
    ``motor_unit``, rounded down, at most :data:`PROFILE_MAX_UNITS`; below one unit (``smallest_deg``
    at the joint, in ``unit``) an AxisConfigError naming the key."""
    units = _floor_units(motor_value / motor_unit)
    if units < 1:
        raise AxisConfigError(cfg.name, key, f"{getattr(cfg, key):g} {unit} is below the servo's smallest profile "
                              f"{quantity} {smallest_deg:.4g} {unit} at the joint")
    return min(units, PROFILE_MAX_UNITS)


def profile_velocity_units(cfg: AxisConfig) -> int:
    """Profile Velocity (112) for the axis's ``max_velocity_deg_s``, rounded down.

    Raises
    ------
    AxisConfigError
        If the limit is below one unit (0.229 rev/min of the motor), which the servo cannot
        honour (0 means "as fast as possible").
    """
    rpm = cfg.max_velocity_deg_s * abs(cfg.gear_ratio) / 6.0  # deg/s -> rev/min
    return _limit_units(cfg, "max_velocity_deg_s", rpm, VELOCITY_UNIT_RPM, velocity_unit_deg_s(cfg), "velocity",
                        "deg/s")


def profile_acceleration_units(cfg: AxisConfig) -> int:
    """Profile Acceleration (108) for the axis's ``max_acceleration_deg_s2``, rounded down.

    Raises
    ------
    AxisConfigError
        If the limit is below one unit (214.577 rev/min² of the motor).
    """
    rpm2 = cfg.max_acceleration_deg_s2 * abs(cfg.gear_ratio) * 10.0  # deg/s² -> rev/min²
    return _limit_units(cfg, "max_acceleration_deg_s2", rpm2, ACCELERATION_UNIT_RPM2, acceleration_unit_deg_s2(cfg),
                        "acceleration", "deg/s^2")


def requested_profile_units(cfg: AxisConfig, velocity_deg_s: float | None, acceleration_deg_s2: float | None,
                            configured: tuple[int, int], *, below_unit: bool = False) -> tuple[int, int]:
    """(velocity units, acceleration units) for a requested joint velocity and acceleration
    (None: the ``configured`` (velocity, acceleration) units), rounded down and never above
    the configured ones.

    Raises
    ------
    LimitError
        A request beyond the configured maxima or below one register unit — with
        ``below_unit`` (a straight path, whose slow axes may ask for less than a unit)
        anything > 0 is allowed and takes one unit.
    """
    units = []
    for value, maximum, per_unit, quantity, unit, most in (
            (velocity_deg_s, cfg.max_velocity_deg_s, velocity_unit_deg_s(cfg), "velocity", "deg/s", configured[0]),
            (acceleration_deg_s2, cfg.max_acceleration_deg_s2, acceleration_unit_deg_s2(cfg), "acceleration",
             "deg/s^2", configured[1])):
        if value is None:
            units.append(most)
            continue
        value = float(value)
        lowest = 0.0 if below_unit else per_unit
        if not (lowest <= value <= maximum and value > 0):  # False for NaN too
            raise LimitError(f"axis {cfg.name}", quantity, value, lowest, maximum, unit)
        units.append(max(1, min(_floor_units(value / per_unit), most, PROFILE_MAX_UNITS)))
    return units[0], units[1]


def profile_time_s(distance_ticks: float, velocity_units: int, acceleration_units: int) -> float:
    """Duration of a velocity-based profile from rest to rest, seconds.

    Trapezoidal when both units are nonzero (triangular when the distance is too short to
    reach the velocity: :func:`drivers.motion.trapezoid_time_s`), rectangular when the
    acceleration is 0 (e-manual, Profile Velocity(112)). A velocity of 0 ("no profile")
    returns 0.
    """
    d = abs(distance_ticks)
    if velocity_units <= 0 or d == 0:
        return 0.0
    v = ticks_per_s(velocity_units)
    if acceleration_units <= 0:
        return d / v
    from ..motion import trapezoid_time_s

    return float(trapezoid_time_s(d, v, ticks_per_s2(acceleration_units)))


# -- straight paths in joint space (fly scans) -------------------------------------------------
#: How far below the request a straight path's lead axis may be slowed to find register units
#: whose ratios keep the axes on the straight line (:func:`joint_profile_units`).
SLOWEST_FRACTION = 0.75
#: Time samples of a profile pair for :func:`path_deviation_deg`.
_DEVIATION_SAMPLES = 200


def profile_fraction(t_s: float | np.ndarray, distance_ticks: float, velocity_units: int,
                     acceleration_units: int) -> np.ndarray:
    """Fraction 0 ... 1 of a rest-to-rest profile's travel done ``t_s`` after its start,
    vectorized over ``t_s``: the servo's trapezoid or triangle from its register units
    (:func:`drivers.motion.trapezoid_position`), a rectangle when the acceleration is 0."""
    import numpy as np

    from ..motion import trapezoid_position

    t = np.asarray(t_s, dtype=float)
    d = abs(distance_ticks)
    if d == 0 or velocity_units <= 0:
        return np.ones_like(t)
    v = ticks_per_s(velocity_units)
    if acceleration_units <= 0:
        return np.clip(v * t / d, 0.0, 1.0)
    fraction: np.ndarray = trapezoid_position(t, d, v, ticks_per_s2(acceleration_units)) / d
    return fraction


def _axis_deviation_deg(distance_ticks: float, travel_deg: float, units: tuple[int, int], lead_distance_ticks: float,
                        lead_units: tuple[int, int]) -> float:
    """One axis's worst distance [deg] from where the straight line puts it, at the lead's position."""
    import numpy as np

    end = max(profile_time_s(distance_ticks, *units), profile_time_s(lead_distance_ticks, *lead_units))
    if end <= 0:
        return 0.0
    t = end * np.arange(_DEVIATION_SAMPLES + 1) / _DEVIATION_SAMPLES
    f = profile_fraction(t, distance_ticks, *units) - profile_fraction(t, lead_distance_ticks, *lead_units)
    return float(np.max(np.abs(f))) * abs(travel_deg)


def path_deviation_deg(distances_ticks: dict, travel_deg: dict, units: dict, lead: str) -> float:
    """The worst distance [deg at the joint] of any axis from the straight joint-space line,
    at the same position of the ``lead`` axis, while the servos run their profiles from the
    register ``units`` ({axis: (velocity, acceleration)}) over ``distances_ticks`` (motor
    ticks) — ``travel_deg`` is each axis's travel at the joint. 0 when the profiles are
    exact scalings of the lead's."""
    return max((_axis_deviation_deg(distances_ticks[k], travel_deg[k], units[k], distances_ticks[lead], units[lead])
                for k in distances_ticks if k != lead), default=0.0)


def joint_profile_units(requested: dict, maxima: dict, distances_ticks: dict, travel_deg: dict,
                        lead: str) -> tuple[dict, float]:
    """Register units for axes that must stay on a straight joint-space line, and the worst
    deviation from it (:func:`path_deviation_deg`) they leave.

    The registers are coarse (a velocity unit is 1.374 deg/s of the motor, an acceleration
    unit 21.5 deg/s²), so rounding each axis down on its own breaks the ratios a straight
    path needs (7.3 and 3.6 units -> 7 and 3: the second axis 14 % slow, degrees off the
    line on a long segment). Here the lead's units are searched downwards from the request
    (never faster, not below :data:`SLOWEST_FRACTION` of it); for each, every other axis
    takes whichever of the units either side of the lead's times its requested ratio (at
    least 1, at most its maximum) keeps it closest to the line — each axis's deviation
    depends only on its own units and the lead's — and the lead units with the smallest
    worst deviation win (the fastest on a tie).

    Parameters
    ----------
    requested : dict of str to (float, float)
        Per axis, the requested (velocity, acceleration) in register units, unrounded.
    maxima : dict of str to (int, int)
        Per axis, the most units allowed (the configured profile).
    distances_ticks, travel_deg : dict of str to float
        The move of each axis in motor ticks and at the joint.
    lead : str
        The axis whose requested velocity is the largest; the others follow its ratios.
    """
    rv, ra = requested[lead]
    top_v, top_a = (max(1, min(math.floor(x * (1 + _FLOOR_EPS)), m)) for x, m in zip((rv, ra), maxima[lead]))
    best = None
    for v_lead in range(top_v, min(top_v, max(1, math.ceil(rv * SLOWEST_FRACTION))) - 1, -1):
        for a_lead in range(top_a, min(top_a, max(1, math.ceil(ra * SLOWEST_FRACTION))) - 1, -1):
            units, worst = {lead: (v_lead, a_lead)}, 0.0
            for k, (v, a) in requested.items():
                if k == lead:
                    continue
                options = {(min(max(1, vu), maxima[k][0]), min(max(1, au), maxima[k][1]))
                           for vu in (math.floor(v_lead * v / rv), math.ceil(v_lead * v / rv))
                           for au in (math.floor(a_lead * a / ra), math.ceil(a_lead * a / ra))}
                scored = sorted((_axis_deviation_deg(distances_ticks[k], travel_deg[k], u, distances_ticks[lead],
                                                     (v_lead, a_lead)), u) for u in options)
                units[k] = scored[0][1]
                worst = max(worst, scored[0][0])
            if best is None or worst < best[1] - 1e-12:
                best = (units, worst)
    assert best is not None  # both ranges start at the top units, so the first pair tried is kept
    return best
