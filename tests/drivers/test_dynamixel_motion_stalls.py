"""Moves that cannot arrive fail fast (drivers/dynamixel/motion.py): an axis that stands still short
of its target, its torque switched off or a goal it does not follow, is stopped and named at once.

The real driver and SDK against the emulated servos over a pty, on a VirtualClock shared with
the emulator that rings an alarm mid-wait: the assertions are on what the servos did (their
goals, their positions, the packets received), never on how long the machine took.
"""

import pytest

from drivers.dynamixel.bus import ABORT_POLL_S, STALL_S
from drivers.errors import MotionStalled, TorqueOff
from simulator.emulators import dynamixel_protocol as p

from .dynamixel_bench import FAR_DEG, ClockWithAlarm, far_axis_config, goal_deg, two_servos, zenith_and_azimuth


@pytest.fixture
def clock():
    return ClockWithAlarm()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock, far_axis_config) as b:
        emu.clear_log()
        yield b


def test_a_torque_switched_off_mid_move_fails_the_move_at_once_naming_the_axis(bus, emu, clock):
    clock.at_s, clock.alarm = clock.now() + 2.0, lambda: emu.write_register(1, "Torque Enable", 0)
    t0 = clock.now()
    with pytest.raises(TorqueOff, match=r"axis zenith: .*target 900 deg, at .* deg, torque off \(Torque Enable reads 0\)"):
        bus.move({"zenith": FAR_DEG}, timeout_s=300.0)
    # it gave up STALL_S after the servo stopped, long before the ~8 s profile (let alone the timeout) was over
    assert clock.now() - clock.rang_at <= STALL_S + 1.0 + ABORT_POLL_S
    stopped = bus.axes["zenith"].position_deg()
    assert stopped < FAR_DEG / 2
    assert goal_deg(emu, bus, "zenith") == pytest.approx(stopped, abs=0.1)  # its goal is where it stands
    assert clock.now() - t0 < 8.0


def test_a_torque_switched_off_mid_stream_ends_the_stream_at_once(bus, emu, clock):
    """A fly scan's move: start_move, then the positions streamed until arrival."""
    bus.start_move({"zenith": FAR_DEG})
    clock.at_s, clock.alarm = clock.now() + 2.0, lambda: emu.write_register(1, "Torque Enable", 0)
    with pytest.raises(TorqueOff, match="axis zenith: .*torque off"):
        list(bus.stream_positions(["zenith"], interval_s=0.1))
    assert clock.now() - clock.rang_at <= STALL_S + 0.1 + ABORT_POLL_S  # not the stream's margin after the profile
    assert bus.axes["zenith"].position_deg() < FAR_DEG / 2


def test_a_move_with_the_torque_already_off_fails_without_waiting_out_the_profile(bus, emu, clock):
    emu.write_register(2, "Torque Enable", 0)
    t0 = clock.now()
    with pytest.raises(TorqueOff, match="axis azimuth: .*torque off") as err:
        bus.move({"zenith": 30.0, "azimuth": FAR_DEG}, timeout_s=300.0)
    assert "zenith" not in str(err.value)  # the zenith arrived: only the azimuth is named
    assert clock.now() - t0 <= STALL_S + 1.0 + ABORT_POLL_S
    assert bus.axes["zenith"].position_deg() == pytest.approx(30.0, abs=0.1)
    emu.clear_log()  # once found off, the torque is read before the next goal: still off, nothing is sent
    with pytest.raises(TorqueOff, match="axis azimuth: the torque is still off .*no goal was sent"):
        bus.move({"azimuth": 0.0}, timeout_s=300.0)
    assert not emu.received(p.SYNC_WRITE)
    emu.write_register(2, "Torque Enable", 1)  # switched back on: the axis moves again
    assert bus.move({"azimuth": 10.0}, timeout_s=300.0)["azimuth"] == pytest.approx(10.0, abs=0.1)


def test_a_servo_that_does_not_follow_its_goal_is_a_stall_with_the_torque_on(bus, emu, clock, monkeypatch):
    servo = emu.servo(1)
    real = servo.write

    def deaf(address, data, now):  # takes the goal into its register, does not move
        if address == servo.table["Goal Position"].address:
            servo._set("Goal Position", int.from_bytes(data, "little", signed=True))
            return 0
        return real(address, data, now)

    monkeypatch.setattr(servo, "write", deaf)
    with pytest.raises(MotionStalled, match="axis zenith: .*not moving, torque on") as err:
        bus.move({"zenith": 45.0}, timeout_s=300.0)
    assert not isinstance(err.value, TorqueOff)  # another attempt may help: the runner retries this one
