"""A fly segment on the Dynamixel bus: start_move with FlySegment's per-axis profile (units
chosen together, so the path stays near the straight line), the stream to arrival, stop()
mid-stream from another thread; against the emulator on a shared VirtualClock."""

from __future__ import annotations

import math
import threading

import pytest

from drivers.dynamixel import PositionSample, StartedMove
from drivers.dynamixel.control_table import TICKS_PER_TURN
from drivers.dynamixel.units import path_deviation_deg
from drivers.fly import FlySegment
from simulator.clock import VirtualClock

from ..waiting import HANG_S, wait_until
from .dynamixel_bench import two_servos, zenith_and_azimuth

TICK_DEG = 360.0 / TICKS_PER_TURN


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock) as b:
        yield b


def off_line_deg(sample: PositionSample, segment: FlySegment) -> float:
    """How far the azimuth is from where the straight line puts it at the zenith's position."""
    s = (sample.positions_deg["zenith"] - segment.start_deg["zenith"]) / (segment.end_deg["zenith"] - segment.start_deg["zenith"])
    line = segment.start_deg["azimuth"] + s * (segment.end_deg["azimuth"] - segment.start_deg["azimuth"])
    return abs(sample.positions_deg["azimuth"] - line)


@pytest.mark.parametrize("velocity, share", [(12.0, 0.75), (10.0, 0.5), (20.0, 0.35)])
def test_a_fly_segment_runs_near_its_straight_line_as_predicted(bus, emu, clock, velocity, share):
    segment = FlySegment({"zenith": 0.0, "azimuth": 0.0}, {"zenith": 40.0, "azimuth": -40.0 * share}, velocity, 60.0)
    started = bus.start_move(segment.end_deg, segment.velocities_deg_s(), segment.accelerations_deg_s2())
    assert isinstance(started, StartedMove)
    units = {i: (emu.peek(i, "Profile Velocity"), emu.peek(i, "Profile Acceleration")) for i in (1, 2)}
    # never faster than asked on the lead; the other at its ratio of the lead
    assert started.velocity_deg_s["zenith"] <= velocity and started.velocity_deg_s["zenith"] >= 0.75 * velocity - 1.4
    assert units[2][0] in (math.floor(units[1][0] * share), math.ceil(units[1][0] * share))
    # the units each axis would get rounding down alone bend the path more (or as much)
    ticks = {"zenith": round(40.0 * 4096 / 360), "azimuth": round(-40.0 * share * 4096 / 360)}
    travel = {"zenith": 40.0, "azimuth": -40.0 * share}
    alone = {k: (math.floor(v / 1.374), max(1, math.floor(a / 21.4577)))
             for k, v, a in ((k, segment.velocities_deg_s()[k], segment.accelerations_deg_s2()[k]) for k in travel)}
    assert started.path_deviation_deg <= path_deviation_deg(ticks, travel, alone, "zenith") + 1e-9
    samples = list(bus.stream_positions())
    assert samples[-1].positions_deg == pytest.approx(segment.end_deg, abs=TICK_DEG)
    moving = [s for s in samples if 0.01 < s.positions_deg["zenith"] < 39.99]
    assert len(moving) > 20
    worst = max(off_line_deg(s, segment) for s in moving)
    # what the stream shows is what the units predict, within a tick of each reading
    assert worst <= started.path_deviation_deg + 2 * TICK_DEG
    assert worst >= 0.5 * started.path_deviation_deg - 2 * TICK_DEG


def test_stop_from_another_thread_ends_the_stream_cleanly_at_rest(bus, emu, clock):
    bus.start_move({"zenith": 80.0, "azimuth": -60.0}, {"zenith": 10.0, "azimuth": 7.5}, {"zenith": 60.0, "azimuth": 45.0})
    samples: list[PositionSample] = []
    errors: list[BaseException] = []

    def stream():
        try:
            for s in bus.stream_positions():
                samples.append(s)
        except BaseException as exc:  # the test fails on it below
            errors.append(exc)

    worker = threading.Thread(target=stream)
    worker.start()
    wait_until(lambda: len(samples) >= 5, "five samples of the stream")
    bus.stop()
    worker.join(HANG_S)
    assert not worker.is_alive() and errors == []
    last = samples[-1]
    assert not any(last.moving.values())
    assert 0.0 < last.positions_deg["zenith"] < 80.0 and -60.0 < last.positions_deg["azimuth"] < 0.0
    assert bus.axes["zenith"].setpoint_deg() == 80.0  # the last target sent
    # the arms stay where they stopped
    t = clock.now()
    clock.advance(5.0)
    assert bus.positions_deg() == pytest.approx(last.positions_deg, abs=TICK_DEG)
    assert clock.now() >= t + 5.0


def test_the_emulated_servo_follows_the_trapezoid_its_start_move_sets_in_time(bus, emu, clock):
    """What the wire-level bench integrates over: the servo's position at past instants, from
    the Profile Velocity/Acceleration the start_move wrote."""
    started = bus.start_move({"zenith": 30.0, "azimuth": 0.0}, {"zenith": 15.0}, {"zenith": 90.0})
    v, a = started.velocity_deg_s["zenith"], started.acceleration_deg_s2["zenith"]
    t0 = emu.servo(1).profile.t0
    clock.advance(started.predicted_s + 1.0)
    ta = v / a
    goal = round(30.0 / TICK_DEG) * TICK_DEG  # the goal in whole ticks
    for tau in (0.0, 0.5 * ta, ta, 1.0, started.predicted_s - 0.5 * ta, started.predicted_s, started.predicted_s + 0.5):
        if tau <= ta:
            want = 0.5 * a * tau * tau
        elif tau <= started.predicted_s - ta:
            want = 0.5 * a * ta * ta + v * (tau - ta)
        else:
            rest = max(0.0, started.predicted_s - tau)
            want = goal - 0.5 * a * rest * rest
        got = emu.positions_at(1, [t0 + tau])[0] * TICK_DEG
        assert got == pytest.approx(want, abs=1e-6 + 1e-9 * abs(want))
