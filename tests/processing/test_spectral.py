"""Node spectra: the CIE 1931 fit, luminance, linear sRGB and the three-band upsampling."""

import numpy as np
import pytest

from processing.spectral import RGBUpsampling, cie1931_xyz, luminance_weights, rgb_projection

LAMBDA = np.arange(360.0, 841.0, 20.0)


def test_cie_fit_matches_the_tabulated_observer():
    lam = np.arange(360.0, 831.0, 1.0)
    integrals = cie1931_xyz(lam).sum(axis=0)
    # the CIE 1931 2° tables (1 nm) integrate to 106.86 each; Wyman et al.'s fit is within 0.2 %
    np.testing.assert_allclose(integrals, 106.857, rtol=3e-3)
    assert float(cie1931_xyz(555.0)[1]) == pytest.approx(1.0, abs=5e-3)  # ȳ peaks at 555 nm at 1


@pytest.mark.parametrize("lam", [LAMBDA, np.array([360.0, 830.0]), np.array([550.0])])
def test_flat_spectrum_is_its_value_in_luminance_and_grey_in_rgb(lam):
    w = luminance_weights(lam)
    assert w.sum() == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(rgb_projection(lam) @ np.full(lam.size, 0.3), [0.3, 0.3, 0.3], rtol=1e-13)


def test_upsampling_projects_back_to_the_rgb():
    up = RGBUpsampling(LAMBDA)
    np.testing.assert_allclose(up.projection @ up.basis, np.eye(3), atol=1e-13)
    np.testing.assert_allclose(up.bands.sum(axis=1), 1.0, rtol=1e-15)
    rng = np.random.default_rng(3)
    rgb = rng.uniform(0.05, 0.9, (200, 3))
    rgb = rgb[np.all(rgb @ up.coefficients.T >= 0, axis=1)]  # the band coefficients' gamut: nothing clamped
    assert rgb.shape[0] > 100
    spectra = up.spectra(rgb)
    assert np.all(spectra >= 0)
    np.testing.assert_allclose(spectra @ up.projection.T, rgb, rtol=1e-12)


def test_grey_is_flat_and_saturated_colours_are_clamped():
    up = RGBUpsampling(LAMBDA)
    np.testing.assert_allclose(up.spectra([0.4, 0.4, 0.4]), 0.4, rtol=1e-12)
    red = up.spectra([1.0, 0.0, 0.0])
    assert red.min() == 0.0  # the raw spectrum dips below 0 in the green band (coefficient ≈ −0.04)
    assert np.all(np.abs(red @ up.projection.T - [1.0, 0.0, 0.0]) < 0.05)  # only the clamp's bit lost


def test_bad_wavelengths_are_refused():
    with pytest.raises(ValueError, match="increasing positive wavelengths"):
        RGBUpsampling([500.0, 400.0, 600.0])
    with pytest.raises(ValueError, match="at least 3 wavelengths"):
        RGBUpsampling([400.0, 600.0])
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        RGBUpsampling(LAMBDA).spectra([0.1, 0.2])
