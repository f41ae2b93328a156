"""Raw decoding (DNGs from the simulator's writer), ROI means, HDR merge, Debevec response."""

import logging
import subprocess
import sys

import numpy as np
import pytest

from processing.hdr import linearize, merge_hdr, recover_response
from processing.raw import RawFormatError, RawImage, read_raw, roi_mean
from simulator.dng import write_dng

from ..numerics import EPS32

H, W = 32, 48
WHITE = 4095
#: Black level per 2×2 pattern position (row-major), all different: LibRaw reports them per
#: colour index, so a reader that indexes them by position gets them wrong.
BLACK_BY_POSITION = (100, 220, 340, 460)
PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")


def position_map(h=H, w=W):
    rows, cols = np.mgrid[0:h, 0:w]
    return 2 * (rows % 2) + cols % 2


def make_dng(path, pattern="RGGB", fraction=None, black=BLACK_BY_POSITION, white=WHITE, **kwargs):
    """A DNG whose pixel (r, c) holds black[pos] + fraction · (white − black[pos]), rounded.
    Returns the path and the normalized values the file encodes exactly."""
    pos = position_map()
    b = np.asarray(black, dtype=float)[pos]
    if fraction is None:
        fraction = np.random.default_rng(0).uniform(-0.01, 1.0, (H, W))
    raw = np.clip(np.rint(b + fraction * (white - b)), 0, white).astype(np.uint16)
    write_dng(path, raw, cfa_pattern=pattern, black_level_dn=list(black), white_level_dn=white, **kwargs)
    return path, raw, (raw - b) / (white - b)


# ---------------------------------------------------------------- decoding


@pytest.mark.parametrize("pattern", PATTERNS)
def test_decode_normalizes_by_the_black_level_of_each_pixels_colour(tmp_path, pattern):
    path, raw, expected = make_dng(tmp_path / "a.dng", pattern)
    img = read_raw(path)
    assert isinstance(img, RawImage) and img.path == path
    assert img.mosaic.dtype == np.float32 and img.mosaic.shape == (H, W)
    np.testing.assert_allclose(img.mosaic, expected, rtol=0, atol=EPS32)  # float32 of the exact value (<= 1)
    assert img.cfa_name == pattern and img.cfa_pattern.shape == (2, 2)
    assert img.white_level == WHITE
    # the colour at each position is the pattern's letter there; the black per colour index
    letters = np.array(list(img.color_desc))[img.colors]
    np.testing.assert_array_equal(letters, np.array(list(pattern))[position_map()])
    np.testing.assert_array_equal(img.black_levels[img.colors], np.asarray(BLACK_BY_POSITION)[position_map()])


def test_position_ordered_black_levels_would_be_wrong(tmp_path):
    """The trap the module avoids: black_level_per_channel indexed by pattern position."""
    path, raw, expected = make_dng(tmp_path / "gbrg.dng", "GBRG")
    img = read_raw(path)
    wrong = img.black_levels[position_map()]
    assert not np.array_equal(wrong, np.asarray(BLACK_BY_POSITION)[position_map()])
    assert np.abs((raw - wrong) / (WHITE - wrong) - expected).max() > 0.05


def test_values_below_black_are_kept_negative(tmp_path):
    fraction = np.full((H, W), -0.005)
    path, raw, expected = make_dng(tmp_path / "dark.dng", "RGGB", fraction=fraction)
    img = read_raw(path)
    assert np.all(img.mosaic < 0)
    np.testing.assert_allclose(img.mosaic, expected, atol=1e-6)


def test_saturation_mask_marks_raw_at_the_white_level(tmp_path):
    fraction = np.full((H, W), 0.5)
    fraction[3, 5] = fraction[10, 10] = 1.0
    fraction[20, 7] = 1.3  # clipped to the white level in the file
    path, raw, _ = make_dng(tmp_path / "sat.dng", "BGGR", fraction=fraction)
    img = read_raw(path)
    np.testing.assert_array_equal(np.argwhere(img.saturated), [[3, 5], [10, 10], [20, 7]])
    np.testing.assert_array_equal(img.mosaic[img.saturated], 1.0)
    assert np.all(img.mosaic[~img.saturated] < 0.51)


