"""Dark calibration (calibration.dark) against the simulator's sensor model: dark current, read
noise and hot pixels of a camera; dark level, drift and noise of a meter; the calibration file."""

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("rawpy")

from calibration.dark import camera_dark, load_dark, meter_dark, save_camera_dark
from calibration.files import CalibrationError
from calibration.radiometric import read_plane, stack_frames
from drivers.config import ConfigError

from .radiometric_frames import DARK_EXPOSURES, SENSOR, H, W, dark_files, hot_map, load, write_frames


def test_dark_current_and_read_noise_of_the_simulated_sensor_are_recovered(tmp_path):
    dark = camera_dark(load(dark_files(tmp_path)))
    k = SENSOR.e_per_dn
    # 19,200 pixels x 16 frames: the median rate is known to ~0.2 %, the read noise to ~1 %
    assert dark.median_rate_dn_per_s * k == pytest.approx(60.0, rel=0.02)
    assert dark.read_noise_dn * k == pytest.approx(3.0, rel=0.04)
    assert abs(dark.median_offset_dn) < 0.2  # no offset beyond the black level
    assert dark.exposures_s == DARK_EXPOSURES and dark.frames == (4, 4, 4, 4)


def test_read_noise_is_not_the_dark_shot_noise(tmp_path):
    # A strong dark current (600 e-/s: 1200 e- at 2 s) dwarfs the read noise in the long frames;
    # the fit of variance against exposure must still find 3 e- at t = 0.
    sensor = replace(SENSOR, dark_current_e_per_s=600.0)
    dark = camera_dark(load(dark_files(tmp_path, sensor)), max_level=0.2)
    assert dark.read_noise_dn * sensor.e_per_dn == pytest.approx(3.0, rel=0.06)
    assert dark.median_rate_dn_per_s * sensor.e_per_dn == pytest.approx(600.0, rel=0.01)


def test_injected_hot_pixels_are_found_and_nothing_else(tmp_path):
    hot = hot_map()
    dark = camera_dark(load(dark_files(tmp_path, hot=hot)))
    assert set(map(tuple, dark.hot_pixels.tolist())) == set(map(tuple, np.argwhere(hot > 0).tolist()))
    # their rates too: the per-pixel fit, not just a flag
    found = dark.rate_dn_per_s[hot > 0] * SENSOR.e_per_dn
    assert np.allclose(found, hot[hot > 0] + 60.0, rtol=0.05, atol=10.0)


def test_dark_frames_with_the_light_on_are_refused_naming_the_file(tmp_path):
    paths = dark_files(tmp_path, frames=2)
    lit = write_frames(tmp_path / "lit", SENSOR, lambda t: np.full((H, W), 12000.0), [1.0], 1, "lit")[0]
    with pytest.raises(CalibrationError, match=rf"{lit.name}.*(light is on)") as err:
        camera_dark(load(paths + [lit]))
    assert "\n" not in str(err.value)


def test_dark_frames_at_one_exposure_are_refused(tmp_path):
    paths = write_frames(tmp_path, SENSOR, lambda t: np.full((H, W), 60.0 * t), [0.5], 3, "dark")
    with pytest.raises(CalibrationError, match="two exposures or more"):
        camera_dark(load(paths))


def test_the_dark_rate_temperature_coefficient_is_fitted_where_temperatures_are_reported(tmp_path):
    # the dark rate grows by 7 %/K about 25 °C; each exposure taken at another sensor temperature
    temps = {0.01: 24.0, 0.5: 27.0, 1.0: 23.0, 2.0: 26.0}
    planes = []
    for t, temp in temps.items():
        e_per_s = 60.0 * (1 + 0.07 * (temp - 25.0))
        paths = write_frames(tmp_path, SENSOR, lambda t, r=e_per_s: np.full((H, W), r * t), [t], 2, f"T{temp:g}")
        planes += [read_plane(p, temperature_c=temp) for p in paths]
    dark = camera_dark(stack_frames(planes))
    assert dark.rate_temperature_coefficient_per_k == pytest.approx(0.07, rel=0.05)
    assert camera_dark(load(dark_files(tmp_path / "plain", frames=1))).rate_temperature_coefficient_per_k is None


def test_meter_dark_drift_temperature_coefficient_and_noise():
    rng = np.random.default_rng(1)
    t = np.arange(300) * 10.0  # 50 min of readings
    temp = 25.0 + 2.0 * np.sin(t / 300.0)
    readings = 2e-13 + 2e-14 * t / 3600 + 3e-15 * (temp - 25.0) + 2e-15 * rng.standard_normal(t.size)
    dark = meter_dark(readings, t_s=t, temperature_c=temp, integration_s=0.02)
    assert dark.drift_per_h == pytest.approx(2e-14, abs=3 * dark.drift_sem_per_h)
    assert dark.drift_sem_per_h < 0.1 * 2e-14
    assert dark.temperature_coefficient_per_k == pytest.approx(3e-15, rel=0.05)
    assert dark.noise == pytest.approx(2e-15, rel=0.1)
    assert dark.dark == pytest.approx(readings.mean()) and dark.settings[0]["readings"] == 300
    with pytest.raises(CalibrationError, match=r"reading #2 is 9.9e\+37: over range"):
        meter_dark([1e-13, 1e-13, 9.9e37, 1e-13])
    with pytest.raises(CalibrationError, match="the light is on"):
        meter_dark([1e-7] * 5, max_dark=1e-9)
    with pytest.raises(CalibrationError, match="times and the temperatures change together"):
        meter_dark(readings, t_s=t, temperature_c=25 + t / 3600)


def test_dark_calibration_file_round_trip_and_map_tamper_check(tmp_path):
    dark = camera_dark(load(dark_files(tmp_path / "frames", hot=hot_map(5), frames=2)))
    f = save_camera_dark(dark, tmp_path / "cal")
    assert f.path.name == f"{f.id}.toml" and f.id.startswith("dark-")
    back = load_dark(f.path)
    assert np.array_equal(back.rate_dn_per_s, dark.rate_dn_per_s) and np.array_equal(back.hot, dark.hot)
    assert back.read_noise_dn == dark.read_noise_dn and back.id == f.id
    rate_file = f.path.with_name(f"{f.id}.rate_dn_per_s.npy")
    np.save(rate_file, np.zeros((H, W), np.float32))
    with pytest.raises(ConfigError, match="SHA-256"):
        load_dark(f.path)
