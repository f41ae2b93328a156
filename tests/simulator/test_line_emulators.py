"""The line emulators on their own, driven by raw pyserial over their ptys (no driver)."""

from __future__ import annotations

import time

import pytest

from drivers.clock import SYSTEM_CLOCK
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import DEFAULT_IDN, Keithley6485Emulator
from simulator.emulators.line import Exchange
from simulator.emulators.newport1830c import Newport1830CEmulator, fmt_watts

from ..waiting import HANG_S, NO_REPLY_S, wait_until
from .line_wire import ask, emulator, no_reply, wire


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def keithley(clock):
    with emulator(Keithley6485Emulator, lambda t: 1e-6, clock=clock) as e, wire(e.port) as s:
        yield e, s


# -- framing ------------------------------------------------------------------------------------
def test_a_command_split_over_chunks(keithley):
    e, s = keithley
    sent = 0
    for part in (b"*I", b"DN", b"?"):
        s.write(part)
        s.flush()
        sent += len(part)
        wait_until(lambda: e.bytes_in == sent, "the emulator to read the chunk")  # chunks arrive separately
    assert not e.wait_for_commands(1, timeout_s=NO_REPLY_S)  # no terminator yet: nothing dispatched
    s.write(b"\n")
    assert s.readline() == DEFAULT_IDN.encode() + b"\n"
    assert e.commands == ["*IDN?"]


def test_several_commands_in_one_chunk_and_crlf(keithley):
    e, s = keithley
    s.write(b"*IDN?\r\nSYST:FOO\nSYST:ERR?\nSYST:ERR?\n\n")
    assert [s.readline() for _ in range(3)] == [DEFAULT_IDN.encode() + b"\n", b'-113,"Undefined header"\n', b'0,"No error"\n']
    assert e.commands == ["*IDN?", "SYST:FOO", "SYST:ERR?", "SYST:ERR?"]


def test_expect_exchanges_fails_when_an_exchange_is_missing_or_out_of_order(keithley):
    e, s = keithley
    ask(s, "*IDN?")
    ask(s, "*OPC?")
    e.expect_exchanges([("*IDN?", DEFAULT_IDN), "*OPC?"])
    with pytest.raises(AssertionError, match=r"expected exchange '\*OPC\?' -> '0' not found"):
        e.expect_exchanges([("*OPC?", "0")])
    with pytest.raises(AssertionError, match=r"'\*IDN\?' not found .*\n  '\*IDN\?' -> "):
        e.expect_exchanges(["*OPC?", "*IDN?"])


# -- Keithley 6485 model ------------------------------------------------------------------------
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


# -- fault injection ------------------------------------------------------------------------------
def test_drop_executes_and_logs_but_sends_nothing(keithley):
    e, s = keithley
    e.drop_next_reply()
    assert no_reply(s, "*IDN?")
    assert e.wait_for_commands(1, timeout_s=HANG_S)
    assert e.exchanges == [Exchange("*IDN?", DEFAULT_IDN, "dropped")]
    assert ask(s, "*OPC?") == "1"


def test_garble_sets_a_high_bit_or_replaces(keithley):
    e, s = keithley
    e.garble_next_reply()
    s.write(b"*OPC?\n")
    raw = s.readline()
    assert raw == bytes([ord("1") | 0x80]) + b"\n"
    e.garble_next_reply(b"xyz")
    assert ask(s, "*OPC?") == "xyz"
    assert [x.fault for x in e.exchanges] == ["garbled", "garbled"]


def test_reply_delay(keithley):
    e, s = keithley
    e.reply_delay_s = 0.1
    t0 = time.monotonic()
    assert ask(s, "*OPC?") == "1"  # within the wire's timeout
    assert time.monotonic() - t0 >= 0.09
    e.reply_delay_s = 10 * NO_REPLY_S  # far beyond the listening: a slow machine only delays it more
    assert no_reply(s, "*OPC?")


def test_reading_source_failure_is_recorded(clock):
    def broken(now_s: float) -> float:
        raise RuntimeError("model exploded")

    e = Keithley6485Emulator(broken, clock=clock)
    try:
        with wire(e.port) as s:
            s.write(b"SYST:ZCH OFF\n")
            assert no_reply(s, "READ?")
            assert e.wait_for_commands(2, timeout_s=HANG_S)  # logged after the error is recorded
            assert e.internal_errors and "model exploded" in e.internal_errors[0]
    finally:
        e.close()


# -- Newport 1830-C model ------------------------------------------------------------------------
@pytest.mark.parametrize("x, text", [(7.5e-10, "+.75E-9"), (5e-9, "+.5E-8"), (1.23456e-3, "+.1235E-2"), (-2e-6, "-.2E-5"), (0.0, "+.0E0")])
def test_watts_format(x, text):
    assert fmt_watts(x) == text
    assert float(text) == pytest.approx(x, rel=1e-3)


def test_newport_set_commands_get_no_reply_and_errors_go_to_the_status_byte(clock):
    with emulator(Newport1830CEmulator, lambda t: 1e-6, clock=clock) as e, wire(e.port) as s:
        s.write(b"W800\nF1\nR3\n")
        assert ask(s, "q?") == "136"  # read done + over range (1 uW on the 200 nW range)
        assert ask(s, "W?") == "800" and ask(s, "F?") == "1" and ask(s, "R?") == "3"
        s.write(b"X1\n")
        assert ask(s, "Q?") == str(128 | 8 | 2)
        s.write(b"W5000\n")
        assert ask(s, "Q?") == str(128 | 8 | 2 | 1)
        s.write(b"C\nR0\n")
        assert ask(s, "Q?") == "128"
        assert ask(s, "D?") == "+.1E-5"


def test_newport_filter_averages_over_samples(clock):
    clock.advance(10.0)
    ramp = lambda t: 1e-6 * t  # noqa: E731 - a signal that changes between samples
    with emulator(Newport1830CEmulator, ramp, clock=clock, sample_period_s=0.1) as e, wire(e.port) as s:
        s.write(b"F3\n")
        assert float(ask(s, "D?")) == pytest.approx(1e-5, rel=1e-3)
        s.write(b"F1\n")  # mean over t = 10.0, 9.9, ..., 8.5
        assert float(ask(s, "D?")) == pytest.approx(1e-6 * 9.25, rel=1e-3)


def test_newport_units_zero_hold(clock):
    with emulator(Newport1830CEmulator, lambda t: 1e-3, clock=clock) as e, wire(e.port) as s:
        s.write(b"U3\n")
        assert ask(s, "D?") == "0.00"  # 1 mW = 0 dBm
        s.write(b"U1\nZ1\n")
        assert ask(s, "Z?") == "1" and float(ask(s, "D?")) == 0.0
        s.write(b"Z0\nG0\n")
        held = ask(s, "D?")
        e.reading_source = lambda t: 2e-3
        assert ask(s, "D?") == held
        s.write(b"G1\n")
        assert ask(s, "D?") == "+.2E-2"
