"""Keithley 6485 driver against its emulator over a real pty and real pyserial.

Exchanges are checked against the emulator's command log (pymeasure style); a missing or
reordered exchange fails the test.
"""

from __future__ import annotations

import math
import time

import pytest

from drivers.clock import SYSTEM_CLOCK
from drivers.errors import (
    DeviceError,
    DeviceTimeoutError,
    LimitError,
    NotConnectedError,
    OverRangeError,
    ProtocolError,
)
from drivers.keithley6485 import RANGES_A, Keithley6485, Keithley6485Error, parse_read_reply
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import DEFAULT_IDN, Keithley6485Emulator

from ..waiting import HANG_S, NO_REPLY_S, REPLY_S, wait_until
from .line_devices import closing_quietly, serving

NO_ERROR = ("SYST:ERR?", '0,"No error"')
DEV = "keithley6485 test (/dev/null)"


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with serving(Keithley6485Emulator(lambda now_s: 1.040564e-6, clock=clock)) as e:
        yield e


@pytest.fixture
def meter(emu, clock):
    with closing_quietly(Keithley6485(emu.port, timeout_s=REPLY_S, clock=clock, name="pd")) as m:
        yield m


@pytest.fixture
def measuring(meter, emu):
    """A meter with zero check off and the log cleared."""
    meter.set_zero_check(False)
    emu.clear_log()
    return meter


# -- exchanges ----------------------------------------------------------------------------------
def test_identify_exchange(meter, emu):
    assert meter.identify() == DEFAULT_IDN
    assert emu.exchanges[0].command == "*IDN?"
    emu.expect_exchanges([("*IDN?", DEFAULT_IDN)])


def test_identify_rejects_another_instrument(clock):
    with Keithley6485Emulator(clock=clock, idn="KEITHLEY INSTRUMENTS INC.,MODEL 2000,1,A01") as e:
        with Keithley6485(e.port, timeout_s=REPLY_S) as m:
            with pytest.raises(ProtocolError, match="MODEL 2000"):
                m.identify()


def test_zero_correct_sends_the_documented_sequence_and_removes_the_offset(clock):
    with Keithley6485Emulator(lambda t: 1e-9, clock=clock, offset_a=5e-12) as e, Keithley6485(e.port, timeout_s=REPLY_S, clock=clock) as m:
        m.set_zero_check(False)
        assert m.read(REPLY_S).value == pytest.approx(1.005e-9, rel=1e-6)  # offset included
        e.clear_log()
        m.zero_correct(timeout_s=REPLY_S)
        steps = ["*RST", "SYST:ZCH ON", "RANG 2e-9", "INIT", "SYST:ZCOR:ACQ", "SYST:ZCOR ON", "RANG:AUTO ON", "SYST:ZCH OFF"]
        expected = [x for step in steps for x in ((step, None), NO_ERROR)]
        assert [(x.command, x.reply) for x in e.exchanges] == expected
        r = m.read(REPLY_S)
        assert r.value == pytest.approx(1e-9, rel=1e-6)
        assert r.meta["zero_corrected"] is True and r.meta["range_a"] == "auto"
        assert e.zero_correct and not e.zero_check and e.auto_range


def test_read_exchange_and_reading(measuring, emu, clock):
    r = measuring.read(REPLY_S)
    # Zero check off at t=0; READ? integrates NPLC 6 at 60 Hz = 0.1 s of virtual time.
    emu.expect_exchanges([("READ?", "+1.040564E-06A,+1.000000E-01,+0.000000E+00")])
    assert r.value == 1.040564e-6 and r.unit == "A"
    assert r.time_s == pytest.approx(0.1) and r.meta["device_time_s"] == pytest.approx(0.1)
    assert r.meta["status"] == 0


def test_negative_current(measuring, emu):
    emu.reading_source = lambda t: -2.5e-10
    assert measuring.read(REPLY_S).value == pytest.approx(-2.5e-10)


