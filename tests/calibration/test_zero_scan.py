"""Arm zero offsets measured on a bench (calibration.zero_scan): a simulated rig whose rig file is
wrong by known amounts is put right (the model and its fit alone: test_zero.py).

Convention under test: Δ = physical − commanded joint angle; a rig file wrong by e (its
zero_offset_deg = truth + e) makes the arm stand at commanded − e, so Δ = −e and the
corrected rig has zero_offset_deg = truth.
"""

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from acquisition.cli.calibrate import simulated_mirror
from acquisition.run.bench import open_bench
from calibration.files import CalibrationError, read_calibration
from calibration.zero import ZeroSettings, plan_stations
from calibration.zero_scan import calibrate_zero
from drivers.kinematics import joints_to_angles
from drivers.rig import load_rig, parse_rig

from .zero_rigs import DEMO_RIG, ROTATING

#: A rig file wrong by these amounts [deg] (a worked example: a few tenths of a degree per joint).
ERRORS = {"light_zenith": 0.7, "detector_zenith": -0.4, "detector_azimuth": 0.3}
TOLERANCE_DEG = 0.05


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


def run(rig, errors, settings=ZeroSettings(), model_wrapper=None):
    """The zero calibration on the simulated twin of ``rig`` with a mirror on the holder and
    the rig file wrong by ``errors``."""
    with open_bench(rig, simulate=True) as bench:
        simulated_mirror(bench.world)
        if model_wrapper is not None:
            bench.world.sample = replace(bench.world.sample, model=model_wrapper(bench.world.sample.model))
        bench.world.true_zero_offset_deg = {j: rig.axes[j].zero_offset_deg - e for j, e in errors.items()}
        return calibrate_zero(bench, settings), bench.world.true_zero_offset_deg


class Tilted:
    """A BRDF on a mirror whose normal is tilted to (tx, ty, 1) in the holder's frame."""

    def __init__(self, model, tilt_x_deg, tilt_y_deg):
        n = np.array([np.radians(tilt_x_deg), np.radians(tilt_y_deg), 1.0])
        n /= np.linalg.norm(n)
        axis = np.cross(n, [0.0, 0.0, 1.0])
        angle = np.arcsin(np.linalg.norm(axis))
        from scipy.spatial.transform import Rotation

        self.rotation = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()  # n -> +z
        self.model, self.channels = model, getattr(model, "channels", None)

    def eval(self, wi, wo):
        r = self.rotation
        return self.model.eval(np.einsum("ij,...j->...i", r, wi), np.einsum("ij,...j->...i", r, wo))


def test_known_offsets_are_recovered_within_0_05_deg(rig):
    result, truth = run(rig, ERRORS)
    fit = result.fit
    for joint, e in ERRORS.items():
        assert abs(fit.offsets_deg[joint] + e) < TOLERANCE_DEG, (joint, fit.offsets_deg[joint])
        # the corrected rig file holds the true zero offsets
        assert abs(result.corrected.axes[joint].zero_offset_deg - truth[joint]) < TOLERANCE_DEG
        assert fit.std_deg[joint] < 0.01
    assert fit.offsets_deg["light_azimuth"] == 0.0  # fixed by convention: it defines φ = 0
    assert result.corrected.axes["light_azimuth"] == rig.axes["light_azimuth"]
    assert fit.residual_rms_deg < 0.01
    assert np.all(np.abs(fit.mirror_tilt_deg) < 0.01)  # the simulated mirror is level
    assert len(result.measurements) >= 12


def test_after_correction_the_arms_stand_where_they_are_told(rig):
    result, truth = run(rig, ERRORS)
    with open_bench(result.corrected, simulate=True) as bench:
        bench.world.true_zero_offset_deg = truth  # the same physical servos
        targets = {"light_azimuth": 30.0, "light_zenith": 45.0, "detector_azimuth": -150.0, "detector_zenith": 45.0}
        bench.axes.move(targets, 60.0)
        actual = np.array(bench.world.configuration_deg())
        wanted = np.array([float(v) for v in joints_to_angles(rig.kinematics, targets)])
        assert np.abs(actual - wanted).max() < TOLERANCE_DEG
    with open_bench(rig, simulate=True) as bench:  # while the uncorrected rig is off by the errors
        bench.world.true_zero_offset_deg = truth
        bench.axes.move(targets, 60.0)
        assert np.abs(np.array(bench.world.configuration_deg()) - wanted).max() > 0.3


