"""Time as the drivers see it (drivers/clock.py): the real clock, and the Clock protocol every clock meets."""

from __future__ import annotations

import time

from drivers.clock import SYSTEM_CLOCK, Clock, SystemClock
from simulator.clock import VirtualClock


def test_the_system_clock_is_the_monotonic_clock():
    before = time.monotonic()
    now = SYSTEM_CLOCK.now()
    after = time.monotonic()
    assert before <= now <= after  # monotonic time, not the wall clock that NTP may step
    assert isinstance(SYSTEM_CLOCK, SystemClock)


def test_sleep_lets_at_least_that_much_time_pass():
    t0 = SYSTEM_CLOCK.now()
    SYSTEM_CLOCK.sleep(0.02)
    assert SYSTEM_CLOCK.now() - t0 >= 0.02  # a loaded machine may take longer, never shorter


def test_no_time_or_a_negative_time_is_no_sleep_and_no_error():
    # time.sleep(-1) raises ValueError: a deadline already past must not
    SYSTEM_CLOCK.sleep(0.0)
    SYSTEM_CLOCK.sleep(-1.0)
    SYSTEM_CLOCK.sleep(float("-inf"))


def test_both_clocks_are_clocks_and_other_objects_are_not():
    assert isinstance(SYSTEM_CLOCK, Clock) and isinstance(VirtualClock(), Clock)

    class NowOnly:
        def now(self) -> float:
            return 0.0

    assert not isinstance(NowOnly(), Clock) and not isinstance(time, Clock)