def test_set_range_and_auto_exchanges(measuring, emu):
    assert measuring.set_range(2e-6) == 2e-6
    assert measuring.set_range("auto") == "auto"
    assert [(x.command, x.reply) for x in emu.exchanges] == [
        ("RANG 2e-6", None), NO_ERROR, ("RANG?", "+2.000000E-06"),
        ("RANG:AUTO ON", None), NO_ERROR, ("RANG:AUTO?", "1"),
    ]


def test_set_nplc_exchange_and_integration_time_in_virtual_time(measuring, emu, clock):
    assert measuring.set_nplc(60) == 60.0
    emu.expect_exchanges([("NPLC 60", None), NO_ERROR, ("NPLC?", "+6.000000E+01")])
    t0 = clock.now()
    real0 = time.monotonic()
    measuring.read(REPLY_S)
    assert clock.now() - t0 == pytest.approx(1.0)  # 60 cycles at 60 Hz
    assert time.monotonic() - real0 < 1.0  # virtual: nobody waited the second (that alone would take 1 s)


def test_integration_time_is_real_with_the_system_clock():
    with Keithley6485Emulator(lambda t: 1e-9, clock=SYSTEM_CLOCK) as e, Keithley6485(e.port, timeout_s=REPLY_S) as m:
        m.set_zero_check(False)
        m.set_nplc(12)  # 0.2 s at 60 Hz
        t0 = time.monotonic()
        m.read(REPLY_S)
        assert time.monotonic() - t0 >= 0.19


# -- parsing ------------------------------------------------------------------------------------
def test_parse_manual_example():
    assert parse_read_reply(DEV, "+1.040564E-06A,+2.236299E+02,+1.380000E+02") == (1.040564e-6, 223.6299, 138)


@pytest.mark.parametrize("reply, value", [
    ("-2.500000E-10A,+1.000000E+00,+0.000000E+00", -2.5e-10),
    ("+0.000000E+00A,+1.000000E+00,+0.000000E+00", 0.0),
    ("-1.999999E-02A,+9.999999E+04,+0.000000E+00", -1.999999e-2),
])
def test_parse_signed_values(reply, value):
    assert parse_read_reply(DEV, reply)[0] == value


@pytest.mark.parametrize("reply", [
    "+9.900000E+37A,+1.000000E+00,+1.000000E+00",
    "-9.900000E+37A,+1.000000E+00,+1.000000E+00",
    "+9.9E37A,+1.0E+00,+0.0E+00",  # huge value, status bit not set: still an overflow
    "+1.000000E-09A,+1.000000E+00,+1.000000E+00",  # OFLO status bit alone
])
def test_parse_overflow(reply):
    with pytest.raises(OverRangeError, match="range 2e-09 A"):
        parse_read_reply(DEV, reply, lambda: "range 2e-09 A")


@pytest.mark.parametrize("reply, why", [
    ("", "empty reply"),
    ("   ", "empty reply"),
    ("garbage", "malformed"),
    ("+1.040564E-06A,+2.236299E+02", "malformed"),
    ("+1.040564E-06A,+2.236299E+02,+1.380000E+02,+1.0", "malformed"),
    ("+1.040564E-06 A,+2.236299E+02,+1.380000E+02", "malformed"),
    ("+1.04056#E-06A,+2.236299E+02,+1.380000E+02", "malformed"),
    ("inf,+2.236299E+02,+1.380000E+02", "malformed"),
    ("+1.040564E-06V,+2.236299E+02,+1.380000E+02", "unit 'V'"),
    ("+1.040564E-06,+2.236299E+02,+1.380000E+02", "unit ''"),
    ("+1.040564E-06A,+2.236299E+02,+1.500000E+00", "status word"),
    ("+1.040564E-06A,+2.236299E+02,+7.000000E+04", "status word"),
    ("+9.910000E+37A,+2.236299E+02,+0.000000E+00", "NAN"),
])
def test_parse_rejects(reply, why):
    with pytest.raises(ProtocolError, match=why) as info:
        parse_read_reply(DEV, reply)
    assert DEV in str(info.value) and repr(reply) in str(info.value)