def test_a_tilted_mirror_is_told_apart_from_the_zenith_offsets(rig):
    result, _ = run(rig, ERRORS, model_wrapper=lambda m: Tilted(m, 0.3, -0.2))
    fit = result.fit
    for joint, e in ERRORS.items():
        assert abs(fit.offsets_deg[joint] + e) < TOLERANCE_DEG, (joint, fit.offsets_deg[joint])
    np.testing.assert_allclose(fit.mirror_tilt_deg, (0.3, -0.2), atol=0.02)
    # taking that mirror for level does not fit: the residuals say so (and the log warns)
    level, _ = run(rig, ERRORS, ZeroSettings(fit_tilt=False), model_wrapper=lambda m: Tilted(m, 0.3, -0.2))
    assert level.fit.residual_rms_deg > 0.2 > 20 * fit.residual_rms_deg


def test_the_light_azimuth_zero_is_a_convention(rig):
    # light_azimuth off by 0.5: invisible on its own; the detector azimuth is corrected relative to it
    errors = {**ERRORS, "light_azimuth": 0.5}
    result, truth = run(rig, errors)
    fit = result.fit
    assert fit.offsets_deg["light_azimuth"] == 0.0
    assert abs(fit.offsets_deg["detector_azimuth"] - (0.5 - 0.3)) < TOLERANCE_DEG
    with open_bench(result.corrected, simulate=True) as bench:
        bench.world.true_zero_offset_deg = truth
        bench.axes.move({"light_azimuth": 20.0, "light_zenith": 30.0, "detector_azimuth": -100.0, "detector_zenith": 50.0}, 60.0)
        phi_i, theta_i, phi_o, theta_o = bench.world.configuration_deg()
    assert abs((phi_o - phi_i) - (-120.0)) < TOLERANCE_DEG  # relative azimuth (what an isotropic BRDF sees) is right
    assert abs(theta_i - 30.0) < TOLERANCE_DEG and abs(theta_o - 50.0) < TOLERANCE_DEG
    assert abs(phi_i - 19.5) < TOLERANCE_DEG  # and the frame turned with the light arm's true zero




def test_a_rotating_sample_rig_with_a_tilted_mirror():
    rig = parse_rig(tomllib.loads(ROTATING), "turntable.toml")
    result, truth = run(rig, ERRORS, model_wrapper=lambda m: Tilted(m, -0.25, 0.15))
    fit = result.fit
    assert fit.fixed_joint == "sample_rotation" and fit.offsets_deg["sample_rotation"] == 0.0
    for joint, e in ERRORS.items():
        assert abs(fit.offsets_deg[joint] + e) < TOLERANCE_DEG, (joint, fit.offsets_deg[joint])
    assert abs(result.corrected.axes["light_zenith"].zero_offset_deg - truth["light_zenith"]) < TOLERANCE_DEG
    np.testing.assert_allclose(fit.mirror_tilt_deg, (-0.25, 0.15), atol=0.02)


def test_what_a_mirror_cannot_see_is_refused_before_anything_moves(rig):
    def limited(**limits):
        axes = dict(rig.axes)
        for joint, (lo, hi) in limits.items():
            axes[joint] = replace(axes[joint], min_deg=lo, max_deg=hi, park_deg=max(lo, min(hi, 20.0)))
        return replace(rig, axes=axes)

    # both zeniths positive: both arms off by the same amount still meet at the specular peak
    with pytest.raises(CalibrationError, match=r"cannot determine 0\.71·light_zenith \+ 0\.71·detector_zenith "
                                               r"\(a common zenith offset .*allow negative zeniths on one arm"):
        plan_stations(limited(light_zenith=(0.0, 85.0), detector_zenith=(0.0, 85.0)))
    # the light cannot turn by 180°: its zenith offset and the mirror's tilt look alike
    one_side = limited(light_azimuth=(-60.0, 60.0))
    with pytest.raises(CalibrationError, match=r"cannot determine .*mirror_tilt.*--level-mirror"):
        plan_stations(one_side)
    result, _ = run(one_side, ERRORS, ZeroSettings(fit_tilt=False))  # ... unless the mirror is taken as level
    for joint, e in ERRORS.items():
        assert abs(result.fit.offsets_deg[joint] + e) < TOLERANCE_DEG


def test_a_detector_that_cannot_flip_is_helped_by_the_light_flipping(rig):
    axes = {**rig.axes, "detector_zenith": replace(rig.axes["detector_zenith"], min_deg=0.0)}
    result, _ = run(replace(rig, axes=axes), ERRORS)
    assert any(m.station.held["light_zenith"] < 0 for m in result.measurements)
    for joint, e in ERRORS.items():
        assert abs(result.fit.offsets_deg[joint] + e) < TOLERANCE_DEG