def test_exposure_and_iso_come_from_exif(tmp_path):
    path, _, _ = make_dng(tmp_path / "e.dng", exposure_s=0.01, iso=200)
    img = read_raw(path)
    assert img.exposure_s == 0.01 and img.iso == 200.0  # not float32's 0.009999999776
    path, _, _ = make_dng(tmp_path / "none.dng")
    assert read_raw(path).exposure_s is None


@pytest.mark.parametrize("pattern", ["RGGB", "GBRG"])
def test_demosaic_is_linear_and_normalized_like_the_mosaic(tmp_path, pattern):
    # a flat field per colour: R 0.2, G 0.5, B 0.8 of each pixel's own black-to-white range
    letter_value = {"R": 0.2, "G": 0.5, "B": 0.8}
    fraction = np.vectorize(letter_value.get)(np.array(list(pattern))[position_map()])
    path, _, _ = make_dng(tmp_path / "flat.dng", pattern, fraction=fraction)
    img = read_raw(path, demosaic=True)
    assert img.rgb.shape == (H, W, 3) and img.rgb.dtype == np.float32
    # 1 DN of rounding in the file and 1/65535 in LibRaw's output
    np.testing.assert_allclose(img.rgb.reshape(-1, 3).mean(axis=0), [0.2, 0.5, 0.8], atol=5e-4)
    assert img.rgb.reshape(-1, 3).std(axis=0).max() < 5e-4
    assert read_raw(path).rgb is None


def test_missing_and_corrupt_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.dng"):
        read_raw(tmp_path / "nothing.dng")
    junk = tmp_path / "junk.dng"
    junk.write_bytes(b"not a raw file at all" * 10)
    with pytest.raises(RawFormatError, match=r"junk\.dng.*LibRaw cannot decode"):
        read_raw(junk)
    path, _, _ = make_dng(tmp_path / "whole.dng")
    cut = tmp_path / "cut.dng"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(RawFormatError, match=r"cut\.dng"):
        read_raw(cut)


def test_camera_libraries_are_imported_only_when_used():
    code = "import sys, processing.raw, processing.hdr; print([m for m in ('rawpy', 'cv2') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


# ---------------------------------------------------------------- ROI means


def test_roi_mean_of_a_raw_is_per_colour_and_leaves_saturated_pixels_out(tmp_path):
    letter_value = {"R": 0.2, "G": 0.5, "B": 0.8}
    fraction = np.vectorize(letter_value.get)(np.array(list("GRBG"))[position_map()])
    fraction[4, 4] = 1.0  # a saturated green (GRBG: position (0, 0) is green)
    path, _, _ = make_dng(tmp_path / "roi.dng", "GRBG", fraction=fraction)
    stats = roi_mean(read_raw(path), (0, 8, 0, 8))
    np.testing.assert_allclose(stats.mean, [0.2, 0.5, 0.8], atol=2e-4)
    np.testing.assert_array_equal(stats.count, [16, 31, 16])
    np.testing.assert_array_equal(stats.saturated, [0, 1, 0])


def test_roi_mean_of_arrays():
    img = np.arange(12.0).reshape(3, 4)
    s = roi_mean(img, (1, 3, 0, 2))
    assert s.mean == pytest.approx(np.mean([4, 5, 8, 9])) and s.count == 4
    assert s.std_error == pytest.approx(np.std([4, 5, 8, 9], ddof=1) / 2)
    rgb = np.stack([img, 2 * img, 3 * img], axis=-1)
    sat = np.zeros((3, 4), bool)
    sat[1, 0] = True
    s = roi_mean(rgb, (1, 3, 0, 2), saturated=sat)
    np.testing.assert_allclose(s.mean, np.array([1, 2, 3]) * np.mean([5, 8, 9]))
    np.testing.assert_array_equal(s.saturated, [1, 1, 1])