def test_overflow_on_fixed_range_names_the_range(measuring, emu):
    measuring.set_range(2e-9)
    emu.reading_source = lambda t: 1e-6
    with pytest.raises(OverRangeError, match=r"\+9\.900000E\+37 A on range 2e-09 A"):
        measuring.read(REPLY_S)


def test_negative_overflow_under_auto_range(measuring, emu):
    measuring.set_range("auto")
    emu.reading_source = lambda t: -1.0
    with pytest.raises(OverRangeError, match=r"-9\.900000E\+37 A on auto range"):
        measuring.read(REPLY_S)


def test_overflow_with_unknown_range_asks_the_instrument(measuring, emu):
    emu.reading_source = lambda t: 1.0  # never set here: the driver does not know the range
    measuring.query("*OPC?")  # a raw query: the driver forgets what it knew
    measuring.set_zero_check(False)
    with pytest.raises(OverRangeError, match="auto range 0.02 A"):
        measuring.read(REPLY_S)
    emu.expect_exchanges(["READ?", ("RANG:AUTO?", "1"), ("RANG?", "+2.000000E-02")])


# -- faults -------------------------------------------------------------------------------------
def test_dropped_reply_times_out_within_the_timeout(measuring, emu):
    emu.drop_next_reply()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match="READ") as info:
        measuring.read(0.2)
    # its own timeout (not the meter's default, REPLY_S), and one attempt
    assert 0.19 <= time.monotonic() - t0 < REPLY_S / 2
    assert emu.wait_for_commands(1, timeout_s=HANG_S) and emu.commands.count("READ?") == 1  # logged, however late
    assert emu.port in str(info.value)
    assert measuring.read(REPLY_S).value == 1.040564e-6  # the line recovers


def test_garbled_reply_is_a_protocol_error(measuring, emu):
    emu.garble_next_reply()
    with pytest.raises(ProtocolError, match="not ASCII"):
        measuring.read(REPLY_S)
    emu.garble_next_reply(b"+1.040564E-06A,,")
    with pytest.raises(ProtocolError, match="malformed"):
        measuring.read(REPLY_S)


def test_late_reply_is_discarded_not_taken_for_the_next_answer(measuring, emu):
    emu.reading_source = lambda t: 1e-9
    emu.reply_delay_s = 5 * NO_REPLY_S  # far beyond the read's timeout: a slow machine only delays it more
    with pytest.raises(DeviceTimeoutError):
        measuring.read(NO_REPLY_S)
    emu.reply_delay_s = 0.0
    # Landed means readable at the meter's end of the pty, all of it — not merely written at the
    # emulator's end (the kernel hands the bytes across later), nor guessed from the emulator's
    # byte counter (it counts a reply only after writing it, so it may still be counting the
    # previous one).
    late = wait_until(lambda: emu.exchanges, "the emulator to take READ? in")[-1]
    assert late.command == "READ?"
    port = measuring._line.require_open()
    wait_until(lambda: port.in_waiting >= len(late.reply) + len(emu.reply_terminator), "the late reply to land")
    emu.reading_source = lambda t: 2e-9
    assert measuring.read(REPLY_S).value == pytest.approx(2e-9)


def test_instrument_error_is_raised_with_code_and_command(measuring, emu):
    with pytest.raises(Keithley6485Error, match=r'-113,"Undefined header" after \'SYST:FOO\'') as info:
        measuring.command("SYST:FOO")
    assert info.value.errors == [(-113, "Undefined header")]


def test_instrument_limit_at_50_hz_is_reported(clock):
    with Keithley6485Emulator(clock=clock, line_frequency_hz=50) as e, Keithley6485(e.port, timeout_s=REPLY_S) as m:
        with pytest.raises(Keithley6485Error, match=r"-222.*'NPLC 55'"):
            m.set_nplc(55)  # within the driver's 0.01 ... 60, beyond a 50 Hz instrument's 50


def test_read_refuses_while_zero_check_is_on(meter, emu):
    with pytest.raises(DeviceError, match="zero check is ON") as info:
        meter.read(REPLY_S)
    assert type(info.value) is DeviceError
    assert emu.commands == ["SYST:ZCH?"]  # asked, and no READ? sent


