"""The sensor model: mosaic, noise statistics, seeding, saturation, clipping."""

import numpy as np
import pytest

from simulator.sensor import (
    DEFAULT_SENSITIVITY,
    Sensor,
    cfa_colour_map,
    decode_8bit,
    digitize,
    electron_rate,
    encode_8bit,
    noise_rng,
    sensitivity_from_optics,
)

H, W = 40, 60


def test_default_sensitivity_is_the_documented_optics():
    # 5 µm pixel, f/8: etendue 25e-12 m² · π/256 sr = 3.068e-13 m² sr; 0.5 e⁻ per photon,
    # 2.769e18 photons per joule at 550 nm.
    assert DEFAULT_SENSITIVITY == pytest.approx(3.068e-13 * 0.5 * 2.7687e18, rel=1e-3)
    assert sensitivity_from_optics(10e-6, 8.0, 0.5) == pytest.approx(4 * DEFAULT_SENSITIVITY)


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_mosaic_takes_each_pixels_own_colour(pattern):
    rad = np.zeros((H, W, 3))
    rad[..., 0], rad[..., 1], rad[..., 2] = 1.0, 10.0, 100.0
    sensor = Sensor(sensitivity=1.0, cfa_pattern=pattern)
    rate = electron_rate(rad, sensor)
    expect = {"R": 1.0, "G": 10.0, "B": 100.0}
    for dy in (0, 1):
        for dx in (0, 1):
            assert np.all(rate[dy::2, dx::2] == expect[pattern[2 * dy + dx]])
    np.testing.assert_array_equal(cfa_colour_map(pattern, 2, 2).ravel(), ["RGB".index(ch) for ch in pattern])


def test_grey_radiance_is_the_same_in_every_colour_and_per_colour_sensitivity_applies():
    rate = electron_rate(np.full((H, W), 2.0), Sensor(sensitivity=(1.0, 2.0, 3.0), cfa_pattern="RGGB"))
    assert np.all(rate[0::2, 0::2] == 2.0) and np.all(rate[1::2, 1::2] == 6.0)
    assert np.all(rate[0::2, 1::2] == 4.0) and np.all(rate[1::2, 0::2] == 4.0)


def test_mono_sensor_weights_the_channels():
    rad = np.zeros((H, W, 3))
    rad[..., 1] = 3.0
    rate = electron_rate(rad, Sensor(sensitivity=2.0, cfa_pattern=None, mono_weights=(0.2, 0.7, 0.1)))
    np.testing.assert_allclose(rate, 2.0 * 0.7 * 3.0)


def test_noise_statistics_follow_poisson_plus_read_noise():
    sensor = Sensor(cfa_pattern=None, black_level_dn=100, e_per_dn=2.0, read_noise_e=5.0, full_well_e=None)
    mu = np.full((200, 200), 900.0)
    raw = digitize(mu, sensor, 1.0, noise_rng(1, "stats")).astype(float)
    signal_e = (raw - 100) * 2.0
    assert signal_e.mean() == pytest.approx(900, abs=3 * np.sqrt(925 / raw.size) + 1)
    assert signal_e.var() == pytest.approx(900 + 25 + 4 / 12, rel=0.05)  # shot + read + quantization (in e⁻²)


def test_gain_divides_the_conversion_factor():
    sensor = Sensor(cfa_pattern=None, black_level_dn=0, e_per_dn=4.0)
    mu = np.full((4, 4), 1000.0)
    assert np.all(digitize(mu, sensor, 1.0, None) == 250)
    assert np.all(digitize(mu, sensor, 4.0, None) == 1000)


def test_same_seed_and_key_same_noise_other_key_or_seed_other_noise():
    sensor = Sensor()
    mu = np.full((H, W), 500.0)
    a = digitize(mu, sensor, 1.0, noise_rng(7, "view 3"))
    b = digitize(mu, sensor, 1.0, noise_rng(7, "view 3"))
    c = digitize(mu, sensor, 1.0, noise_rng(7, "view 4"))
    d = digitize(mu, sensor, 1.0, noise_rng(8, "view 3"))
    assert np.array_equal(a, b)
    assert np.mean(a != c) > 0.5 and np.mean(a != d) > 0.5


def test_saturation_clips_at_the_white_level_even_for_absurd_signals():
    sensor = Sensor()
    mu = np.array([[1e3, 1e6], [1e12, 1e30]])
    raw = digitize(mu, sensor, 1.0, noise_rng(0, "sat"))
    assert raw.dtype == np.uint16
    assert raw[0, 0] < sensor.white_level_dn
    assert np.all(raw.ravel()[1:] == sensor.white_level_dn)


def test_full_well_below_the_adc_range_saturates_there():
    sensor = Sensor(cfa_pattern=None, black_level_dn=0, e_per_dn=1.0, white_level_dn=65535, full_well_e=20000.0, read_noise_e=0.0)
    raw = digitize(np.full((3, 3), 1e6), sensor, 1.0, noise_rng(0, "fw"))
    assert np.all(raw == 20000)
    assert sensor.saturation_e(1.0) == 20000.0


def test_dark_frames_never_wrap_below_zero():
    # Black level 0: read noise pushes half the pixels negative; they must clip to 0,
    # not wrap around to 65535.
    sensor = Sensor(black_level_dn=0, read_noise_e=20.0)
    raw = digitize(np.zeros((100, 100)), sensor, 1.0, noise_rng(0, "dark"))
    assert raw.min() == 0 and raw.max() < 100
    assert 0.3 < np.mean(raw == 0) < 0.7


def test_negative_or_nan_free_electrons_only():
    sensor = Sensor()
    raw = digitize(np.array([[-5.0, 0.0]]), sensor, 1.0, None)
    assert np.all(raw == 512)


def test_eight_bit_response_round_trips():
    x = np.linspace(0, 1, 1001)
    v = encode_8bit(x, 2.2)
    assert v.dtype == np.uint8 and v[0] == 0 and v[-1] == 255
    assert encode_8bit(np.array([0.5]), 2.2)[0] == round(255 * 0.5 ** (1 / 2.2))
    np.testing.assert_array_equal(encode_8bit(decode_8bit(np.arange(256)), 2.2), np.arange(256))


def test_sensor_validates_its_parameters():
    with pytest.raises(ValueError, match="cfa_pattern"):
        Sensor(cfa_pattern="RGBG")
    with pytest.raises(ValueError, match="black levels"):
        Sensor(black_level_dn=20000)
    with pytest.raises(ValueError, match="white_level_dn"):
        Sensor(white_level_dn=70000)
    with pytest.raises(ValueError, match="seed"):
        noise_rng(-1, "x")
