"""A servo's hardware errors (drivers/dynamixel/servo.py, Servo.recover): a latched error cleared by a
reboot, the servo reconfigured (its turn count restored) and the move retried once; a second fault a
HardwareFault; warnings logged. The real driver and SDK against injected emulator faults over a pty."""

import logging

import pytest

from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.units import angle_to_ticks
from drivers.errors import HardwareFault
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel_servo import INPUT_VOLTAGE, OVERLOAD

from .dynamixel_bench import BAUD, two_servos, wide_axis_config, zenith_and_azimuth


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock, wide_axis_config) as b:
        emu.clear_log()
        yield b


def test_overload_midway_reboots_reconfigures_and_finishes_the_move(bus, emu, clock, caplog):
    # Far enough to latch beyond one motor turn: the reboot resets the turn count, which the
    # driver must restore or it would send the joint round once more.
    emu.latch_on_next_move(1, OVERLOAD)
    with caplog.at_level(logging.WARNING):
        got = bus.move({"zenith": 1000.0, "azimuth": 20.0}, timeout_s=10.0)
    assert got == pytest.approx({"zenith": 1000.0, "azimuth": 20.0}, abs=0.2)
    assert emu.servo(1).shaft == angle_to_ticks(bus.axes["zenith"].config, 1000.0)
    assert [(r.axis, r.errors) for r in bus.recoveries] == [("zenith", ("overload",))]
    assert len(emu.received(p.REBOOT)) == 1
    assert (emu.peek(1, "Operating Mode"), emu.peek(1, "Torque Enable"), emu.peek(1, "Profile Velocity")) == (4, 1, 174)
    assert "hardware error overload" in caplog.text
    assert bus.axes["zenith"].position_deg() == pytest.approx(1000.0, abs=0.1)


def test_overload_that_persists_raises_hardware_fault(bus, emu):
    emu.latch_on_next_move(1, OVERLOAD, count=2)
    with pytest.raises(HardwareFault) as info:
        bus.move({"zenith": 90.0}, timeout_s=10.0)
    assert str(info.value) == (f"axis zenith: hardware error overload (Hardware Error Status 0x20) again after a "
                               f"reboot and one retry of the move to 90 deg; servo id 1 on {emu.port}")
    assert len(emu.received(p.REBOOT)) == 1


def test_error_latched_before_the_move_is_cleared_first(bus, emu):
    emu.latch_error(2, OVERLOAD)
    assert bus.move({"azimuth": 10.0}, 5.0)["azimuth"] == pytest.approx(10.0, abs=0.2)
    assert len(bus.recoveries) == 1


def test_error_latched_at_open_is_cleared_and_persistent_overheating_is_a_fault(emu, clock):
    emu.latch_error(1, OVERLOAD)
    with DynamixelBus(emu.port, BAUD, [wide_axis_config("zenith", 1)], clock=clock) as bus:
        assert [r.errors for r in bus.recoveries] == [("overload",)]
        assert emu.peek(1, "Torque Enable") == 1
    emu.set_temperature(1, 90)  # above the XM430's 80 degC limit: back at once after a reboot
    with pytest.raises(HardwareFault, match=r"^axis zenith: hardware error overheating .* persists after a reboot"):
        DynamixelBus(emu.port, BAUD, [wide_axis_config("zenith", 1)], clock=clock)


def test_non_latching_warning_is_logged_and_the_move_completes(bus, emu, caplog):
    emu.set_voltage(2, 5.5)  # below 6.0 V: input-voltage bit, not in the Shutdown mask
    with caplog.at_level(logging.WARNING):
        assert bus.move({"azimuth": -15.0}, 5.0)["azimuth"] == pytest.approx(-15.0, abs=0.2)
    assert "hardware warning input voltage, torque still on" in caplog.text
    assert bus.recoveries == []
    assert bus.status()["azimuth"].hardware_errors == ("input voltage",)
    assert bus.status()["azimuth"].hardware_error_status == INPUT_VOLTAGE


def test_servo_that_misses_its_goal_gets_it_again(bus, emu, monkeypatch):
    # Emulate a sync write corrupted on the wire for servo 2 only: it keeps its old goal.
    real = emu.servo(2).write
    calls = {"n": 0}

    def deaf(address, data, now):
        if address == 116 and calls["n"] == 0:
            calls["n"] += 1
            return 0
        return real(address, data, now)
    monkeypatch.setattr(emu.servo(2), "write", deaf)
    assert bus.move({"zenith": 10.0, "azimuth": 10.0}, 5.0) == pytest.approx({"zenith": 10.0, "azimuth": 10.0}, abs=0.2)
    assert len(emu.received(p.SYNC_WRITE)) == 2


def test_hardware_fault_and_comm_errors_leave_close_working(bus, emu):
    emu.latch_on_next_move(1, OVERLOAD, count=2)
    with pytest.raises(HardwareFault):
        bus.move({"zenith": 30.0}, 10.0)
    bus.close()
    assert emu.peek(1, "Torque Enable") == 0 and emu.peek(2, "Torque Enable") == 0
    assert bus.axes["zenith"].setpoint_deg() == 30.0