def test_roi_mean_errors():
    with pytest.raises(ValueError, match="inside 3×4"):
        roi_mean(np.zeros((3, 4)), (0, 4, 0, 2))
    with pytest.raises(ValueError, match="no unsaturated pixel"):
        roi_mean(np.zeros((3, 4)), (0, 1, 0, 1), saturated=np.ones((3, 4), bool))


# ---------------------------------------------------------------- ROI decoding (the fast path)

#: Boxes (row0, row1, col0, col1) at even and odd offsets and sizes: an odd offset starts
#: the box inside a CFA cell, so its colours (and black levels) are the pattern shifted.
BOXES = [(0, H, 0, W), (4, 12, 6, 20), (3, 20, 5, 31), (1, 2, 1, 2), (7, 30, 0, 47), (0, 5, 43, 48), (31, 32, 0, W)]


def mixed_fraction():
    """Values across the range, with saturated (at and clipped above white) and dark (below
    black) pixels spread over every colour."""
    rng = np.random.default_rng(11)
    fraction = rng.uniform(0.0, 0.999, (H, W))
    fraction[rng.random((H, W)) < 0.08] = 1.0
    fraction[rng.random((H, W)) < 0.04] = 1.4  # clipped to the white level in the file
    fraction[rng.random((H, W)) < 0.08] = -0.02  # below black
    return fraction


def reference_decode(path, box):
    """The straightforward computation: the whole visible frame in float64 from rawpy's own
    per-pixel colours and black levels, normalized, then sliced."""
    import rawpy

    r0, r1, c0, c1 = box
    with rawpy.imread(str(path)) as raw:
        full = raw.raw_image_visible.astype(np.float64)
        colors = np.asarray(raw.raw_colors_visible).copy()
        black = np.asarray(raw.black_level_per_channel, dtype=float)
        white = float(raw.white_level)
    b = black[colors]
    mosaic = ((full - b) / (white - b)).astype(np.float32)
    return mosaic[r0:r1, c0:c1], (full >= white)[r0:r1, c0:c1], colors[r0:r1, c0:c1]


@pytest.mark.parametrize("pattern", PATTERNS)
def test_roi_decode_equals_the_whole_frame_reference(tmp_path, pattern):
    path, raw, expected = make_dng(tmp_path / "m.dng", pattern, fraction=mixed_fraction())
    whole = read_raw(path)
    assert whole.roi == (0, H, 0, W) and whole.frame_shape == (H, W)
    for box in BOXES:
        r0, r1, c0, c1 = box
        img = read_raw(path, roi=box)
        ref_mosaic, ref_sat, ref_colors = reference_decode(path, box)
        assert img.roi == box and img.frame_shape == (H, W)
        assert img.mosaic.shape == img.saturated.shape == img.colors.shape == (r1 - r0, c1 - c0)
        assert img.mosaic.dtype == np.float32
        # bit for bit: the same float32 values as the float64 computation rounded once
        np.testing.assert_array_equal(img.mosaic.view(np.int32), ref_mosaic.view(np.int32))
        np.testing.assert_array_equal(img.mosaic, whole.mosaic[r0:r1, c0:c1])
        np.testing.assert_array_equal(img.saturated, ref_sat)
        np.testing.assert_array_equal(img.colors, ref_colors)
        np.testing.assert_array_equal(img.colors, whole.colors[r0:r1, c0:c1])
        # the colours and blacks of an odd offset are the pattern's there, independently of rawpy
        letters = np.array(list(img.color_desc))[img.colors]
        np.testing.assert_array_equal(letters, np.array(list(pattern))[position_map()][r0:r1, c0:c1])
        black_here = np.asarray(BLACK_BY_POSITION)[position_map()][r0:r1, c0:c1]
        np.testing.assert_array_equal(img.black_levels[img.colors], black_here)
        np.testing.assert_allclose(img.mosaic, expected[r0:r1, c0:c1], rtol=0, atol=EPS32)
        assert (img.cfa_name, img.color_desc, img.white_level) == (whole.cfa_name, whole.color_desc, whole.white_level)
        np.testing.assert_array_equal(img.cfa_pattern, whole.cfa_pattern)
        np.testing.assert_array_equal(img.black_levels, whole.black_levels)
    # the mixture is what it claims to be: saturated and dark pixels of every colour
    for ch in range(4):
        assert whole.saturated[whole.colors == ch].any() and (whole.mosaic[whole.colors == ch] < 0).any()


