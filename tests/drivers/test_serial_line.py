"""The line transport (drivers/serial_line.py) over a real pty: framing both ways, and every failure
turned into one of the drivers' errors naming the device and the port."""

from __future__ import annotations

import threading

import pytest

from drivers.errors import DeviceTimeoutError, NotConnectedError, ProtocolError
from drivers.serial_line import MAX_LINE_BYTES, SerialLine

from ..waiting import HANG_S, NO_REPLY_S, REPLY_S
from .line_devices import FarEnd

DEVICE = "meter pd (test)"


@pytest.fixture(autouse=True)
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("GONIO_LOCK_DIR", str(tmp_path / "locks"))


@pytest.fixture
def far():
    with FarEnd() as f:
        yield f


@pytest.fixture
def line(far):
    with SerialLine(far.port, device=DEVICE, terminator="\r\n") as s:
        yield s


def test_a_command_goes_out_with_its_terminator_and_the_reply_comes_back_without_it(far, line):
    line.write_line("*IDN?")
    assert far.wait_for(b"*IDN?\r\n") == b"*IDN?\r\n"
    far.send(b"KEITHLEY 6485\r\n")  # CR LF read with a LF terminator: the CR goes too
    assert line.read_line(REPLY_S) == "KEITHLEY 6485"


def test_a_reply_in_pieces_and_two_replies_in_one_chunk(far, line):
    far.send(b"+1.2")
    far.send(b"3E-9\n+4.5")
    assert line.read_line(REPLY_S) == "+1.23E-9"
    far.send(b"6E-9\n")
    assert line.read_line(REPLY_S) == "+4.56E-9"  # the rest of the chunk was kept for the next line


def test_another_read_terminator():
    with FarEnd() as far, SerialLine(far.port, device=DEVICE, read_terminator="\r") as s:
        far.send(b"OK\rSTATE\n\r")
        assert s.read_line(REPLY_S) == "OK"
        assert s.read_line(REPLY_S) == "STATE\n"  # only the terminator ends a line


def test_query_discards_a_stale_reply_before_it_asks(far, line):
    far.send(b"the late reply to an earlier command\n")
    line.write_line("NOOP")
    far.wait_for(b"NOOP\r\n")  # the stale line is in the pty by now
    assert line.query("ASK", REPLY_S) == "ANSWER"


def test_no_reply_is_a_timeout_naming_device_port_time_what_was_awaited_and_any_partial_bytes(far, line):
    with pytest.raises(DeviceTimeoutError) as info:
        line.read_line(NO_REPLY_S, waiting_for="the reply to 'READ?'")
    assert str(info.value) == (f"{DEVICE}: no reply line on {far.port!r} within {NO_REPLY_S:g} s "
                               "waiting for the reply to 'READ?'")
    far.send(b"+1.0E-")
    with pytest.raises(DeviceTimeoutError, match=r"received only b'\+1\.0E-'$"):
        line.read_line(NO_REPLY_S)
    far.send(b"OK\n")
    assert line.read_line(REPLY_S) == "OK"  # the partial line was dropped with its timeout


def test_a_garbled_or_endless_reply_is_a_protocol_error_and_the_line_goes_on(far, line):
    far.send(b"+1.0\xb0E-9\n")
    with pytest.raises(ProtocolError, match=r"^meter pd \(test\): reply is not ASCII \(garbled line\?\): b'\+1\.0\\xb0E-9'$"):
        line.read_line(REPLY_S)
    # from a thread: more than a pty buffers may wait on the reader
    flood = threading.Thread(target=far.send, args=(b"x" * (MAX_LINE_BYTES + 100),))
    flood.start()
    with pytest.raises(ProtocolError, match=f"reply longer than {MAX_LINE_BYTES} bytes without a terminator: b'xxx"):
        line.read_line(REPLY_S)
    flood.join(HANG_S)
    assert not flood.is_alive()
    line.clear_input()
    far.send(b"fine\n")
    assert line.read_line(REPLY_S) == "fine"


@pytest.mark.parametrize("command, why", [("A\nB", "must not contain line breaks"), ("A\r", "must not contain line breaks"),
                                          ("µA?", "is not ASCII")])
def test_a_command_that_cannot_be_one_line_is_refused_and_nothing_is_sent(far, line, command, why):
    with pytest.raises(ValueError, match=f"^meter pd \\(test\\): command .* {why}$"):
        line.write_line(command)
    line.write_line("NEXT")
    assert far.wait_for(b"NEXT\r\n") == b"NEXT\r\n"


def test_bad_timeouts_and_terminators_are_value_errors(far, line):
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"^meter pd \(test\): timeout_s .* must be a finite number of seconds > 0$"):
            line.read_line(bad)
    with pytest.raises(ValueError, match="terminators must be non-empty"):
        SerialLine(far.port, device=DEVICE, read_terminator="")


def test_a_port_that_cannot_be_opened_is_not_connected_naming_it(tmp_path):
    missing = str(tmp_path / "ttyUSB-gone")
    with pytest.raises(NotConnectedError, match=f"^{DEVICE.replace('(', '.').replace(')', '.')}: cannot open serial port '{missing}'"):
        SerialLine(missing, device=DEVICE)
    with pytest.raises(NotConnectedError, match="cannot open serial port 'nonsense://x'"):
        SerialLine("nonsense://x", device=DEVICE)


def test_one_opener_at_a_time_and_the_port_free_again_once_closed(far):
    first = SerialLine(far.port, device=DEVICE)
    with pytest.raises(NotConnectedError, match=f"cannot open serial port '{far.port}'"):
        SerialLine(far.port, device="second")  # exclusive: no silent interleaving of traffic
    first.close()
    with SerialLine(far.port, device="second") as again:
        assert again.is_open


def test_a_closed_line_refuses_io_and_closes_twice(far, line):
    assert line.is_open and repr(line) == f"SerialLine({far.port!r}, device={DEVICE!r}, open)"
    line.close()
    line.close()
    assert not line.is_open and repr(line).endswith(", closed)")
    for call in (lambda: line.write_line("X"), lambda: line.read_line(REPLY_S), line.clear_input):
        with pytest.raises(NotConnectedError, match=f"^meter pd \\(test\\): serial port '{far.port}' is closed$"):
            call()


def test_a_pyserial_url_is_a_port_too():
    with SerialLine("loop://", device=DEVICE) as s:  # pyserial's loopback: what is written comes back
        assert s.query("ECHO", REPLY_S) == "ECHO"
