"""Fly scans through the real drivers, the real Dynamixel SDK and real serial framing, on the
wire-level emulated bench (EmulatedBench: emulators on ptys, the photocell integrating along
the emulated servos' profiles).

The emulators and the drivers share the system clock here: a position stream in one thread
and a meter's timed readings in another only mean something when time passes for both at
once (on a VirtualClock each sleep would jump time for everyone). Every bound below is one
that holds however late the scheduler runs the far end of a pty: it is stated in the times
the drivers measured (round trips, sample windows), never in this machine's speed.
"""

from __future__ import annotations

import math
import threading
import tomllib

import numpy as np
import pytest

from acquisition.bench import open_bench
from drivers.fly import FlySegment
from drivers.kinematics import joints_to_angles
from drivers.rig import parse_rig
from drivers.roles import BufferedDetector
from simulator.bench import photocell_model, simulated_world
from simulator.emulators.bench import EmulatedBench
from simulator.photocell import photocurrent_a

from ..drivers.rig_examples import GEOMETRY, RIG
from ..waiting import HANG_S

KEITHLEY = 'driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0\n'
NEWPORT = 'driver = "newport1830c"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\n'
LAMBERT = GEOMETRY.replace('model = "Lambert"\nalbedo = [0.2, 0.5, 0.8]', 'model = "Lambert"\nalbedo = 0.8')

#: The light arm sweeps its zenith while the detector holds: cos θi changes the signal by a
#: factor of two along the path, so the readings' timing shows in their values.
START = {"light_azimuth": 0.0, "light_zenith": 10.0, "detector_azimuth": 40.0, "detector_zenith": 20.0}
END = dict(START, light_zenith=35.0)


def rig_with(detector: str):
    assert KEITHLEY in RIG
    return parse_rig(tomllib.loads(RIG.replace(KEITHLEY, detector) + LAMBERT), "rig.toml")


class Windows:
    """Wraps the emulated meter's windowed input: every window it was asked for, in order,
    with the mean it got."""

    def __init__(self, emulator):
        self.source = emulator.reading_source
        self.log: list[tuple[float, float, float]] = []
        emulator.reading_source = self

    def __call__(self, end_s: float, window_s: float) -> float:
        value = self.source(end_s, window_s)
        self.log.append((end_s, window_s, value))
        return value


class Truth:
    """The noise-free input [A or W] over a window, from joint positions given in time."""

    def __init__(self, rig, emulated: EmulatedBench, newport: bool):
        self.world = simulated_world(rig)
        self.cell = photocell_model(rig)
        self.emulated = emulated  # for the lamp's intensity in time (its warm-up drifts)
        self.scale = 1.0 / self.cell.responsivity_a_per_w if newport else 1.0

    def mean(self, joints_at, end_s: float, window_s: float, nodes: int = 64) -> float:
        times = end_s - window_s + (np.arange(nodes) + 0.5) * window_s / nodes
        config = joints_to_angles("two-arm", joints_at(times))
        current = photocurrent_a(self.world.sample.model, self.world.geometry, self.cell, *config,
                                 self.emulated.irradiance_w_m2(end_s - 0.5 * window_s, light_on=True))
        return float(np.mean(current)) * self.scale


def fly_once(emulated: EmulatedBench, interval_s: float):
    """One fly segment through the real drivers: the arms to the start, start_move, the
    positions streamed in a thread while the meter reads back to back."""
    with open_bench(emulated.rig) as bench:
        assert isinstance(bench.detector, BufferedDetector)
        bench.light.on()
        bench.axes.move(START, 60.0)
        segment = FlySegment(START, END, 10.0, 60.0)
        count = math.ceil(segment.duration_s / interval_s) + 4
        samples, errors = [], []
        started = bench.axes.start_move(segment.end_deg, segment.velocities_deg_s(), segment.accelerations_deg_s2())

        def stream():
            try:
                samples.extend(bench.axes.stream_positions())
            except BaseException as exc:  # reported by the test
                errors.append(exc)

        worker = threading.Thread(target=stream)
        worker.start()
        readings = bench.detector.read_buffered(count, interval_s)
        worker.join(HANG_S)
        assert not worker.is_alive() and errors == []
        bench.light.off()
    return segment, started, samples, readings


def track(emulated: EmulatedBench):
    """Joint positions [deg] at any recent times, from the emulated servos' own profiles."""
    def joints_at(times):
        return {k: np.asarray(v) for k, v in emulated.joints_at(list(np.atleast_1d(times))).items()}
    return joints_at