# -- validation before anything is sent -----------------------------------------------------------
@pytest.mark.parametrize("bad, error", [
    (1.0, LimitError), (1e-10, LimitError), (-2e-9, LimitError), (math.nan, LimitError), (math.inf, LimitError),
    (3e-9, ValueError), (2.2e-6, ValueError), ("big", ValueError),
])
def test_invalid_range_sends_nothing(meter, emu, bad, error):
    with pytest.raises(error) as info:
        meter.set_range(bad)
    assert meter.device in str(info.value)
    meter.identify()
    assert emu.commands == ["*IDN?"]


def test_range_error_lists_the_ranges(meter):
    with pytest.raises(ValueError, match=r"2e-09, 2e-08, .*0\.02\] A"):
        meter.set_range(5e-6)


def test_every_documented_range_is_accepted(measuring, emu):
    for r in RANGES_A:
        assert measuring.set_range(r) == r
    assert [c for c in emu.commands if c.startswith("RANG ")] == [f"RANG 2e-{k}" for k in range(9, 1, -1)]


@pytest.mark.parametrize("bad", [0.001, 0.0, -1.0, 60.5, 1000.0, math.nan, math.inf])
def test_invalid_nplc_sends_nothing(meter, emu, bad):
    with pytest.raises(LimitError, match=r"NPLC .* outside the limits \[0\.01, 60\]"):
        meter.set_nplc(bad)
    meter.identify()
    assert emu.commands == ["*IDN?"]


@pytest.mark.parametrize("bad", [0, -1.0, math.nan])
def test_invalid_timeout_sends_nothing(meter, emu, bad):
    with pytest.raises(ValueError, match="timeout_s"):
        meter.read(bad)
    assert emu.commands == []


# -- ports and life cycle -------------------------------------------------------------------------
def test_missing_port_names_the_path():
    path = "/dev/gonio-no-such-port"
    with pytest.raises(NotConnectedError, match=path):
        Keithley6485(path)


def test_ports_by_pyserial_url(emu, clock, tmp_path):
    traffic = tmp_path / "traffic.txt"
    with Keithley6485(f"spy://{emu.port}?file={traffic}", timeout_s=REPLY_S, clock=clock) as m:
        m.set_zero_check(False)
        assert m.read(REPLY_S).value == 1.040564e-6
    assert "READ?" in traffic.read_text()
    m = Keithley6485("loop://", timeout_s=0.2)  # a loopback: our own commands come back
    with pytest.raises(ProtocolError, match=r"\*IDN\? answered '\*IDN\?'"):
        m.identify()
    with pytest.raises(ProtocolError, match="SYST:ERR"):
        m.close()  # cannot confirm zero check: says so, and still closes the port
    with pytest.raises(NotConnectedError):
        m.identify()
    with pytest.raises(NotConnectedError, match="nosuch://"):
        Keithley6485("nosuch://x")


def test_busy_port_is_refused(emu, meter):
    with pytest.raises(NotConnectedError, match=emu.port):
        Keithley6485(emu.port)


def test_close_leaves_zero_check_on_and_closes_the_port(measuring, emu):
    assert not emu.zero_check
    measuring.close()
    assert emu.zero_check
    emu.expect_exchanges([("SYST:ZCH ON", None), NO_ERROR, ("SYST:ZCH?", "1")])
    measuring.close()  # idempotent, sends nothing
    assert emu.commands[-1] == "SYST:ZCH?"
    with pytest.raises(NotConnectedError, match="closed"):
        measuring.read(REPLY_S)


def test_close_on_a_silent_instrument_raises_but_closes_the_port(measuring, emu):
    emu.drop_next_reply(10)
    measuring.timeout_s = 0.2
    with pytest.raises(DeviceTimeoutError):
        measuring.close()
    with pytest.raises(NotConnectedError):
        measuring.identify()


