"""The references of a campaign: the white standard's reflectance (constant or BRF table,
applied through photocell_brdf's white_brf hook) and the lamp-drift model, against a
simulated campaign whose lamp drifts by a known 5 %."""

import logging
import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.folder import run_campaign
from acquisition.journal import Journal
from acquisition.planner import make_plan
from acquisition.radiometric import journal_whites
from calibration.drift import fit_drift, load_drift, save_drift
from calibration.files import CalibrationError
from calibration.flatfield import WhiteReference, load_white, save_white, white_from_table
from drivers.config import ConfigError
from drivers.kinematics import directions
from drivers.rig import parse_rig
from processing.photocell import ReferenceSeries, photocell_brdf
from simulator.bench import simulated_world
from simulator.photocell import aperture_integral

from ..acquisition.test_manual import SIM_RIG

# -- white reference ------------------------------------------------------------------------------


def spectralon_like(ti, to):
    """A symmetric, smooth BRF: 0.98 at normal, rising towards grazing (like Spectralon's)."""
    return 0.98 + 2e-5 * (np.asarray(ti) ** 2 + np.asarray(to) ** 2) / 2


def write_table(path, points):
    lines = ["# Spectralon SRS-99 certificate, principal plane", "theta_i_deg,theta_o_deg,brf"]
    lines += [f"{a:g},{b:g},{spectralon_like(a, b):.6f}" for a, b in points]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_constant_white_is_its_reflectance_everywhere():
    w = WhiteReference("SRS-99", 0.99)
    assert np.all(w([0.0, 30.0, 60.0], [45.0, 0.0, 10.0]) == 0.99)
    with pytest.raises(CalibrationError, match=r"reflectance 1.2: expected a number in \(0, 1\]"):
        WhiteReference("x", 1.2)


def test_a_brf_table_is_interpolated_and_mirrored_by_reciprocity(tmp_path):
    grid = [(a, b) for a in range(0, 80, 10) for b in range(0, 80, 10) if a <= b]  # only theta_i <= theta_o given
    w = white_from_table(write_table(tmp_path / "brf.csv", grid))
    assert w(20.0, 50.0) == pytest.approx(spectralon_like(20, 50), abs=1e-6)  # a node
    assert w(50.0, 20.0) == pytest.approx(spectralon_like(50, 20), abs=1e-6)  # its mirror image, not in the file
    ti, to = np.meshgrid(np.linspace(0, 70, 15), np.linspace(0, 70, 15))
    assert np.abs(w(ti, to) - spectralon_like(ti, to)).max() < 2e-3  # linear between 10-degree nodes
    with pytest.raises(ValueError, match=r"theta_i 75 deg.*outside the table"):
        w(75.0, 10.0)


def test_brf_tables_with_bad_contents_are_refused_naming_the_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,10,0.98\n0,20,abc\n")
    with pytest.raises(CalibrationError, match=r"bad.csv: data line 3: brf = 'abc' is not a number"):
        white_from_table(bad)
    bad.write_text("theta_i,theta_o_deg,brf\n0,10,0.98\n")
    with pytest.raises(CalibrationError, match="expected the columns theta_i_deg, theta_o_deg, brf"):
        white_from_table(bad)
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,0,0.98\n10,10,0.99\n20,20,0.99\n")
    with pytest.raises(CalibrationError, match="lie on one line"):
        white_from_table(bad)
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,0,0.98\n10,95,0.99\n20,20,0.99\n")
    with pytest.raises(CalibrationError, match=r"theta_o_deg 95.0 \(row 2\): expected degrees in \[0, 90\)"):
        white_from_table(bad)


def test_white_calibration_files_round_trip(tmp_path):
    toml = tmp_path / "brf.toml"
    toml.write_text('name = "SRS-99 #7"\ntheta_i_deg = [0, 0, 0, 30]\ntheta_o_deg = [0, 30, 60, 30]\n'
                    'brf = [0.98, 0.985, 1.01, 0.99]\n')
    table = white_from_table(toml)
    f = save_white(table, tmp_path / "cal")
    back = load_white(f.path)
    assert back.name == "SRS-99 #7" and back.id == f.id and back(15.0, 30.0) == pytest.approx(table(15.0, 30.0))
    c = load_white(save_white(WhiteReference("plain", 0.97), tmp_path / "cal").path)
    assert c.reflectance == 0.97
    f.path.write_text(f.path.read_text().replace("0.985", "0.995"))
    with pytest.raises(ConfigError, match="does not match the id"):
        load_white(f.path)


def refs(t, v):
    return ReferenceSeries(np.asarray(t, float), np.asarray(v, float), np.zeros(len(t)))


