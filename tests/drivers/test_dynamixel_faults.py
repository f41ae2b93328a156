"""Faults: the real driver and SDK against injected emulator faults over a pty.

Real time passes only in the SDK's reply windows: about 35 ms per missing reply on a wire, plus
:data:`drivers.dynamixel.link.PTY_REPLY_ALLOWANCE_S` over these ptys (an emulator's reply waits
for the scheduler), and the settle before each retry.
"""

import logging

import pytest
import serial
from dynamixel_sdk import COMM_PORT_BUSY

from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.link import PTY_REPLY_ALLOWANCE_S, SdkLink, is_pseudo_terminal
from drivers.dynamixel.retry import ATTEMPTS
from drivers.dynamixel.units import angle_to_ticks
from drivers.errors import DeviceTimeoutError, HardwareFault, NotConnectedError, ProtocolError
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo
from simulator.emulators.dynamixel_servo import INPUT_VOLTAGE, OVERLOAD

from .dynamixel_bench import BAUD, axis_config, two_servos, zenith_and_azimuth


def cfg(name, dxl_id, model="XM430-W350", **kw):
    """Wide limits and fast profiles: the moves here are short in virtual time."""
    return axis_config(name, dxl_id, model, **{"min_deg": -1100.0, "max_deg": 1100.0, "max_velocity_deg_s": 240.0,
                                               "max_acceleration_deg_s2": 3600.0, **kw})


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock, cfg) as b:
        emu.clear_log()
        yield b


def reads(emu):
    return [k for k in emu.received(p.READ)]


# -- communication faults ---------------------------------------------------------------------
def test_dropped_reply_is_retried(bus, emu):
    emu.drop_replies(1, dxl_id=1)
    assert bus.axes["zenith"].position_deg() == 0.0
    assert len(reads(emu)) == 2 and emu.stats()["replies_dropped"] == 1


def test_persistent_drop_names_port_id_and_sdk_result(bus, emu):
    emu.drop_replies(100, dxl_id=1)
    with pytest.raises(DeviceTimeoutError) as info:
        bus.axes["zenith"].position_deg()
    message = str(info.value)
    assert message.startswith(f"axis zenith (id 1 on {emu.port}): read 4 byte(s) at 132")
    assert "There is no status packet" in message and f"after {ATTEMPTS} attempt(s) at 57600 baud" in message
    assert len(reads(emu)) == ATTEMPTS  # the retry policy's, every transaction alike
    emu.drop_replies(0, dxl_id=1)  # let close() talk to it


def test_missing_reply_in_a_sync_read_names_that_servo(bus, emu):
    emu.drop_replies(100, dxl_id=2)
    with pytest.raises(DeviceTimeoutError, match=rf"^axis azimuth \(id 2 on {emu.port}\): sync read"):
        bus.positions_deg()
    emu.drop_replies(0, dxl_id=2)
    emu.drop_replies(1, dxl_id=2)
    assert bus.move({"zenith": 5.0, "azimuth": 5.0}, 5.0) == pytest.approx({"zenith": 5.0, "azimuth": 5.0}, abs=0.2)


def test_corrupt_crc_is_retried_and_persistent_corruption_is_a_protocol_error(bus, emu):
    emu.corrupt_replies(1, dxl_id=2)
    assert bus.axes["azimuth"].position_deg() == 0.0
    assert len(reads(emu)) == 2
    emu.corrupt_replies(100, dxl_id=2)
    with pytest.raises(ProtocolError, match=rf"axis azimuth \(id 2 on .*Incorrect status packet! after {ATTEMPTS} attempt"):
        bus.axes["azimuth"].position_deg()
    emu.corrupt_replies(0, dxl_id=2)


def test_reply_delay_within_and_beyond_the_sdk_timeout(bus, emu):
    link = bus._link
    # the SDK waits 11 bytes x 0.17 ms + 34 ms for this status, plus the pty's allowance
    window_s = 11 * 10 / BAUD + 0.034 + link.reply_window_extra_s
    emu.delay_replies(0.010, count=1)
    assert bus.axes["zenith"].position_deg() == 0.0
    assert len(reads(emu)) == 1
    # Beyond the window, but landing well before the retry is sent: ample margins both ways,
    # since a loaded machine can only make the reply later and the retry later.
    link.settle_s = 1.0
    emu.delay_replies(window_s + 0.3, count=1)
    assert bus.axes["zenith"].position_deg() == 0.0
    assert len(reads(emu)) == 3  # the late reply was flushed, the retry answered
    emu.set_position(1, 100)
    assert bus.axes["zenith"].position_deg() == pytest.approx(100 * 360 / 4096)  # no stale reply left


