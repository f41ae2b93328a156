"""Fresnel reflectance (processing.fresnel) against textbook values and identities."""

import numpy as np
import pytest

from processing.fresnel import fresnel_conductor, fresnel_dielectric, fresnel_schlick


def test_dielectric_textbook_values():
    assert fresnel_dielectric(1.0, 1.5) == pytest.approx(0.04, rel=1e-12)
    assert fresnel_dielectric(0.5, 1.5) == pytest.approx(0.0891867, rel=1e-6)
    assert fresnel_dielectric(0.0, 1.5) == 1.0


def test_dielectric_brewster_angle_has_no_p_reflection():
    n = 1.5
    c = np.cos(np.arctan(n))  # Brewster: Rp = 0, so F = Rs/2
    s = np.sqrt(1 - c * c)
    ct = np.sqrt(1 - (s / n) ** 2)
    rs = ((c - n * ct) / (c + n * ct)) ** 2
    assert fresnel_dielectric(c, n) == pytest.approx(rs / 2, rel=1e-12)


def test_dielectric_index_one_and_total_internal_reflection():
    c = np.linspace(0, 1, 101)
    assert np.all(fresnel_dielectric(c, 1.0) == 0.0)
    assert np.all(fresnel_schlick(c, 1.0) == 0.0)
    assert np.all(fresnel_conductor(c, 1.0, 0.0) == 0.0)
    n = 1 / 1.5
    critical = np.sqrt(1 - n * n)  # cos of the critical angle
    assert np.all(fresnel_dielectric(c[c < critical], n) == 1.0)
    assert np.all(fresnel_schlick(c[c < critical], n) == 1.0)
    assert np.all(fresnel_dielectric(c[c > critical + 1e-3], n) < 1.0)


def test_dielectric_near_index_one_keeps_its_digits():
    # F(c=1) = ((n-1)/(n+1))^2 exactly; with n = 1 + 1e-9 that is 2.5e-19
    n = 1 + 1e-9
    assert fresnel_dielectric(1.0, n) == pytest.approx(((n - 1) / (n + 1)) ** 2, rel=1e-6)


def test_conductor_reduces_to_dielectric_for_k_zero():
    c = np.linspace(0, 1, 57)
    for n in (1.2, 1.5, 3.0, 10.0):
        assert np.allclose(fresnel_conductor(c, n, 0.0), fresnel_dielectric(c, n), rtol=1e-12, atol=1e-15)


def test_conductor_extremes_are_bounded():
    c = np.linspace(0, 1, 201)[:, None]
    eta = np.array([0.05, 0.2, 1.0, 3.0, 10.0])
    for k in (0.0, 1.0, 5.0, 10.0):
        f = fresnel_conductor(c, eta, k)
        assert np.all(np.isfinite(f)) and np.all((f >= 0) & (f <= 1))
        grazing = f[0] if k > 0 else f[0][eta != 1.0]  # η = 1, k = 0 is no interface at all
        assert np.all(grazing == 1.0)


def test_schlick_is_close_to_exact_for_glass():
    c = np.linspace(0, 1, 101)
    assert np.max(np.abs(fresnel_schlick(c, 1.5) - fresnel_dielectric(c, 1.5))) < 0.04  # Schlick's known error for glass
    assert fresnel_schlick(1.0, 1.5) == pytest.approx(0.04)


def test_fresnel_rejects_impossible_cosines_and_indices():
    with pytest.raises(ValueError, match="cos_theta"):
        fresnel_dielectric(1.5, 1.5)
    with pytest.raises(ValueError, match="ior"):
        fresnel_dielectric(0.5, 0.0)
    with pytest.raises(ValueError, match="k must"):
        fresnel_conductor(0.5, 1.0, -1.0)
    assert np.isnan(fresnel_dielectric(np.nan, 1.5))
