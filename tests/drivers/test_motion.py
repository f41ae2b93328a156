"""The motion model (drivers/motion.py): trapezoidal profiles by hand, and a move of several axes together."""

import numpy as np
import pytest

from drivers.motion import move_time_s, trapezoid_position, trapezoid_time_s

from ..numerics import EPS64


def test_trapezoid_by_hand():
    # v = 60 deg/s, a = 120 deg/s²: reaching v takes 0.5 s and 15°
    assert trapezoid_time_s(10.0, 60.0, 120.0) == pytest.approx(2 * np.sqrt(10 / 120))  # triangle
    assert trapezoid_time_s(90.0, 60.0, 120.0) == pytest.approx(90 / 60 + 0.5)  # 0.5 + 1.0 + 0.5
    assert trapezoid_time_s(30.0, 60.0, 120.0) == pytest.approx(1.0)  # exactly the boundary
    assert trapezoid_time_s(0.0, 60.0, 120.0) == 0.0
    t = np.linspace(0, 2.0, 201)
    s = trapezoid_position(t, -90.0, 60.0, 120.0)
    assert s[0] == 0 and s[-1] == -90.0 and np.all(np.diff(s) <= 1e-12)
    assert trapezoid_position(0.5, 90.0, 60.0, 120.0) == pytest.approx(15.0)
    assert trapezoid_position(1.5, 90.0, 60.0, 120.0) == pytest.approx(75.0)
    assert trapezoid_position(0.25, 10.0, 60.0, 120.0) == pytest.approx(0.5 * 120 * 0.25**2)


def test_simultaneous_move_is_the_slowest_axis_plus_settle():
    start = {"a": 0.0, "b": 0.0}
    t = move_time_s(start, {"a": 90.0, "b": 10.0}, {"a": 60.0, "b": 60.0}, {"a": 120.0, "b": 120.0}, settle_s=0.2)
    assert t == pytest.approx(2.0 + 0.2)


@pytest.mark.parametrize("distance", [-90.0, -30.0, 0.5, 10.0, 30.0, 250.0])
def test_the_profile_never_exceeds_v_or_a_and_ends_at_the_distance_at_its_duration(distance):
    v, a = 60.0, 120.0
    total = float(trapezoid_time_s(distance, v, a))
    dt = total / 2000
    t = np.arange(2001) * dt
    s = trapezoid_position(t, distance, v, a)
    assert s[0] == 0.0 and s[-1] == pytest.approx(distance, abs=4 * EPS64 * abs(distance))
    assert trapezoid_position(total + 1.0, distance, v, a) == distance  # it stays there
    # finite differences: each rounding of s is at most eps·|d|, so a difference carries 2 eps·|d|
    rounding = 4 * EPS64 * abs(distance)
    speed = np.abs(np.diff(s)) / dt
    assert speed.max() <= v + rounding / dt
    assert np.abs(np.diff(s, 2)).max() / dt**2 <= a + 2 * rounding / dt**2
    assert np.all(np.sign(np.diff(s)) * np.sign(distance) >= 0)  # never backwards
    # a triangle peaks at √(d·a), below v; a trapezoid cruises at v
    peak = min(v, np.sqrt(abs(distance) * a))
    assert speed.max() == pytest.approx(peak, rel=2 * dt * a / peak)


def test_move_time_is_vectorized_over_moves_and_axes_without_a_target_stay():
    start = {"a": np.zeros(3), "b": np.array([0.0, 5.0, 100.0])}
    target = {"a": np.array([10.0, 90.0, 0.0])}  # "b" is not moved: its distance does not count
    v, acc = {"a": 60.0, "b": 1.0}, {"a": 120.0, "b": 1.0}
    got = move_time_s(start, target, v, acc, settle_s=0.5)
    expected = [2 * np.sqrt(10 / 120) + 0.5, 90 / 60 + 0.5 + 0.5, 0.5]
    assert got == pytest.approx(expected, rel=4 * EPS64)
    assert move_time_s(start, {}, v, acc, settle_s=0.25) == 0.25
