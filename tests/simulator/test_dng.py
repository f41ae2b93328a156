"""DNG files from simulator.dng decode in rawpy (LibRaw) with the data and metadata written."""

import os

import numpy as np
import pytest

rawpy = pytest.importorskip("rawpy")

from processing.models import CookTorrance, Lambert  # noqa: E402
from simulator.camera import SimulatedCamera  # noqa: E402
from simulator.clock import VirtualClock  # noqa: E402
from simulator.dng import write_dng  # noqa: E402
from simulator.render import Intrinsics, look_at  # noqa: E402
from simulator.sensor import Sensor, electron_rate  # noqa: E402

from ..numerics import EPS32  # noqa: E402

LINEAR = dict(gamma=(1, 1), no_auto_bright=True, output_bps=16, user_wb=[1, 1, 1, 1],
              output_color=rawpy.ColorSpace.raw, adjust_maximum_thr=0)
H, W = 48, 64


def flat_raw(pattern, black, levels):
    """A flat field: each CFA colour at ``levels[colour]`` DN above its position's black."""
    raw = np.empty((H, W), np.uint16)
    for dy in (0, 1):
        for dx in (0, 1):
            raw[dy::2, dx::2] = black[2 * dy + dx] + levels[pattern[2 * dy + dx]]
    return raw


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_raw_data_pattern_and_levels_round_trip(tmp_path, pattern):
    rng = np.random.default_rng(0)
    raw = rng.integers(600, 4000, (H, W)).astype(np.uint16)
    raw[5, 7] = 4095
    black = (500, 510, 520, 530)  # one per 2×2 position, row-major
    path = write_dng(tmp_path / "a.dng", raw, cfa_pattern=pattern, black_level_dn=black, white_level_dn=4095,
                     exposure_s=1 / 125, iso=400)
    with rawpy.imread(str(path)) as r:
        assert np.array_equal(r.raw_image, raw)
        assert r.white_level == 4095
        # LibRaw numbers colours R 0, G 1, B 2 and the second green 3
        colours = np.where(r.raw_pattern == 3, 1, r.raw_pattern)
        np.testing.assert_array_equal(colours.ravel(), ["RGB".index(ch) for ch in pattern])
        np.testing.assert_array_equal(r.raw_colors[:2, :2], r.raw_pattern)
        # black_level_per_channel is ordered by LibRaw colour index, not by position
        by_index = {int(r.raw_pattern.ravel()[i]): black[i] for i in range(4)}
        assert list(r.black_level_per_channel) == [by_index[c] for c in range(4)]
        assert r.other.shutter_speed == pytest.approx(1 / 125, rel=EPS32)  # LibRaw keeps it as a float32
        assert r.other.iso_speed == 400


def test_linear_postprocess_matches_the_raw_values_on_a_flat_field(tmp_path):
    black = (500, 510, 520, 530)
    levels = {"R": 4000, "G": 3000, "B": 2000}
    path = write_dng(tmp_path / "flat.dng", flat_raw("RGGB", black, levels), cfa_pattern="RGGB",
                     black_level_dn=black, white_level_dn=16383)
    with rawpy.imread(str(path)) as r:
        rgb = r.postprocess(**LINEAR).astype(float)
    # LibRaw subtracts each channel's black, then scales by 65535 / (white − smallest black)
    scale = 65535 / (16383 - min(black))
    inner = rgb[4:-4, 4:-4].reshape(-1, 3)
    for c, ch in enumerate("RGB"):
        assert inner[:, c].mean() == pytest.approx(levels[ch] * scale, abs=1.0)
        assert inner[:, c].std() < 1.0


def test_rendered_linear_values_come_back_within_noise(tmp_path):
    sensor = Sensor(cfa_pattern="BGGR", black_level_dn=(256, 260, 264, 268), read_noise_e=4.0)
    k = Intrinsics.centred(160, 120, 300.0)
    cam = SimulatedCamera(CookTorrance([0.3, 0.2, 0.1], 0.4, 0.3, 1.5), lambda: (look_at([0.05, -0.1, 0.25]), [0.0, 0.1, 0.3]),
                          VirtualClock(), intrinsics=k, sensor=sensor, folder=tmp_path, light_intensity_w_sr=2.0, seed=1)
    exposure_s = 0.02
    cap = cam.capture(exposure_s, 1.0)
    expected_e = electron_rate(cam.last_render.radiance_w_m2_sr, sensor) * exposure_s
    with rawpy.imread(str(cap.path)) as r:
        black = np.array(r.black_level_per_channel)[r.raw_colors]
        electrons = (r.raw_image.astype(float) - black) * sensor.e_per_dn
    m = cam.last_render.mask
    z = (electrons[m] - expected_e[m]) / np.sqrt(expected_e[m] + 16.0 + sensor.e_per_dn**2 / 12)
    assert m.sum() > 500 and expected_e[m].min() > 100
    assert abs(z.mean()) < 4 / np.sqrt(m.sum())
    assert z.std() == pytest.approx(1.0, rel=0.08)
    assert cap.meta["exposure_s"] == exposure_s


