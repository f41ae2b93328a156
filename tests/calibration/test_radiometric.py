"""Radiometric calibration of a camera against the simulator's sensor model (ground truth):
dark current, read noise and hot pixels; linear range and conversion gain; flat field."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("rawpy")

from calibration.dark import camera_dark, load_dark, meter_dark, save_camera_dark  # noqa: E402
from calibration.files import CalibrationError  # noqa: E402
from calibration.flatfield import correct_mosaic, flat_field, load_flat, save_flat  # noqa: E402
from calibration.linearity import (  # noqa: E402
    camera_linearity,
    capture_settings,
    fit_linearity,
    load_linearity,
    meter_linearity,
    save_linearity,
)
from calibration.radiometric import read_plane, stack_frames  # noqa: E402
from drivers.config import ConfigError  # noqa: E402
from processing.raw import read_raw  # noqa: E402
from simulator.camera import SimulatedCamera  # noqa: E402
from simulator.clock import VirtualClock  # noqa: E402
from simulator.dng import write_dng  # noqa: E402
from simulator.render import Intrinsics, PointLight, Vignetting, look_at  # noqa: E402
from simulator.sensor import Sensor, digitize, noise_rng  # noqa: E402

H, W = 120, 160
#: The truth: 60 e-/s dark current, 3 e- read noise, 1.5 e-/DN (the simulator's defaults but for the dark current).
SENSOR = Sensor(dark_current_e_per_s=60.0, read_noise_e=3.0, e_per_dn=1.5)
DARK_EXPOSURES = (0.01, 0.5, 1.0, 2.0)


def write_frames(folder, sensor, mean_e_of_t, exposures, frames, tag, seed=1):
    """DNG files of the sensor model: mean electrons per pixel mean_e_of_t(t) (H, W)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for t in exposures:
        for k in range(frames):
            raw = digitize(mean_e_of_t(t), sensor, 1.0, noise_rng(seed, f"{tag} {t!r} {k}"))
            path = folder / f"{tag}_{t:.5f}_{k}.dng"
            write_dng(path, raw, cfa_pattern=sensor.cfa_pattern, black_level_dn=sensor.black_levels(),
                      white_level_dn=sensor.white_level_dn, exposure_s=float(t), iso=100)
            paths.append(path)
    return paths


def hot_map(n=20, seed=5):
    """n hot pixels with 100-3000 e-/s of extra dark current, at random places."""
    rng = np.random.default_rng(seed)
    extra = np.zeros((H, W))
    idx = rng.choice(H * W, n, replace=False)
    extra.flat[idx] = rng.uniform(100.0, 3000.0, n)
    return extra


def dark_files(folder, sensor=SENSOR, hot=None, frames=4):
    hot = np.zeros((H, W)) if hot is None else hot
    return write_frames(folder, sensor, lambda t: (sensor.dark_current_e_per_s + hot) * t, DARK_EXPOSURES, frames, "dark")


def load(paths):
    return stack_frames(read_plane(p) for p in paths)


# -- dark -----------------------------------------------------------------------------------------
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


def test_correct_mosaic_subtracts_the_dark_and_flags_hot_pixels(tmp_path):
    hot = hot_map(5)
    dark = camera_dark(load(dark_files(tmp_path, hot=hot, frames=2)))
    level = SENSOR.white_level_dn - 512.0
    mosaic = (60.0 + hot) * 1.0 / SENSOR.e_per_dn / level  # a noise-free 1 s dark frame, normalized
    corrected, flagged = correct_mosaic(mosaic, 1.0, level, dark=dark)
    assert np.array_equal(flagged, hot > 0)
    residual_dn = corrected[~flagged] * level
    assert abs(residual_dn.mean()) < 0.05  # the 40 DN of a 1 s dark, gone
    assert residual_dn.std() < 3.0  # what is left is the per-pixel map's own noise (8 frames)
    assert np.all(corrected[flagged] == 0)


# -- linearity ------------------------------------------------------------------------------------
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


# -- flat field -----------------------------------------------------------------------------------
INTR = Intrinsics.centred(W, H, 200.0)
VIGNETTING = Vignetting(cos4=True, poly=(-0.15,))  # 43 % darker in the corners


