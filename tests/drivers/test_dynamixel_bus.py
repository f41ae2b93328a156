"""The Dynamixel driver (real SDK) against the emulator over a pty, on a shared VirtualClock."""

import logging
import threading

import pytest

from drivers.axis_config import AxisConfigError
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.units import angle_to_ticks, profile_time_s
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, NotConnectedError
from drivers.roles import Axis, AxisGroup
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo

from .dynamixel_bench import BAUD, two_servos, zenith_and_azimuth
from .dynamixel_bench import axis_config as cfg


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


def test_open_configures_each_servo(bus, emu):
    assert isinstance(bus, AxisGroup)
    assert all(isinstance(a, Axis) for a in bus.axes.values())
    for i in (1, 2):
        assert emu.peek(i, "Operating Mode") == 4
        assert emu.peek(i, "Torque Enable") == 1
        # 90 deg/s = 15 rpm = 65.5 units -> 65; 360 deg/s^2 = 3600 rpm/min... -> 16.78 -> 16
        assert emu.peek(i, "Profile Velocity") == 65
        assert emu.peek(i, "Profile Acceleration") == 16


def test_profile_units_never_exceed_the_configured_limits_through_the_gear(emu, clock):
    axes = [cfg("a", 1, gear_ratio=-3.5, max_velocity_deg_s=20.0, max_acceleration_deg_s2=50.0)]
    with DynamixelBus(emu.port, BAUD, axes, clock=clock):
        velocity = emu.peek(1, "Profile Velocity")
        acceleration = emu.peek(1, "Profile Acceleration")
    assert velocity * 0.229 * 6 / 3.5 <= 20.0 < (velocity + 1) * 0.229 * 6 / 3.5
    assert acceleration * 214.577 / 10 / 3.5 <= 50.0 < (acceleration + 1) * 214.577 / 10 / 3.5


def test_velocity_below_one_unit_is_refused_before_anything_is_sent(emu, clock):
    with pytest.raises(AxisConfigError, match="axis 'a': max_velocity_deg_s 0.5"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1, max_velocity_deg_s=0.5)], clock=clock)
    assert emu.bytes_in == 0


def test_multi_axis_move_is_one_sync_write_then_waits_the_profile(bus, emu, clock):
    emu.clear_log()
    t0 = clock.now()
    got = bus.move({"zenith": 45.0, "azimuth": -30.0}, timeout_s=5.0)
    assert got["zenith"] == pytest.approx(45.0, abs=0.2) and got["azimuth"] == pytest.approx(-30.0, abs=0.2)
    writes = emu.received(p.SYNC_WRITE)
    assert len(writes) == 1
    goals = writes[0].params
    assert goals[:4] == b"\x74\x00\x04\x00"
    assert goals[4:] == bytes([1]) + (512).to_bytes(4, "little", signed=True) + \
        bytes([2]) + (-341).to_bytes(4, "little", signed=True)
    assert not [k for k in emu.received(p.WRITE) if k.params[:2] == b"\x74\x00"]
    # It slept the predicted profile, then needed a single arrival poll.
    polls = [k for k in emu.received(p.SYNC_READ) if k.params[:2] == b"\x7a\x00"]
    assert len(polls) == 2  # one before the move, one after the profile
    predicted = profile_time_s(512, 65, 16)
    assert predicted <= clock.now() - t0 < predicted + 0.1
    assert bus.axes["zenith"].setpoint_deg() == 45.0


def test_move_reads_positions_signed(bus, emu):
    bus.move({"zenith": -123.4}, 10.0)
    assert emu.peek(1, "Present Position") == angle_to_ticks(bus.axes["zenith"].config, -123.4) < 0
    assert bus.axes["zenith"].position_deg() == pytest.approx(-123.4, abs=0.05)
    assert bus.positions_deg()["zenith"] == pytest.approx(-123.4, abs=0.05)


