"""One emulated servo (simulator/emulators/dynamixel_servo.py): its control table's access rules,
trapezoidal motion in virtual time, latched hardware errors, reboot and multi-turn; driven with raw
packets through the Dynamixel emulator over a real pty."""

import pytest
import serial

from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo
from simulator.emulators.dynamixel_servo import OVERHEATING, OVERLOAD

from ..waiting import REPLY_S
from .dynamixel_wire import read, silent, status, write


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with DynamixelEmulator([SimServo(1, "XM430-W210", firmware=38, position_ticks=166),
                            SimServo(2, "XL430-W250")], clock=clock) as e:
        yield e


@pytest.fixture
def line(emu):
    with serial.Serial(emu.port, 57600, timeout=REPLY_S) as s:  # reads return once the bytes are in
        yield s


# -- control table access -----------------------------------------------------------------------
def test_eeprom_write_with_torque_on_is_an_access_error(line, emu):
    assert write(line, 1, 64, b"\x01") == 0
    assert write(line, 1, 11, b"\x04") == p.ERR_ACCESS  # ERR 0x07, not the 0x80 alert bit
    assert emu.peek(1, "Operating Mode") == 3
    assert write(line, 1, 64, b"\x00") == 0
    assert write(line, 1, 11, b"\x04") == 0
    assert emu.peek(1, "Operating Mode") == 4


@pytest.mark.parametrize("address, data, err", [
    (0, b"\x00\x00", p.ERR_ACCESS),             # Model Number is read-only
    (132, b"\x00\x00\x00\x00", p.ERR_ACCESS),   # so is Present Position
    (68, b"\x03", p.ERR_DATA_RANGE),            # Status Return Level is 0..2
    (116, b"\x00\x00", p.ERR_DATA_LENGTH),      # half a Goal Position
    (116, (5000).to_bytes(4, "little"), p.ERR_DATA_LIMIT),  # beyond Max Position Limit in mode 3
    (900, b"\x00", p.ERR_ACCESS),               # outside the table
])
def test_refused_writes(line, emu, address, data, err):
    assert write(line, 1, address, data) == err


def test_read_outside_table_is_refused(line):
    assert read(line, 1, 1000, 4)[0] == p.ERR_ACCESS


def test_status_return_level_is_honoured(line, emu):
    emu.poke(1, "Status Return Level", 0)
    assert silent(emu, line, p.build_packet(1, p.READ, b"\x84\x00\x04\x00"))
    assert status(line, 1, p.PING).params[0] == 0  # ping always answers
    emu.poke(1, "Status Return Level", 1)
    assert read(line, 1, 132, 4) == (0, (166).to_bytes(4, "little"))
    assert silent(emu, line, p.build_packet(1, p.WRITE, b"\x41\x00\x01"))
    assert emu.peek(1, "LED") == 1


# -- motion in virtual time ------------------------------------------------------------------------
def test_trapezoidal_motion_in_virtual_time(line, emu, clock):
    write(line, 2, 11, b"\x04")
    write(line, 2, 108, (10).to_bytes(4, "little"))   # 2145.77 rev/min^2
    write(line, 2, 112, (100).to_bytes(4, "little"))  # 22.9 rev/min
    emu.set_position(2, 0)
    write(line, 2, 64, b"\x01")
    write(line, 2, 116, (4096).to_bytes(4, "little"))
    v = 100 * 0.229 / 60 * 4096   # ticks/s
    a = 10 * 214.577 / 3600 * 4096  # ticks/s^2
    duration = 4096 / v + v / a
    assert emu.peek(2, "Moving") == 1
    t0 = emu.servo(2).profile.t0  # when the packet had arrived; the status came later
    clock.advance(t0 + v / a / 2 - clock.now())  # half way through the acceleration
    assert emu.peek(2, "Present Position") == pytest.approx(0.5 * a * (v / a / 2) ** 2, abs=1)
    assert emu.peek(2, "Moving Status") >> 4 == 3  # trapezoidal profile
    clock.advance(t0 + duration - 1e-3 - clock.now())
    assert emu.peek(2, "Moving") == 1
    clock.advance(2e-3)
    assert (emu.peek(2, "Present Position"), emu.peek(2, "Moving")) == (4096, 0)


