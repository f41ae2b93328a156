"""Communication faults of the link (drivers/dynamixel/link.py): the real driver and SDK against
injected emulator faults over a pty.

Real time passes only in the SDK's reply windows: about 35 ms per missing reply on a wire, plus
:data:`drivers.dynamixel.link.PTY_REPLY_ALLOWANCE_S` over these ptys (an emulator's reply waits
for the scheduler), and the settle before each retry.
"""

import pytest
import serial
from dynamixel_sdk import COMM_PORT_BUSY

from drivers.dynamixel.link import PTY_REPLY_ALLOWANCE_S, SdkLink, is_pseudo_terminal
from drivers.dynamixel.retry import ATTEMPTS
from drivers.errors import DeviceTimeoutError, NotConnectedError, ProtocolError
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p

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


def reads(emu):
    return [k for k in emu.received(p.READ)]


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
