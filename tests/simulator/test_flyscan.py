"""Fly scans in the simulator: the simulated devices' streamed moves, positions and buffered
readings (simulator/devices.py), the fast path (simulator/flyscan.py), and the physics of the
smear checked against stop-and-go readings through processing.smear.

Deterministic: the noise is counter-based (simulator.noise), the clock virtual; nothing sleeps.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.dynamixel.bus import PositionSample, StartedMove
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, OverRangeError
from drivers.fly import FlySegment
from drivers.keithley6485 import BufferedReadings
from drivers.kinematics import joints_to_angles
from drivers.motion import trapezoid_position
from drivers.rig import load_rig
from simulator.bench import simulated_devices
from simulator.flyscan import ROUND_TRIP_S, simulate_segments
from simulator.photocell import COUNTS_PER_RANGE, photocurrent_a

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "acquisition" / "defaults" / "demo_rig.toml"
SIM = ROOT / "tests" / "data" / "sim_rig.toml"

#: The light fixed at (0°, 30°), the detector in the plane of incidence on the far side:
#: detector_zenith from 5° to 55° sweeps θo through the specular direction at 30°.
LIGHT = {"light_azimuth": 0.0, "light_zenith": 30.0}
FROM = {**LIGHT, "detector_azimuth": 180.0, "detector_zenith": 5.0}
TO = {**LIGHT, "detector_azimuth": 180.0, "detector_zenith": 55.0}


def bench(path=DEMO, start=FROM):
    rig = load_rig(path)
    world, axes, det, light = simulated_devices(rig)
    axes.move(start, 60.0)
    return rig, world, axes, det


def sweep(v=20.0, a=90.0, start=FROM, end=TO) -> FlySegment:
    return FlySegment(dict(start), dict(end), v, a)


def start(axes, seg: FlySegment):
    return axes.start_move(seg.end_deg, seg.velocities_deg_s(), seg.accelerations_deg_s2())


# -- the simulated devices ---------------------------------------------------------------------


def test_start_move_returns_at_once_and_the_world_sees_the_arms_moving():
    _, world, axes, det = bench()
    seg = sweep()
    t0, moves = world.clock.now(), world.moves
    started = start(axes, seg)
    assert isinstance(started, StartedMove)
    assert world.clock.now() == t0 and started.t_start_s == t0
    assert started.predicted_s == pytest.approx(seg.duration_s, rel=1e-15)
    assert started.start_deg == FROM and started.targets_deg == TO
    assert started.velocity_deg_s["detector_zenith"] == 20.0 and world.moves == moves + 1
    assert world.trajectory is not None and world.trajectory.segment == seg
    for t in (0.1, 0.5 * seg.duration_s, seg.duration_s - 0.05):  # everything reading the world sees it
        world.clock.advance(t0 + t - world.clock.now())
        want = seg.positions_deg(t)
        assert axes.positions_deg() == pytest.approx({k: float(v) for k, v in want.items()}, abs=1e-12)
        assert axes.axes["detector_zenith"].position_deg() == pytest.approx(float(want["detector_zenith"]), abs=1e-12)
        assert world.configuration_deg() == pytest.approx(
            tuple(float(x) for x in joints_to_angles("two-arm", want)), abs=1e-12)
    world.clock.advance(1.0)
    assert world.trajectory is None  # arrived: dropped, the arms still at the end
    assert axes.positions_deg()["detector_zenith"] == pytest.approx(55.0, abs=1e-12)
    assert axes.axes["detector_zenith"].setpoint_deg() == 55.0


def test_stream_positions_follows_the_trajectory_without_advancing_the_clock():
    _, world, axes, det = bench()
    seg = sweep()
    t0 = start(axes, seg).t_start_s
    samples = list(axes.stream_positions())  # back to back: one round trip apart, up to the arrival
    assert world.clock.now() == t0  # the clock is the meter's to advance
    assert all(isinstance(p, PositionSample) for p in samples)
    t = np.array([p.t_s for p in samples])
    assert np.allclose(np.diff(t), ROUND_TRIP_S, rtol=0, atol=1e-12) and t[0] == pytest.approx(t0 + ROUND_TRIP_S / 2)
    assert t[-1] >= t0 + seg.duration_s > t[-2]  # ends with the sample that sees the arrival
    assert [p.moving["detector_zenith"] for p in samples] == [True] * (len(t) - 1) + [False]
    assert not any(p.moving["light_zenith"] for p in samples)  # held
    z = np.array([p.positions_deg["detector_zenith"] for p in samples])
    assert np.allclose(z, seg.positions_deg(t - t0)["detector_zenith"], rtol=0, atol=1e-12)
    assert all(p.windows_s["detector_zenith"][0] < p.t_s < p.windows_s["detector_zenith"][1] for p in samples)
    # a period, a count, an end time
    assert len(list(axes.stream_positions(interval_s=0.1, count=3))) == 3
    late = list(axes.stream_positions(["detector_zenith"], interval_s=0.1, until_s=t0 + 1.0))
    assert len(late) == 10 and set(late[0].positions_deg) == {"detector_zenith"}
    with pytest.raises(DeviceTimeoutError, match="did not arrive"):
        list(axes.stream_positions(interval_s=0.1, timeout_s=0.5))
    with pytest.raises(DeviceError, match="no axis 'elbow'"):
        axes.stream_positions(["elbow"])
    with pytest.raises(ValueError, match="count 0"):
        axes.stream_positions(count=0)
    world.clock.advance(seg.duration_s + 1.0)
    still = list(axes.stream_positions())
    assert len(still) == 1 and not any(still[0].moving.values())


def test_read_buffered_integrates_along_the_move():
    _, world, axes, det = bench()
    seg = sweep()
    t0 = start(axes, seg).t_start_s
    n, dt = int(np.ceil(seg.duration_s / 0.025)) + 4, 0.025
    out = det.read_buffered(n, dt)
    assert isinstance(out, BufferedReadings) and len(out) == n
    assert out.t_s[0] == 0.0 and np.allclose(out.t_s, np.arange(n) * dt) and out.host_time_s == t0
    assert out.interval_s == dt and world.clock.now() == pytest.approx(t0 + n * dt, abs=1e-12)
    centre = out.meta["configuration_deg"]
    theta_o = centre[:, 3]
    assert theta_o[0] > 5.0 and np.all(np.diff(theta_o) >= 0) and theta_o[-1] == pytest.approx(55.0)
    # the peak where the still photocurrent has it (off-specular: f_r grows as 1/cos θo)
    grid = np.linspace(5.0, 55.0, 501)
    still = photocurrent_a(world.sample.model, world.geometry, det.cell, 0.0, 30.0, 180.0, grid, 1.0)
    k = int(np.argmax(out.values))
    assert abs(theta_o[k] - grid[np.argmax(still)]) < 2.0 and out.values[k] > 1.2 * out.values[0]
    assert world.trajectory is None  # the buffer outlasted the move


def test_stop_mid_move_leaves_the_arms_where_they_are():
    _, world, axes, det = bench()
    seg = sweep()
    t0 = start(axes, seg).t_start_s
    world.clock.advance(1.0)
    here = float(seg.positions_deg(1.0)["detector_zenith"])
    axes.stop()
    world.clock.advance(5.0)
    assert world.trajectory is None
    assert axes.positions_deg()["detector_zenith"] == pytest.approx(here, abs=1e-12)
    assert axes.axes["detector_zenith"].setpoint_deg() == pytest.approx(here, abs=1e-12)
    assert 5.0 < here < 55.0
    # a move ends a streamed one too, from where the arms are at that instant
    start(axes, sweep(start=axes.positions_deg()))
    world.clock.advance(0.3)
    mid = axes.positions_deg()["detector_zenith"]
    t = world.clock.now()
    axes.move({"detector_zenith": 40.0}, 30.0)
    assert axes.positions_deg()["detector_zenith"] == pytest.approx(40.0) and world.clock.now() > t
    assert here < mid < 55.0
    axes.axes["detector_zenith"].stop()  # nothing under way: nothing changes
    assert axes.positions_deg()["detector_zenith"] == pytest.approx(40.0)
    assert t0 < t


def test_limits_and_profiles_are_refused_before_anything_moves():
    _, world, axes, det = bench(SIM)
    before, t, moves = dict(world.joints), world.clock.now(), world.moves
    with pytest.raises(LimitError, match="axis detector_zenith: target 95 deg"):
        axes.start_move({"detector_zenith": 95.0, "light_zenith": 10.0})
    with pytest.raises(LimitError, match="axis detector_zenith: velocity 61 deg/s is outside"):
        axes.start_move({"detector_zenith": 50.0}, 61.0)
    with pytest.raises(LimitError, match="acceleration"):
        axes.start_move({"detector_zenith": 50.0}, 10.0, {"detector_zenith": 0.0})
    with pytest.raises(ValueError, match="not moved"):
        axes.start_move({"detector_zenith": 50.0}, {"light_zenith": 10.0})
    with pytest.raises(DeviceError, match="no axis 'elbow'"):
        axes.start_move({"elbow": 1.0})
    assert world.joints == before and world.clock.now() == t and world.moves == moves and world.trajectory is None


def test_a_profile_not_proportional_to_the_travel_runs_each_axis_on_its_own_trapezoid():
    _, world, axes, det = bench(SIM)
    p0 = dict(world.joints)
    target = {"light_zenith": p0["light_zenith"] + 40.0, "detector_zenith": p0["detector_zenith"] + 10.0}
    started = axes.start_move(target, 20.0, 40.0)  # one velocity for both: the short one arrives first
    assert world.trajectory.segment is None
    assert started.predicted_s == pytest.approx(40.0 / 20.0 + 20.0 / 40.0)
    world.clock.advance(0.7)
    got = axes.positions_deg()
    for k in target:
        want = p0[k] + float(trapezoid_position(0.7, target[k] - p0[k], 20.0, 40.0))
        assert got[k] == pytest.approx(want, abs=1e-12)
    out = det.read_buffered(4, 0.05)  # the photocell reads along it too
    assert np.all(out.values > 0)


def test_the_photocells_visits_stay_consistent():
    _, world, axes, det = bench(SIM)  # a lamp without drift: the same configuration, the same mean
    seg = sweep()
    start(axes, seg)
    world.clock.advance(seg.duration_s + 0.1)
    a, b = det.read().value, det.read().value  # at rest: repeats 0 and 1 of this visit
    start(axes, sweep(start=TO, end=FROM))
    world.clock.advance(seg.duration_s + 0.1)
    start(axes, seg)
    world.clock.advance(seg.duration_s + 0.1)
    assert det.read().value == a and det.read().value == b  # away and back: the visit starts again


def test_read_buffered_with_the_arms_still_reads_what_read_would():
    rig, world, axes, det = bench(start=TO)
    ref_rig, ref_world, ref_axes, ref_det = bench(start=TO)
    n = 8
    buffered = det.read_buffered(n, det.cell.integration_s + det.cell.readout_s)
    single = np.array([ref_det.read().value for _ in range(n)])
    # the same noise keys and repeat indices; the lamp's intensity at the window's centre
    # rather than its start: the means differ by the lamp's drift over half a window
    drift = world.lamp.drift_per_hour * (det.cell.integration_s / 2) / 3600.0
    step = buffered.meta["range_a"] / COUNTS_PER_RANGE
    assert np.all(np.abs(buffered.values - single) <= np.abs(single) * drift * 1.01 + step)
    assert world.clock.now() == pytest.approx(ref_world.clock.now())
    again = det.read_buffered(n, 0.025)  # the visit goes on: other noise
    assert not np.array_equal(again.values, buffered.values)


def test_read_buffered_refuses_bad_requests_before_reading():
    _, world, axes, det = bench()
    t = world.clock.now()
    with pytest.raises(LimitError, match="count 0"):
        det.read_buffered(0, 0.025)
    with pytest.raises(LimitError, match="count 2501"):
        det.read_buffered(2501, 0.025)
    with pytest.raises(ValueError, match="integer"):
        det.read_buffered(2.0, 0.025)
    with pytest.raises(ValueError, match="shorter than the integration time"):
        det.read_buffered(10, 0.01)
    with pytest.raises(LimitError, match="interval"):
        det.read_buffered(10, 0.0)
    with pytest.raises(DeviceTimeoutError, match="more than the timeout"):
        det.read_buffered(100, 0.025, timeout_s=1.0)
    assert world.clock.now() == t


def test_a_reading_over_range_raises_as_on_the_meter():
    _, world, axes, det = bench()
    det.cell = replace(det.cell, range_a=2e-9)  # fixed range below the specular peak (~3 nA)
    seg = sweep()
    start(axes, seg)
    with pytest.raises(OverRangeError, match=r"buffered reading \d+ of 120"):
        det.read_buffered(120, 0.025)


# -- the fast path -----------------------------------------------------------------------------


def _devices_run(path, cases):
    """Each case (segment, offset before the buffer [s], count, interval) run on one simulated
    bench in turn, as a runner would; returns (values per case, move start times, buffers'
    starts, lamp on since, the cell)."""
    _, world, axes, det = bench(path, start=cases[0][0].start_deg)
    values, t_move, t_buf = [], [], []
    for seg, offset, count, interval in cases:
        axes.move(seg.start_deg, 60.0)
        t_move.append(start(axes, seg).t_start_s)
        world.clock.advance(offset)
        t_buf.append(world.clock.now())
        values.append(det.read_buffered(count, interval))
        world.clock.advance(seg.duration_s)  # arrived, whatever the buffer's length
    return values, np.array(t_move), np.array(t_buf), world.light_on_since_s, det.cell


CASES = [
    (sweep(20.0), 0.0, 110, 0.025),  # through the peak, back to back, a little past the arrival
    (sweep(45.0, 90.0, TO, FROM), 0.013, 60, 0.03),  # back, fast, the buffer started late
    (FlySegment(FROM, {"light_azimuth": 20.0, "light_zenith": 40.0, "detector_azimuth": 170.0,
                       "detector_zenith": 45.0}, 30.0, 60.0), 0.0, 80, 0.025),  # three joints at once
    (sweep(10.0, 40.0, FROM, {**FROM, "detector_zenith": 7.0}), 0.0, 30, 0.025),  # shorter than the buffer
]


def test_the_fast_path_equals_the_devices_path_bit_for_bit():
    rig = load_rig(DEMO)
    devices, t_move, t_buf, since, cell = _devices_run(DEMO, CASES)
    world = simulated_devices(rig)[0]
    fast = simulate_segments(world, cell, [c[0] for c in CASES], t_move, [c[2] for c in CASES], 0.025,
                             t_buffer_s=t_buf, light_on_since_s=since)
    # one interval per call: the second case again on its own
    fast2 = simulate_segments(world, cell, [CASES[1][0]], t_move[1], CASES[1][2], CASES[1][3], t_buffer_s=t_buf[1],
                              light_on_since_s=since)
    for i, got in enumerate(devices):
        mine = fast2 if i == 1 else fast
        sel = mine.segment == (0 if i == 1 else i)
        assert np.array_equal(mine.current_a[sel], got.values), f"case {i}"
        assert np.array_equal(mine.angles_deg[sel][:, 1, :], got.meta["configuration_deg"]), f"case {i}"
        assert np.array_equal(mine.t_start_s[sel], got.host_time_s + got.t_s)
    assert np.all(fast.sigma_a > 0) and not fast.over_range.any()


def test_the_fast_path_reports_windows_and_noise_keys_per_segment():
    rig = load_rig(DEMO)
    world, _, det, _ = simulated_devices(rig)
    seg = sweep(20.0)
    a = simulate_segments(world, det.cell, [seg, seg], [10.0, 50.0], 40, 0.025)
    first, second = a.segment == 0, a.segment == 1
    # the same segment re-run: the same noise (values differ only by the lamp's drift)
    diff = a.current_a[first] - a.current_a[second]
    assert np.all(np.abs(diff) <= a.mean_a[first] * 0.02 * 40.0 / 3600 + 2 * a.range_a[first] / COUNTS_PER_RANGE)
    other = simulate_segments(world, det.cell, [sweep(21.0)], 10.0, 40, 0.025)
    z = (other.current_a - other.mean_a) / other.sigma_a
    z0 = (a.current_a[first] - a.mean_a[first]) / a.sigma_a[first]
    assert abs(np.corrcoef(z, z0)[0, 1]) < 0.5  # other keys: independent noise
    # the window's path fractions and configurations
    assert np.allclose(a.s[first][:, 0], seg.fraction(a.t_start_s[first] - 10.0), rtol=0, atol=1e-15)
    assert np.allclose(a.s[first][:, 2], seg.fraction(a.t_end_s[first] - 10.0), rtol=0, atol=1e-15)
    assert np.all(a.t_end_s - a.t_start_s == pytest.approx(det.cell.integration_s))
    z_mid = a.joints_deg["detector_zenith"][first][:, 1]
    assert np.allclose(z_mid, seg.at_fraction(a.s[first][:, 1])["detector_zenith"], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="count"):
        simulate_segments(world, det.cell, [seg], 0.0, 0, 0.025)
    with pytest.raises(ValueError, match="shorter than the integration"):
        simulate_segments(world, det.cell, [seg], 0.0, 10, 0.01)
    with pytest.raises(ValueError, match="same position"):
        FlySegment(FROM, FROM, 10.0, 10.0)  # a segment of zero duration is refused where it is made


def test_windows_after_the_arrival_read_the_arms_still_at_the_end():
    rig = load_rig(DEMO)
    world, _, det, _ = simulated_devices(rig)
    seg = sweep(10.0, 40.0, FROM, {**FROM, "detector_zenith": 7.0})  # 2 degrees: 0.45 s
    out = simulate_segments(world, det.cell, [seg], 0.0, 40, 0.025)
    after = out.t_start_s >= seg.duration_s
    assert after.sum() > 15 and np.all(out.s[after] == 1.0) and np.all(out.nodes[after] == 1)
    end = tuple(float(x) for x in joints_to_angles("two-arm", seg.end_deg))
    centre = out.t_start_s[after] + det.cell.integration_s / 2
    still = photocurrent_a(world.sample.model, world.geometry, det.cell, *end,
                           world.lamp.intensity(centre, world.light_on_since_s) / world.geometry.light_distance_m**2)
    assert np.allclose(out.mean_a[after], still, rtol=10 * 1e-7, atol=0)  # the aperture order's tolerance
    assert np.all(out.nodes[~after][:-1] >= 2)


@pytest.mark.parametrize("roughness, velocity, integration", [(0.25, 45.0, 0.1), (0.25, 20.0, 0.02), (0.05, 45.0, 0.1),
                                                             (0.004, 20.0, 0.02)])
def test_the_quadrature_converges(roughness, velocity, integration, monkeypatch):
    """The node counts chosen from the smear and the aperture order from the lobe are within
    the stated tolerance of a far finer quadrature (32 time nodes, the photocell's 12 × 24)."""
    from processing.models import CookTorrance
    from simulator import flyscan

    rig = load_rig(DEMO)
    world, _, det, _ = simulated_devices(rig)
    world.mount(CookTorrance(0.25, 0.6, roughness, 1.5, geometry="smith"), f"roughness {roughness}")
    cell = replace(det.cell, integration_s=integration)
    seg = sweep(velocity, 90.0, {**FROM, "detector_zenith": 20.0}, {**FROM, "detector_zenith": 45.0})
    n = int(seg.duration_s / integration) + 1
    chosen = simulate_segments(world, cell, [seg], 0.0, n, integration)
    monkeypatch.setitem(flyscan._FORCE, "nodes", flyscan.MAX_NODES)
    monkeypatch.setitem(flyscan._FORCE, "aperture", cell.aperture_nodes)
    fine = simulate_segments(world, cell, [seg], 0.0, n, integration)
    rel = np.abs(chosen.mean_a - fine.mean_a) / fine.mean_a
    assert rel.max() < 10 * flyscan.NODE_TOLERANCE, (rel.max(), np.bincount(chosen.nodes))
    assert np.max(np.abs(chosen.mean_a - fine.mean_a) / fine.sigma_a) < 0.01  # far below the noise


# -- the physics: fly readings after the smear model against stop-and-go readings ---------------

#: Planes of incidence for the sweeps (the sample is isotropic: the same lobe, other noise).
PLANES_DEG = (0.0, 60.0, 120.0, -60.0, -120.0, 180.0)
#: Confidence of each statistic's acceptance region (two-sided).
CONFIDENCE = 0.999


def _fly_vs_stop_and_go(velocity, integration_s, readout_s=0.005):
    """z = (fly − stop-and-go)/σ per reading, corrected and raw, for detector-zenith sweeps
    5° → 55° through the demo sample's specular lobe (light fixed at θi = 30°) in each
    plane of :data:`PLANES_DEG`; the stop-and-go readings by SimulatedPhotocell.read at the
    fly windows' centre configurations (what the stop-and-go runner would measure there:
    independent noise, the same integration time).

    The lamp does not drift here: the two kinds of readings are minutes apart, and a run
    takes the drift out with its white references (not what is tested)."""
    from processing.smear import desmear, segment_moments
    from simulator.devices import LampModel
    from simulator.photocell import ELEMENTARY_CHARGE_C, meter_reading_a

    rig = load_rig(DEMO)
    world, _, det, _ = simulated_devices(rig)
    world.lamp = LampModel(world.lamp.intensity_w_sr)
    cell = replace(det.cell, integration_s=integration_s)
    interval = integration_s + readout_s
    segs = []
    for phi in PLANES_DEG:
        opposite = phi - 180.0 if phi > 0 else phi + 180.0
        a = {"light_azimuth": phi, "light_zenith": 30.0, "detector_azimuth": opposite, "detector_zenith": 5.0}
        segs.append(FlySegment(a, {**a, "detector_zenith": 55.0}, velocity, 90.0))
    counts = [int(s.duration_s / interval) for s in segs]  # the windows while the arms move
    t0 = 10.0 * np.arange(len(segs))
    fly = simulate_segments(world, cell, segs, t0, counts, interval)
    step2 = (fly.range_a / COUNTS_PER_RANGE) ** 2 / 12  # the meter's rounding
    var = fly.sigma_a**2 + step2
    c, V = np.empty(len(fly)), np.empty(len(fly))
    for i, s in enumerate(segs):  # the windows' exact moments along the trapezoid
        sel = fly.segment == i
        c[sel], V[sel] = segment_moments(s, t0[i], fly.t_start_s[sel], fly.t_end_s[sel])
    assert np.allclose(fly.s_centroid, c, rtol=0, atol=1e-13) and np.allclose(fly.s_variance, V, rtol=1e-9, atol=1e-20)
    d = desmear(fly.current_a, fly.s[:, 0], fly.s[:, 2], fly.segment, var, moments=(c, V))
    values, centre, variances, corrected = d  # unpacks as the four
    # stop and go at the centres
    _, axes2, det2, _ = simulated_devices(rig)
    axes2.world.lamp = world.lamp
    det2.set_integration_s(integration_s)
    sg = np.empty(len(fly))
    for k in range(len(fly)):
        joints = segs[fly.segment[k]].at_fraction(d.s_centre[k])
        axes2.move({j: float(x) for j, x in joints.items()}, 60.0)
        sg[k] = det2.read().value
    _, rng, _ = meter_reading_a(sg)
    sg_var = ELEMENTARY_CHARGE_C * np.abs(sg) / integration_s + det2.cell.read_noise_a**2 + (rng / COUNTS_PER_RANGE) ** 2 / 12
    assert corrected.all()
    z = (values - sg) / np.sqrt(variances + sg_var)
    z_raw = (fly.current_a - sg) / np.sqrt(var + sg_var)
    smear_deg = velocity * integration_s
    return z, z_raw, smear_deg


def _agrees(z) -> tuple[bool, str]:
    """mean ≈ 0 (|mean| within the normal quantile / √N) and Σz² within the χ²_N quantiles,
    each at :data:`CONFIDENCE` two-sided. The corrected values of neighbouring windows share
    readings (correlation ≈ (w/h)²/24 < 0.04), which moves these bounds by far less than
    their width."""
    from scipy import stats

    n = len(z)
    tail = (1 - CONFIDENCE) / 2
    mean_ok = abs(z.mean()) <= stats.norm.ppf(1 - tail) / np.sqrt(n)
    chi2 = float(np.sum(z**2))
    chi_ok = stats.chi2.ppf(tail, n) <= chi2 <= stats.chi2.ppf(1 - tail, n)
    return bool(mean_ok and chi_ok), f"N={n} mean z {z.mean():+.3f} rms {np.sqrt(chi2 / n):.3f}"


@pytest.mark.parametrize("velocity", [5.0, 20.0, 45.0])
def test_fly_readings_after_the_smear_model_agree_with_stop_and_go(velocity):
    """5 PLC windows (0.1 s) at up to the joint's 45°/s: up to 4.5° of smear on a lobe ~20°
    wide. After the correction the fly readings agree with the stop-and-go ones within the
    noise; at the top velocity the raw readings do not (so the test can fail)."""
    z, z_raw, smear = _fly_vs_stop_and_go(velocity, 0.1)
    ok, what = _agrees(z)
    assert ok, f"{velocity} deg/s ({smear:g} deg of smear): corrected {what}"
    if velocity == 45.0:
        bad, what_raw = _agrees(z_raw)
        assert not bad, f"raw readings at {velocity} deg/s pass: {what_raw}"


def test_beyond_the_model_the_correction_fails_visibly():
    """10 PLC windows at 45°/s: 9° of smear, half the lobe's width — past what a second-order
    correction can hold (processing.smear: w ≲ σ_ℓ/4); the planner must not go there."""
    z, _, _ = _fly_vs_stop_and_go(45.0, 0.2)
    assert not _agrees(z)[0]


def test_grazing_the_pole_and_the_detectors_shadow():
    """Sweeps to the joints' 85° limit with the light at 84°, through the pole, and through
    the head's shadow (ωo within min_separation of ωi): finite readings, the dark current
    where the sample is shadowed for the whole window, the devices path equal to the fast
    path throughout."""
    rig = load_rig(DEMO)
    light = {"light_azimuth": 0.0, "light_zenith": 84.0}
    grazing = FlySegment({**light, "detector_azimuth": 180.0, "detector_zenith": 60.0},
                         {**light, "detector_azimuth": 180.0, "detector_zenith": 85.0}, 20.0, 90.0)
    pole = FlySegment({**FROM, "detector_zenith": -30.0}, {**FROM, "detector_zenith": 30.0}, 30.0, 90.0)
    shade = {"light_azimuth": 0.0, "light_zenith": 30.0, "detector_azimuth": 0.0}
    shadow = FlySegment({**shade, "detector_zenith": 20.0}, {**shade, "detector_zenith": 40.0}, 10.0, 90.0)
    cases = [(grazing, 0.0, 60, 0.025), (pole, 0.0, 100, 0.025), (shadow, 0.0, 100, 0.025)]
    devices, t_move, t_buf, since, cell = _devices_run(DEMO, cases)
    world = simulated_devices(rig)[0]
    fast = simulate_segments(world, cell, [c[0] for c in cases], t_move, [c[2] for c in cases], 0.025,
                             t_buffer_s=t_buf, light_on_since_s=since)
    for i, got in enumerate(devices):
        assert np.array_equal(fast.current_a[fast.segment == i], got.values)
    assert np.all(np.isfinite(fast.mean_a)) and np.all(fast.mean_a >= det_dark(cell) * (1 - 1e-12))
    g = fast.segment == 0
    assert fast.angles_deg[g][-1, 2, 3] == pytest.approx(85.0) and not fast.over_range[g].any()
    p = fast.segment == 1
    phi_o = fast.angles_deg[p][:, 1, 2]
    assert set(np.round(np.abs(phi_o))) == {0.0, 180.0}  # the detector crossed the pole
    sh = fast.segment == 2
    ang = fast.angles_deg[sh]
    from drivers.kinematics import separation_deg
    sep = np.stack([separation_deg(*ang[:, j, :].T) for j in range(3)], axis=1)
    inside = np.all(sep < rig.geometry.min_separation_deg, axis=1)
    assert inside.sum() > 10 and np.allclose(fast.mean_a[sh][inside], det_dark(cell), rtol=1e-12, atol=0)
    edge = ~inside & np.any(sep < rig.geometry.min_separation_deg, axis=1)
    assert edge.any() and np.all(fast.mean_a[sh][edge] > 1.01 * det_dark(cell))  # lit for part of the window


def det_dark(cell):
    return cell.dark_current_a
