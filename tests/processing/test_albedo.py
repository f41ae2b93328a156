"""Directional albedo by quadrature (processing.albedo) against brute force, known limits and
its own conventions."""

import numpy as np
import pytest

from processing.albedo import directional_albedo
from processing.fresnel import fresnel_dielectric
from processing.geometry import spherical_to_vector
from processing.models import CookTorrance

from .model_zoo import MODELS


def test_directional_albedo_matches_brute_force_for_a_moderate_lobe():
    m = CookTorrance(0.1, 0.8, 0.3, 1.5, geometry="smith")
    wi = spherical_to_vector(np.radians(40), 0.0)
    t = np.linspace(0, np.pi / 2, 1501)
    p = np.linspace(-np.pi, np.pi, 1501)
    T, P = np.meshgrid(t, p, indexing="ij")
    f = m.eval(wi, spherical_to_vector(T, P)) * np.cos(T) * np.sin(T)
    brute = np.trapezoid(np.trapezoid(f, p, axis=1), t)
    assert directional_albedo(m, wi) == pytest.approx(brute, rel=1e-5)


@pytest.mark.parametrize("theta_deg", [0, 30, 60, 80, 89])
def test_directional_albedo_of_a_near_mirror_is_fresnel(theta_deg):
    # as m -> 0 the microfacet lobe is a mirror: albedo -> F(cos θi) (G -> 1)
    ci = np.cos(np.radians(theta_deg))
    a = directional_albedo(CookTorrance(0.0, 1.0, 1e-4, 1.5), spherical_to_vector(np.radians(theta_deg), 0.2))
    assert a == pytest.approx(fresnel_dielectric(ci, 1.5), abs=1e-5)


def test_directional_albedo_shapes_and_errors():
    wi = spherical_to_vector(np.radians([[0, 30], [60, 95]]), 0.0)
    a = directional_albedo(MODELS["lambert-rgb"], wi)
    assert a.shape == (2, 2, 3)
    assert np.all(a[1, 1] == 0)  # below the horizon
    with pytest.raises(ValueError, match="n must be"):
        directional_albedo(MODELS["lambert"], wi, n=1)


@pytest.mark.parametrize("theta_deg", [0.0, 60.0, 85.0])
def test_a_phong_lobe_cut_by_the_horizon_matches_an_independent_quadrature(theta_deg):
    # The mirror-space rule (rings around r, cut by the horizon in closed form) against a plain
    # product rule over the hemisphere: Gauss–Legendre in θo, the periodic trapezoid in φo
    # (exponentially accurate for a periodic integrand); converged to 1e-14 at half these
    # orders. At 85° much of the lobe around r lies below the horizon.
    m = MODELS["modified-phong"]
    wi = spherical_to_vector(np.radians(theta_deg), 0.7)
    x, w = np.polynomial.legendre.leggauss(400)
    t, wt = (x + 1) * np.pi / 4, w * np.pi / 4
    p = np.arange(1024) * 2 * np.pi / 1024
    T, P = np.meshgrid(t, p, indexing="ij")
    f = m.eval(wi, spherical_to_vector(T, P)) * np.cos(T) * np.sin(T)
    reference = (f.mean(axis=1) * 2 * np.pi) @ wt
    assert directional_albedo(m, wi) == pytest.approx(reference, rel=1e-6)  # the accuracy the docstring states


def test_the_albedo_of_nan_horizon_and_below_directions_follows_the_models_convention():
    wi = np.array([[np.nan, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.0, 1.0]])
    a = directional_albedo(MODELS["lambert"], wi)
    assert np.isnan(a[0]) and a[1] == 0.0 and a[2] == 0.0
    assert a[3] == pytest.approx(0.6, abs=1e-9)


@pytest.mark.parametrize("wi, n, match", [
    (np.zeros((2, 2)), 24, r"wi must have shape \(\.\.\., 3\), got \(2, 2\)"),
    (np.array([0.0, 0.0, 1.0]), 2.5, "n must be an integer >= 2, got 2.5"),
    (np.array([0.0, 0.0, 2.0]), 24, "directional_albedo wi"),
])
def test_bad_directions_and_orders_are_named(wi, n, match):
    with pytest.raises(ValueError, match=match):
        directional_albedo(MODELS["lambert"], wi, n=n)
