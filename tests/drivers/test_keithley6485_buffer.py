"""Keithley 6485 buffered, timed readings (read_buffered) against its emulator over a pty.

The arm timer's interval elapses on the shared VirtualClock, so the readings' times and values
are exact: each is the source's current at its conversion's end.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, ProtocolError
from drivers.keithley6485 import BufferedReadings, Keithley6485
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator

from ..waiting import NO_REPLY_S, REPLY_S
from .line_devices import closing_quietly, serving

NO_ERROR = ("SYST:ERR?", '0,"No error"')


def source(t: float) -> float:
    return 1e-7 * (1.0 + 0.5 * math.sin(t))


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with serving(Keithley6485Emulator(source, clock=clock)) as e:
        yield e


@pytest.fixture
def meter(emu, clock):
    with closing_quietly(Keithley6485(emu.port, timeout_s=REPLY_S, clock=clock, name="pd", line_frequency_hz=60)) as m:
        m.set_zero_check(False)
        m.set_nplc(6)  # 0.1 s at 60 Hz
        m.set_range(2e-6)
        emu.clear_log()
        yield m


def on_command(emu, command: str, act, *, every: bool = False) -> None:
    """Call ``act()`` as the emulator handles the next ``command`` (or, with ``every``, each
    one), before its reply goes out: e.g. ``emu.drop_next_reply`` drops that reply."""
    handle = emu.handle

    def acting(cmd: str):
        reply = handle(cmd)
        if cmd == command:
            if not every:
                emu.handle = handle
            act()
        return reply

    emu.handle = acting


def drop_reply_to(emu, command: str) -> None:
    """Drop the reply to the next ``command`` (and only that one)."""
    on_command(emu, command, emu.drop_next_reply)


def garble_reply_to(emu, command: str, wire: bytes | None = None) -> None:
    on_command(emu, command, lambda: emu.garble_next_reply(wire))


SETUP = ["TRAC:CLE", "TRAC:POIN 5", "TRAC:FEED SENS", "TRAC:TST:FORM ABS", "FORM:ELEM READ,UNIT,TIME,STAT",
         "TRIG:SOUR IMM", "TRIG:DEL 0", "TRIG:COUN 1", "ARM:SOUR TIM", "ARM:TIM 0.25", "ARM:COUN 5", "TRAC:FEED:CONT NEXT"]
RESTORE = ["TRAC:FEED:CONT NEV", "ARM:SOUR IMM", "ARM:COUN 1"]


def test_buffered_exchange_bytes(meter, emu):
    got = meter.read_buffered(5, 0.25)
    ex = [(x.command, x.reply) for x in emu.exchanges]
    expected_setup = [y for c in SETUP for y in ((c, None), NO_ERROR)]
    assert ex[:len(expected_setup)] == expected_setup
    rest = ex[len(expected_setup):]
    assert rest[0] == ("INIT", None)
    assert rest[1] == ("TRAC:POIN:ACT?", "5")  # the emulated run ends inside INIT
    assert rest[2] == NO_ERROR
    assert rest[3][0] == "TRAC:DATA?" and rest[3][1].count(",") == 3 * 5 - 1
    assert rest[4:] == [y for c in RESTORE for y in ((c, None), NO_ERROR)]
    assert isinstance(got, BufferedReadings) and len(got) == 5 and got.unit == "A"


def test_values_and_timestamps_are_the_source_at_the_trigger_times(meter, emu, clock):
    t_init = clock.now()
    got = meter.read_buffered(5, 0.25)
    # arm events at INIT + k·0.25 s, each conversion ends NPLC 6 / 60 Hz = 0.1 s later
    t_read = t_init + 0.25 * np.arange(5) + 0.1
    np.testing.assert_allclose(got.t_s, t_read - t_read[0], atol=1e-6)  # ABS: from the first stored reading
    np.testing.assert_allclose(got.values, [source(t) for t in t_read], rtol=1e-6)
    assert got.t_s[0] == 0.0 and got.host_time_s == t_init and got.interval_s == 0.25
    assert (got.status == 0).all()
    assert not emu.trace_control == "NEXT" and emu.arm_source == "IMM" and emu.arm_count == 1


def test_timestamps_are_absolute_whatever_format_was_left_set(meter, emu):
    emu.trace_tstamp = "DELT"  # whatever was left set, the driver asks for ABS
    got = meter.read_buffered(3, 0.5)
    np.testing.assert_allclose(got.t_s, [0.0, 0.5, 1.0], atol=1e-6)


def test_buffered_then_ordinary_read_interleave(meter, emu, clock):
    a = meter.read_buffered(3, 0.2)
    r = meter.read(REPLY_S)
    assert r.value == pytest.approx(source(clock.now()), rel=1e-6)
    assert emu.commands[-1] == "READ?" and emu.exchanges[-1].reply.count(",") == 2  # one reading
    b = meter.read_buffered(4, 0.2)
    assert len(a) == 3 and len(b) == 4
    assert meter.read(REPLY_S).value == pytest.approx(source(clock.now()), rel=1e-6)


def test_interval_at_the_integration_time_is_accepted(meter, emu):
    got = meter.read_buffered(2, 0.1)
    np.testing.assert_allclose(got.t_s, [0.0, 0.1], atol=1e-6)


@pytest.mark.parametrize("count, interval, error, match", [
    (0, 0.5, LimitError, r"count 0 is outside the limits \[1, 2500\]"),
    (2501, 0.5, LimitError, r"count 2501 is outside the limits \[1, 2500\]"),
    (-3, 0.5, LimitError, "count -3"),
    (2.0, 0.5, ValueError, "must be an integer"),
    (True, 0.5, ValueError, "must be an integer"),
    (5, 0.0005, LimitError, r"interval 0.0005 s is outside the limits \[0.001, 100000\] s"),
    (5, 1e6, LimitError, "interval"),
    (5, math.nan, LimitError, "interval"),
    (5, -1.0, LimitError, "interval"),
])
def test_limits_are_refused_with_nothing_sent(meter, emu, count, interval, error, match):
    with pytest.raises(error, match=match) as info:
        meter.read_buffered(count, interval)
    assert str(info.value).startswith(meter.device)
    meter.identify()
    assert emu.commands == ["*IDN?"]


def test_interval_shorter_than_the_integration_is_refused_with_nothing_sent(meter, emu):
    with pytest.raises(ValueError, match=r"interval 0.05 s is shorter than the integration time 0.1 s \(NPLC 6 at 60 Hz\)"):
        meter.read_buffered(5, 0.05)
    assert emu.commands == []


def test_zero_check_on_is_refused(meter, emu):
    meter.set_zero_check(True)
    emu.clear_log()
    with pytest.raises(DeviceError, match="zero check is ON"):
        meter.read_buffered(5, 0.25)
    assert emu.commands == []


def test_dropped_reply_during_the_read_leaves_the_meter_idle_and_names_the_device(meter, emu):
    drop_reply_to(emu, "TRAC:POIN:ACT?")
    with pytest.raises(DeviceTimeoutError, match="TRAC:POIN:ACT") as info:
        meter.read_buffered(5, 0.25, timeout_s=NO_REPLY_S)
    assert meter.device in str(info.value)
    after = emu.commands[emu.commands.index("TRAC:POIN:ACT?") + 1:]
    assert after[0] == "ABOR" and [c for c in after if c != "SYST:ERR?"][1:] == RESTORE
    assert emu.trace_control == "NEV" and emu.arm_source == "IMM" and emu.arm_count == 1
    assert meter.read(REPLY_S).value == pytest.approx(source(emu.clock.now()), rel=1e-6)  # the line recovers


@pytest.mark.parametrize("wire, match", [(None, "not ASCII"), (b"+1.0E-07A,+0.0E+00", "fields, expected 15"),
                                         (b"+1.0E-07A,+0.0,+0.0,+1.0E-07V,+0.1,+0.0,+1E-7A,+0.2,+0,+1E-7A,+0.3,+0,+1E-7A,+0.4,+0",
                                          "reading 2 of 5 .*unit 'V'")])
def test_garbled_data_reply_aborts_and_names_the_device(meter, emu, wire, match):
    garble_reply_to(emu, "TRAC:DATA?", wire)
    with pytest.raises(ProtocolError, match=match) as info:
        meter.read_buffered(5, 0.25)
    assert meter.device in str(info.value)
    assert "ABOR" in emu.commands and emu.commands[-6:][::2] == RESTORE
    assert emu.trace_control == "NEV" and emu.arm_source == "IMM"
    assert meter.read(REPLY_S).unit == "A"


def test_overflowed_buffered_reading_is_named(meter, emu):
    emu.reading_source = lambda t: 1e-3 if t > 0.3 else 1e-7  # beyond the 2 µA range from the 2nd reading
    from drivers.errors import OverRangeError
    with pytest.raises(OverRangeError, match=r"buffered reading 2 of 3: .*range 2e-06 A"):
        meter.read_buffered(3, 0.25)
    assert emu.arm_source == "IMM" and emu.trace_control == "NEV"


def test_a_meter_silent_mid_run_fails_after_its_run_s_deadline_and_one_more_poll_not_at_a_long_budget(emu, clock):
    """The 6485 holds a poll's reply until its run ends; a meter that has not answered by the
    run's derived deadline is asked once more, and silent then too it is gone, however long
    the caller allowed for the run."""
    with closing_quietly(Keithley6485(emu.port, timeout_s=NO_REPLY_S, clock=clock, name="pd", line_frequency_hz=60)) as m:
        m.set_zero_check(False)
        m.set_nplc(6)
        handle = emu.handle
        on_command(emu, "TRAC:POIN:ACT?", emu.drop_next_reply, every=True)  # the meter stops answering polls
        with pytest.raises(DeviceTimeoutError, match="TRAC:POIN:ACT"):
            m.read_buffered(3, 0.1, timeout_s=1000.0)
        # asked once more, no more: a driver spending the caller's 1000 s would poll on (the
        # mechanism, not the wall clock, says it gave up at the run's own deadline)
        assert emu.commands.count("TRAC:POIN:ACT?") == 2
        emu.handle = handle
        assert "ABOR" in emu.commands  # aborted, the trigger model put back


def test_on_the_system_clock_the_emulated_arm_timer_keeps_its_schedule_however_slow_a_reading_computes():
    """The 6485's arm timer fires on its own clock: each conversion begins at its event, not
    after the emulator has finished computing the previous reading (a busy host's emulator
    did, and 290 readings took 7.11 s for their 6.09). Here every reading costs the emulator
    20 ms of real time, more than the 13 ms the 30 ms interval leaves beside the 16.7 ms
    integration: the stamps are the timer's all the same."""
    import time

    def costly(t: float) -> float:
        time.sleep(0.02)  # what computing one reading costs the emulator (a loaded host: more)
        return 1e-7

    with serving(Keithley6485Emulator(costly)) as emu, \
            closing_quietly(Keithley6485(emu.port, timeout_s=REPLY_S, name="pd", line_frequency_hz=60)) as m:
        m.set_zero_check(False)
        m.set_nplc(1)
        m.set_range(2e-6)
        got = m.read_buffered(10, 0.03)
    np.testing.assert_allclose(np.diff(got.t_s), 0.03, atol=1e-6)  # the stamps carry 7 significant digits