def test_positions_with_stuffed_bytes_round_trip(emu, clock):
    # -131073 ticks is FF FF FD FF: unstuffed in the SDK's goal, stuffed in the servo's reply.
    config = cfg("a", 1, min_deg=-12000.0, max_deg=0.0, max_velocity_deg_s=20000.0, max_acceleration_deg_s2=1e5)
    target = -131073 * 360 / 4096
    with DynamixelBus(emu.port, BAUD, [config], clock=clock) as bus:
        assert bus.move({"a": target}, 60.0)["a"] == pytest.approx(target, abs=0.1)
        assert emu.peek(1, "Present Position") == -131073
        assert any(b"\xff\xff\xfd\xfd" in raw for raw in emu.sent())


def test_gear_ratio_and_zero_offset(emu, clock):
    config = cfg("a", 1, gear_ratio=3.0, zero_offset_deg=10.0, min_deg=-50.0, max_deg=50.0)
    with DynamixelBus(emu.port, BAUD, [config], clock=clock) as bus:
        bus.axes["a"].move_to(40.0, 10.0)
        assert emu.peek(1, "Goal Position") == round(30.0 * 3 * 4096 / 360) == 1024
        assert bus.axes["a"].position_deg() == pytest.approx(40.0, abs=0.05)


def test_out_of_limit_target_raises_and_sends_nothing(bus, emu):
    before = emu.stats()["bytes_in"]
    with pytest.raises(LimitError, match=r"axis zenith: target 200 deg is outside the limits \[-180, 180\] deg"):
        bus.move({"zenith": 0.0, "azimuth": 0.0} | {"zenith": 200.0}, 5.0)
    with pytest.raises(LimitError, match="nan"):
        bus.axes["azimuth"].move_to(float("nan"), 5.0)
    with pytest.raises(LimitError):
        bus.axes["azimuth"].check(-180.5)
    # One known transaction afterwards: the emulator saw exactly its 14 bytes and nothing else.
    bus.axes["zenith"].position_deg()
    assert emu.stats()["bytes_in"] - before == 14


def test_unknown_axis_and_too_short_timeout_send_nothing(bus, emu):
    before = emu.stats()["bytes_in"]
    with pytest.raises(DeviceError, match="unknown axis 'elbow'"):
        bus.check({"elbow": 1.0})
    assert emu.stats()["bytes_in"] == before
    emu.clear_log()
    with pytest.raises(DeviceTimeoutError, match="more than the timeout 0.1 s; no goal was sent"):
        bus.move({"zenith": 170.0}, 0.1)
    assert not emu.received(p.SYNC_WRITE)


def test_timeout_names_axes_targets_and_positions(bus, emu, clock):
    emu.poke(1, "Velocity Limit", 1)  # the servo crawls whatever the profile says
    with pytest.raises(DeviceTimeoutError) as info:
        bus.move({"zenith": 90.0, "azimuth": 10.0}, 2.0)
    message = str(info.value)
    assert message.startswith("axis zenith: did not arrive within 2 s")
    assert "target 90 deg, at" in message and "(moving)" in message and "azimuth" not in message


def test_stop_holds_present_position(bus, emu, clock):
    zenith = bus.axes["zenith"]
    servo = emu.servo(1)
    with emu._lock:  # start a motion behind the driver's back
        servo._start_motion(2000, clock.now())
    clock.advance(0.3)
    zenith.stop()
    held = emu.peek(1, "Goal Position")
    assert 0 < held < 2000
    clock.advance(5.0)
    assert emu.peek(1, "Present Position") == held
    assert zenith.position_deg() == pytest.approx(held * 360 / 4096)


def test_bus_stop_is_one_sync_write_of_present_positions(bus, emu, clock):
    emu.set_position(2, -77)
    emu.clear_log()
    bus.stop()
    bus.positions_deg()  # a transaction with a reply: the sync write before it has been handled
    assert [k.params for k in emu.received(p.SYNC_WRITE)] == [
        b"\x74\x00\x04\x00" + bytes([1]) + (0).to_bytes(4, "little") + bytes([2]) + (-77).to_bytes(4, "little", signed=True)]


