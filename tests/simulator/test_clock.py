"""The virtual clock (simulator/clock.py): hardware time that passes only when someone waits."""

from __future__ import annotations

import threading
import time

import pytest

from simulator.clock import VirtualClock

from ..waiting import HANG_S


def test_sleep_advances_by_exactly_the_time_asked_and_never_backwards():
    clock = VirtualClock(start_s=100.0)
    assert clock.now() == 100.0
    clock.sleep(0.25)
    clock.sleep(0.0)
    clock.sleep(-3.0)  # a deadline already past: no time passes, none is taken back
    assert clock.now() == 100.25
    clock.advance(1.5)
    clock.advance(-1.0)
    assert clock.now() == 101.75


def test_at_speed_zero_a_long_sleep_takes_no_real_time():
    clock = VirtualClock()
    done = threading.Event()
    threading.Thread(target=lambda: (clock.sleep(1e9), done.set()), daemon=True).start()
    assert done.wait(HANG_S)  # a billion seconds of hardware time, at once
    assert clock.now() == 1e9


def test_at_a_speed_sleep_also_waits_its_share_of_real_time_and_advance_never_does():
    clock = VirtualClock(speed=10.0)
    t0 = time.monotonic()
    clock.sleep(0.5)
    assert time.monotonic() - t0 >= 0.05  # 0.5 s at ten times real speed; a slow machine only waits longer
    assert clock.now() == 0.5
    slow = VirtualClock(speed=1e-6)  # a second of hardware time would be twelve days
    done = threading.Event()
    threading.Thread(target=lambda: (slow.advance(1.0), done.set()), daemon=True).start()
    assert done.wait(HANG_S) and slow.now() == 1.0


def test_a_negative_speed_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"^virtual clock: speed -1 must be >= 0 \(0 = never sleep\)$"):
        VirtualClock(speed=-1.0)


def test_sleeps_from_many_threads_all_count():
    clock = VirtualClock()
    n_threads, n_sleeps, step = 8, 2000, 0.001
    barrier = threading.Barrier(n_threads)

    def sleeper():
        barrier.wait()
        for _ in range(n_sleeps):
            clock.sleep(step)

    threads = [threading.Thread(target=sleeper) for _ in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(HANG_S)
    expected = 0.0
    for _ in range(n_threads * n_sleeps):  # equal steps: the same partial sums in any order
        expected += step
    assert clock.now() == expected