def test_profile_velocity_zero_moves_at_the_velocity_limit(line, emu, clock):
    write(line, 1, 64, b"\x01")
    emu.set_position(1, 0)
    write(line, 1, 116, (2000).to_bytes(4, "little"))
    limit = 330 * 0.229 / 60 * 4096  # XM430-W210 Velocity Limit 330
    clock.advance(emu.servo(1).profile.t0 + 1000 / limit - clock.now())
    assert emu.peek(1, "Present Position") == pytest.approx(1000, abs=2)
    clock.advance(1.0)
    assert emu.peek(1, "Present Position") == 2000


# -- latched errors, reboot, multi-turn -------------------------------------------------------------
def test_latched_overload_sets_alert_ignores_goals_until_reboot(line, emu, clock):
    write(line, 1, 64, b"\x01")
    emu.latch_error(1, OVERLOAD)
    assert emu.peek(1, "Torque Enable") == 0
    err, data = read(line, 1, 70, 1)
    assert err == 0x80 and data == bytes([OVERLOAD])
    assert write(line, 1, 116, (900).to_bytes(4, "little")) == 0x80  # accepted, ignored
    assert write(line, 1, 64, b"\x01") == 0x80
    clock.advance(1.0)
    assert emu.peek(1, "Present Position") == 166 and emu.peek(1, "Torque Enable") == 0
    assert status(line, 1, p.REBOOT).params == b"\x80"
    assert silent(emu, line, p.build_packet(1, p.PING))  # still booting
    clock.advance(emu.boot_time_s)
    assert read(line, 1, 70, 1) == (0, b"\x00")


def test_reboot_resets_ram_keeps_eeprom_and_loses_the_turn_count(line, emu, clock):
    write(line, 1, 11, b"\x04")
    write(line, 1, 65, b"\x01")
    emu.set_position(1, 3 * 4096 + 7)
    status(line, 1, p.REBOOT)
    clock.advance(emu.boot_time_s)
    assert emu.peek(1, "Operating Mode") == 4 and emu.peek(1, "LED") == 0
    assert emu.peek(1, "Present Position") == 7


def test_switching_to_position_mode_resets_turns_and_profile(line, emu):
    write(line, 1, 11, b"\x04")
    write(line, 1, 112, (50).to_bytes(4, "little"))
    emu.set_position(1, -4096 + 10)
    write(line, 1, 11, b"\x03")
    assert emu.peek(1, "Present Position") == 10 and emu.peek(1, "Profile Velocity") == 0


def test_clear_multi_turn_refused_while_moving(line, emu):
    write(line, 1, 11, b"\x04")
    write(line, 1, 112, (1).to_bytes(4, "little"))
    write(line, 1, 64, b"\x01")
    write(line, 1, 116, (10000).to_bytes(4, "little"))
    assert status(line, 1, p.CLEAR, p.CLEAR_MULTI_TURN_PARAMS).params[0] == p.ERR_RESULT_FAIL


def test_overheating_latches_and_voltage_warns(line, emu):
    emu.set_voltage(2, 5.0)  # below Min Voltage Limit 6.0 V; bit 0 is not in Shutdown (52)
    assert read(line, 2, 70, 1) == (0x80, b"\x01")
    emu.set_voltage(2, 11.1)
    assert read(line, 2, 70, 1) == (0, b"\x00")
    emu.set_temperature(2, 80)  # XL430 Temperature Limit is 72
    assert read(line, 2, 70, 1) == (0x80, bytes([OVERHEATING]))
    emu.set_temperature(2, 40)
    assert read(line, 2, 70, 1)[1] == bytes([OVERHEATING])  # latched


def test_latch_on_next_move_stops_halfway(line, emu, clock):
    write(line, 1, 11, b"\x04")
    write(line, 1, 112, (100).to_bytes(4, "little"))
    write(line, 1, 64, b"\x01")
    emu.set_position(1, 0)
    emu.latch_on_next_move(1)
    write(line, 1, 116, (4000).to_bytes(4, "little"))
    clock.advance(10.0)
    assert emu.peek(1, "Present Position") == pytest.approx(2000, abs=2)
    assert emu.peek(1, "Hardware Error Status") == OVERLOAD
