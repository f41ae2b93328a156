"""What the line instruments share (drivers.line_instrument.LineInstrument): a reply of the wrong
form named with its command and what was expected, a buffered run's count checked before anything
is sent, the line's baud rate — the same for the Keithley 6485, the Newport 1830-C and the serial
shutter, each against its emulator over a real pty."""

from __future__ import annotations

import re

import numpy as np
import pytest

from drivers.errors import LimitError, ProtocolError
from drivers.keithley6485 import BUFFER_MAX, Keithley6485
from drivers.light import SerialShutter
from drivers.newport1830c import BUFFERED_MAX, Newport1830C
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator
from simulator.emulators.newport1830c import Newport1830CEmulator
from simulator.emulators.shutter import ShutterEmulator

from ..waiting import REPLY_S
from .line_devices import closing_quietly, serving

INSTRUMENTS = {
    "keithley": (lambda clock: Keithley6485Emulator(lambda now_s: 1e-7, clock=clock),
                 lambda port, clock: Keithley6485(port, baudrate=19200, timeout_s=REPLY_S, clock=clock)),
    "newport": (lambda clock: Newport1830CEmulator(lambda now_s: 1e-6, clock=clock),
                lambda port, clock: Newport1830C(port, timeout_s=REPLY_S, clock=clock)),
    "shutter": (lambda clock: ShutterEmulator(clock=clock),
                lambda port, clock: SerialShutter(port, baudrate=4800, timeout_s=REPLY_S, clock=clock)),
}


def answering(emu, command: str, reply: str) -> None:
    """Make the emulator answer ``reply`` to ``command`` (whatever it would have said)."""
    handle = emu.handle
    emu.handle = lambda cmd: reply if cmd == command else handle(cmd)


@pytest.mark.parametrize("kind, command, call, reply, expected", [
    ("keithley", "NPLC?", lambda m: m.set_nplc(1.0), "fast", "expected a number"),
    ("keithley", "SYST:ZCH?", lambda m: m.set_zero_check(True), "2", "expected '0' or '1'"),
    ("newport", "F?", lambda m: m.set_filter("slow"), "1.5", "expected an integer"),
    ("shutter", "STATE?", lambda s: s.is_on(), "AJAR", "expected 'OPEN' or 'CLOSED'"),
    ("shutter", "OPEN", lambda s: s.on(), "DONE", "expected 'OK'"),
])
def test_a_reply_of_the_wrong_form_is_named_with_its_command(kind, command, call, reply, expected):
    clock = VirtualClock()
    emulator, driver = INSTRUMENTS[kind]
    with serving(emulator(clock)) as emu, closing_quietly(driver(emu.port, clock)) as device:
        answering(emu, command, reply)
        message = f"{device.device}: reply to {command!r} is {reply!r}, {expected}"
        with pytest.raises(ProtocolError, match=f"^{re.escape(message)}$"):
            call(device)


@pytest.mark.parametrize("kind, most", [("keithley", BUFFER_MAX), ("newport", BUFFERED_MAX)])
def test_a_buffered_runs_count_is_checked_before_anything_is_sent(kind, most):
    clock = VirtualClock()
    emulator, driver = INSTRUMENTS[kind]
    with serving(emulator(clock)) as emu, closing_quietly(driver(emu.port, clock)) as meter:
        for count in (True, 3.0, "3", None):
            message = f"buffered reading count {count!r} must be an integer 1 ... {most}"
            with pytest.raises(ValueError, match=f"{re.escape(message)}$"):
                meter.read_buffered(count, 0.1)
        for count in (0, -1, most + 1, np.int64(most + 1)):
            with pytest.raises(LimitError, match="buffered reading count"):
                meter.read_buffered(count, 0.1)
        assert emu.exchanges == []


def test_the_line_keeps_its_baud_rate():
    clock = VirtualClock()
    for kind, baudrate in (("keithley", 19200), ("newport", 9600), ("shutter", 4800)):
        emulator, driver = INSTRUMENTS[kind]
        with serving(emulator(clock)) as emu, closing_quietly(driver(emu.port, clock)) as device:
            assert device.baudrate == baudrate and isinstance(device.baudrate, int)