def test_saturated_pixels_sit_at_the_white_level_and_are_counted(tmp_path):
    sensor = Sensor()
    cam = SimulatedCamera(CookTorrance(0.1, 1.0, 0.05, 1.5), lambda: (look_at([0.1, 0.0, 0.3]), [-0.1, 0.0, 0.3]),
                          VirtualClock(), intrinsics=Intrinsics.centred(160, 120, 300.0), sensor=sensor,
                          folder=tmp_path, light_intensity_w_sr=5.0)
    cap = cam.capture(0.005, 1.0)
    expected_e = electron_rate(cam.last_render.radiance_w_m2_sr, sensor) * 0.005
    with rawpy.imread(str(cap.path)) as r:
        raw = r.raw_image.copy()
        white = r.white_level
    saturated = raw == white
    sat_e = sensor.saturation_e(1.0)
    assert 0 < saturated.sum() < cam.last_render.mask.sum()  # a highlight, not the whole sample
    assert cap.meta["saturated_pixels"] == saturated.sum()
    assert np.all(saturated[expected_e > 1.1 * sat_e])
    assert not np.any(saturated[expected_e < 0.9 * sat_e])


def test_writing_is_atomic_and_never_overwrites(tmp_path, monkeypatch):
    raw = np.full((H, W), 1000, np.uint16)
    path = write_dng(tmp_path / "x.dng", raw)
    with pytest.raises(FileExistsError, match="x.dng exists"):
        write_dng(path, raw)
    write_dng(path, raw + 1, overwrite=True)
    with rawpy.imread(str(path)) as r:
        assert r.raw_image[0, 0] == 1001

    import simulator.dng as dng

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(dng.tifffile, "imwrite", broken)
    with pytest.raises(OSError, match="disk full"):
        write_dng(tmp_path / "y.dng", raw)
    assert sorted(os.listdir(tmp_path)) == ["x.dng"]  # no partial file, no temporary left


def test_writer_refuses_what_a_dng_cannot_hold(tmp_path):
    with pytest.raises(ValueError, match="uint16"):
        write_dng(tmp_path / "a.dng", np.zeros((H, W), np.float32))
    with pytest.raises(ValueError, match="even"):
        write_dng(tmp_path / "a.dng", np.zeros((H, W + 1), np.uint16))
    with pytest.raises(ValueError, match="CFA pattern"):
        write_dng(tmp_path / "a.dng", np.zeros((H, W), np.uint16), cfa_pattern="RGBW")
    with pytest.raises(ValueError, match="black_level_dn"):
        write_dng(tmp_path / "a.dng", np.zeros((H, W), np.uint16), black_level_dn=(1, 2, 3), white_level_dn=100)


def test_tifffile_sees_the_dng_and_exif_tags(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    path = write_dng(tmp_path / "t.dng", np.full((H, W), 700, np.uint16), black_level_dn=100, white_level_dn=4095,
                     exposure_s=0.25, iso=800, camera_model="unit test")
    with tifffile.TiffFile(path) as tif:
        tags = tif.pages[0].tags
        assert tags["PhotometricInterpretation"].value == 32803
        assert tags["UniqueCameraModel"].value == "unit test"
        assert tags["CFARepeatPatternDim"].value == (2, 2)
        assert tags["ExifTag"].value["ExposureTime"] == (1, 4)
        assert tags["ExifTag"].value["ISOSpeedRatings"] == 800
        assert tags["WhiteLevel"].value == 4095
    with rawpy.imread(str(path)) as r:
        assert r.num_colors == 3 and r.color_desc == b"RGBG"


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_a_red_only_sample_lights_only_the_sites_libraw_calls_red(tmp_path, pattern):
    sensor = Sensor(cfa_pattern=pattern, black_level_dn=200, read_noise_e=3.0)
    cam = SimulatedCamera(Lambert([0.8, 0.0, 0.0]), lambda: (look_at([0.0, -0.05, 0.25]), [0.0, 0.05, 0.3]),
                          VirtualClock(), intrinsics=Intrinsics.centred(160, 120, 300.0), sensor=sensor,
                          folder=tmp_path, light_intensity_w_sr=2.0)
    cap = cam.capture(0.01, 1.0)
    with rawpy.imread(str(cap.path)) as r:
        raw = r.raw_image.astype(float)
        red = r.raw_colors == 0
    sample = cam.last_render.mask
    noise_dn = 3.0 / sensor.e_per_dn
    assert np.all(raw[sample & red] > 200 + 20 * noise_dn)
    assert np.all(np.abs(raw[~red] - 200) < 6 * noise_dn)
