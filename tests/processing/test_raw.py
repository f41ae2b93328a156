"""Raw decoding (DNGs from the simulator's writer) and ROI means."""

import subprocess
import sys

import numpy as np
import pytest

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