def test_roi_mean_of_a_roi_decode_equals_the_whole_frames(tmp_path):
    path, _, _ = make_dng(tmp_path / "m.dng", "GBRG", fraction=mixed_fraction())
    whole = read_raw(path)
    for box in [(3, 20, 5, 31), (4, 12, 6, 20), (7, 30, 0, 47)]:
        img = read_raw(path, roi=box)
        for roi in (box, (box[0] + 1, box[1] - 2, box[2] + 3, box[3])):  # frame coordinates, inside the box
            a, b = roi_mean(img, roi), roi_mean(whole, roi)
            for field in ("mean", "std_error", "count", "saturated"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            assert a.saturated.sum() > 0  # saturated pixels were left out of both
    with pytest.raises(ValueError, match=r"m\.dng.*inside the box \(3, 20, 5, 31\)"):
        roi_mean(read_raw(path, roi=(3, 20, 5, 31)), (2, 20, 5, 31))


def test_roi_decode_takes_a_function_of_the_frame_size(tmp_path):
    path, _, _ = make_dng(tmp_path / "f.dng")
    seen = []

    def centre(h, w):
        seen.append((h, w))
        return h // 4, h - h // 4, w // 4 + 1, w - w // 4

    img = read_raw(path, roi=centre)
    assert seen == [(H, W)] and img.roi == centre(H, W)
    np.testing.assert_array_equal(img.mosaic, read_raw(path).mosaic[8:24, 13:36])


@pytest.mark.parametrize("box", [(0, H + 1, 0, W), (5, 5, 0, W), (-1, 4, 0, 4), (0, 4, 10, 2), (0, 4, 0)])
def test_roi_decode_refuses_boxes_outside_the_frame(tmp_path, box):
    path, _, _ = make_dng(tmp_path / "box.dng")
    with pytest.raises(ValueError, match=r"box\.dng") as info:
        read_raw(path, roi=box)
    assert not isinstance(info.value, RawFormatError) and "\n" not in str(info.value)


def test_roi_decode_names_missing_and_corrupt_files(tmp_path):
    box = (2, 10, 3, 9)
    with pytest.raises(FileNotFoundError, match="nothing.dng"):
        read_raw(tmp_path / "nothing.dng", roi=box)
    junk = tmp_path / "junk.dng"
    junk.write_bytes(b"not a raw file at all" * 10)
    with pytest.raises(RawFormatError, match=r"junk\.dng.*LibRaw cannot decode"):
        read_raw(junk, roi=box)
    path, _, _ = make_dng(tmp_path / "whole.dng")
    cut = tmp_path / "cut.dng"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(RawFormatError, match=r"cut\.dng") as info:
        read_raw(cut, roi=box)
    assert "\n" not in str(info.value)


def test_roi_decode_with_demosaic_cuts_the_box_from_the_whole_image(tmp_path):
    path, _, _ = make_dng(tmp_path / "d.dng", "GBRG")
    whole = read_raw(path, demosaic=True)
    img = read_raw(path, demosaic=True, roi=(3, 20, 5, 31))
    np.testing.assert_array_equal(img.rgb, whole.rgb[3:20, 5:31])
    np.testing.assert_array_equal(img.mosaic, whole.mosaic[3:20, 5:31])  # read before LibRaw rewrote its buffer


# ---------------------------------------------------------------- HDR merge

GAIN_E = 20000.0  # electrons between black and white
READ_NOISE_E = 3.0
EXPOSURES_S = np.array([1e-3, 4e-3, 1.6e-2, 6.4e-2])


def bracket(rate, seed=0, exposures=EXPOSURES_S):
    """Normalized frames of a scene of signal rate ``rate`` [1/s]: Poisson electrons, Gaussian
    read noise, clipped at the white level — the noise model merge_hdr assumes."""
    rng = np.random.default_rng(seed)
    t = exposures.reshape((-1,) + (1,) * rate.ndim)
    electrons = rng.poisson(GAIN_E * rate[None] * t) + rng.normal(0.0, READ_NOISE_E, (len(exposures),) + rate.shape)
    return np.minimum(electrons / GAIN_E, 1.0)


def test_merge_recovers_the_rate_within_its_stated_noise():
    rate = np.exp(np.random.default_rng(1).uniform(np.log(0.05), np.log(900.0), (100, 100)))
    rate[0, :10] = 1e5  # saturated in every exposure
    rate[1, :10] = 0.0  # black in every exposure
    h = merge_hdr(bracket(rate), EXPOSURES_S, read_noise=READ_NOISE_E, gain=GAIN_E)
    assert all(np.all(np.isfinite(a)) for a in (h.radiance, h.variance))
    np.testing.assert_array_equal(np.argwhere(h.no_valid), [[0, k] for k in range(10)])
    np.testing.assert_array_equal(np.argwhere(h.dark), [[1, k] for k in range(10)])
    np.testing.assert_allclose(h.radiance[0, :10], 0.95 / 1e-3)  # the lower bound, flagged
    assert np.all(np.abs(h.radiance[1, :10]) < 5 * np.sqrt(h.variance[1, :10]))  # 0 within noise
    ok = ~(h.no_valid | h.dark)
    z = (h.radiance - rate)[ok] / np.sqrt(h.variance[ok])
    assert abs(z.mean()) < 0.05 and 0.9 < z.std() < 1.1
    # the merge beats the best single exposure everywhere a longer one saturates
    assert np.median(h.exposures_used[ok]) >= 2


def test_merge_weights_beat_a_plain_average():
    rate = np.full((50, 50), 10.0)
    frames = bracket(rate, seed=2)
    h = merge_hdr(frames, EXPOSURES_S, read_noise=READ_NOISE_E, gain=GAIN_E)
    plain = (frames / EXPOSURES_S[:, None, None]).mean(axis=0)
    assert np.std(h.radiance - rate) < 0.5 * np.std(plain - rate)


def test_single_exposure_skips_the_merge(caplog):
    x = np.array([[0.1, 0.5], [0.97, -0.0001]])
    with caplog.at_level(logging.INFO, logger="processing.hdr"):
        h = merge_hdr(x[None], [0.01], read_noise=READ_NOISE_E, gain=GAIN_E)
    assert "HDR merge skipped" in caplog.text
    np.testing.assert_allclose(h.radiance[0], x[0] / 0.01)
    np.testing.assert_array_equal(h.no_valid, [[False, False], [True, False]])
    np.testing.assert_array_equal(h.dark, [[False, False], [False, True]])
    assert np.all(np.isfinite(h.variance)) and np.all(h.variance > 0)


def test_merge_respects_extra_saturation_masks():
    rate = np.full((4, 4), 10.0)
    frames = bracket(rate, seed=3)
    mask = np.zeros(frames.shape, bool)
    mask[:, 0, 0] = True
    h = merge_hdr(frames, EXPOSURES_S, read_noise=READ_NOISE_E, gain=GAIN_E, saturated=mask)
    assert h.no_valid[0, 0] and h.no_valid.sum() == 1


@pytest.mark.parametrize("kwargs, message", [
    (dict(exposures_s=[1e-3, 2e-3]), "one exposure time per image"),
    (dict(exposures_s=[1e-3, 2e-3, 0.0, 1.0]), "finite and > 0"),
    (dict(read_noise=0.0), "read_noise must be finite and > 0"),
    (dict(gain=-1.0), "gain must be finite and > 0"),
    (dict(saturation=1.5), r"saturation must lie in \(0, 1\]"),
    (dict(images=np.full((4, 2, 2), np.nan)), "non-finite"),
])
def test_merge_input_errors(kwargs, message):
    args = dict(images=np.zeros((4, 2, 2)), exposures_s=EXPOSURES_S, read_noise=READ_NOISE_E, gain=GAIN_E)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        merge_hdr(args.pop("images"), args.pop("exposures_s"), **args)


# ---------------------------------------------------------------- 8-bit cameras

GAMMA = 2.2
TIMES_8BIT = np.array([1, 4, 16, 64, 256], dtype=np.float32) / 256


def gamma_bracket(channels=None):
    rng = np.random.default_rng(4)
    shape = (64, 64) if channels is None else (64, 64, channels)
    irradiance = np.exp(rng.uniform(np.log(1e-3), 0.0, shape))
    imgs = [np.clip(np.rint(255 * np.clip(4 * irradiance * t, 0, 1) ** (1 / GAMMA)), 0, 255).astype(np.uint8)
            for t in TIMES_8BIT]
    return imgs, irradiance


@pytest.mark.parametrize("channels", [None, 3])
def test_debevec_recovers_a_gamma_response(channels):
    imgs, irradiance = gamma_bracket(channels)
    response = recover_response(imgs, TIMES_8BIT)
    assert response.shape == (256, 1 if channels is None else 3)
    z = np.arange(20, 236)
    ratio = response[z] / ((z / 255.0) ** GAMMA)[:, None]  # flat where the recovery is linear
    assert np.all(np.ptp(ratio, axis=0) / ratio.mean(axis=0) < 0.04)
    # linearized frames over their exposure agree with the scene up to one factor
    stack = np.array(imgs)
    lin = linearize(stack, response)
    assert lin.dtype == np.float32 and lin.shape == stack.shape
    rate = lin / TIMES_8BIT.reshape((-1,) + (1,) * imgs[0].ndim)
    mid = (stack > 20) & (stack < 235)
    q = rate[mid] / np.broadcast_to(irradiance, rate.shape)[mid]
    assert np.std(q) / np.median(q) < 0.03


def test_debevec_input_errors():
    imgs, _ = gamma_bracket()
    with pytest.raises(ValueError, match="8-bit"):
        recover_response([im.astype(np.uint16) for im in imgs], TIMES_8BIT)
    with pytest.raises(ValueError, match="exposure times"):
        recover_response(imgs, TIMES_8BIT[:2])
    with pytest.raises(ValueError, match=r"\(256, C\)"):
        linearize(imgs[0], np.ones(10))


def test_bracket_of_simulated_sensor_dngs_merges_to_the_electron_rate(tmp_path):
    """End to end through real files: the simulator's sensor model (Poisson, read noise,
    rounding, white-level clipping; per-position black levels, GBRG) → DNG → read_raw →
    merge_hdr with the per-pixel gain of each colour's black-to-white range."""
    from simulator.camera import Sensor, digitize, noise_rng

    sensor = Sensor(cfa_pattern="GBRG", black_level_dn=(500, 510, 520, 530), white_level_dn=16383,
                    e_per_dn=1.5, read_noise_e=3.0, full_well_e=None)
    rate_e = np.exp(np.random.default_rng(7).uniform(np.log(2e3), np.log(2e7), (64, 64)))  # e⁻/s
    exposures = np.array([1e-3, 8e-3, 6.4e-2])
    images, masks = [], []
    for k, t in enumerate(exposures):
        raw = digitize(rate_e * t, sensor, 1.0, noise_rng(0, ("bracket", k)))
        img = read_raw(write_dng(tmp_path / f"{k}.dng", raw, cfa_pattern="GBRG", black_level_dn=list(sensor.black_levels()),
                                 white_level_dn=sensor.white_level_dn, exposure_s=float(t)))
        assert img.exposure_s == t
        images.append(img.mosaic)
        masks.append(img.saturated)
    gain_e = (img.white_level - img.black_levels[img.colors]) * sensor.e_per_dn  # e⁻ per normalized unit
    h = merge_hdr(images, exposures, read_noise=sensor.read_noise_e, gain=gain_e, saturated=masks)
    expected = rate_e / gain_e
    assert not h.no_valid.any() and not h.dark.any()
    z = (h.radiance - expected) / np.sqrt(h.variance)
    assert abs(z.mean()) < 0.1 and 0.85 < z.std() < 1.15
    assert np.all(np.isin(h.exposures_used, [1, 2, 3])) and np.any(h.exposures_used == 1)  # a real bracket
