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

from acquisition.run.bench import open_bench
from drivers.dynamixel.retry import ATTEMPTS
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

#: The light arm sweeps its zenith while the detector's zenith follows at half the rate (two
#: joints on one straight path, their profile units chosen together): cos θi changes the
#: signal along the path, so the readings' timing shows in their values.
START = {"light_azimuth": 0.0, "light_zenith": 10.0, "detector_azimuth": 40.0, "detector_zenith": 20.0}
END = dict(START, light_zenith=24.0, detector_zenith=27.0)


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
        tick_deg = {name: 360.0 / 4096 / abs(rig.axes[name].gear_ratio) for name in segment.moving}

        # 1. The stream saw the servos where they were: each sample within its round trip.
        assert len(samples) > 10 and not any(samples[-1].moving.values())
        assert set(segment.moving) == {"light_zenith", "detector_zenith"} <= set(samples[0].positions_deg)
        for s in samples[::5]:
            for name in segment.moving:
                w0, w1 = s.windows_s[name]
                lo, hi = sorted(joints_track([w0, w1])[name])
                assert lo - tick_deg[name] <= s.positions_deg[name] <= hi + tick_deg[name]

        # 2. Each reading is the input integrated over its window along the arm's real path.
        def moved(end, window):  # the arms moved in the window (else it reads as at rest, lamp as of now)
            at = joints_track([end - window, end - 0.5 * window, end])
            return any(np.ptp(v) > 0 for v in at.values())

        moving = [(e, w, v) for e, w, v in windows.log if moved(e, w)]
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
            for k, est in enumerate(ends):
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


# -- fly campaigns through the runner (acquisition.run.runner) on the emulated bench -----------------
CHANGER_RIG = """
[axes.sample_changer]
bus = "main"
id = 5
model = "XL430-W250"
min_deg = 0.0
max_deg = 180.0
max_velocity_deg_s = 300.0
max_acceleration_deg_s2 = 1200.0
tolerance_deg = 0.2

[changer]
sample_deg = 0.0
white_deg = 90.0
white_reflectance = 0.99
"""
GLOSSY = 'model = "CookTorrance"\nkd = 0.3\nks = 0.5\nroughness = 0.3\nior = 1.5\nseed = 4\n'
FLY_CAMPAIGN = """
[campaign]
name = "fly-emulated"
[grid]
resolution = RESOLUTION
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
exposures_s = [EXPOSURE]
[reference]
dark_every = 5
white_every_s = 600
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 90.0, 30.0]
white_mode = "changer"
[scan]
mode = "fly"
velocity_deg_s = 40.0
"""


def campaign_rig(detector: str):
    """The example rig with a sample changer (whites through the real drivers) and a glossy
    sample, its arms three times as quick between segments (the fly velocity is the
    campaign's, from max_smear_deg): this runs in real time."""
    geometry = GEOMETRY.split("[sample]")[0] + "[sample]\n" + GLOSSY
    text = RIG.replace(KEITHLEY, detector) + CHANGER_RIG
    for slow, quick in (("max_velocity_deg_s = 30.0", "max_velocity_deg_s = 90.0"),
                        ("max_velocity_deg_s = 60.0", "max_velocity_deg_s = 120.0"),
                        ("max_acceleration_deg_s2 = 60.0", "max_acceleration_deg_s2 = 360.0"),
                        ("max_acceleration_deg_s2 = 120.0", "max_acceleration_deg_s2 = 480.0")):
        text = text.replace(slow, quick)
    return parse_rig(tomllib.loads(text + geometry), "rig.toml")


def fly_campaign(resolution: int, exposure_s: float, fly: bool = True):
    from acquisition.campaign import parse_campaign

    text = FLY_CAMPAIGN.replace("RESOLUTION", str(resolution)).replace("EXPOSURE", repr(exposure_s))
    if not fly:
        text = text.split("[scan]")[0]
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def aperture_truth(rig, s):
    from drivers.kinematics import directions
    from simulator.photocell import aperture_integral

    g = rig.geometry
    return aperture_integral(simulated_world(rig).sample.model, directions(s.phi_i, s.theta_i),
                             directions(s.phi_o, s.theta_o), g.detector_half_angle_rad) / g.detector_solid_angle_sr


class MidSegment:
    """The meter's windowed input, wrapped: calls ``fault()`` once, at the ``at``-th conversion
    that integrated while the arms moved (so: mid-segment, during a buffered run)."""

    def __init__(self, emulated: EmulatedBench, at: int, fault):
        self.emulated, self.at, self.fault = emulated, at, fault
        self.source = emulated.detector.reading_source
        self.moving = 0
        emulated.detector.reading_source = self

    def __call__(self, end_s: float, window_s: float) -> float:
        at = self.emulated.joints_at([end_s - window_s, end_s])
        if any(abs(b - a) > 1e-6 for a, b in at.values()):
            self.moving += 1
            if self.moving == self.at:
                self.fault()
        return self.source(end_s, window_s)


