import numpy as np
import pytest

from drivers.errors import DeviceError, DeviceTimeoutError, LimitError
from simulator.devices import SimulatedAxisGroup

from .sim_rig import world


def test_virtual_clock_durations_equal_hand_computed_trapezoids():
    w = world(settle_s=0.25)
    axes = SimulatedAxisGroup(w)
    start = w.clock.now()
    # long move: 90° at 60 °/s, 120 °/s²: 0.5 s up, 1.0 s cruise, 0.5 s down
    axes.move({"light_azimuth": 90.0}, 10.0)
    assert w.clock.now() - start == pytest.approx(2.0 + 0.25)
    # short (triangular) move of 10° together with a 5° one: the slowest is 2·√(10/120)
    t0 = w.clock.now()
    axes.move({"light_azimuth": 80.0, "detector_azimuth": 5.0}, 10.0)
    assert w.clock.now() - t0 == pytest.approx(2 * np.sqrt(10 / 120) + 0.25)
    assert axes.positions_deg()["light_azimuth"] == 80.0


def test_limits_are_checked_before_anything_moves():
    w = world()
    axes = SimulatedAxisGroup(w)
    before, t = dict(w.joints), w.clock.now()
    with pytest.raises(LimitError, match=r"axis light_zenith: target 95 deg is outside the limits \[-85, 85\] deg"):
        axes.move({"light_azimuth": 10.0, "light_zenith": 95.0}, 10.0)
    assert w.joints == before and w.clock.now() == t
    with pytest.raises(DeviceError, match="no axis 'elbow'"):
        axes.move({"elbow": 1.0}, 10.0)


def test_timeout_stops_the_arms_part_way():
    w = world()
    axes = SimulatedAxisGroup(w)
    with pytest.raises(DeviceTimeoutError, match="more than the timeout"):
        axes.move({"light_azimuth": 170.0}, 1.0)
    assert 0 < w.joints["light_azimuth"] < 170.0
    assert w.clock.now() == pytest.approx(1.0)


def test_park_and_close():
    w = world()
    with SimulatedAxisGroup(w) as axes:
        axes.move({"light_zenith": 40.0}, 10.0)
        axes.park(10.0)
        assert axes.positions_deg()["light_zenith"] == 10.0
    assert axes.closed
