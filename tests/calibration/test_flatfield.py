"""Flat field and frame correction (calibration.flatfield) against a simulated vignetted camera:
the flat recovers the vignetting, correct_mosaic subtracts the dark and divides by the flat,
unusable flats are refused naming the file."""

import numpy as np
import pytest

pytest.importorskip("rawpy")

from calibration.dark import camera_dark
from calibration.files import CalibrationError
from calibration.flatfield import correct_mosaic, flat_field, load_flat, save_flat
from calibration.radiometric import stack_frames
from processing.raw import read_raw
from simulator.dng import write_dng

from .radiometric_frames import INTR, SENSOR, VIGNETTING, H, W, dark_files, hot_map, load, uniform_target_camera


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




def test_a_vignetting_model_with_more_terms_than_the_frame_can_fix_is_refused():
    from calibration.radiometric import Plane

    rng = np.random.default_rng(0)
    level = np.full((10, 10), 65535.0, np.float32)
    planes = [Plane(f"f{k}.npy", (20000 + 100 * rng.standard_normal((10, 10))).astype(np.float32), 0.01,
                    np.zeros((10, 10), bool), level, None, "", False) for k in range(2)]
    with pytest.raises(CalibrationError, match="100 usable pixels.*degree-8.*lower the degree"):
        flat_field(stack_frames(planes))
    assert flat_field(stack_frames(planes), degree=2).gain.shape == (10, 10)