def test_park_moves_every_axis_to_its_park_position(emu, clock):
    axes = [cfg("zenith", 1, park_deg=20.0), cfg("azimuth", 2, "XL430-W250", park_deg=-5.0)]
    with DynamixelBus(emu.port, BAUD, axes, clock=clock) as bus:
        got = bus.park(10.0)
    assert got == pytest.approx({"zenith": 20.0, "azimuth": -5.0}, abs=0.2)


def test_close_torque_off_or_park_as_configured(emu, clock):
    axes = [cfg("zenith", 1, park_deg=30.0, on_close="park"), cfg("azimuth", 2, "XL430-W250")]
    bus = DynamixelBus(emu.port, BAUD, axes, clock=clock)
    bus.move({"azimuth": 40.0}, 10.0)
    bus.close()
    bus.close()  # idempotent
    assert emu.peek(1, "Torque Enable") == 1 and emu.peek(1, "Present Position") == angle_to_ticks(axes[0], 30.0)
    assert emu.peek(2, "Torque Enable") == 0
    with pytest.raises(NotConnectedError, match="closed"):
        bus.positions_deg()


def test_axis_close_makes_only_that_axis_safe(bus, emu):
    bus.axes["azimuth"].close()
    assert emu.peek(2, "Torque Enable") == 0 and emu.peek(1, "Torque Enable") == 1
    assert bus.axes["zenith"].move_to(10.0, 5.0) == pytest.approx(10.0, abs=0.2)


def test_close_on_a_broken_port_logs_and_does_not_raise(emu, clock, caplog):
    bus = DynamixelBus(emu.port, BAUD, [cfg("zenith", 1)], clock=clock)
    emu.close()  # the adapter is gone: writes to the port fail with EIO
    with caplog.at_level(logging.WARNING):
        bus.close()
    assert "cannot stop axes on close" in caplog.text


def test_unwraps_one_turn_readings_into_the_limits_at_open(emu, clock):
    emu.set_position(1, 4096 - 114)  # -10 deg after power-on reads as +350 deg
    with DynamixelBus(emu.port, BAUD, [cfg("a", 1, min_deg=-90.0, max_deg=90.0)], clock=clock) as bus:
        assert bus.axes["a"].position_deg() == pytest.approx(-10.0, abs=0.1)
        bus.axes["a"].move_to(-20.0, 5.0)
        assert emu.peek(1, "Present Position") == 4096 - 228


def test_servo_at_status_return_level_zero_is_brought_to_two(clock):
    with DynamixelEmulator([SimServo(1, registers={"Status Return Level": 0})], clock=clock) as emu:
        with DynamixelBus(emu.port, BAUD, [cfg("a", 1)], clock=clock) as bus:
            assert emu.peek(1, "Status Return Level") == 2
            assert bus.axes["a"].move_to(5.0, 5.0) == pytest.approx(5.0, abs=0.2)


def test_time_based_profile_is_switched_off_and_eeprom_is_written_only_when_needed(clock):
    with DynamixelEmulator([SimServo(1, registers={"Drive Mode": 0b101})], clock=clock) as emu:
        with DynamixelBus(emu.port, BAUD, [cfg("a", 1)], clock=clock):
            assert emu.peek(1, "Drive Mode") == 0b001  # direction bit kept
        emu.clear_log()
        with DynamixelBus(emu.port, BAUD, [cfg("a", 1)], clock=clock):
            pass
        eeprom_writes = [k for k in emu.received(p.WRITE) if int.from_bytes(k.params[:2], "little") < 64]
        assert eeprom_writes == []


def test_concurrent_callers_are_serialised_by_the_bus_lock(bus):
    errors = []

    def reader():
        try:
            for _ in range(20):
                bus.positions_deg()
        except Exception as exc:  # collected and asserted below
            errors.append(exc)
    threads = [threading.Thread(target=reader) for _ in range(3)]
    for t in threads:
        t.start()
    bus.move({"zenith": 15.0}, 5.0)
    for t in threads:
        t.join()
    assert errors == []
