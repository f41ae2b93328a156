"""HDR from exposure brackets (processing.hdr): the noise-weighted merge against simulated
Poisson and read noise, the Debevec response of 8-bit cameras, a bracket of real DNG files."""

import logging

import numpy as np
import pytest

from processing.hdr import linearize, merge_hdr, recover_response
from processing.raw import read_raw
from simulator.dng import write_dng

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


def test_a_noise_free_bracket_merges_to_its_rate_with_the_model_variance():
    # Every exposure reads R·t exactly: the weighted mean is R whatever the weights, and Var(R)
    # is 1/Σ t²/V_k with V_k = (gain·R·t + read²)/gain² at the predicted signal (the
    # exposure that saturates, 6.4e-2 s at R = 20/s, left out).
    rate = np.array([[2.0, 20.0]])
    frames = np.minimum(rate[None] * EXPOSURES_S[:, None, None], 1.0)
    h = merge_hdr(frames, EXPOSURES_S, read_noise=READ_NOISE_E, gain=GAIN_E)
    np.testing.assert_allclose(h.radiance, rate, rtol=1e-12)
    used = [EXPOSURES_S, EXPOSURES_S[:3]]
    expected = [1.0 / np.sum(t * t / ((GAIN_E * r * t + READ_NOISE_E**2) / GAIN_E**2)) for r, t in zip(rate[0], used)]
    np.testing.assert_allclose(h.variance[0], expected, rtol=1e-12)
    np.testing.assert_array_equal(h.exposures_used, [[4, 3]])
    assert not h.no_valid.any() and not h.dark.any()


@pytest.mark.parametrize("kwargs, message", [
    (dict(iterations=-1), "iterations must be an integer >= 0, got -1"),
    (dict(iterations=True), "iterations must be an integer >= 0"),
    (dict(gain=np.ones(3)), r"gain of shape \(3,\) does not broadcast to the image shape \(2, 2\)"),
    (dict(black_threshold=0.99), r"black_threshold \S*0\.99\S* must lie below saturation 0\.95"),  # a numpy repr: np.float64(0.99)
    (dict(saturated=np.zeros((4, 2), bool)), r"saturated has shape \(4, 2\), the images \(4, 2, 2\)"),
])
def test_merge_names_the_argument_it_cannot_use(kwargs, message):
    args = {"read_noise": READ_NOISE_E, "gain": GAIN_E, **kwargs}
    with pytest.raises(ValueError, match=message):
        merge_hdr(np.zeros((4, 2, 2)), EXPOSURES_S, **args)


def test_linearize_and_recover_response_name_mismatched_images():
    imgs, _ = gamma_bracket(3)
    with pytest.raises(ValueError, match=r"a 3-channel response needs images with 3 channels on the last axis, got shape \(64, 64\)"):
        linearize(imgs[0][..., 0], np.ones((256, 3)))
    with pytest.raises(ValueError, match=r"image 1 is \(64, 64\), image 0 \(64, 64, 3\)"):
        recover_response([imgs[0], imgs[1][..., 0]], TIMES_8BIT[:2])
    with pytest.raises(ValueError, match="linearize: images must be uint8, got float64"):
        linearize(imgs[0].astype(float), np.ones(256))
    lut = np.arange(256, dtype=np.float32) / 255
    np.testing.assert_array_equal(linearize(imgs[0], lut), lut[imgs[0]])  # a grey table maps every channel alike
