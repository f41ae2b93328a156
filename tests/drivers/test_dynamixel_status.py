"""Servo health reports (drivers/dynamixel/status.py): a configured bus's status in joint degrees, and
ping_all, which finds whatever answers on a port, in motor-shaft degrees; the real driver and SDK
against the emulator over a pty."""

import pytest

from drivers.dynamixel import DynamixelBus, ping_all
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator
from simulator.emulators.dynamixel_servo import OVERHEATING, OVERLOAD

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


def test_status_and_ping_all(bus, emu):
    emu.set_temperature(2, 51)
    emu.set_voltage(1, 11.7)
    status = bus.status()
    assert status["azimuth"].model == "XL430-W250" and status["azimuth"].temperature_C == 51.0
    assert status["zenith"].voltage_V == pytest.approx(11.7)
    assert status["zenith"].firmware == 46 and status["zenith"].hardware_errors == ()
    assert status["zenith"].position_deg == 0.0 and status["zenith"].torque_on
    found = ping_all(emu.port, BAUD, ids=[1, 2, 3])
    assert [(s.id, s.model, s.model_number) for s in found] == [(1, "XM430-W350", 1020), (2, "XL430-W250", 1060)]


def test_ping_all_broadcast(clock):
    # The SDK waits out its whole broadcast window (0.8 s at 1 Mbps, 1.4 s at 57600 baud).
    with DynamixelEmulator({1: "XM430-W350", 7: "XL430-W250"}, baudrate=1_000_000, clock=clock) as emu:
        emu.set_position(7, 1024)
        found = ping_all(emu.port, 1_000_000)
    assert [(s.id, s.model, s.position_deg) for s in found] == [(1, "XM430-W350", 0.0), (7, "XL430-W250", 90.0)]


def test_a_geared_axis_reports_joint_degrees_and_ping_all_the_motor_shaft_s(emu, clock):
    emu.set_position(1, 1024)  # a quarter motor turn: 90 deg of shaft
    with DynamixelBus(emu.port, BAUD, [cfg("a", 1, gear_ratio=2.0, zero_offset_deg=5.0)], clock=clock) as bus:
        assert bus.status()["a"].position_deg == pytest.approx(90.0 / 2.0 + 5.0)
        assert bus.status()["a"].axis == "a"
    (found,) = ping_all(emu.port, BAUD, ids=[1])
    assert (found.axis, found.position_deg) == (None, 90.0)


def test_latched_errors_are_reported_raw_and_decoded_by_ping_all(emu):
    emu.latch_error(2, OVERLOAD | OVERHEATING)
    found = {s.id: s for s in ping_all(emu.port, BAUD, ids=[1, 2])}
    assert found[1].hardware_error_status == 0 and found[1].hardware_errors == ()
    assert found[2].hardware_error_status == OVERLOAD | OVERHEATING
    assert found[2].hardware_errors == ("overheating", "overload")
    assert not emu.received(p.REBOOT)  # a report changes nothing on the servo


def test_ping_all_of_no_ids_sends_nothing(emu):
    assert ping_all(emu.port, BAUD, ids=[]) == []
    assert emu.bytes_in == 0
