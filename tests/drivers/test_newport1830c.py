"""Newport 1830-C driver against its emulator over a real pty and real pyserial."""

from __future__ import annotations

import math
import time

import pytest

from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, NotConnectedError, OverRangeError, ProtocolError
from drivers.newport1830c import FILTER_SAMPLES, Newport1830C, Newport1830CError, filter_for_s, integration_window_s, parse_power
from simulator.clock import VirtualClock
from simulator.emulators.newport1830c import Newport1830CEmulator

from ..waiting import HANG_S, REPLY_S
from .line_devices import closing_quietly, pairs, serving

DEV = "newport1830c test (/dev/null)"
SETUP = [("C", None), ("U1", None), ("Q?", "128"), ("U?", "1")]


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with serving(Newport1830CEmulator(lambda now_s: 1.5e-6, clock=clock)) as e:
        yield e


@pytest.fixture
def meter(emu, clock):
    with closing_quietly(Newport1830C(emu.port, timeout_s=REPLY_S, clock=clock, name="pm")) as m:
        yield m


# -- exchanges ----------------------------------------------------------------------------------
def test_first_read_sets_watts_then_reads_and_checks_status(meter, emu):
    r = meter.read(REPLY_S)
    assert pairs(emu) == SETUP + [("D?", "+.15E-5"), ("Q?", "128")]
    assert r.value == 1.5e-6 and r.unit == "W" and r.meta["status"] == 128
    meter.read(REPLY_S)
    assert pairs(emu)[len(SETUP) + 2:] == [("D?", "+.15E-5"), ("Q?", "128")]  # setup only once


def test_identify_reports_what_the_meter_answers(meter, emu):
    assert meter.identify() == f"Newport 1830-C on {emu.port}: wavelength 633 nm, units W"
    assert pairs(emu) == [("W?", "633"), ("U?", "1")]


def test_configuration_exchanges(meter, emu):
    assert meter.set_wavelength(800) == 800
    assert meter.set_filter("slow") == 1
    assert meter.set_range(5) == 5
    # R? answers the range in use; range n has full scale 2e-9 * 10**(n-1) W, so 1.5 uW is in R4.
    assert meter.set_range("auto") == 4
    assert pairs(emu)[len(SETUP):] == [
        ("W800", None), ("Q?", "128"), ("W?", "800"),
        ("F1", None), ("Q?", "128"), ("F?", "1"),
        ("R5", None), ("Q?", "128"), ("R?", "5"),
        ("R0", None), ("Q?", "128"), ("R?", "4"),
    ]


def test_zero_correct_and_clear(meter, emu):
    emu.reading_source = lambda t: 2e-9  # the dark signal with the beam blocked
    meter.zero_correct()
    assert meter.read(REPLY_S).value == pytest.approx(0.0, abs=1e-15)
    emu.reading_source = lambda t: 1e-6
    assert meter.read(REPLY_S).value == pytest.approx(1e-6 - 2e-9, rel=1e-3)
    meter.clear_zero()
    assert meter.read(REPLY_S).value == pytest.approx(1e-6, rel=1e-3)
    emu.expect_exchanges([("Z1", None), "Q?", ("Z?", "1"), ("Z0", None), "Q?", ("Z?", "0")])


# -- parsing ------------------------------------------------------------------------------------
@pytest.mark.parametrize("reply, value", [
    ("+.75E-9", 7.5e-10), ("5E-9", 5e-9), ("1.23E-6", 1.23e-6), ("-.1E-9", -1e-10), ("+.0E0", 0.0), (" +.15E-5\r", 1.5e-6),
])
def test_parse_power(reply, value):
    assert parse_power(DEV, reply) == value


@pytest.mark.parametrize("reply", ["", "  ", "inf", "nan", "1.0 W", "+.75E", "E-9", "abc", "1,5E-9"])
def test_parse_power_rejects(reply):
    with pytest.raises(ProtocolError, match=r"(empty|malformed) reply to 'D\?'") as info:
        parse_power(DEV, reply)
    assert repr(reply) in str(info.value)


# -- over range, busy, errors -----------------------------------------------------------------------
def test_over_range_on_a_fixed_range(meter, emu):
    meter.set_range(1)  # full scale 2 nW
    with pytest.raises(OverRangeError, match=r"exceeds the range .* on fixed range R1; status byte 136"):
        meter.read(REPLY_S)
    emu.expect_exchanges(["D?", ("Q?", "136"), ("C", None), ("R?", "1")])


def test_saturation_under_auto_range(meter, emu):
    emu.reading_source = lambda t: 1.0
    with pytest.raises(OverRangeError, match="saturates the detector"):
        meter.read(REPLY_S)
    emu.reading_source = lambda t: 1e-6
    assert meter.read(REPLY_S).value == pytest.approx(1e-6)  # C cleared it


