"""The line emulators' common part (simulator/emulators/line.py): framing, the exchange log and fault
injection, on the Keithley emulator driven by raw pyserial over its pty (no driver)."""

from __future__ import annotations

import time

import pytest

from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import DEFAULT_IDN, Keithley6485Emulator
from simulator.emulators.line import Exchange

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
