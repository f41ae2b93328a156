"""Physics checks applied to every model: non-negativity, reciprocity, isotropy, energy."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from processing.geometry import spherical_to_vector
from processing.models import CookTorrance, Lambert, ModifiedPhong, Phong, beckmann, directional_albedo, fresnel_dielectric, g_vcavity

from .model_zoo import MODELS

direction = st.tuples(st.floats(0.0, np.pi / 2 - 1e-6), st.floats(-np.pi, np.pi)).map(lambda tp: spherical_to_vector(*tp))
RECIPROCAL = [k for k, m in MODELS.items() if m.reciprocal]
CONSERVING = [k for k, m in MODELS.items() if m.energy_conserving]


@pytest.mark.parametrize("name", MODELS)
@given(wi=direction, wo=direction)
def test_non_negative_and_finite(name, wi, wo):
    f = MODELS[name].eval(wi, wo)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)


@pytest.mark.parametrize("name", RECIPROCAL)
@given(wi=direction, wo=direction)
def test_reciprocity(name, wi, wo):
    m = MODELS[name]
    assert np.allclose(m.eval(wi, wo), m.eval(wo, wi), rtol=1e-10, atol=1e-300)


@pytest.mark.parametrize("name", MODELS)
@given(wi=direction, wo=direction, angle=st.floats(-np.pi, np.pi))
def test_isotropy(name, wi, wo, angle):
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    m = MODELS[name]
    assert np.allclose(m.eval(wi @ rot.T, wo @ rot.T), m.eval(wi, wo), rtol=1e-9, atol=1e-300)


def test_classic_phong_is_neither_reciprocal_nor_energy_conserving():
    m = Phong(0.2, 0.5, 10.0)
    wi = spherical_to_vector(np.radians(20), 0.0)
    wo = spherical_to_vector(np.radians(60), np.pi)
    assert not np.isclose(m.eval(wi, wo), m.eval(wo, wi), rtol=1e-3)
    assert not m.reciprocal and not m.energy_conserving
    # kd without 1/π already reflects π·kd > 1 for kd = 0.4; and the 1/cos θi lobe at grazing
    assert directional_albedo(Phong(0.4, 0.0, 1.0), spherical_to_vector(0.3, 0.0)) == pytest.approx(0.4 * np.pi, rel=1e-6)
    assert directional_albedo(Phong(0.0, 0.9, 10.0), spherical_to_vector(np.radians(89), 0.0)) > 3.0


@pytest.mark.parametrize("name", CONSERVING)
def test_energy_conservation_over_a_theta_sweep(name):
    m = MODELS[name]
    p = m._params
    bound = p.get("kd", p.get("albedo", 0.0)) + p.get("ks", 0.0)
    theta = np.radians([0, 15, 30, 45, 60, 75, 85, 89, 89.9])
    a = directional_albedo(m, spherical_to_vector(theta, 0.4))
    assert np.all(a <= np.broadcast_to(bound, a.shape) + 1e-3)
    assert np.all(a >= 0)


@pytest.mark.parametrize("n", [0.0, 1.0, 10.0, 1e3, 1e6])
def test_modified_phong_lobe_albedo_is_ks_at_normal_incidence(n):
    assert directional_albedo(ModifiedPhong(0.0, 0.7, n), np.array([0, 0, 1.0])) == pytest.approx(0.7, abs=1e-6)


def test_white_furnace_for_lambert():
    theta = np.radians([0, 30, 60, 89, 89.99])
    assert np.allclose(directional_albedo(Lambert(1.0), spherical_to_vector(theta, 1.0)), 1.0, atol=1e-9)
    assert np.allclose(directional_albedo(Lambert([0.2, 1.0]), np.array([0, 0, 1.0])), [0.2, 1.0], atol=1e-9)


def test_gaussian_cook_torrance_need_not_conserve_energy():
    # The slides' Gaussian D is not normalized: a rough surface lit at grazing incidence
    # reflects more than it receives, a smooth one loses most of its specular energy.
    metal = 10.0 + 10.0j  # F ≈ 0.8–1 everywhere
    grazing = spherical_to_vector(np.radians(85), 0.0)
    rough = CookTorrance(0.0, 1.0, 0.5, metal, distribution="gaussian", fresnel="conductor", geometry="smith")
    assert not rough.energy_conserving
    assert directional_albedo(rough, grazing) > 1.1
    beck = CookTorrance(0.0, 1.0, 0.5, metal, distribution="beckmann", fresnel="conductor", geometry="smith")
    assert beck.energy_conserving and directional_albedo(beck, grazing) < 1.0
    smooth = CookTorrance(0.0, 1.0, 0.02, metal, distribution="gaussian", fresnel="conductor")
    f0 = directional_albedo(CookTorrance(0.0, 1.0, 0.02, metal, fresnel="conductor"), np.array([0, 0, 1.0]))
    # ∫ D cos θh dωh ≈ √(2π)·m against the π/4 a normalized slides' D integrates to
    assert directional_albedo(smooth, np.array([0, 0, 1.0])) == pytest.approx(f0 * 4 * np.sqrt(2 * np.pi) * 0.02 / np.pi, rel=0.02)


def slides_beckmann(cos_gamma, m):
    """The slides' D(γ) = 1/(4 m² cos⁴γ) · exp(−(tan γ / m)²), written out independently."""
    tan2 = (1 - cos_gamma**2) / cos_gamma**2
    return np.exp(-tan2 / m**2) / (4 * m**2 * cos_gamma**4)


@given(wi=direction, wo=direction, m=st.floats(0.02, 1.0), n=st.floats(1.05, 3.0), kd=st.floats(0, 1), ks=st.floats(0, 1))
def test_cook_torrance_equals_the_slides_form_and_the_normalized_form(wi, wo, m, n, kd, ks):
    ci, co = wi[2], wo[2]
    if ci < 1e-3 or co < 1e-3:
        return
    h = (wi + wo) / np.linalg.norm(wi + wo)
    F = fresnel_dielectric(np.clip(wi @ h, 0, 1), n)
    G = g_vcavity(wi, wo, h)
    slides = kd / np.pi + ks * F * G * slides_beckmann(h[2], m) / (np.pi * ci * co)
    normalized = kd / np.pi + ks * F * G * beckmann(h[2], m) / (4 * ci * co)
    model = CookTorrance(kd, ks, m, n).eval(wi, wo)
    assert model == pytest.approx(slides, rel=1e-9, abs=1e-300)
    assert model == pytest.approx(normalized, rel=1e-9, abs=1e-300)
