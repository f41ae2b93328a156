"""A fly segment through the real Keithley driver at 9600 baud, its emulator answering at the line's
speed, with the machine's CPUs kept busy: it completes, within deadlines derived from its counts.

The emulated meter runs its trigger model on the system clock and sends its replies at the baud
rate the driver set (``LineEmulator.pace``), as a Keithley on a wire does: the buffer's read-back
takes its bytes × 10 / 9600 of real time. Two busy processes load the CPUs meanwhile (what a
shared machine does to ``gonio emulate`` and ``gonio run``). Nothing here asserts a wall time:
that the segment completes, whole, is the test; that the driver's deadlines cover the line time
the emulator itself reports is checked in the emulator's own terms.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from acquisition.run.bench import open_bench
from acquisition.scans.flyer import FLY_MARGIN_S, segment_deadline_s
from drivers.fly import FlySegment
from drivers.readback import LOADED_HOST_FACTOR
from simulator.emulators.bench import EmulatedBench

from ..numerics import EPS64
from ..waiting import HANG_S
from .test_fly_emulated import END, START, rig_with

KEITHLEY_9600 = 'driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0\n'
INTERVAL_S = 0.05
#: Processes that keep the CPUs busy while the segment flies (the machines here have two cores).
LOADERS = 2


def busy_processes(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_a_fly_segment_at_9600_baud_completes_with_the_cpus_loaded_within_its_derived_deadlines():
    rig = rig_with(KEITHLEY_9600)
    with EmulatedBench(rig, pace_lines=True) as emulated, open_bench(emulated.rig) as bench:
        bench.light.on()
        bench.axes.move(START, 60.0)
        segment = FlySegment(START, END, 10.0, 60.0)
        count = math.ceil(segment.duration_s / INTERVAL_S) + 4
        timeout = segment_deadline_s(count, INTERVAL_S, segment.duration_s)
        loaders = busy_processes(LOADERS)
        try:
            got = bench.fly(segment, count, INTERVAL_S, timeout)
        finally:
            for proc in loaders:
                proc.kill()
            for proc in loaders:
                proc.wait(HANG_S)
        bench.light.off()
        assert len(got.values) == count and all(v > 0 for v in got.values)
        assert all(b > a for a, b in zip(got.window_start_s, got.window_start_s[1:]))
        meter = bench.detector
        data = [e for e in emulated.detector.exchanges if e.command == "TRAC:DATA?"][-1]
        # the read-back really was on the line at 9600 baud: 43 bytes a reading, ~1.04 ms a byte
        assert data.wire_s == pytest.approx((len(data.reply) + 1) * 10 / 9600, rel=4 * EPS64)
        assert len(data.reply) + 1 == 43 * count
        # ... and the driver's deadline for it is twice that and the meter's timeout: covered
        assert meter.data_deadline_s(count) >= LOADED_HOST_FACTOR * data.wire_s + meter.timeout_s
        # the run: the arm timer's count intervals and one integration, at the same margin
        assert meter.run_deadline_s(count, INTERVAL_S, got.integration_s) >= \
            LOADED_HOST_FACTOR * (count * INTERVAL_S + got.integration_s) + meter.timeout_s
        assert timeout >= LOADED_HOST_FACTOR * (count * INTERVAL_S + segment.duration_s) + FLY_MARGIN_S
