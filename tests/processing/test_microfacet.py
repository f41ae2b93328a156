"""Microfacet distributions and shadowing terms (processing.microfacet) against their
normalization, textbook limits and identities."""

import numpy as np
import pytest

from processing.geometry import spherical_to_vector
from processing.microfacet import beckmann, g_smith_beckmann, g_vcavity, gaussian


def _hemisphere_integral(fn, m, n_theta=4000):
    # ∫ D(θh) cos θh dωh with a fine product rule in θ (D is isotropic), substituted u = θ²
    # so narrow lobes get points
    t = np.linspace(0, np.sqrt(np.pi / 2), n_theta) ** 2
    y = fn(np.cos(t), m) * np.cos(t) * np.sin(t) * 2 * np.pi
    return np.trapezoid(y, t)


@pytest.mark.parametrize("m", [1e-3, 0.01, 0.1, 0.3, 0.5, 1.0])
def test_beckmann_is_normalized(m):
    assert _hemisphere_integral(beckmann, m) == pytest.approx(1.0, rel=2e-4)


@pytest.mark.parametrize("m,expected", [(0.01, np.sqrt(2 * np.pi) * 0.01), (0.05, np.sqrt(2 * np.pi) * 0.05)])
def test_gaussian_is_not_normalized(m, expected):
    assert _hemisphere_integral(gaussian, m) == pytest.approx(expected, rel=1e-2)  # small-angle estimate


def test_distributions_at_extreme_roughness():
    c = np.cos(np.linspace(0, np.pi / 2, 1001))
    for m in (1e-4, 1e-3, 1.0):
        for fn in (beckmann, gaussian):
            d = fn(c, m)
            assert np.all(np.isfinite(d)) and np.all(d >= 0)
    assert beckmann(1.0, 1e-4) == pytest.approx(1 / (np.pi * 1e-8))
    assert beckmann(0.0, 0.5) == 0.0
    with pytest.raises(ValueError, match="roughness"):
        beckmann(1.0, 0.0)


def test_vcavity_geometry_term():
    wi = spherical_to_vector(0.3, 0.0)
    wo = spherical_to_vector(0.3, np.pi)
    assert g_vcavity(wi, wo, np.array([0, 0, 1.0])) == 1.0
    # grazing outgoing: masking reduces G towards 0
    wo = spherical_to_vector(np.radians(89.9), np.pi / 2)
    h = (wi + wo) / np.linalg.norm(wi + wo)
    g = g_vcavity(wi, wo, h)
    assert 0 < g < 0.05
    assert g_vcavity(wi, np.array([1.0, 0.0, 0.0]), h) == 0.0  # exactly on the horizon


def test_smith_limits():
    n = np.array([0.0, 0.0, 1.0])
    assert g_smith_beckmann(n, n, 0.5) == 1.0
    grazing = np.array([1.0, 0.0, 0.0])
    assert g_smith_beckmann(n, grazing, 0.5) == 0.0
    near = spherical_to_vector(np.radians(89.999), 0.0)
    assert 0 < g_smith_beckmann(n, near, 0.5) < 1e-3