def uniform_target_camera(folder, irradiance_w_m2=12.0, vignetting=VIGNETTING, seed=3):
    """A simulated vignetted camera 0.3 m above a 20 m Lambertian sheet lit from 1 km: uniform radiance."""
    from processing.models import Lambert

    light = None if irradiance_w_m2 == 0 else PointLight.from_irradiance((0.0, 0.0, 1000.0), irradiance_w_m2)
    pose = look_at((0.0, 0.0, 0.3))
    return SimulatedCamera(Lambert(1.0), lambda: (pose, light), VirtualClock(), intrinsics=INTR, folder=folder,
                           vignetting=vignetting, sample_size_m=20.0, seed=seed)


def per_position_mean_one(a):
    out = np.empty_like(a)
    for dy in (0, 1):
        for dx in (0, 1):
            out[dy::2, dx::2] = a[dy::2, dx::2] / a[dy::2, dx::2].mean()
    return out


def test_flat_field_of_a_vignetted_camera_recovers_the_vignetting_within_1_percent(tmp_path):
    cam = uniform_target_camera(tmp_path / "flats")
    flat = flat_field(load([cam.capture(0.01, 10.0).path for _ in range(8)]))
    truth = per_position_mean_one(VIGNETTING.factor(INTR))
    assert np.abs(flat.vignetting / truth - 1).max() < 0.01
    assert (flat.gain / truth - 1).std() < 0.005  # per pixel: the flat's own shot noise (8 x ~9000 e-)
    assert flat.corner_falloff_percent == pytest.approx(100 * (1 - truth[:6, :6].mean() / truth[57:63, 77:83].mean()), abs=1.0)
    # applied as a division, it flattens a new image of the target
    raw = read_raw(cam.capture(0.01, 10.0).path)
    level = raw.white_level - raw.black_levels[raw.colors]
    corrected, flagged = correct_mosaic(raw.mosaic, 0.01, level, flat=flat, smooth=True)
    before, after = per_position_mean_one(raw.mosaic.astype(float)), per_position_mean_one(corrected)
    assert not flagged.any()
    assert before.std() > 0.1 and after.std() < 0.012  # what is left: one frame's shot noise (~1 %)
    f = save_flat(flat, tmp_path / "cal")
    assert np.array_equal(load_flat(f.path).gain, flat.gain)


def test_blank_saturated_and_constant_flats_are_refused_naming_the_file(tmp_path):
    blank = uniform_target_camera(tmp_path / "blank", irradiance_w_m2=0).capture(0.01, 10.0).path
    with pytest.raises(CalibrationError, match=rf"{blank.name}.*blank"):
        flat_field(load([blank]))
    bright = uniform_target_camera(tmp_path / "bright").capture(0.05, 10.0).path
    with pytest.raises(CalibrationError, match=rf"{bright.name}.*saturated.*shorter exposure"):
        flat_field(load([bright]))
    const = tmp_path / "const.dng"
    write_dng(const, np.full((H, W), 8000, np.uint16), cfa_pattern="RGGB", black_level_dn=512, white_level_dn=16383,
              exposure_s=0.01, iso=100)
    with pytest.raises(CalibrationError, match=rf"{const.name}.*constant image"):
        flat_field(load([const]))


def test_frames_of_different_sizes_are_refused(tmp_path):
    a = write_frames(tmp_path, SENSOR, lambda t: np.full((H, W), 100.0), [0.1], 1, "a")[0]
    b = tmp_path / "small.dng"
    write_dng(b, np.full((64, 64), 600, np.uint16), cfa_pattern="RGGB", black_level_dn=512, white_level_dn=16383,
              exposure_s=0.1, iso=100)
    with pytest.raises(CalibrationError, match=r"small.dng: frame of 64x64 px"):
        load([a, b])


def test_a_vignetting_model_with_more_terms_than_the_frame_can_fix_is_refused():
    from calibration.radiometric import Plane

    rng = np.random.default_rng(0)
    level = np.full((10, 10), 65535.0, np.float32)
    planes = [Plane(f"f{k}.npy", (20000 + 100 * rng.standard_normal((10, 10))).astype(np.float32), 0.01,
                    np.zeros((10, 10), bool), level, None, "", False) for k in range(2)]
    with pytest.raises(CalibrationError, match="100 usable pixels.*degree-8.*lower the degree"):
        flat_field(stack_frames(planes))
    assert flat_field(stack_frames(planes), degree=2).gain.shape == (10, 10)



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