def streamed(samples):
    """Joint positions [deg] at any times, interpolated in the streamed samples."""
    times = {name: np.array([s.times_s[name] for s in samples]) for name in samples[0].positions_deg}
    values = {name: np.array([s.positions_deg[name] for s in samples]) for name in samples[0].positions_deg}

    def joints_at(t):
        return {name: np.interp(t, times[name], values[name]) for name in times}
    return joints_at


@pytest.mark.parametrize("detector, interval_s", [(KEITHLEY, 0.05), (NEWPORT, 0.04)], ids=["keithley", "newport"])
def test_a_fly_segment_on_the_wire_reads_the_photocell_integrated_along_the_moving_arm(detector, interval_s):
    rig = rig_with(detector)
    newport = "newport" in detector
    with EmulatedBench(rig) as emulated:
        windows = Windows(emulated.detector)
        segment, started, samples, got = fly_once(emulated, interval_s)
        joints_track = track(emulated)
        truth = Truth(rig, emulated, newport)
        tick_deg = 360.0 / 4096 / 2.0  # light_zenith: gear 2

        # 1. The stream saw the servos where they were: each sample within its round trip.
        assert len(samples) > 50 and not any(samples[-1].moving.values())
        for s in samples[::5]:
            w0, w1 = s.windows_s["light_zenith"]
            lo, hi = sorted(joints_track([w0, w1])["light_zenith"])
            assert lo - tick_deg <= s.positions_deg["light_zenith"] <= hi + tick_deg

        # 2. Each reading is the input integrated over its window along the arm's real path.
        moving = [(e, w, v) for e, w, v in windows.log if 0 < e - started.t_start_s < segment.duration_s]
        assert len(moving) > 10
        for end, window, value in moving:
            exact = truth.mean(lambda t: joints_track(t), end, window)
            assert value == pytest.approx(exact, rel=1e-4)  # shot noise ~1e-6 at ~1e-7 A
        if newport:
            assert {w for _, w, _ in windows.log} == {0.04}  # one sample period each
            # 3. The driver's window ends hold the samples it was answered, within its stated
            #    uncertainty (a bound measured from each round trip: load only widens it).
            ends = got.end_times_s()
            sample_ends = np.array([e for e, _, _ in windows.log])
            for k, (est, value) in enumerate(zip(ends, got.values)):
                near = sample_ends[np.abs(sample_ends - est) <= got.time_uncertainty_s + 1e-9]
                assert len(near), f"reading {k}: no sample ended within ±{got.time_uncertainty_s:.3f} s of {est:.3f}"
        else:
            assert len(windows.log) == len(got) and {w for _, w, _ in windows.log} == {0.02}
            # 3. The instrument's timestamps are the conversions' ends; the driver's t0 can only
            #    be early (the run starts when INIT arrives, after the driver's clock was read).
            actual = np.array([e for e, _, _ in windows.log])
            assert np.allclose(got.t_s, actual - actual[0], atol=1e-5)
            assert got.t0_s - actual[0] <= got.time_uncertainty_s + 1e-9
            assert np.allclose(got.values, [v for _, _, v in windows.log], rtol=1e-5, atol=1e-15)
        # 4. Configurations from the stream: each reading against the truth along the streamed
        #    path at the driver's own window, within what the timing allows (the signal's rate
        #    of change times the driver's stated uncertainty and the actual offset measured).
        along = streamed(samples)
        ends = got.end_times_s()
        offset = abs(ends[0] - windows.log[0][0]) if not newport else got.time_uncertainty_s
        inside = [(k, e) for k, e in enumerate(ends) if started.t_start_s + 0.2 < e < started.t_start_s + segment.duration_s - 0.2]
        assert len(inside) > 10
        errors = []
        for k, end in inside:
            expect = truth.mean(along, end, got.integration_s)
            rate = abs(truth.mean(along, end + 0.01, got.integration_s) - truth.mean(along, end - 0.01, got.integration_s)) / 0.02
            slack = rate * (offset + got.time_uncertainty_s + 0.02) + 2e-3 * abs(expect)
            errors.append(abs(got.values[k] - expect) / abs(expect))
            assert abs(got.values[k] - expect) <= slack, f"reading {k}"
        print(f"{'newport' if newport else 'keithley'}: {len(got)} readings, path deviation {started.path_deviation_deg:.3f} deg, "
              f"median |reading - truth along the stream| {np.median(errors):.2e}, max {np.max(errors):.2e}")
