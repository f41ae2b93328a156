"""Opening a bus (drivers/dynamixel/opening.py): the axis configs checked against each other before
anything is sent, then every servo found and its model checked, each failure naming the axis, the
id, the port and what was expected; the real driver and SDK against the emulator over a pty."""

import pytest

from drivers.axis_config import AxisConfigError
from drivers.dynamixel import DynamixelBus
from drivers.errors import NotConnectedError
from simulator.clock import VirtualClock
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo

from .dynamixel_bench import BAUD, two_servos, wide_axis_config
from .dynamixel_bench import axis_config as cfg


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


def test_wrong_model_names_axis_id_port_and_both_models(emu, clock):
    with pytest.raises(NotConnectedError) as info:
        DynamixelBus(emu.port, BAUD, [wide_axis_config("zenith", 1), wide_axis_config("azimuth", 2)], clock=clock)
    assert str(info.value) == (f"axis azimuth: servo id 2 on {emu.port} is XL430-W250 (model number 1060), "
                               "but the config says XM430-W350 (1020)")


def test_missing_id_names_axis_id_port_and_baud(emu, clock):
    with pytest.raises(NotConnectedError, match=rf"^axis wrist: no Dynamixel answers at id 5 on {emu.port} at 57600 baud"):
        DynamixelBus(emu.port, BAUD, [wide_axis_config("zenith", 1), wide_axis_config("wrist", 5)], clock=clock)


def test_wrong_baud_rate_finds_nobody(emu, clock):
    with pytest.raises(NotConnectedError, match="no Dynamixel answers at id 1 .* at 1000000 baud"):
        DynamixelBus(emu.port, 1_000_000, [wide_axis_config("zenith", 1)], clock=clock)


def test_port_that_does_not_exist(clock):
    with pytest.raises(NotConnectedError, match="dynamixel bus /dev/nonexistent-gonio: cannot open"):
        DynamixelBus("/dev/nonexistent-gonio", BAUD, [wide_axis_config("zenith", 1)], clock=clock)


def test_model_1030_from_the_manuals_ping_vector_is_accepted(clock):
    with DynamixelEmulator([SimServo(1, "XM430-W210", firmware=38)], clock=clock) as emu:
        with DynamixelBus(emu.port, BAUD, [wide_axis_config("zenith", 1, "XM430-W210")], clock=clock) as bus:
            assert bus.status()["zenith"].firmware == 38
            assert emu.sent()[0] == bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


def test_config_errors(emu, clock):
    with pytest.raises(AxisConfigError, match="'b': id 1 is already used by axis 'a'"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1), cfg("b", 1)], clock=clock)
    with pytest.raises(AxisConfigError, match="'b': bus 'other' differs"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1), cfg("b", 2, bus="other")], clock=clock)
    with pytest.raises(AxisConfigError, match="'a': model unknown Dynamixel model 'AX-12'"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1, model="AX-12")], clock=clock)
    with pytest.raises(AxisConfigError, match="beyond the servo's"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1, max_deg=1e5)], clock=clock)
    with pytest.raises(AxisConfigError, match="'a': tolerance_deg 0.05 deg is finer than one motor tick, 0.08789"):
        DynamixelBus(emu.port, BAUD, [cfg("a", 1, tolerance_deg=0.05)], clock=clock)
    assert emu.bytes_in == 0