def test_a_lost_reply_to_a_poll_is_not_fatal_the_meter_is_asked_once_more(emu, clock, caplog):
    """A poll's reply line lost on the wire (the meter answered, the line did not carry it):
    once the run's deadline has passed without it, one more poll finds the buffer full."""
    with closing_quietly(Keithley6485(emu.port, timeout_s=NO_REPLY_S, clock=clock, name="pd", line_frequency_hz=60)) as m:
        m.set_zero_check(False)
        m.set_nplc(6)

        def lose_the_reply():
            emu.drop_next_reply()
            m.timeout_s = REPLY_S  # for the poll after it, whose reply must come
        on_command(emu, "TRAC:POIN:ACT?", lose_the_reply)
        got = m.read_buffered(3, 0.1)
        assert len(got) == 3 and emu.commands.count("TRAC:POIN:ACT?") == 2
        assert "asking once more" in caplog.text
        assert m.read(REPLY_S).unit == "A"  # nothing stale left to answer the next command


def test_a_full_buffer_comes_back_whole_however_long_its_line(meter, emu):
    """2500 readings are ~100 kB in one TRAC:DATA? line (longer than any other reply), and at
    9600 baud they take ~110 s: the driver reads that line with its own bound and its own
    time (the wire time of the bytes), not the run's budget."""
    got = meter.read_buffered(2500, 0.1)
    assert len(got) == 2500 and np.allclose(np.diff(got.t_s), 0.1, atol=1e-6)
    # each the source at its conversion's end (the INIT's transfer takes no virtual time here)
    assert got.values == pytest.approx([source(t) for t in got.t0_s - got.time_uncertainty_s + got.t_s], rel=1e-5)
