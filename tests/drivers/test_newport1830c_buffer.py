"""Newport 1830-C readings at its fastest rate (read_buffered) against its emulator over a pty.

The meter has no buffer: one ``D?`` + ``Q?`` per reading on the driver's clock, the fast
filter set for the run and the previous one put back — after a failure too. The emulator
samples on a grid of its sample period (a new value per period), so on a shared VirtualClock
each reading's value and window are exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.errors import DeviceTimeoutError, LimitError, OverRangeError
from drivers.keithley6485 import Keithley6485
from drivers.newport1830c import FAST_FILTER, Newport1830C
from drivers.roles import BufferedDetector, BufferedReadings
from simulator.clock import VirtualClock
from simulator.emulators.newport1830c import Newport1830CEmulator

from ..waiting import NO_REPLY_S, REPLY_S
from .line_devices import closing_quietly, pairs, serving

P = 0.04  # the emulator's and the driver's sample period


class Ramp:
    """A windowed source, as the EmulatedBench's: the exact mean of a ramp over each window,
    with every call recorded."""

    def __init__(self):
        self.calls: list[tuple[float, float]] = []

    @staticmethod
    def at(t: float) -> float:
        return 1e-6 * (1.0 + 2.0 * t)

    def __call__(self, end_s: float, window_s: float) -> float:
        self.calls.append((end_s, window_s))
        return self.at(end_s - 0.5 * window_s)  # the mean of a linear input over the window


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def ramp() -> Ramp:
    return Ramp()


@pytest.fixture
def emu(clock, ramp):
    with serving(Newport1830CEmulator(ramp, clock=clock, sample_period_s=P)) as e:
        yield e


@pytest.fixture
def meter(emu, clock):
    with closing_quietly(Newport1830C(emu.port, timeout_s=REPLY_S, clock=clock, name="pm", sample_period_s=P)) as m:
        m.set_filter("medium")
        m.set_range(5)  # 2e-5 W full scale: no auto-ranging mid-run
        emu.clear_log()
        yield m


def test_both_meters_stream_buffered_readings():
    assert issubclass(Newport1830C, BufferedDetector) and issubclass(Keithley6485, BufferedDetector)


def test_readings_at_the_fastest_rate_are_one_sample_each_and_the_filter_is_put_back(meter, emu, clock, ramp):
    t_before = clock.now()
    got = meter.read_buffered(6, 0.08)
    assert isinstance(got, BufferedReadings) and len(got) == 6 and got.unit == "W"
    log = pairs(emu)
    assert log[:3] == [("F3", None), ("Q?", "128"), ("F?", "3")]
    assert [c for c, _ in log[3:15]] == ["D?", "Q?"] * 6
    assert log[15:] == [("F2", None), ("Q?", "128"), ("F?", "2")]
    assert emu.filter == 2 and meter._filter == 2
    # one query per interval on the driver's clock; each answers the sample completed by then
    assert got.host_time_s >= t_before and got.t_s[0] == 0.0
    assert np.allclose(np.diff(got.t_s), 0.08, atol=1e-9)
    assert got.integration_s == P and got.interval_s == 0.08 and got.meta["filter"] == FAST_FILTER
    for k, (value, end) in enumerate(zip(got.values, got.end_times_s())):
        true_end = math.floor((got.host_time_s + k * 0.08) / P + 1e-9) * P  # the emulator's sample
        assert abs(end - true_end) <= got.time_uncertainty_s + 1e-12
        assert value == pytest.approx(Ramp.at(true_end - 0.5 * P), rel=1e-3)  # 4 digits on the wire
    # the windowed source was asked once per sample, over one sample period each
    assert all(w == P for _, w in ramp.calls)
    assert len({e for e, _ in ramp.calls}) == len(ramp.calls)


def test_a_new_value_per_sample_period_however_often_asked(meter, emu, clock, ramp):
    first = meter.read(REPLY_S).value
    clock.advance(0.3 * P)
    assert meter.read(REPLY_S).value == first  # the same sample
    clock.advance(P)
    assert meter.read(REPLY_S).value != first  # the next one


@pytest.mark.parametrize("interval_s", [0.039, 0.0, -1.0, math.nan])
def test_an_interval_shorter_than_the_sample_period_is_refused_before_sending(meter, emu, interval_s):
    with pytest.raises(LimitError, match=r"buffered reading interval .* new reading once per sample period, 0\.04 s"):
        meter.read_buffered(5, interval_s)
    assert emu.commands == []


@pytest.mark.parametrize("count", [0, 100_001, 2.5, True])
def test_a_bad_count_is_refused_before_sending(meter, emu, count):
    with pytest.raises((LimitError, ValueError)):
        meter.read_buffered(count, 0.04)
    assert emu.commands == []


def test_a_reply_lost_mid_run_names_the_reading_and_the_filter_goes_back(emu, clock, ramp):
    with closing_quietly(Newport1830C(emu.port, timeout_s=NO_REPLY_S, clock=clock, name="pm", sample_period_s=P)) as m:
        m.set_filter("slow")
        calls = {"D?": 0}
        handle = emu.handle

        def dropping(cmd: str):
            reply = handle(cmd)
            if cmd == "D?":
                calls["D?"] += 1
                if calls["D?"] == 3:
                    emu.drop_next_reply()
            return reply

        emu.handle = dropping
        with pytest.raises(DeviceTimeoutError, match=r"buffered reading 3 of 10"):
            m.read_buffered(10, 0.04, timeout_s=REPLY_S)
        emu.handle = handle
        assert emu.filter == 1  # slow again
        assert m.read(REPLY_S).meta["filter"] == 1  # and the meter reads on


def test_over_range_mid_run_raises_and_the_filter_goes_back(meter, emu, clock):
    emu.reading_source = lambda t: 1e-6 if t < 0.1 else 1e-3  # beyond range 5 from 0.1 s on
    with pytest.raises(OverRangeError, match=r"buffered reading \d+ of 8: input exceeds the range"):
        meter.read_buffered(8, 0.04)
    assert emu.filter == 2 and emu.sticky == 0


def test_a_meter_already_on_the_fast_filter_is_left_on_it(meter, emu):
    meter.set_filter("fast")
    emu.clear_log()
    meter.read_buffered(2, 0.04)
    assert [c for c, _ in pairs(emu)] == ["D?", "Q?"] * 2


def test_readings_taken_while_the_meter_is_busy_are_flagged_suspect(meter, emu, clock):
    """A reading answered while the meter reports busy (auto-ranging, powering up) is kept,
    counted and flagged in ``suspect``: a fly scan's reduction leaves it out."""
    emu.busy_until = clock.now() + 0.1  # busy through the first readings of the run
    got = meter.read_buffered(6, 0.08)
    flagged = got.suspect
    assert flagged is not None and flagged.dtype == bool and len(flagged) == 6
    assert flagged[0] and not flagged[-1] and int(flagged.sum()) == got.meta["busy"]