def test_busy_meter_is_waited_for_in_clock_time(clock):
    with Newport1830CEmulator(lambda t: 1e-6, clock=clock, busy_s=0.3) as e, Newport1830C(e.port, timeout_s=REPLY_S, clock=clock) as m:
        m.set_wavelength(900)
        t0 = clock.now()
        assert m.read(REPLY_S).value == pytest.approx(1e-6)
        assert clock.now() - t0 >= 0.3
        assert e.commands.count("D?") >= 2


def test_meter_busy_past_the_deadline_times_out(clock):
    with Newport1830CEmulator(lambda t: 1e-6, clock=clock, busy_s=1e9) as e, Newport1830C(e.port, timeout_s=REPLY_S, clock=clock) as m:
        m.set_wavelength(700)
        with pytest.raises(DeviceTimeoutError, match="still busy"):
            m.read(0.2)


def test_meter_busy_until_the_deadline_runs_out_in_a_look_is_still_busy():
    class SilencingClock(VirtualClock):  # the meter goes quiet while the driver waits on it
        def sleep(self, seconds):
            super().sleep(seconds)
            e.drop_next_reply(1000)

    with Newport1830CEmulator(lambda t: 1e-6, clock=VirtualClock(), busy_s=1e9) as e, \
            Newport1830C(e.port, timeout_s=REPLY_S, clock=SilencingClock()) as m:
        m.set_wavelength(700)
        with pytest.raises(DeviceTimeoutError, match=r"still busy .* after 0.3 s; status byte"):
            m.read(0.3)
        e.clear_faults()


def test_parameter_error_reported_by_the_meter(clock):
    # The driver allows 400 ... 1100 nm; this detector head only 400 ... 900.
    with Newport1830CEmulator(clock=clock, wavelength_limits_nm=(400, 900)) as e, Newport1830C(e.port, timeout_s=REPLY_S) as m:
        with pytest.raises(Newport1830CError, match=r"status byte 129 reports parameter error after 'W1000'"):
            m.set_wavelength(1000)
        assert m.status() == 128  # cleared (and, being a query, the C is in the log by now)
        e.expect_exchanges([("W1000", None), ("Q?", "129"), ("C", None), ("Q?", "128")])


def test_dropped_reply_times_out_within_the_timeout(meter, emu):
    meter.read(REPLY_S)
    emu.drop_next_reply()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match=r"'D\?'"):
        meter.read(0.2)
    # its own timeout (not the meter's default, REPLY_S), and one attempt
    assert 0.19 <= time.monotonic() - t0 < REPLY_S / 2
    n = len(SETUP) + 3  # the first read's setup, D? and Q?, then this D?
    assert emu.wait_for_commands(n, timeout_s=HANG_S) and emu.commands.count("D?") == 2  # logged, however late


def test_garbled_and_wrong_replies(meter, emu):
    meter.read(REPLY_S)
    emu.garble_next_reply()
    with pytest.raises(ProtocolError, match="not ASCII"):
        meter.read(REPLY_S)
    emu.garble_next_reply(b"-15.24 dBm")
    with pytest.raises(ProtocolError, match="malformed"):
        meter.read(REPLY_S)
    emu.garble_next_reply(b"")
    with pytest.raises(ProtocolError, match="empty"):
        meter.read(REPLY_S)


def test_units_not_watts_after_setup_is_refused(meter, emu):
    emu.garble_next_reply(b"128")  # Q? after U1: no error
    emu.garble_next_reply(b"3")  # U?: dBm, as if the meter ignored U1
    with pytest.raises(DeviceError, match=r"units read back 3 after 'U1'"):
        meter.read(REPLY_S)


# -- validation before anything is sent -----------------------------------------------------------
@pytest.mark.parametrize("call, error", [
    (lambda m: m.set_wavelength(399), LimitError),
    (lambda m: m.set_wavelength(1101), LimitError),
    (lambda m: m.set_wavelength(math.nan), LimitError),
    (lambda m: m.set_wavelength(632.8), ValueError),
    (lambda m: m.set_range(0), LimitError),
    (lambda m: m.set_range(9), LimitError),
    (lambda m: m.set_range(2.5), ValueError),
    (lambda m: m.set_range(True), ValueError),
    (lambda m: m.set_range("fast"), ValueError),
    (lambda m: m.set_filter("quick"), ValueError),
    (lambda m: m.set_filter(4), ValueError),
    (lambda m: m.read(0), ValueError),
])
def test_invalid_arguments_send_nothing(meter, emu, call, error):
    with pytest.raises(error) as info:
        call(meter)
    assert meter.device in str(info.value)
    meter.status()
    assert emu.commands == ["Q?"]


def test_filter_accepts_names_and_codes(meter, emu):
    assert [meter.set_filter(f) for f in ("slow", "Medium", "fast", 1, 2, 3)] == [1, 2, 3, 1, 2, 3]
    assert [c for c in emu.commands if c.startswith("F") and c != "F?"] == ["F1", "F2", "F3", "F1", "F2", "F3"]


# -- ports and life cycle -------------------------------------------------------------------------
def test_missing_port_names_the_path():
    with pytest.raises(NotConnectedError, match="/dev/gonio-no-such-meter"):
        Newport1830C("/dev/gonio-no-such-meter")


