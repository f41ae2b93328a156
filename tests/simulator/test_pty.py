"""The pseudo-terminal under every emulator (simulator/emulators/pty.py): raw bytes both ways, no echo,
the line speed the driver set, and a reader thread that survives a subclass's error; with pyserial."""

from __future__ import annotations

import logging
import threading

import pytest
import serial

from simulator.emulators.pty import PtyEmulator

from ..waiting import HANG_S, NO_REPLY_S, REPLY_S, wait_until

EVERY_BYTE = bytes(range(256))


class Recorder(PtyEmulator):
    """Keeps what arrives; raises on a chunk that starts with ``BOOM`` (an emulator bug)."""

    name = "recorder"

    def __init__(self) -> None:
        self.got = bytearray()
        self._arrived = threading.Condition()
        super().__init__()

    def on_bytes(self, data: bytes) -> None:
        if data.startswith(b"BOOM"):
            raise RuntimeError("emulator bug")
        with self._arrived:
            self.got += data
            self._arrived.notify_all()

    def wait_for(self, n: int) -> bytes:
        with self._arrived:
            assert self._arrived.wait_for(lambda: len(self.got) >= n, HANG_S), bytes(self.got)
            return bytes(self.got)


@pytest.fixture
def emu():
    with Recorder() as e:
        yield e


def test_every_byte_value_arrives_untranslated_and_is_counted(emu):
    with serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        line.write(EVERY_BYTE)  # CR, XON/XOFF, ^C, DEL ...: a tty in cooked mode would eat or change some
        assert emu.wait_for(256) == EVERY_BYTE
        assert emu.bytes_in == 256


def test_every_byte_value_sent_back_arrives_untranslated_and_nothing_is_echoed(emu):
    with serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        line.write(b"ping")
        emu.wait_for(4)
        emu.send(EVERY_BYTE)
        assert line.read(256) == EVERY_BYTE  # LF not turned into CR LF, nothing dropped
        line.timeout = NO_REPLY_S
        assert line.read(1) == b""  # and what the driver wrote did not come back to it
        assert emu.bytes_out == 256


@pytest.mark.parametrize("baud", [9600, 57600, 1_000_000])
def test_the_line_speed_is_the_one_the_driver_set(emu, baud):
    with serial.Serial(emu.port, baud, timeout=REPLY_S):
        assert emu.line_baud() == baud


def test_an_error_in_a_subclass_is_logged_and_the_reader_goes_on(emu, caplog):
    with caplog.at_level(logging.ERROR), serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        line.write(b"BOOM")
        line.flush()
        wait_until(lambda: "error handling" in caplog.text, "the emulator's error to be logged")
        line.write(b"after")  # the next chunk is handled: the reader thread is alive
        assert emu.wait_for(5) == b"after"
    assert "recorder: error handling b'BOOM'" in caplog.text and "emulator bug" in caplog.text


def test_close_stops_the_reader_and_may_be_called_again():
    emu = Recorder()
    port = emu.port
    with serial.Serial(port, 57600, timeout=REPLY_S) as line:
        line.write(b"x")
        emu.wait_for(1)
    emu.close()
    assert not emu._thread.is_alive()
    emu.close()
    with pytest.raises(OSError):  # its side of the pty is gone
        emu.send(b"late")
