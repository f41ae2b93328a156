"""The one statement of the trapezoid (drivers.motion.trapezoid_corners), in degrees and in a
Dynamixel's register units (drivers.dynamixel.units times its profiles with it)."""

import numpy as np
import pytest

from drivers.dynamixel.units import profile_fraction, profile_time_s, ticks_per_s, ticks_per_s2
from drivers.motion import trapezoid_corners, trapezoid_position, trapezoid_time_s

from ..numerics import EPS64


def test_corners_of_a_trapezoid_and_of_a_triangle_by_hand():
    # v = 60 deg/s, a = 120 deg/s²: reaching v takes 0.5 s and 15°
    t_acc, t_total, v_peak = trapezoid_corners(-90.0, 60.0, 120.0)  # the sign does not matter
    assert (float(t_acc), float(t_total), float(v_peak)) == (0.5, 2.0, 60.0)
    t_acc, t_total, v_peak = trapezoid_corners(10.0, 60.0, 120.0)  # too short to reach v
    assert float(v_peak) == pytest.approx(np.sqrt(10.0 * 120.0), rel=4 * EPS64)
    assert float(t_total) == pytest.approx(2 * float(t_acc), rel=4 * EPS64)
    assert trapezoid_corners(0.0, 60.0, 120.0) == (0.0, 0.0, 0.0)


def test_the_position_turns_at_the_corners():
    d = np.array([10.0, 30.0, 90.0])
    t_acc, t_total, v_peak = trapezoid_corners(d, 60.0, 120.0)
    np.testing.assert_array_equal(t_total, trapezoid_time_s(d, 60.0, 120.0))
    tol = 8 * EPS64 * float(d.max())  # a few roundings of values up to d
    np.testing.assert_allclose(trapezoid_position(t_acc, d, 60.0, 120.0), 0.5 * 120.0 * t_acc**2, rtol=0, atol=tol)
    np.testing.assert_allclose(trapezoid_position(t_total - t_acc, d, 60.0, 120.0), d - 0.5 * 120.0 * t_acc**2,
                               rtol=0, atol=tol)
    np.testing.assert_array_equal(trapezoid_position(t_total, d, 60.0, 120.0), d)
    # between the corners the velocity is v_peak: a finite difference in the middle of the cruise
    mid, h = 0.5 * t_total, 1e-3
    speed = (trapezoid_position(mid + h, d, 60.0, 120.0) - trapezoid_position(mid - h, d, 60.0, 120.0)) / (2 * h)
    # (the 10° move is a triangle and the 30° one just reaches v: neither cruises)
    assert float(speed[2]) == pytest.approx(float(v_peak[2]), rel=1e-9)
    assert float(v_peak[1]) == 60.0 and float(v_peak[0]) < 60.0


@pytest.mark.parametrize("ticks, velocity, acceleration", [(40000, 100, 10), (300, 100, 10), (-5000, 37, 3)])
def test_a_servos_profile_is_the_trapezoid_in_ticks(ticks, velocity, acceleration):
    v, a = ticks_per_s(velocity), ticks_per_s2(acceleration)
    assert profile_time_s(ticks, velocity, acceleration) == float(trapezoid_time_s(ticks, v, a))
    t = np.linspace(-0.1, 1.1, 121) * profile_time_s(ticks, velocity, acceleration)
    got = profile_fraction(t, ticks, velocity, acceleration)
    assert got.shape == t.shape  # vectorized over the times
    np.testing.assert_array_equal(got, trapezoid_position(t, abs(ticks), v, a) / abs(ticks))
    assert got[0] == 0.0 and got[-1] == 1.0 and np.all(np.diff(got) >= 0)


def test_a_servos_rectangle_and_no_profile():
    v = ticks_per_s(100)
    assert profile_time_s(1000, 100, 0) == 1000 / v  # acceleration 0: a rectangle
    np.testing.assert_allclose(profile_fraction([-1.0, 0.0, 0.5 * 1000 / v, 2 * 1000 / v], 1000, 100, 0),
                               [0.0, 0.0, 0.5, 1.0], rtol=2 * EPS64, atol=0)  # v·t/d: two roundings
    np.testing.assert_array_equal(profile_fraction([0.0, 1.0], 1000, 0, 10), [1.0, 1.0])  # velocity 0: no profile
    np.testing.assert_array_equal(profile_fraction([0.0, 1.0], 0, 100, 10), [1.0, 1.0])  # nowhere to go