def test_no_mirror_on_the_holder_is_a_clear_error(rig):
    with open_bench(rig, simulate=True) as bench:  # the demo rig's rough plastic: no specular peak to find
        from processing.models import Lambert
        from simulator.sample import Sample

        bench.world.sample = Sample(Lambert(0.5), 1, "grey card")
        with pytest.raises(CalibrationError, match=r"station .*detector_zenith scan around .*(no peak|still rise)"):
            calibrate_zero(bench, ZeroSettings(max_recentre=1))


def test_a_camera_detector_is_refused(rig):
    class Bench:
        def __init__(self):
            self.rig, self.axes, self.detector, self.light = rig, object(), object(), None

    with pytest.raises(CalibrationError, match="needs a point detector with read"):
        calibrate_zero(Bench())


def test_cli_zero_writes_the_corrected_rig_and_the_record(gonio, tmp_path, capsys):
    out, record = tmp_path / "CORRECTED.toml", tmp_path / "calibrations"
    args = ["calibrate", "zero", "--rig", str(DEMO_RIG), "--out", str(out), "--record", str(record), "--simulate",
            *[f"--simulate-zero-error={j}={e}" for j, e in ERRORS.items()]]
    assert gonio(args) == 0
    text = capsys.readouterr().out
    corrected = load_rig(out)
    original = load_rig(DEMO_RIG)
    for joint, e in ERRORS.items():
        assert abs(corrected.axes[joint].zero_offset_deg - (original.axes[joint].zero_offset_deg - e)) < TOLERANCE_DEG
    (path,) = record.glob("zero-*.toml")
    cal = read_calibration(path, "zero")
    assert cal.id in out.read_text() and cal.id in text  # the corrected rig names its calibration
    assert cal.body["fixed_by_convention"] == "light_azimuth" and "defines azimuth 0" in text
    assert cal.body["zero_offset_deg"]["light_zenith"] == corrected.axes["light_zenith"].zero_offset_deg
    assert len(cal.body["peaks"]) >= 12


def test_cli_zero_errors_are_one_line_exit_2(gonio, tmp_path, capsys):
    base = ["calibrate", "zero", "--rig", str(DEMO_RIG), "--out", str(tmp_path / "c.toml"), "--simulate"]
    for extra, expected in [(["--simulate-zero-error", "elbow=1"], "expected JOINT=DEG with JOINT one of"),
                            (["--zeniths", "20,abc"], "--zeniths: expected numbers in [5, 90) deg separated by commas"),
                            (["--zeniths", "95"], "--zeniths: expected numbers in [5, 90) deg"),
                            (["--step-deg", "2"], "window_deg 3 must be >= 3 x step_deg 2")]:
        assert gonio(base + extra) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err and "Traceback" not in err
    assert not (tmp_path / "c.toml").exists()


MIRROR = """
[sample]
model = "CookTorrance"
kd = 0.0
ks = 1.0
roughness = 0.01
ior = 1.2
ior_imag = 7.0
fresnel = "conductor"
geometry = "smith"
"""


def test_through_the_real_drivers_against_the_emulators():
    # Dynamixel servos (0.088° ticks), a Keithley 6485 and a shutter on ptys, the SDK and the
    # real drivers; the emulated servos hold the true zero offsets, the drivers' rig file is
    # wrong by ERRORS
    from simulator.clock import VirtualClock
    from simulator.emulators.bench import EmulatedBench

    from ..drivers.rig_examples import RIG

    text = RIG.replace("min_deg = 0.0\nmax_deg = 85.0", "min_deg = -85.0\nmax_deg = 85.0")  # zeniths through the pole
    truth = parse_rig(tomllib.loads(text + MIRROR), "truth.toml")
    clock = VirtualClock()
    with EmulatedBench(truth, clock=clock) as emu:
        wrong = replace(emu.rig, axes={n: replace(a, zero_offset_deg=a.zero_offset_deg + ERRORS.get(n, 0.0))
                                       for n, a in emu.rig.axes.items()})
        with open_bench(wrong, clock=clock) as bench:
            result = calibrate_zero(bench)
    assert emu.buses["main"].stats()["packets_in"] > 1000  # it really went over the wire
    for joint in ERRORS:
        assert abs(result.corrected.axes[joint].zero_offset_deg - truth.axes[joint].zero_offset_deg) < TOLERANCE_DEG
    assert result.corrected.axes["light_azimuth"].zero_offset_deg == truth.axes["light_azimuth"].zero_offset_deg
