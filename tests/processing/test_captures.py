"""Capture sets -> ROI signal rates: the ROI-only decode gives what the whole-frame
computation gives (simulated sensor DNGs: per-position black levels, noise, saturation)."""

import numpy as np
import pytest

from processing.captures import CaptureSettings, capture_rate
from processing.hdr import merge_hdr
from processing.raw import read_raw
from simulator.camera import Sensor, digitize, noise_rng
from simulator.dng import write_dng

EXPOSURES_S = [1e-3, 8e-3, 6.4e-2]
REPEATS = 2


def reference_capture_rate(files, exposures_s, repeats, settings=CaptureSettings()):
    """The straightforward computation: every frame decoded whole, binned into 2×2
    super-pixels, the central ROI cut from the super-pixel grid, then averaged or merged."""
    exposures = np.asarray(exposures_s, dtype=float)
    rates, problems = [], []
    for r in range(repeats):
        raws = [read_raw(files[e * repeats + r]) for e in range(len(exposures))]
        h, w = (raws[0].mosaic.shape[0] // 2) * 2, (raws[0].mosaic.shape[1] // 2) * 2
        sp = np.stack([0.25 * (m[0:h:2, 0:w:2] + m[0:h:2, 1:w:2] + m[1:h:2, 0:w:2] + m[1:h:2, 1:w:2])
                       for m in (raw.mosaic for raw in raws)])
        sat = np.stack([s[0:h:2, 0:w:2] | s[0:h:2, 1:w:2] | s[1:h:2, 0:w:2] | s[1:h:2, 1:w:2]
                        for s in (raw.saturated for raw in raws)])
        side = max(1, int(round(min(sp.shape[1:]) * settings.roi_fraction)))
        r0, c0 = (sp.shape[1] - side) // 2, (sp.shape[2] - side) // 2
        roi, roi_sat = sp[:, r0:r0 + side, c0:c0 + side], sat[:, r0:r0 + side, c0:c0 + side]
        gain = (raws[-1].white_level - float(np.mean(raws[-1].black_levels))) * settings.e_per_dn
        if len(exposures) > 1:
            hdr = merge_hdr(roi, exposures, read_noise=settings.read_noise_e, gain=gain, saturated=roi_sat)
            if hdr.no_valid.any():
                problems.append(f"{files[r]}: {int(hdr.no_valid.sum())} ROI pixel(s) saturated in every exposure; "
                                "add a shorter exposure to the bracket")
                rates.append(np.nan)
            else:
                rates.append(float(hdr.radiance.mean()))
        elif roi_sat[0].any():
            problems.append(f"{files[r]}: {int(roi_sat[0].sum())} ROI pixel(s) saturated; shorten the exposure")
            rates.append(np.nan)
        else:
            rates.append(float(roi[0].mean() / exposures[0]))
    return np.asarray(rates), tuple(problems)


def write_bracket(folder, pattern, shape, rate_e, name="c"):
    """DNGs of one capture set (exposure-major, REPEATS repeats) from the simulated sensor:
    per-position black levels all different, Poisson and read noise, white-level clipping."""
    sensor = Sensor(cfa_pattern=pattern, black_level_dn=(500, 517, 534, 551), white_level_dn=16383,
                    e_per_dn=1.5, read_noise_e=3.0, full_well_e=None)
    files = []
    for k, t in enumerate(EXPOSURES_S):
        for r in range(REPEATS):
            raw = digitize(rate_e * t, sensor, 1.0, noise_rng(0, (name, pattern, shape, k, r)))
            files.append(write_dng(folder / f"{name}_{k}_{r}.dng", raw, cfa_pattern=pattern,
                                   black_level_dn=list(sensor.black_levels()), white_level_dn=sensor.white_level_dn,
                                   exposure_s=t))
    return files, sensor


def scene(shape, seed=0):
    """Electron rates [e⁻/s] over four decades, a dark patch (0: only read noise, below black)
    and a bright one (saturates the longer exposures), both inside the central ROIs."""
    h, w = shape
    rate = np.exp(np.random.default_rng(seed).uniform(np.log(2e3), np.log(2e6), shape))
    rate[h // 2 - 3:h // 2 + 1, w // 2 - 2:w // 2 + 3] = 0.0
    rate[h // 2 + 1:h // 2 + 4, w // 2 - 5:w // 2 - 1] = 3e6
    return rate


def assert_same(files, exposures, repeats, settings):
    got = capture_rate(files, exposures, repeats, settings)
    rates, problems = reference_capture_rate(files, exposures, repeats, settings)
    # the same float32 super-pixels in the same order: the same rates, bit for bit
    np.testing.assert_array_equal(got.rates, rates)
    assert got.problems == problems and got.merged == (len(exposures) > 1)
    return got


@pytest.mark.parametrize("pattern", ["RGGB", "GBRG"])
@pytest.mark.parametrize("shape", [(64, 96), (46, 70)])  # (46, 70): odd super-pixel counts, an odd ROI offset
@pytest.mark.parametrize("fraction", [0.25, 0.5, 1.0])
def test_roi_rate_equals_the_whole_frame_computation(tmp_path, pattern, shape, fraction):
    files, sensor = write_bracket(tmp_path, pattern, shape, scene(shape))
    settings = CaptureSettings(read_noise_e=sensor.read_noise_e, e_per_dn=sensor.e_per_dn, roi_fraction=fraction)
    merged = assert_same(files, EXPOSURES_S, REPEATS, settings)
    assert np.all(np.isfinite(merged.rates))
    single = assert_same(files[:REPEATS], EXPOSURES_S[:1], REPEATS, settings)
    assert np.all(np.isfinite(single.rates))
    assert_same(files[:2 * REPEATS], EXPOSURES_S[:2], REPEATS, settings)
    # the longest exposure alone saturates in the bright patch: the same NaN and message
    longest = assert_same(files[-REPEATS:], EXPOSURES_S[-1:], REPEATS, settings)
    assert np.all(np.isnan(longest.rates)) and all("saturated; shorten the exposure" in p for p in longest.problems)
    # the dark patch really is below black in the shortest exposure
    assert (read_raw(files[0]).mosaic < 0).any()


def test_saturated_in_every_exposure_is_reported_like_the_whole_frame(tmp_path):
    shape = (48, 64)
    rate = scene(shape)
    rate[24, 32] = 1e9  # saturated even at 1 ms
    files, sensor = write_bracket(tmp_path, "BGGR", shape, rate)
    got = assert_same(files, EXPOSURES_S, REPEATS, CaptureSettings(read_noise_e=3.0, e_per_dn=1.5))
    assert np.all(np.isnan(got.rates)) and all("saturated in every exposure" in p for p in got.problems)


def test_undecodable_and_mismatched_files_are_named(tmp_path):
    shape = (48, 64)
    files, _ = write_bracket(tmp_path, "GRBG", shape, scene(shape))
    junk = tmp_path / "junk.dng"
    junk.write_bytes(b"not a raw file" * 20)
    bad = list(files)
    bad[REPEATS + 1] = junk  # exposure 1, repeat 1
    got = capture_rate(bad, EXPOSURES_S, REPEATS)
    assert np.isfinite(got.rates[0]) and np.isnan(got.rates[1])
    assert len(got.problems) == 1 and "junk.dng" in got.problems[0] and "LibRaw cannot decode" in got.problems[0]
    # a frame of another size in the bracket: the same box would not be the same ROI
    other, _ = write_bracket(tmp_path, "GRBG", (48, 80), scene((48, 80)), name="other")
    mixed = list(files)
    mixed[REPEATS] = other[REPEATS]  # exposure 1, repeat 0
    got = capture_rate(mixed, EXPOSURES_S, REPEATS)
    assert np.isnan(got.rates[0]) and np.isfinite(got.rates[1])
    assert len(got.problems) == 1 and "differ in size" in got.problems[0] and "other_1_0.dng 48×80" in got.problems[0]


@pytest.mark.parametrize("shape", [(40, 60), (41, 63, 3)])
def test_linear_npy_frames_take_the_same_roi(tmp_path, shape):
    rng = np.random.default_rng(5)
    files = []
    for k, t in enumerate(EXPOSURES_S):
        frame = np.clip(rng.uniform(0.0, 40.0, shape) * t, 0.0, 1.0)
        np.save(tmp_path / f"f{k}.npy", frame)
        files.append(tmp_path / f"f{k}.npy")
    full = capture_rate(files, EXPOSURES_S, 1)
    # reference: the whole frame's super-pixels, then the central ROI of them
    frames = [np.load(f) for f in files]
    frames = [(f.mean(axis=2), (f >= 0.999).any(axis=2)) if f.ndim == 3 else (f, f >= 0.999) for f in frames]
    h, w = (shape[0] // 2) * 2, (shape[1] // 2) * 2
    sp = np.stack([0.25 * (m[0:h:2, 0:w:2] + m[0:h:2, 1:w:2] + m[1:h:2, 0:w:2] + m[1:h:2, 1:w:2]) for m, _ in frames])
    sat = np.stack([s[0:h:2, 0:w:2] | s[0:h:2, 1:w:2] | s[1:h:2, 0:w:2] | s[1:h:2, 1:w:2] for _, s in frames])
    side = int(round(min(sp.shape[1:]) * 0.25))
    r0, c0 = (sp.shape[1] - side) // 2, (sp.shape[2] - side) // 2
    s = CaptureSettings()
    gain = (65535 - 0.0) * s.e_per_dn
    hdr = merge_hdr(sp[:, r0:r0 + side, c0:c0 + side], EXPOSURES_S, read_noise=s.read_noise_e, gain=gain,
                    saturated=sat[:, r0:r0 + side, c0:c0 + side])
    assert not hdr.no_valid.any()
    np.testing.assert_array_equal(full.rates, [float(hdr.radiance.mean())])
