"""The buffered read-back deadline (drivers.readback): derived from counts, bytes, baud rate and the
meter's timing at the loaded-host margin, and what the meters' drivers take from it."""

import math

import pytest

from drivers.keithley6485 import Keithley6485
from drivers.newport1830c import Newport1830C
from drivers.readback import BITS_PER_BYTE, LOADED_HOST_FACTOR, readback_deadline_s
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator
from simulator.emulators.newport1830c import Newport1830CEmulator

from .line_devices import closing_quietly, serving


def test_the_deadline_is_the_bytes_at_the_baud_rate_and_the_meter_s_time_doubled_plus_a_floor():
    # 290 readings of 43 bytes and 12 bytes of query and terminator, at 9600 baud: 13.0 s of line
    wire = (290 * 43 + 12) * BITS_PER_BYTE / 9600
    assert wire == pytest.approx(13.002, abs=1e-3)
    got = readback_deadline_s(290, bytes_per_reading=43, overhead_bytes=12, baudrate=9600, floor_s=1.0)
    assert got == LOADED_HOST_FACTOR * wire + 1.0 == pytest.approx(27.004, abs=1e-3)
    # six times the baud rate: a sixth of the line time; the floor stays
    fast = readback_deadline_s(290, bytes_per_reading=43, overhead_bytes=12, baudrate=57600, floor_s=1.0)
    assert fast - 1.0 == pytest.approx((got - 1.0) / 6, rel=1e-12)
    # the meter's own timing adds to the line's, and both scale with the count
    run = readback_deadline_s(290, per_reading_s=0.021, fixed_s=0.02, floor_s=1.0)
    assert run == pytest.approx(2 * (290 * 0.021 + 0.02) + 1.0, rel=1e-12)
    assert readback_deadline_s(0, bytes_per_reading=43, baudrate=9600, floor_s=0.5) == 0.5  # nothing: the floor


def test_it_covers_the_run_a_loaded_host_stretched_past_its_fixed_second():
    """Issue 21: 290 buffered readings, nominally 6.09 s, took 7.11 s on a loaded machine: a
    second of slack was not enough, the derived deadline is (twice the nominal and the floor)."""
    nominal = 290 * 0.021
    assert nominal + 1.0 < 7.11 < readback_deadline_s(290, per_reading_s=0.021, floor_s=1.0)


@pytest.mark.parametrize("kwargs, what", [
    ({"count": -1}, "count -1"), ({"count": math.nan}, "count nan"), ({"floor_s": 0.0}, "floor_s 0.0 must be > 0"),
    ({"bytes_per_reading": 43.0, "baudrate": None}, "need a baud rate"), ({"per_reading_s": -0.1}, "per_reading_s"),
    ({"count": True}, "count True")])
def test_bad_inputs_are_refused(kwargs, what):
    args = {"count": 10, "floor_s": 1.0, **kwargs}
    with pytest.raises(ValueError, match=what):
        readback_deadline_s(args.pop("count"), **args)


@pytest.mark.parametrize("baud", [9600, 57600])
def test_the_keithley_s_deadlines_follow_its_baud_rate_and_its_run(baud):
    clock = VirtualClock()
    with serving(Keithley6485Emulator(clock=clock)) as emu, \
            closing_quietly(Keithley6485(emu.port, baud, timeout_s=1.0, clock=clock, name="pd")) as meter:
        data = meter.data_deadline_s(290)
        assert data == pytest.approx(2 * (290 * 43 + 12) * 10 / baud + 1.0, rel=1e-12)
        run = meter.run_deadline_s(290, 0.021, 0.02)
        assert run == pytest.approx(2 * (290 * 0.021 + 0.02 + (5 + 15 + 5) * 10 / baud) + 1.0, rel=1e-12)


def test_the_newport_s_budget_is_its_host_timed_run_at_the_margin():
    clock = VirtualClock()
    with serving(Newport1830CEmulator(clock=clock)) as emu, \
            closing_quietly(Newport1830C(emu.port, timeout_s=1.0, clock=clock, name="pm")) as meter:
        # 21 bytes a reading (D?, Q? and their replies) are 22 ms at 9600 baud: a 50 ms interval rules
        assert meter.run_deadline_s(100, 0.05) == pytest.approx(2 * 100 * 0.05 + 1.0, rel=1e-12)
        assert meter.run_deadline_s(100, 0.01) == pytest.approx(2 * 100 * 21 * 10 / 9600 + 1.0, rel=1e-12)
        assert len(meter.read_buffered(5, 0.05)) == 5  # the default budget in use
