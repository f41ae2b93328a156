"""The Newport 1830-C emulator's instrument model (simulator/emulators/newport1830c.py): its watts
format, set commands without replies, the status byte, the filter, units, zero and hold; driven by raw
pyserial over its pty."""

from __future__ import annotations

import pytest

from simulator.clock import VirtualClock
from simulator.emulators.newport1830c import Newport1830CEmulator, fmt_watts

from .line_wire import ask, emulator, wire


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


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