def test_close_is_idempotent_and_final(meter, emu):
    meter.read(REPLY_S)
    n = len(emu.commands)
    meter.close()
    meter.close()
    assert len(emu.commands) == n  # a passive meter: nothing sent on close
    with pytest.raises(NotConnectedError, match="closed"):
        meter.read(REPLY_S)


# -- integration time (a campaign's exposure) as the averaging filter -------------------------------
@pytest.mark.parametrize("seconds, code, window", [
    (0.04, 3, 0.04), (0.1, 3, 0.04), (0.159, 3, 0.04), (0.16, 2, 0.16), (0.5, 2, 0.16), (0.64, 1, 0.64),
])
def test_integration_time_picks_the_longest_filter_that_fits_read_back(meter, emu, seconds, code, window):
    assert meter.set_integration_s(seconds) == pytest.approx(window)
    assert pairs(emu) == SETUP + [(f"F{code}", None), ("Q?", "128"), ("F?", str(code))]
    assert emu.filter == code  # through the wire, as the meter holds it
    assert meter.read(REPLY_S).meta["filter"] == code


def test_the_emulator_averages_what_the_filter_is_set_to(clock):
    # a ramp of 1 µW/s: the mean of n samples 0.04 s apart lags the present by (n - 1) × 0.02 s
    with Newport1830CEmulator(lambda now_s: 1e-6 * now_s, clock=clock) as e, \
            Newport1830C(e.port, timeout_s=REPLY_S, clock=clock) as m:
        clock.advance(10.0)
        for seconds, lag_s in ((0.64, 0.3), (0.16, 0.06), (0.04, 0.0)):
            m.set_integration_s(seconds)
            assert m.read(REPLY_S).value == pytest.approx(1e-6 * (10.0 - lag_s), rel=1e-3)


def test_integration_windows_follow_the_sample_period(clock):
    with Newport1830CEmulator(clock=clock, sample_period_s=0.1) as e, \
            Newport1830C(e.port, timeout_s=REPLY_S, clock=clock, sample_period_s=0.1) as m:
        assert m.integration_limits_s() == pytest.approx((0.1, 1.6))
        assert m.set_integration_s(1.0) == pytest.approx(0.4) and e.filter == 2


@pytest.mark.parametrize("seconds, code, window_s", [
    (0.04, 3, 0.04), (0.1, 3, 0.04), (0.159, 3, 0.04), (0.16, 2, 0.16), (0.5, 2, 0.16), (0.639, 2, 0.16), (0.64, 1, 0.64),
])
def test_the_window_is_the_filter_averaging_the_most_samples_that_fit(seconds, code, window_s):
    assert filter_for_s(seconds) == code
    assert integration_window_s(seconds) == FILTER_SAMPLES[code] * 0.04 == window_s  # × 1, 4, 16: exact


@pytest.mark.parametrize("period_s", [0.04, 0.1, 0.025])
def test_the_driver_sets_the_window_the_module_function_states(clock, period_s):
    """The planner estimates with :func:`integration_window_s`: the driver must set just that."""
    lo, hi = FILTER_SAMPLES[3] * period_s, FILTER_SAMPLES[1] * period_s
    exposures = [lo, hi] + [lo + (hi - lo) * k / 37 for k in range(1, 37)] + [4 * period_s, 4 * period_s * (1 - 1e-6)]
    with Newport1830CEmulator(clock=clock, sample_period_s=period_s) as e, \
            Newport1830C(e.port, timeout_s=REPLY_S, clock=clock, sample_period_s=period_s) as m:
        for seconds in exposures:
            assert m.set_integration_s(seconds) == integration_window_s(seconds, period_s), seconds
            assert e.filter == filter_for_s(seconds, period_s), seconds
            assert integration_window_s(seconds, period_s) <= seconds * (1 + 1e-9)  # it fits in the exposure


@pytest.mark.parametrize("bad", [0.039, 0.65, 0.0, -0.1, math.nan, math.inf])
def test_the_window_of_an_exposure_outside_the_limits_is_refused(bad):
    with pytest.raises(ValueError, match=r"^integration time .* s is outside the limits \[0\.04, 0\.64\] s \(the filters "
                                         r"average 1, 4 or 16 samples 0\.04 s apart\)$"):
        integration_window_s(bad)


@pytest.mark.parametrize("bad", [0.02, 0.039, 0.65, 1.0, 0.0, -0.1, math.nan, math.inf])
def test_integration_time_out_of_range_sends_nothing(meter, emu, bad):
    with pytest.raises(LimitError, match=r"^newport1830c pm .*: integration time .* s is outside the limits \[0\.04, 0\.64\] s "
                                         r"\(the filters average 1, 4 or 16 samples 0\.04 s apart\)"):
        meter.set_integration_s(bad)
    assert pairs(emu) == []


def test_sample_period_must_be_positive():
    with pytest.raises(ValueError, match="sample_period_s 0 must be > 0"):
        Newport1830C("/dev/null-not-opened", sample_period_s=0)