def check_fly_folder(rig, folder, reference, tmp_path, label):
    """Every reading's configuration from the stream, f_r against the aperture truth and the
    stop-and-go run at the nearest configurations; returns the figures."""
    from acquisition.reduction.reduce import load_samples
    from acquisition.run.journal import Journal
    from drivers.kinematics import directions

    with Journal.open(folder) as j:
        segments = list(j.segments())
    assert segments
    for row, rec in segments:
        assert len(row.readings[0]) == rec["count"] == len(rec["window_start_s"])
        seg = FlySegment.from_json(rec["segment"])
        for name in seg.moving:  # the stream of every moving joint went with its readings
            assert len(rec["stream"][name]["t_s"]) > 5
    b = load_samples(folder)
    truth = aperture_truth(rig, b)
    ok = b.brdf.valid
    assert ok.sum() > 50
    off = np.abs(b.brdf.f_r[ok] / truth[ok] - 1.0)
    a = load_samples(reference)
    ai, ao, bi, bo = (directions(p, t) for p, t in ((a.phi_i, a.theta_i), (a.phi_o, a.theta_o),
                                                    (b.phi_i, b.theta_i), (b.phi_o, b.theta_o)))
    rel, dist = [], []
    for k in range(len(a.t_s)):
        d = np.degrees(np.arccos(np.clip(bi @ ai[k], -1, 1)) + np.arccos(np.clip(bo @ ao[k], -1, 1)))
        d[~ok] = np.inf
        j = int(np.argmin(d))
        if d[j] < 1.0:  # a stop-and-go configuration the fly paths passed through
            rel.append(b.brdf.f_r[j] / a.brdf.f_r[k] - 1.0)
            dist.append(d[j])
    rel = np.abs(rel)
    print(f"\n{label}: {len(b.t_s)} fly readings in {len(segments)} segments; f_r vs aperture truth: median "
          f"{np.median(off):.2e}, max {off.max():.2e}; vs stop-and-go at {len(rel)} nearest configurations "
          f"(<= {max(dist):.2f} deg away): median {np.median(rel):.2e}, max {rel.max():.2e}")
    return off, rel


def stop_and_go_reference(rig, resolution, exposure_s, folder):
    from acquisition.run.staged import run_campaign
    from simulator.clock import VirtualClock

    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as emulated:
        run_campaign(fly_campaign(resolution, exposure_s, fly=False), emulated.rig, folder, clock=clock)


@pytest.mark.parametrize("detector, exposure_s, resolution, fault", [
    (KEITHLEY, 0.02, 3, "meter"), (NEWPORT, 0.04, 3, "servo")], ids=["keithley-meter-silent", "newport-servo-silent"])
def test_a_fly_campaign_on_the_wire_faults_mid_segment_resumes_and_agrees_with_the_truth(
        tmp_path, detector, exposure_s, resolution, fault):
    from acquisition.run.journal import Journal
    from acquisition.run.runner import RunFault
    from acquisition.run.staged import run_campaign

    rig = campaign_rig(detector)
    campaign = fly_campaign(resolution, exposure_s)
    folder = tmp_path / "fly"
    with EmulatedBench(rig) as emulated:
        bus = emulated.buses["main"]
        silent = {}

        def go_silent():
            if fault == "meter":
                emulated.detector.drop_next_reply(10**6)  # the meter stops answering mid-run
            else:  # a servo that moves stops answering: long enough to lose a stream sample
                # (its Sync Read reply, then the retry policy's other attempts as reads alone)
                silent["id"] = next(a.id for a in rig.axes.values() if bus.peek(a.id, "Moving"))
                bus.drop_replies(ATTEMPTS, dxl_id=silent["id"])

        MidSegment(emulated, 15, go_silent)
        what = r"keithley6485 detector .*TRAC:POIN:ACT\?" if fault == "meter" else r"axis \w+ \(id \d"
        with pytest.raises(RunFault, match=what + r".* at segment \d+"):
            run_campaign(campaign, emulated.rig, folder, retries=0)
        # the arms stopped and parked, the light off, the journal resumable
        assert emulated.light.state == "CLOSED"
        parked = emulated.joints_deg()
        for name, a in rig.axes.items():
            assert bus.peek(a.id, "Moving") == 0
            assert abs(parked[name] - a.park_deg) <= a.tolerance_deg, name
        with Journal.open(folder) as j:
            assert j.runs()[-1]["status"] == "fault"
            done = j.count("segment")
        if fault == "meter":
            emulated.detector.clear_faults()
        else:
            bus.drop_replies(0, dxl_id=silent["id"])
        result = run_campaign(campaign, emulated.rig, folder)  # repaired: resume
        assert result.samples_done == result.samples_planned
        with Journal.open(folder) as j:
            assert j.count("segment") > done and j.runs()[-1]["status"] != "fault"
        assert emulated.light.state == "CLOSED"
    reference = tmp_path / "stop-and-go"
    stop_and_go_reference(rig, resolution, exposure_s, reference)
    off, rel = check_fly_folder(rig, folder, reference, tmp_path, f"{'keithley' if fault == 'meter' else 'newport'}")
    assert np.median(off) < 0.01 and off.max() < 0.05
    assert len(rel) >= 3 and np.median(rel) < 0.01 and rel.max() < 0.05
