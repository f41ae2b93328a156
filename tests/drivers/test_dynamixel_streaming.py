"""Streamed moves of the Dynamixel bus (fly scans): start_move at a velocity, then
stream_positions, against the emulator over a pty on a shared VirtualClock."""

import math

import pytest

from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.control_table import TICKS_PER_TURN
from drivers.dynamixel.units import angle_to_ticks, ticks_per_s, ticks_per_s2
from drivers.errors import DeviceError, DeviceTimeoutError, HardwareFault, LimitError
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p

from .dynamixel_bench import BAUD, SERVOS, two_servos, zenith_and_azimuth
from .dynamixel_bench import axis_config as cfg

TICK_DEG = 360.0 / TICKS_PER_TURN  # gear ratio 1: one motor tick at the joint
MOTION = 122  # Moving..Present Position, the block a stream sample reads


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


def trapezoid(start: float, goal: float, t0: float, v: float, a: float):
    """Position (ticks) against time of a rest-to-rest trapezoidal profile, computed here."""
    d, sign = abs(goal - start), (1.0 if goal >= start else -1.0)
    if d <= v * v / a:
        ta, tf, v = math.sqrt(d / a), 0.0, math.sqrt(d * a)
    else:
        ta, tf = v / a, d / v - v / a

    def x(t: float) -> float:
        tau = min(max(t - t0, 0.0), 2 * ta + tf)
        if tau < ta:
            s = 0.5 * a * tau * tau
        elif tau < ta + tf:
            s = 0.5 * v * ta + v * (tau - ta)
        else:
            rest = 2 * ta + tf - tau
            s = d - 0.5 * a * rest * rest
        return start + sign * s
    return x, 2 * ta + tf, v


def motion_reads(emu, instruction):
    return [k for k in emu.received(instruction) if k.params[:2] == MOTION.to_bytes(2, "little")]


def test_start_move_returns_at_once_and_the_stream_follows_the_trapezoid(bus, emu, clock):
    started = bus.start_move({"zenith": 60.0, "azimuth": 30.0}, velocity_deg_s=45.0)
    # 45 deg/s = 7.5 rpm = 32.75 units -> 32 (never faster); acceleration as configured (16).
    assert emu.peek(1, "Profile Velocity") == emu.peek(2, "Profile Velocity") == 32
    assert emu.peek(1, "Profile Acceleration") == 16
    assert started.velocity_deg_s["zenith"] == pytest.approx(32 * 0.229 * 6)
    assert started.acceleration_deg_s2["azimuth"] == pytest.approx(16 * 214.577 / 10)
    assert started.start_deg == {"zenith": 0.0, "azimuth": 0.0}
    assert clock.now() - started.t_start_s < 0.1 < started.predicted_s  # it did not wait for arrival
    profiles = {i: emu.servo(i).profile for i in (1, 2)}
    assert started.predicted_s == pytest.approx(max(pr.duration for pr in profiles.values()), abs=1e-6)
    emu.clear_log()

    samples = list(bus.stream_positions())

    assert len(motion_reads(emu, p.SYNC_READ)) == len(samples) > 20
    assert not motion_reads(emu, p.READ)
    times = [t for t, _ in samples]
    assert all(b > a for a, b in zip(times, times[1:]))
    for name, dxl_id, goal in (("zenith", 1, 60.0), ("azimuth", 2, 30.0)):
        track = [pos[name] for _, pos in samples]
        assert all(b >= a for a, b in zip(track, track[1:]))
        assert track[0] < track[-1]
        x, duration, v = trapezoid(0.0, angle_to_ticks(bus.axes[name].config, goal), profiles[dxl_id].t0,
                                   ticks_per_s(32), ticks_per_s2(16))
        v_deg = v * TICK_DEG
        for s in samples:
            w0, w1 = s.windows_s[name]
            assert w0 <= s.t_s <= w1 and s.times_s[name] == s.t_s
            # the servo sampled somewhere in the round trip; its reading is rounded to a tick
            assert x(w0) * TICK_DEG - TICK_DEG <= s.positions_deg[name] <= x(w1) * TICK_DEG + TICK_DEG
            assert abs(s.positions_deg[name] - x(s.t_s) * TICK_DEG) <= TICK_DEG + v_deg * (w1 - w0) / 2
    # The stream ended with the sample that saw both arrive, no later.
    last = samples[-1]
    assert last.positions_deg == pytest.approx({"zenith": 60.0, "azimuth": 30.0}, abs=TICK_DEG)
    assert not any(last.moving.values()) and any(samples[-2].moving.values())
    assert last.t_s >= started.t_start_s + started.predicted_s - 0.05


@pytest.mark.parametrize("fault", ["drop", "corrupt"])
def test_a_lost_reply_mid_stream_is_read_alone(bus, emu, clock, fault):
    bus.start_move({"zenith": 20.0, "azimuth": -20.0}, velocity_deg_s=60.0)
    emu.clear_log()
    stream = bus.stream_positions()
    before = [next(stream) for _ in range(3)]
    getattr(emu, f"{fault}_replies")(1, dxl_id=2)
    hit = next(stream)
    rest = list(stream)
    samples = before + [hit] + rest
    assert len(motion_reads(emu, p.SYNC_READ)) == len(samples)
    alone = motion_reads(emu, p.READ)
    assert [k.id for k in alone] == [2]  # one plain read, of the servo whose reply was lost
    w_sync, w_alone = hit.windows_s["zenith"], hit.windows_s["azimuth"]
    assert w_sync[1] <= w_alone[0] and hit.t_s == hit.times_s["zenith"] < hit.times_s["azimuth"]
    track = [s.positions_deg["azimuth"] for s in samples]
    assert all(b <= a for a, b in zip(track, track[1:]))
    assert samples[-1].positions_deg == pytest.approx({"zenith": 20.0, "azimuth": -20.0}, abs=TICK_DEG)


