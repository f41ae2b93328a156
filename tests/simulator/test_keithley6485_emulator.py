"""The Keithley 6485 emulator's instrument model (simulator/emulators/keithley6485.py): zero check,
ranges, the error queue, integration time and timestamps; driven by raw pyserial over its pty."""

from __future__ import annotations

import time

import pytest

from drivers.clock import SYSTEM_CLOCK
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator

from .line_wire import ask, emulator, no_reply, wire


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def keithley(clock):
    with emulator(Keithley6485Emulator, lambda t: 1e-6, clock=clock) as e, wire(e.port) as s:
        yield e, s


def test_zero_check_reads_the_offset_only(clock):
    with emulator(Keithley6485Emulator, lambda t: 1e-6, clock=clock, offset_a=3e-12) as e, wire(e.port) as s:
        assert ask(s, "SYST:ZCH?") == "1"  # power-on state
        assert ask(s, "READ?").startswith("+3.000000E-12A,")
        s.write(b"SYSTem:ZCHeck OFF\n")
        assert ask(s, "READ?").startswith("+1.000003E-06A,")


def test_fixed_range_overflow_and_overrange_margin(keithley):
    e, s = keithley
    s.write(b"SYST:ZCH OFF\nRANG 2e-9\n")
    e.reading_source = lambda t: 2.1e-9  # within 105 % of full scale
    assert ask(s, "READ?").startswith("+2.100000E-09A,")
    e.reading_source = lambda t: 3e-9
    assert ask(s, "READ?").split(",")[::2] == ["+9.900000E+37A", "+1.000000E+00"]
    e.reading_source = lambda t: -3e-9
    assert ask(s, "READ?").startswith("-9.900000E+37A,")
    assert ask(s, "RANG:AUTO?") == "0"


def test_auto_range_follows_the_signal(keithley):
    e, s = keithley
    s.write(b"SYST:ZCH OFF\n:sens:curr:rang:auto on\n")
    e.reading_source = lambda t: 1.5e-7
    ask(s, "READ?")
    assert ask(s, "RANG?") == "+2.000000E-07"
    e.reading_source = lambda t: 0.03  # beyond 105 % of 20 mA
    assert ask(s, "READ?").startswith("+9.900000E+37A")


def test_range_and_nplc_limits_queue_errors(clock):
    with emulator(Keithley6485Emulator, clock=clock, line_frequency_hz=50) as e, wire(e.port) as s:
        s.write(b"RANG 0.05\nNPLC 55\nNPLC 0.001\nNPLC\nSYST:ZCH MAYBE\nNPLC abc\n")
        got = [ask(s, "SYST:ERR?") for _ in range(7)]
        assert got == ['-222,"Parameter data out of range"'] * 3 + [
            '-109,"Missing parameter"', '-224,"Illegal parameter value"', '-104,"Data type error"', '0,"No error"']
        assert ask(s, "NPLC?") == "+5.000000E+00"  # 50 Hz default, unchanged


def test_error_queue_overflow_and_cls(keithley):
    e, s = keithley
    s.write(b"FOO\n" * 12)
    errors = [ask(s, "SYST:ERR?") for _ in range(11)]
    assert errors[:9] == ['-113,"Undefined header"'] * 9
    assert errors[9:] == ['-350,"Queue overflow"', '0,"No error"']
    s.write(b"FOO\n*CLS\n")
    assert ask(s, "SYST:ERR?") == '0,"No error"'


def test_zcor_acq_needs_zero_check(keithley):
    e, s = keithley
    s.write(b"SYST:ZCH OFF\nSYST:ZCOR:ACQ\n")
    assert ask(s, "SYST:ERR?") == '-221,"Settings conflict"'


def test_integration_time_and_timestamp_in_virtual_time(clock):
    with emulator(Keithley6485Emulator, clock=clock) as e, wire(e.port) as s:
        s.write(b"NPLC 60\n")
        assert ask(s, "READ?").split(",")[1] == "+1.000000E+00"
        s.write(b"NPLC 0.6\n")
        assert ask(s, "READ?").split(",")[1] == "+1.010000E+00"
        assert clock.now() == pytest.approx(1.01)
        assert e.conversions == 2


def test_timestamp_wraps_like_the_instrument():
    clock = VirtualClock(start_s=5.0)
    with emulator(Keithley6485Emulator, clock=clock) as e, wire(e.port) as s:
        clock.advance(99_999.95)
        assert ask(s, "READ?").split(",")[1] == "+5.000000E-02"  # 99,999.95 s + 0.1 s (NPLC 6) wraps


def test_integration_really_waits_with_the_system_clock():
    with emulator(Keithley6485Emulator, clock=SYSTEM_CLOCK) as e, wire(e.port) as s:
        s.write(b"NPLC 9\n")  # 0.15 s
        t0 = time.monotonic()
        ask(s, "READ?")
        assert time.monotonic() - t0 >= 0.14


def test_init_then_fetch(keithley):
    e, s = keithley
    assert no_reply(s, "FETC?")  # no reading yet: no reply, an error instead
    assert ask(s, "SYST:ERR?") == '-230,"Data corrupt or stale"'
    s.write(b"SYST:ZCH OFF\nINIT\n")
    assert ask(s, "FETC?").startswith("+1.000000E-06A,")
