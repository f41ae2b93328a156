"""Linearity and photon transfer (calibration.linearity) against the simulator's sensor model: the
linear range and the conversion gain of a camera, a meter's range, the fit, the calibration file."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("rawpy")

from calibration.dark import camera_dark
from calibration.files import CalibrationError
from calibration.linearity import (
    camera_linearity,
    capture_settings,
    fit_linearity,
    load_linearity,
    meter_linearity,
    save_linearity,
)
from drivers.config import ConfigError

from .radiometric_frames import SENSOR, H, W, dark_files, load, write_frames


def linearity_files(folder, sensor, saturation_dn, frames=2):
    """A uniform target at exposures from 5 % to 130 % of saturation (1 % steps near it)."""
    rate_e = saturation_dn * sensor.e_per_dn  # e-/s: saturation at t = 1 s
    exposures = np.concatenate([np.linspace(0.05, 0.9, 10), np.arange(0.92, 1.3, 0.01)])
    return write_frames(folder, sensor, lambda t: np.full((H, W), rate_e * t), exposures, frames, "lin", seed=2)


@pytest.mark.parametrize("full_well_e, limit", [(30000.0, "ADC"), (15000.0, "full well")])
def test_linear_range_of_the_simulated_camera_ends_at_its_saturation(tmp_path, full_well_e, limit):
    sensor = replace(SENSOR, full_well_e=full_well_e, dark_current_e_per_s=0.0)
    truth_dn = sensor.saturation_e(1.0) / sensor.e_per_dn  # 15871 DN (white level) or 10000 DN (full well)
    lin = camera_linearity(load(linearity_files(tmp_path, sensor, truth_dn)))
    assert [f.channel for f in lin.fits] == ["R", "G", "B"]
    for fit in lin.fits:
        assert fit.linear_max == pytest.approx(truth_dn, rel=0.02), limit
        assert fit.saturation_x == pytest.approx(1.0, abs=0.03), limit  # saturation at 1 s by construction
        inside = (fit.y >= fit.linear_min) & (fit.y <= fit.linear_max)
        assert np.abs(fit.deviation[inside]).max() <= 0.01
    assert lin.full_well_e == pytest.approx(sensor.saturation_e(1.0), rel=0.04)


def test_photon_transfer_recovers_the_conversion_gain(tmp_path):
    for e_per_dn in (1.5, 0.6):
        sensor = replace(SENSOR, e_per_dn=e_per_dn, dark_current_e_per_s=0.0)
        truth_dn = sensor.saturation_e(1.0) / e_per_dn
        lin = camera_linearity(load(linearity_files(tmp_path / f"k{e_per_dn}", sensor, truth_dn)))
        assert lin.e_per_dn == pytest.approx(e_per_dn, rel=0.03)
        assert lin.e_per_dn_sem < 0.02 * e_per_dn


def test_capture_settings_come_from_the_calibrations(tmp_path):
    dark = camera_dark(load(dark_files(tmp_path / "d", frames=2)))
    sensor = replace(SENSOR, dark_current_e_per_s=0.0)
    lin = camera_linearity(load(linearity_files(tmp_path / "l", sensor, 15871.0)))
    s = capture_settings(dark, lin)
    assert s.e_per_dn == lin.e_per_dn
    assert s.read_noise_e == pytest.approx(3.0, rel=0.06)


def test_too_few_exposures_for_a_linearity_fit_is_a_clear_error(tmp_path):
    paths = write_frames(tmp_path, SENSOR, lambda t: np.full((H, W), 10000.0 * t), [0.1, 0.2, 0.4], 2, "lin")
    with pytest.raises(CalibrationError, match=r"3 distinct exposure.*at least 4") as err:
        camera_linearity(load(paths))
    assert paths[0].name in str(err.value)


def test_gamma_encoded_response_is_not_called_linear():
    x = np.geomspace(0.01, 1.0, 12)
    with pytest.raises(CalibrationError, match="not a linear detector"):
        fit_linearity(x, x ** (1 / 2.2), where="8-bit frames")


def test_meter_linearity_ends_where_the_range_overflows():
    from simulator.photocell import meter_reading_a

    x = np.linspace(0.1, 1.6, 16)  # relative stimulus (e.g. neutral densities)
    reading, _, over = meter_reading_a(1.5e-7 * x, 2e-7)  # a fixed 200 nA range: over range above x = 1.33
    reading = np.where(over, 9.9e37, reading)  # as the Keithley reports it
    lin = meter_linearity(x, reading)
    fit = lin.fits[0]
    assert fit.slope == pytest.approx(1.5e-7, rel=1e-4)
    assert fit.linear_max == pytest.approx(1.5e-7 * 1.3, rel=1e-3)  # the last reading in range
    assert fit.saturation_x == pytest.approx(1.4)


def test_a_linearity_file_roi_is_four_indices(tmp_path):
    x = np.linspace(0.1, 1.0, 10)
    lin = meter_linearity(x, 1.5e-7 * x)
    saved = save_linearity(replace(lin, roi=(10, 50, 20, 60)), tmp_path / "box.toml")
    assert load_linearity(saved.path).roi == (10, 50, 20, 60)
    three = save_linearity(replace(lin, roi=(10, 50, 20)), tmp_path / "three.toml")
    with pytest.raises(ConfigError, match=r"three\.toml: linearity\.roi: expected \[row0, row1, col0, col1\]; got \[10, 50, 20\]"):
        load_linearity(three.path)




@given(slope=st.floats(10.0, 1e5), offset_frac=st.floats(-0.004, 0.004), n=st.integers(10, 40),
       clip_frac=st.floats(0.6, 0.95))
def test_a_clipped_line_is_linear_up_to_its_clip(slope, offset_frac, n, clip_frac):
    x = np.linspace(0.05, 1.0, n)  # at least 3 points below half the clip
    clip = clip_frac * slope  # a clip at clip_frac of the largest unclipped response
    line = slope * x + offset_frac * slope
    y = np.minimum(line, clip)
    fit = fit_linearity(x, y)
    assert fit.slope == pytest.approx(slope, rel=1e-6) and fit.offset == pytest.approx(offset_frac * slope, abs=1e-6 * slope)
    assert clip - slope * (x[1] - x[0]) <= fit.linear_max <= clip * (1 + 1e-9)  # within one step of the clip
    if np.any(line - y > 0.01 * line):  # the clip is visible beyond the tolerance: saturation is reported
        assert fit.saturation_x is not None and fit.saturation_x <= x[np.argmax(line > clip)] + 1e-12