def test_a_servo_that_never_answers_ends_the_stream_naming_it(emu, clock):
    axes = [cfg("zenith", 1), cfg("azimuth", 2, SERVOS[2])]
    with DynamixelBus(emu.port, BAUD, axes, clock=clock, retries=0) as bus:
        bus.start_move({"zenith": 30.0, "azimuth": 30.0})
        stream = bus.stream_positions()
        next(stream)
        emu.drop_replies(100, dxl_id=2)
        with pytest.raises(DeviceTimeoutError, match=r"^axis azimuth \(id 2 on "):
            next(stream)
        emu.drop_replies(0, dxl_id=2)


def test_targets_velocities_and_accelerations_beyond_the_limits_send_nothing(bus, emu):
    before = emu.stats()["bytes_in"]
    with pytest.raises(LimitError, match=r"axis zenith: target 200 deg is outside the limits \[-180, 180\] deg"):
        bus.start_move({"zenith": 200.0, "azimuth": 0.0}, velocity_deg_s=10.0)
    with pytest.raises(LimitError, match=r"axis azimuth: velocity 100 deg/s is outside the limits"):
        bus.start_move({"zenith": 10.0, "azimuth": 10.0}, velocity_deg_s={"azimuth": 100.0})
    with pytest.raises(LimitError, match="velocity 0 deg/s"):
        bus.start_move({"zenith": 10.0}, velocity_deg_s=0.0)
    with pytest.raises(LimitError, match="acceleration nan"):
        bus.start_move({"zenith": 10.0}, acceleration_deg_s2=float("nan"))
    with pytest.raises(ValueError, match="not moved"):
        bus.start_move({"zenith": 10.0}, velocity_deg_s={"azimuth": 10.0})
    with pytest.raises(DeviceError, match="unknown axis 'elbow'"):
        bus.start_move({"elbow": 10.0})
    with pytest.raises(DeviceError, match="unknown axis 'elbow'"):
        bus.stream_positions(["elbow"])
    assert emu.stats()["bytes_in"] == before


def test_per_axis_velocity_and_acceleration_and_move_restores_the_configured_profile(bus, emu, clock):
    started = bus.start_move({"zenith": 10.0, "azimuth": 10.0}, velocity_deg_s={"zenith": 9.0},
                             acceleration_deg_s2=100.0)
    assert (emu.peek(1, "Profile Velocity"), emu.peek(2, "Profile Velocity")) == (6, 65)
    assert emu.peek(1, "Profile Acceleration") == emu.peek(2, "Profile Acceleration") == 4
    assert started.velocity_deg_s["zenith"] == pytest.approx(6 * 0.229 * 6)
    assert started.velocity_deg_s["zenith"] <= 9.0
    *_, last = bus.stream_positions()
    assert last.positions_deg == pytest.approx({"zenith": 10.0, "azimuth": 10.0}, abs=TICK_DEG)
    got = bus.move({"zenith": 0.0}, 5.0)
    assert got["zenith"] == pytest.approx(0.0, abs=0.2)
    assert (emu.peek(1, "Profile Velocity"), emu.peek(1, "Profile Acceleration")) == (65, 16)
    assert emu.peek(2, "Profile Acceleration") == 4  # azimuth did not move: still the streamed profile
    bus.move({"azimuth": 0.0}, 5.0)
    assert (emu.peek(2, "Profile Velocity"), emu.peek(2, "Profile Acceleration")) == (65, 16)


def test_stream_by_count_or_bus_clock_time_at_a_period(bus, emu, clock):
    emu.clear_log()
    samples = list(bus.stream_positions(["azimuth"], interval_s=0.1, count=4))
    assert len(samples) == 4 == len(motion_reads(emu, p.SYNC_READ))
    starts = [s.windows_s["azimuth"][0] for s in samples]
    assert [b - a for a, b in zip(starts, starts[1:])] == pytest.approx([0.1] * 3, abs=1e-9)
    assert all(s.positions_deg == {"azimuth": 0.0} for s in samples)
    t0 = clock.now()
    timed = list(bus.stream_positions(interval_s=0.25, until_s=t0 + 1.0))
    assert len(timed) == 4 and set(timed[0].positions_deg) == {"zenith", "azimuth"}
    assert timed[-1].t_s < t0 + 1.0 <= clock.now()


def test_stream_times_out_when_the_axes_do_not_arrive(bus, emu, clock):
    emu.poke(1, "Velocity Limit", 1)  # the servo crawls whatever the profile says
    bus.start_move({"zenith": 90.0})
    with pytest.raises(DeviceTimeoutError, match=r"axis zenith: did not arrive by the end of the stream .*"
                                                  r"goal 90.0 deg, at .* \(moving\)"):
        for _ in bus.stream_positions(interval_s=0.05, timeout_s=1.0):
            pass
    assert clock.now() < 1.5 + 1.0


def test_a_fault_latched_mid_stream_raises_and_the_next_move_recovers(bus, emu, clock):
    emu.latch_on_next_move(1)  # overload halfway through the motion: torque off, alert bit set
    bus.start_move({"zenith": 40.0})
    with pytest.raises(HardwareFault, match=r"axis zenith: hardware error overload .* during a position stream"):
        for _ in bus.stream_positions():
            pass
    assert bus.move({"zenith": 40.0}, 10.0)["zenith"] == pytest.approx(40.0, abs=0.2)
    assert [r.axis for r in bus.recoveries] == ["zenith"]