def test_photocell_brdf_applies_the_white_brf_at_the_white_geometry():
    args = dict(whites=refs([0], [1.0]), darks=None, white_theta_i_deg=10.0)
    lambertian = photocell_brdf([[0.5]], [0.0], [30.0], white_reflectance=0.99, **args)
    seen = []

    def brf(ti, to):
        seen.append((ti, to))
        return 0.95

    tabled = photocell_brdf([[0.5]], [0.0], [30.0], white_brf=brf, white_theta_o_deg=30.0, **args)
    assert seen == [(10.0, 30.0)]
    assert tabled.f_r[0] == pytest.approx(lambertian.f_r[0] * 0.95 / 0.99)
    with pytest.raises(ValueError, match="not both or neither"):
        photocell_brdf([[0.5]], [0.0], [30.0], white_reflectance=0.99, white_brf=brf, white_theta_o_deg=30.0, **args)
    with pytest.raises(ValueError, match="needs white_theta_o_deg"):
        photocell_brdf([[0.5]], [0.0], [30.0], white_brf=brf, **args)


# -- lamp drift -----------------------------------------------------------------------------------
CAMPAIGN = """
[campaign]
name = "drift"
[grid]
resolution = 8
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
repeats = 3
[reference]
dark_every = 10
white_every_s = 20
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""
SAMPLE = 'model = "CookTorrance"\nkd = 0.3\nks = 0.5\nroughness = 0.3\nior = 1.5\nseed = 4\n'


def rig_with(sample, light='driver = "simulated"', detector=None):
    text = SIM_RIG.read_text().replace('[light]\ndriver = "simulated"', "[light]\n" + light)
    if detector is not None:
        text = text.replace('[detector]\ndriver = "simulated"', "[detector]\n" + detector)
    return parse_rig(tomllib.loads(text + "\n[sample]\n" + sample), "rig.toml")


def campaign(text=CAMPAIGN):
    return parse_campaign(tomllib.loads(text), "c.toml", text)


@pytest.fixture(scope="module")
def drifting_campaign(tmp_path_factory):
    """A simulated photocell campaign whose lamp drifts by 5 % over the planned run."""
    hours = make_plan(campaign(), rig_with(SAMPLE)).estimate["total_s"] / 3600
    per_hour = 0.05 / hours
    rig = rig_with(SAMPLE, f'driver = "simulated"\ndrift_per_hour = {per_hour:.6g}')
    folder = tmp_path_factory.mktemp("drift") / "campaign"
    run_campaign(campaign(), rig, folder, simulate=True)
    return folder, rig, per_hour


def samples_of(folder):
    with Journal.open(folder) as j:
        rows = list(j.rows())
    samples = [r for r in rows if r.kind == "sample"]
    darks = [r for r in rows if r.kind == "dark"]
    dark = ReferenceSeries.from_repeats([r.t_start_s for r in darks], np.array([np.ravel(r.readings) for r in darks]))
    return samples, dark


def test_a_5_percent_lamp_drift_is_corrected_by_the_drift_model_within_half_a_percent(drifting_campaign):
    folder, rig, per_hour = drifting_campaign
    w = journal_whites(folder)
    drift = fit_drift(w["t_s"], w["readings"], model="linear", names=w["names"], unit=w["unit"])
    # the reported drift: the lamp's, relative to its mean over the whites' span
    mid = drift.t0_s + drift.span_s / 2
    assert drift.drift_percent_per_h == pytest.approx(100 * per_hour / (1 + per_hour * mid / 3600), rel=0.01)
    assert drift.residual_rms_percent < 0.05
    samples, dark = samples_of(folder)
    readings = np.array([np.ravel(r.readings) for r in samples])
    t = np.array([r.t_start_s for r in samples])
    theta_i = np.array([r.theta_i for r in samples])
    world = simulated_world(rig)
    truth = aperture_integral(world.sample.model, directions([r.phi_i for r in samples], theta_i),
                              directions([r.phi_o for r in samples], [r.theta_o for r in samples]),
                              rig.geometry.detector_half_angle_rad) / rig.geometry.detector_solid_angle_sr

    def error(whites):
        b = photocell_brdf(readings, t, theta_i, whites=whites, darks=dark, white_reflectance=0.99,
                           white_theta_i_deg=w["theta_i_deg"])
        assert np.all(b.valid)
        return np.abs(b.f_r / truth - 1)

    assert t.max() - t.min() > 0.8 * drift.span_s  # the samples span the drift
    uncorrected = error(refs([0.0], [w["readings"].mean()]))  # one white for the whole run
    assert uncorrected.max() > 0.015  # so the drift matters
    assert error(drift).max() < 0.005
    spline = fit_drift(w["t_s"], w["readings"], model="spline")
    assert error(spline).max() < 0.005


def test_a_warm_up_is_followed_by_the_spline_and_flagged_by_the_line(caplog):
    # synthetic whites: a lamp 3 % short at switch-on, warming with tau = 10 min, 0.02 % noise
    t = np.arange(0.0, 7200.0, 120.0)
    truth = 1e-7 * (1 - 0.03 * np.exp(-t / 600.0))
    rng = np.random.default_rng(0)
    readings = truth[:, None] * (1 + 2e-4 * rng.standard_normal((len(t), 4)))
    with caplog.at_level(logging.WARNING, logger="calibration.radiometric"):
        line = fit_drift(t, readings, model="linear")
    assert "not linear" in caplog.text and line.chi2_red > 100
    spline = fit_drift(t, readings, model="spline")
    assert spline.chi2_red < 2.0
    dense = np.linspace(0, t.max(), 200)
    model_truth = 1e-7 * (1 - 0.03 * np.exp(-dense / 600.0))
    value, sem = spline.at(dense)
    assert np.abs(value / model_truth - 1).max() < 1.5e-3  # worst at the start, where it bends most
    assert spline.peak_to_peak_percent == pytest.approx(100 * np.ptp(truth) / truth.mean(), rel=0.03)
    assert np.all(sem > 0) and np.all(sem < 1e-3 * value)


def test_drift_files_round_trip(tmp_path):
    t = np.linspace(0, 3600, 12)
    readings = (1 + 0.01 * t / 3600 + 1e-3 * np.sin(t / 500))[:, None] * np.array([1.0, 1.0002, 0.9998])
    for model in ("linear", "spline"):
        drift = fit_drift(t, readings, model=model)
        back = load_drift(save_drift(drift, tmp_path / model).path)
        probe = np.linspace(-100, 3700, 9)
        assert np.allclose(back.at(probe)[0], drift.at(probe)[0], rtol=1e-12)
        assert np.allclose(back.at(probe)[1], drift.at(probe)[1], rtol=1e-9)
        assert back.drift_percent_per_h == pytest.approx(drift.drift_percent_per_h)


def test_saturated_and_too_few_white_references_are_clear_errors():
    t = [0.0, 60.0, 120.0]
    with pytest.raises(CalibrationError, match=r"white #1 at t = 60.0 s.*saturated or over range"):
        fit_drift(t, [[1e-7], [9.9e37], [1e-7]])
    with pytest.raises(CalibrationError, match=r"white #2 at t = 120.0 s.*saturated or over range"):
        fit_drift(t, [[1e-7], [1e-7], [np.nan]])
    with pytest.raises(CalibrationError, match="1 white reference.*at least 2"):
        fit_drift([0.0], [[1e-7]])
    with pytest.raises(CalibrationError, match="3 white reference.*spline drift model needs at least 5"):
        fit_drift(t, [[1e-7]] * 3, model="spline")
    with pytest.raises(CalibrationError, match="reads -1e-12 A: expected a positive signal"):
        fit_drift(t, [[1e-7], [-1e-12], [1e-7]], unit="A")
    with pytest.raises(CalibrationError, match="every white reference was taken at t = 5 s"):
        fit_drift([5.0, 5.0], [[1e-7], [1e-7]])


CAMERA_CAMPAIGN = """
[campaign]
name = "camera"
[grid]
theta_i_deg = [30.0]
phi_i_deg = [0.0]
theta_o_deg = [20.0, 40.0]
phi_o_deg = [180.0]
[capture]
exposures_s = [EXPOSURE]
[reference]
white_every_s = 1000
"""


@pytest.mark.parametrize("exposure, problem", [(0.02, None), (20.0, "saturated")])
def test_camera_white_references_are_read_from_their_captures(tmp_path, exposure, problem):
    pytest.importorskip("rawpy")
    rig = rig_with('model = "Lambert"\nalbedo = 0.4\nseed = 3\n',
                   detector='driver = "simulated-camera"\nwidth = 64\nheight = 48')
    text = CAMERA_CAMPAIGN.replace("EXPOSURE", repr(exposure))
    run_campaign(campaign(text), rig, tmp_path / "f", simulate=True)
    if problem is None:
        w = journal_whites(tmp_path / "f")
        assert w["readings"].shape == (2, 1) and np.all(w["readings"] > 0) and w["unit"] == "normalized/s"
        assert fit_drift(w["t_s"], w["readings"]).span_s > 0
    else:
        with pytest.raises(CalibrationError, match=rf"white #0 \(seq \d+\):.*{problem}.*use shorter exposures"):
            journal_whites(tmp_path / "f")