def test_context_manager_does_not_mask_the_original_error(emu, clock):
    with pytest.raises(RuntimeError, match="boom"):
        with Keithley6485(emu.port, timeout_s=0.2, clock=clock) as m:
            emu.drop_next_reply(10)  # close() will fail too
            raise RuntimeError("boom")
    with pytest.raises(NotConnectedError):
        m.identify()


# -- integration time (a campaign's exposure) ------------------------------------------------------
@pytest.mark.parametrize("hz, seconds, nplc, sent", [
    (50, 0.02, 1.0, "NPLC 1"), (50, 0.1, 5.0, "NPLC 5"), (50, 1.0, 50.0, "NPLC 50"), (50, 0.0002, 0.01, "NPLC 0.01"),
    (60, 1 / 60, 1.0, "NPLC 1"), (60, 0.1, 6.0, "NPLC 6"), (60, 1.0, 60.0, "NPLC 60"), (60, 0.5, 30.0, "NPLC 30"),
])
def test_integration_time_is_nplc_over_the_mains_frequency_read_back(clock, hz, seconds, nplc, sent):
    with Keithley6485Emulator(lambda now_s: 1e-7, clock=clock, line_frequency_hz=hz) as e, \
            Keithley6485(e.port, timeout_s=REPLY_S, clock=clock, line_frequency_hz=hz) as m:
        m.set_zero_check(False)
        e.clear_log()
        assert m.set_integration_s(seconds) == pytest.approx(seconds, rel=1e-9)
        e.expect_exchanges([(sent, None), NO_ERROR, ("NPLC?", f"{nplc:+.6E}")])
        assert e.nplc == pytest.approx(nplc)  # through the wire, as the instrument holds it
        t0 = clock.now()
        r = m.read(REPLY_S)
        assert clock.now() - t0 == pytest.approx(seconds)  # the emulator integrates what it was set to
        assert r.meta["nplc"] == pytest.approx(nplc)


@pytest.mark.parametrize("hz, bad, limits", [
    (50, 1.2, r"\[0\.0002, 1\] s \(NPLC 0\.01 \.\.\. 50 at 50 Hz mains\)"),
    (50, 1e-4, r"\[0\.0002, 1\] s \(NPLC 0\.01 \.\.\. 50 at 50 Hz mains\)"),
    (60, 1.01, r"\[0\.000166667, 1\] s \(NPLC 0\.01 \.\.\. 60 at 60 Hz mains\)"),
    (60, 1e-4, r"\[0\.000166667, 1\] s \(NPLC 0\.01 \.\.\. 60 at 60 Hz mains\)"),
    (50, math.nan, r"\[0\.0002, 1\] s"), (50, 0.0, r"\[0\.0002, 1\] s"), (50, -0.02, r"\[0\.0002, 1\] s"),
])
def test_integration_time_out_of_range_sends_nothing(clock, hz, bad, limits):
    with Keithley6485Emulator(clock=clock, line_frequency_hz=hz) as e, \
            Keithley6485(e.port, timeout_s=REPLY_S, clock=clock, name="pd", line_frequency_hz=hz) as m:
        with pytest.raises(LimitError, match=r"^keithley6485 pd .*: integration time .* s is outside the limits " + limits):
            m.set_integration_s(bad)
        assert m.integration_limits_s()[1] == pytest.approx(1.0)
        m.identify()
        assert e.commands == ["*IDN?"]


def test_one_statement_of_the_nplc_limits():
    from drivers.keithley6485 import nplc_limits

    assert nplc_limits(50) == (0.01, 50.0) and nplc_limits(60) == (0.01, 60.0)
    with pytest.raises(ValueError, match="must be 50 or 60"):
        nplc_limits(55)
    for hz in (50, 60):  # the emulator refuses exactly what the driver does
        with Keithley6485Emulator(line_frequency_hz=hz) as e:
            assert (e.nplc_min, e.nplc_max) == nplc_limits(hz)


@pytest.mark.parametrize("bad", [55, 0, True, 50.5])
def test_line_frequency_must_be_50_or_60(bad):
    with pytest.raises(ValueError, match=r"line_frequency_hz .* must be 50 or 60"):
        Keithley6485("/dev/null-not-opened", line_frequency_hz=bad)
