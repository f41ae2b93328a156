"""Simulated photocell campaigns reduced to BRDF values against the analytic truth."""

import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.reduction.reduce import load_samples
from acquisition.run.staged import run_campaign
from drivers.kinematics import directions
from drivers.rig import parse_rig
from simulator.photocell import aperture_integral

from .test_manual import SIM_RIG

CAMPAIGN = """
[campaign]
name = "reduce"
[grid]
resolution = 4
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
repeats = 3
[reference]
dark_every = 10
white_every_s = 30
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""


def rig_with(sample: str, light: str = 'driver = "simulated"'):
    text = SIM_RIG.read_text().replace('[light]\ndriver = "simulated"', "[light]\n" + light) + "\n[sample]\n" + sample
    return parse_rig(tomllib.loads(text), "rig.toml")


def campaign():
    return parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)


def test_lambert_sample_reads_rho_over_pi(tmp_path):
    rig = rig_with('model = "Lambert"\nalbedo = 0.5\nseed = 2\n')
    run_campaign(campaign(), rig, tmp_path / "f", simulate=True)
    s = load_samples(tmp_path / "f")
    assert np.all(s.brdf.valid)
    z = (s.brdf.f_r - 0.5 / np.pi) / s.brdf.sigma
    assert np.abs(np.mean(s.brdf.f_r) / (0.5 / np.pi) - 1) < 2e-3
    assert np.all(np.abs(z) < 6)  # the stated uncertainties are honest


def test_lamp_drift_of_5_percent_is_corrected_within_half_a_percent(tmp_path):
    from acquisition.planner import make_plan

    rig = rig_with('model = "CookTorrance"\nkd = 0.3\nks = 0.5\nroughness = 0.3\nior = 1.5\nseed = 4\n')
    plan = make_plan(campaign(), rig)
    hours = plan.estimate["total_s"] / 3600
    rig = rig_with('model = "CookTorrance"\nkd = 0.3\nks = 0.5\nroughness = 0.3\nior = 1.5\nseed = 4\n',
                   f'driver = "simulated"\ndrift_per_hour = {0.05 / hours:.6g}')
    run_campaign(campaign(), rig, tmp_path / "f", simulate=True)
    s = load_samples(tmp_path / "f")
    from simulator.bench import simulated_world

    world = simulated_world(rig)
    truth = aperture_integral(world.sample.model, directions(s.phi_i, s.theta_i), directions(s.phi_o, s.theta_o),
                              rig.geometry.detector_half_angle_rad) / rig.geometry.detector_solid_angle_sr
    ratio = s.brdf.f_r / truth
    assert np.median(np.abs(ratio - 1)) < 5e-3
    assert s.t_s.max() - s.t_s.min() > 0.8 * plan.estimate["total_s"] - 60  # the drift really spans the run


def test_no_white_reference_is_a_clear_error(tmp_path):
    text = CAMPAIGN.replace("white_every_s = 30", "white_every_s = 0")
    c = parse_campaign(tomllib.loads(text), "c.toml", text)
    run_campaign(c, rig_with('model = "Lambert"\nalbedo = 0.5\n'), tmp_path / "f", simulate=True)
    with pytest.raises(ValueError, match="no white reference"):
        load_samples(tmp_path / "f")


def test_white_brf_and_drift_calibrations_are_applied_by_gonio_process(tmp_path, capsys):
    import json

    from acquisition.cli import main
    from calibration.files import write_calibration

    rig = rig_with('model = "Lambert"\nalbedo = 0.5\nseed = 2\n')
    run_campaign(campaign(), rig, tmp_path / "f", simulate=True)
    base = load_samples(tmp_path / "f")
    # a white standard certified at 0.90 instead of the campaign's 0.99: f_r scales by 0.90/0.99
    cal = write_calibration("white", {"name": "test standard", "reflectance": 0.90}, tmp_path / "cal")
    from calibration.flatfield import load_white

    scaled = load_samples(tmp_path / "f", white=load_white(cal.path))
    assert np.allclose(scaled.brdf.f_r, base.brdf.f_r * 0.90 / 0.99, rtol=1e-9)
    assert main(["calibrate", "radiometric", "drift", str(tmp_path / "f"), "--out", str(tmp_path / "cal")]) == 0
    drift = next((tmp_path / "cal").glob("drift-*.toml"))
    assert main(["process", str(tmp_path / "f"), "--resolution", "4", "--terms", "1", "--white", str(cal.path),
                 "--drift", str(drift)]) == 0
    summary = json.loads((tmp_path / "f" / "products" / "manifest.json").read_text())["summary"]
    assert summary["samples"] == int(base.brdf.valid.sum())


@pytest.mark.parametrize("case", ["dark_every = 0", "light always on", "detector dark_corrected"])
def test_photocell_campaign_without_darks_is_processed_end_to_end(case, tmp_path, caplog):
    import logging

    from acquisition.cli import main
    from drivers.rig import dump_rig

    text = CAMPAIGN.replace("dark_every = 10", "dark_every = 0") if case != "detector dark_corrected" else CAMPAIGN
    campaign_file = tmp_path / "c.toml"
    campaign_file.write_text(text)
    rig = rig_with('model = "Lambert"\nalbedo = 0.3\nseed = 5\n',
                   'driver = "always-on"' if case == "light always on" else 'driver = "simulated"')
    rig_text = dump_rig(rig)
    if case == "detector dark_corrected":
        rig_text = rig_text.replace("dark_corrected = false", "dark_corrected = true")
        assert "dark_corrected = true" in rig_text
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text(rig_text)
    folder = tmp_path / "f"
    assert main(["run", str(campaign_file), "--rig", str(rig_file), "--out", str(folder), "--simulate"]) == 0
    with caplog.at_level(logging.INFO, logger="acquisition.reduction.reduce"):
        assert main(["process", str(folder), "--terms", "1"]) == 0
    assert "no dark subtraction" in caplog.text
    s = load_samples(folder)
    assert np.all(s.brdf.valid)
    assert abs(np.mean(s.brdf.f_r) / (0.3 / np.pi) - 1) < 5e-3