def test_a_pty_gets_the_scheduler_allowance_and_a_wire_does_not(bus, emu):
    assert is_pseudo_terminal(emu.port) and bus._link.reply_window_extra_s == PTY_REPLY_ALLOWANCE_S > 0.2
    assert bus._link.settle_s > PTY_REPLY_ALLOWANCE_S
    wire = SdkLink("/dev/ttyUSB-gonio-none", BAUD)  # not opened: only its settings are looked at
    assert not is_pseudo_terminal(wire.port_name) and wire.reply_window_extra_s == 0.0
    assert SdkLink(emu.port, BAUD, reply_allowance_s=0.0).settle_s == pytest.approx(0.035)


def test_stuck_is_using_flag_is_recovered(bus):
    link = bus._link
    link.port.is_using = True  # what an exception between the SDK's send and receive leaves
    with link.lock:
        _, result, _ = link.packets.read4ByteTxRx(link.port, 1, 132)
    assert result == COMM_PORT_BUSY  # the bare SDK is stuck ...
    assert bus.axes["zenith"].position_deg() == 0.0  # ... the driver is not
    assert link.port.is_using is False


def test_interrupt_between_send_and_receive_leaves_the_bus_usable(bus, monkeypatch):
    port = bus._link.port
    real = port.readPort
    calls = {"n": 0}

    def interrupted(length):
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt  # Ctrl-C while the SDK waits for a reply
        return real(length)
    monkeypatch.setattr(port, "readPort", interrupted)
    with pytest.raises(KeyboardInterrupt):
        bus.axes["zenith"].position_deg()
    assert bus.axes["zenith"].position_deg() == 0.0

    def broken(length):
        raise serial.SerialException("device reports readiness to read but returned no data")
    monkeypatch.setattr(port, "readPort", broken)
    with pytest.raises(NotConnectedError, match=r"axis zenith \(id 1 on .*\): read .*serial I/O .* failed"):
        bus.axes["zenith"].position_deg()
    monkeypatch.setattr(port, "readPort", real)
    assert bus.axes["zenith"].position_deg() == 0.0


# -- opening -------------------------------------------------------------------------------------
def test_wrong_model_names_axis_id_port_and_both_models(emu, clock):
    with pytest.raises(NotConnectedError) as info:
        DynamixelBus(emu.port, BAUD, [cfg("zenith", 1), cfg("azimuth", 2)], clock=clock)
    assert str(info.value) == (f"axis azimuth: servo id 2 on {emu.port} is XL430-W250 (model number 1060), "
                               "but the config says XM430-W350 (1020)")


def test_missing_id_names_axis_id_port_and_baud(emu, clock):
    with pytest.raises(NotConnectedError, match=rf"^axis wrist: no Dynamixel answers at id 5 on {emu.port} at 57600 baud"):
        DynamixelBus(emu.port, BAUD, [cfg("zenith", 1), cfg("wrist", 5)], clock=clock)


def test_wrong_baud_rate_finds_nobody(emu, clock):
    with pytest.raises(NotConnectedError, match="no Dynamixel answers at id 1 .* at 1000000 baud"):
        DynamixelBus(emu.port, 1_000_000, [cfg("zenith", 1)], clock=clock)


def test_port_that_does_not_exist(clock):
    with pytest.raises(NotConnectedError, match="dynamixel bus /dev/nonexistent-gonio: cannot open"):
        DynamixelBus("/dev/nonexistent-gonio", BAUD, [cfg("zenith", 1)], clock=clock)


def test_model_1030_from_the_manuals_ping_vector_is_accepted(clock):
    with DynamixelEmulator([SimServo(1, "XM430-W210", firmware=38)], clock=clock) as emu:
        with DynamixelBus(emu.port, BAUD, [cfg("zenith", 1, "XM430-W210")], clock=clock) as bus:
            assert bus.status()["zenith"].firmware == 38
            assert emu.sent()[0] == bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


# -- hardware errors --------------------------------------------------------------------------------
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
    with DynamixelBus(emu.port, BAUD, [cfg("zenith", 1)], clock=clock) as bus:
        assert [r.errors for r in bus.recoveries] == [("overload",)]
        assert emu.peek(1, "Torque Enable") == 1
    emu.set_temperature(1, 90)  # above the XM430's 80 degC limit: back at once after a reboot
    with pytest.raises(HardwareFault, match=r"^axis zenith: hardware error overheating .* persists after a reboot"):
        DynamixelBus(emu.port, BAUD, [cfg("zenith", 1)], clock=clock)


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
