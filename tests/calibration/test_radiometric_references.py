"""The references of a campaign: the white standard's reflectance applied through photocell_brdf's
white_brf hook, and the lamp-drift model against a simulated campaign whose lamp drifts by a
known 5 % (the white reference itself: test_flatfield_white.py; the drift model alone:
test_drift.py)."""

import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.planner import make_plan
from acquisition.reduction.radiometric import journal_whites
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from calibration.drift import fit_drift
from calibration.files import CalibrationError
from drivers.kinematics import directions
from drivers.rig import parse_rig
from processing.photocell import ReferenceSeries, photocell_brdf
from simulator.bench import simulated_world
from simulator.photocell import aperture_integral

from ..acquisition.test_manual import SIM_RIG


# -- the white standard's reflectance applied ----------------------------------------------------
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
